/* mm_flow.h — measurement model of the downward optical-flow sensor (PAA3905-class), and the gyro
 * history it needs for derotation.
 *
 * The sensor accumulates image motion counts (dx, dy) over its window [t0, t1] and reports them at
 * read time. Calibration maps raw axes to body axes once (sign, swap) and scales counts to angle:
 *   phi_x = sign_x * scale * (swap ? dy : dx),  phi_y = sign_y * scale * (swap ? dx : dy)   [rad]
 * so that phi is positive when the ground appears to slide backwards/rightwards, i.e. for forward
 * (+x) / leftward (+y) motion. For a camera at body position r looking along body -z at distance D
 * (along its axis) to a flat surface, the flow rate over the window is
 *
 *   phi_x / T = (v_x + (w x r)_x) / D - w_y
 *   phi_y / T = (v_y + (w x r)_y) / D + w_x
 *
 * with v the body-frame velocity of the body origin and w the body rate averaged over the same
 * window. Derotation integrates the bias-corrected gyro over [t0 - latency, t1 - latency] (the
 * frame is exposed before it is read), so rotation cancels to the extent the gyro is right.
 * Solving for v:
 *   v_x = D (phi_x / T + w_y) - (w x r)_x,   v_y = D (phi_y / T - w_x) - (w x r)_y,
 *   D   = h_cam / R33,  h_cam = z + (R r)_z.
 * The lateral filter (lateral.h) uses v as a measurement of the world-frame velocity through
 * v_body = R^T v_world.
 *
 * Gating, beside the model: surface quality below min_squal, |phi/T| above max_rate (the sensor
 * saturates), camera height below min_height (out of focus) or above max_height, tilt beyond
 * max_tilt, an empty or over-long window, non-finite values.
 *
 * Saturation as a bound (sat_frac > 0): a PAA3905-class sensor clamps each axis's counts at its
 * max rate, so a clamped axis reads LOW and passes a |phi/T| > max_rate test (the flight software
 * measures T between reports on its tick grid, one tick longer than the frame for most reports,
 * and its scale differs from the sensor's by a few %: a clamped 7.4 rad/s reads ~6.8 rad/s).
 * With sat_frac > 0, an axis reading |phi/T| >= sat_frac * max_rate is taken as clamped: the true
 * rate is at least the reading, in its sign, so its v_body_ms is a one-sided bound
 *   sign(phi) * v_true >= sign(phi) * v_body_ms   (bit i of bound_axes)
 * and the frame is not rejected: the other axis is still a measurement (lateral.h uses a bound
 * only where the estimate violates it). sat_frac = 0: the whole frame is rejected above max_rate.
 */
#ifndef HOVERFLY_MM_FLOW_H
#define HOVERFLY_MM_FLOW_H

#include "hoverfly/calibration.h"
#include "hoverfly/hf_math.h"

#define HF_GYRO_HISTORY 48 /* 100 ms at 480 Hz: covers window + latency */

typedef struct {
    uint32_t t_us[HF_GYRO_HISTORY];   /* end of the interval the sample covers */
    float dt_s[HF_GYRO_HISTORY];      /* length of that interval */
    hf_vec3_t rate[HF_GYRO_HISTORY];
    hf_vec3_t angle_rad[HF_GYRO_HISTORY]; /* rate * dt_s, computed once at push: a window adds
                                           * its full samples' increments without scaling */
    uint32_t head;                    /* index of the newest sample */
    uint32_t count;
} hf_gyro_history_t;

void hf_gyro_history_init(hf_gyro_history_t *h);
void hf_gyro_history_push(hf_gyro_history_t *h, uint32_t t_us, float dt_s, hf_vec3_t rate_rads);
/* Integral of the body rate over [t_start, t_end] (rad), piecewise constant per sample;
 * outside the stored span the nearest sample's rate is extended. A sample wholly inside the
 * window adds its stored increment (rate * dt_s); only the partly covered ones are scaled. */
hf_vec3_t hf_gyro_history_integrate(const hf_gyro_history_t *h, uint32_t t_start_us,
                                    uint32_t t_end_us);

typedef struct {
    float lever_m[3];        /* camera position in the body frame */
    float latency_s;         /* exposure-to-report delay of the frame */
    float min_squal;
    float max_rate_rads;
    float min_height_m;
    float max_height_m;
    float max_tilt_rad;
    float max_window_s;
    float noise_rads;        /* 1-sigma flow-rate noise besides quantisation */
    float use_lever_arm;     /* 1: include (w x r); 0: ignore the lever arm */
    float use_window;        /* 1: derotate with gyro over the shifted window; 0: instantaneous rate */
    float sat_frac;          /* > 0: an axis at >= sat_frac * max_rate is a lower bound (see above);
                                0: a frame above max_rate is rejected */
} hf_flow_params_t;

typedef enum {
    HF_FLOW_OK = 0,
    HF_FLOW_REJECT_VALUE = 1,
    HF_FLOW_REJECT_QUALITY = 2,
    HF_FLOW_REJECT_SATURATED = 3,
    HF_FLOW_REJECT_HEIGHT = 4,
    HF_FLOW_REJECT_TILT = 5,
    HF_FLOW_REJECT_WINDOW = 6,
} hf_flow_status_t;

typedef struct {
    float v_body_ms[2];      /* measured body-frame velocity of the body origin, x and y */
    float sigma_ms;          /* 1-sigma per axis */
    float rate_rads[2];      /* calibrated flow rate phi/T */
    float derot_rads[2];     /* mean body rate (w_x, w_y) used for derotation */
    uint8_t status;          /* hf_flow_status_t */
    uint8_t bound_axes;      /* bit i: axis i clamped, v_body_ms[i] a bound in the sign of rate_rads[i] */
} hf_flow_measurement_t;

/* The parameters' trigonometry, computed once (hf_flow_trig_init, at hf_flight_init) instead of on
 * every frame. */
typedef struct {
    float cos_max_tilt;      /* cos(max_tilt_rad) */
} hf_flow_trig_t;

void hf_flow_params_default(hf_flow_params_t *p);
void hf_flow_trig_init(hf_flow_trig_t *t, const hf_flow_params_t *p);
/* trig: hf_flow_trig_init(p), or NULL to compute it here (tests, one-off calls).
 * window_s: T; w_window: body-rate integral over the shifted window (rad); w_now: current rate.
 * z_m: estimated height of the body origin. */
hf_flow_measurement_t hf_flow_measure(const hf_flow_params_t *p, const hf_flow_trig_t *trig,
                                      const hf_calibration_t *cal, int16_t dx, int16_t dy, uint8_t squal,
                                      float window_s, hf_vec3_t w_window_rad, hf_vec3_t w_now_rads,
                                      float z_m, hf_quat_t q);

#endif
