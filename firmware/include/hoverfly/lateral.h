/* lateral.h — Kalman filter on x = [vx, vy] (world-frame horizontal velocity), 2x2 matrices, and
 * lateral position by integrating it.
 *
 * Predict every tick with the thrust tilt and the flapping counter-force drag:
 *   a_xy = (R e_z)_xy * T / m - c_drag * v,   v += a_xy dt,
 *   P = A P A^T + (q_acc dt)^2 I,  A = (1 - c_drag dt) I
 * Update with a flow-derived body-frame velocity y = [v_bx, v_by] (mm_flow.h):
 *   y = H v + R^T[0:2, 2] vz,   H = R^T[0:2, 0:2]   (rows of R^T for the body x and y axes)
 * Innovation gate: nu^T S^-1 nu > gate^2 rejects (gate 0 = off). A gate must not lock the filter
 * out: after gate_reset_after consecutive rejections of flow that passed every quality check, the
 * model is what is wrong (a coast through saturation or a take-off tip left the velocity far off),
 * so the velocity is re-initialised from the measurement, v = H^-1 (y - R^T[0:2, 2] vz), with
 * P = sigma^2 I, and gate_resets counts it.
 *
 * A frame with a clamped axis (mm_flow.h, bound_axes; the hoverfly stack) is used axis by axis:
 * a measured axis as a scalar update (gated), a bound only where the estimate violates it, as a
 * measurement at the bound (ungated).
 *
 * Coast: when flow is rejected (saturated above max_rate, out of focus below min_height, low
 * surface quality, tilt) the filter keeps predicting with the thrust-tilt model and drag, so the
 * velocity decays towards what the commanded tilt sustains and P grows; position keeps integrating.
 * After stale_s without an accepted sample, valid goes false.
 *
 * Position: x += vx dt (the paper's plain integration); origin set by hf_lateral_reset.
 *
 * Tilt-bias states (bias_noise_ms2 > 0; the hoverfly stack): x = [vx, vy, bx, by], b an
 * acceleration the thrust-tilt model misses, held in the HEADING frame (yaw psi of the last flow
 * update) because its main source is body-fixed: an IMU tilt against the thrust axis (zero-g
 * offset, mounting) that the attitude filter reads as level, g * tilt = 0.25 m/s^2 for 1.4 deg.
 *   v += (a_xy + Rz(psi) b) dt,  b a random walk of density bias_noise_ms2 (m/s^2 / sqrt(s))
 *   F = [[d I, dt Rz], [0, I]],  P = F P F^T + diag((q_acc dt)^2 I, bias_noise^2 dt I)
 * with P = [[P (vv), Pvb], [Pvb^T, Pbb]]; a flow update corrects b through Pvb (H = [H_v, 0]). It
 * also absorbs any slow world-steady force (tether, a module's lift mismatch not trimmed out).
 * |b| is clamped at max_bias_ms2 per component. bias_noise_ms2 = 0: the 2-state filter, exactly
 * as before. hf_lateral_reset keeps b (a property of the robot) and zeroes Pvb.
 */
#ifndef HOVERFLY_LATERAL_H
#define HOVERFLY_LATERAL_H

#include "hoverfly/mm_flow.h"

typedef struct {
    float accel_noise_ms2;
    float drag_per_s;        /* flapping counter-force damping / mass (1/s) */
    float gate_sigma;        /* 0 = off */
    float stale_s;
    float p0_v_m2s2;
    float gate_reset_after;  /* consecutive gate rejections of good-quality flow after which the
                                velocity is re-initialised from the measurement (0 = never) */
    float bias_noise_ms2;    /* tilt-bias random walk, m/s^2 per sqrt(s) (0 = no bias states) */
    float p0_bias_ms2;       /* 1-sigma prior of each bias component (m/s^2) */
    float max_bias_ms2;      /* clamp on each component (m/s^2) */
    float cov_lazy;          /* 1: hf_lateral_predict leaves the covariance to hf_lateral_propagate,
                                which propagates it over the time since (once before an update);
                                0: every predict propagates it */
    float release_thrust_frac; /* on the gear in a take-off the estimate is held (velocity 0)
                                until the thrust exceeds this fraction of the weight (flight.c);
                                0: until the take-off is airborne (the ToF sees the rise) */
} hf_lateral_params_t;

typedef struct {
    hf_lateral_params_t p;
    float v_ms[2];
    float pos_m[2];
    float P[2][2];
    float last_innovation_ms[2];
    float since_update_s;
    uint32_t accepted, rejected;
    uint8_t last_status;     /* hf_flow_status_t */
    bool valid;
    uint32_t gate_run;       /* consecutive innovation-gate rejections */
    uint32_t gate_resets;    /* re-initialisations from the measurement */
    float bias_ms2[2];       /* tilt-bias acceleration, heading frame (bias_noise_ms2 > 0) */
    float Pvb[2][2];         /* cov(v world, b heading) */
    float Pbb[2][2];
    float heading_cs[2];     /* cos, sin of the heading at the last flow update */
    float cov_dt_s;          /* cov_lazy: the time the covariance has not been propagated over */
    float cov_q2;            /* and the process noise of those predicts, (accel_noise_ms2 dt)^2 each */
} hf_lateral_t;

void hf_lateral_params_default(hf_lateral_params_t *p);
void hf_lateral_init(hf_lateral_t *s, const hf_lateral_params_t *p);
void hf_lateral_reset(hf_lateral_t *s, float x_m, float y_m);
void hf_lateral_predict(hf_lateral_t *s, float dt_s, float ax_ms2, float ay_ms2);
/* cov_lazy: the covariance over the predicts since the last propagation, as one step of their
 * summed time (its damping 1 - drag dt over the sum) with their summed process noise; a no-op
 * when nothing is pending. */
void hf_lateral_propagate(hf_lateral_t *s);
bool hf_lateral_update(hf_lateral_t *s, const hf_flow_measurement_t *m, hf_quat_t q, float vz_ms);
void hf_lateral_integrate(hf_lateral_t *s, float dt_s);

#endif
