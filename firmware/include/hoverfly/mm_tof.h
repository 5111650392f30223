/* mm_tof.h — measurement model of the downward time-of-flight sensor (TMF8806-class).
 *
 * The sensor sits at r (body frame, from the altitude reference point = the body origin at the
 * centre of mass) and looks along body -z with a cone of full angle fov. It reports one distance
 * d per reading. With tilt theta (cos theta = R33) over a flat surface, the estimator's altitude z
 * (height of the body origin above the surface below it) follows from
 *
 *   h_sensor = d_corr * c(theta),    d_corr = d - offset
 *   z        = h_sensor - (R r)_z
 *
 * where c() is the tilt model:
 *   HF_TOF_TILT_AXIS:  c = cos(theta)                 — the ray along the sensor axis (d * R33)
 *   HF_TOF_TILT_CONE:  c = cos(max(0, theta - fov/2)) — a histogram-peak sensor reports the nearest
 *                      large surface within its cone: the perpendicular distance while the vertical
 *                      is still inside the cone, the cone edge beyond that
 *   HF_TOF_TILT_NONE:  c = 1
 *
 * The measurement is the height under the robot: over a step (an obstacle, a flower) it jumps by
 * the step height. The altitude filter decides what to do with that (altitude.h).
 *
 * Gating, beside the model (as PX4 EKF2 keeps it): reliability below min_reliability, distance
 * outside [min_range, max_range], tilt beyond max_tilt, or a non-finite value -> rejected.
 */
#ifndef HOVERFLY_MM_TOF_H
#define HOVERFLY_MM_TOF_H

#include "hoverfly/hf_math.h"

enum { HF_TOF_TILT_NONE = 0, HF_TOF_TILT_AXIS = 1, HF_TOF_TILT_CONE = 2 };

typedef struct {
    float lever_m[3];       /* sensor position in the body frame */
    float fov_rad;          /* full cone angle */
    float tilt_model;       /* HF_TOF_TILT_* (stored as float for the parameter table) */
    float min_range_m;
    float max_range_m;
    float max_tilt_rad;
    float min_reliability;  /* 0..63 */
    float noise_m;          /* 1-sigma at 0 m */
    float noise_per_m;      /* added sigma per metre of range */
} hf_tof_params_t;

typedef enum {
    HF_TOF_OK = 0,
    HF_TOF_REJECT_VALUE = 1,
    HF_TOF_REJECT_RANGE = 2,
    HF_TOF_REJECT_RELIABILITY = 3,
    HF_TOF_REJECT_TILT = 4,
} hf_tof_status_t;

/* The parameters' trigonometry, computed once (hf_tof_trig_init, at hf_flight_init) instead of on
 * every sample: a sin/cos costs ~80 instructions on the M4. Same values, same results. */
typedef struct {
    float cos_max_tilt;     /* cos(max_tilt_rad) */
    float sin_half_fov;     /* sin(fov_rad / 2), cos(fov_rad / 2): the cone model */
    float cos_half_fov;
} hf_tof_trig_t;

typedef struct {
    float z_m;              /* height of the body origin above the surface below */
    float sigma_m;          /* 1-sigma of z_m */
    uint8_t status;         /* hf_tof_status_t */
    uint8_t reserved[3];    /* 0: the padding as a field, so a copy of the struct is the same bytes
                               on every build (the recorder's snapshots copy hf_flight_t whole) */
} hf_tof_measurement_t;

void hf_tof_params_default(hf_tof_params_t *p);
void hf_tof_trig_init(hf_tof_trig_t *t, const hf_tof_params_t *p);
/* trig: hf_tof_trig_init(p), or NULL to compute it here (tests, one-off calls). */
hf_tof_measurement_t hf_tof_measure(const hf_tof_params_t *p, const hf_tof_trig_t *trig, float distance_m,
                                    float offset_m, uint8_t reliability, hf_quat_t q);

#endif
