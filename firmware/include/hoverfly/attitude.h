/* attitude.h — Mahony nonlinear complementary filter (gyro + accelerometer), after
 * Mahony, Hamel & Pflimlin, "Nonlinear complementary filters on the special orthogonal group",
 * IEEE TAC 2008 (the "explicit complementary filter" with a single vector measurement).
 *
 *   w_hat   = w_m - b_prior - b_int                    (bias-corrected body rate)
 *   v_hat   = R(q)^T e_z                               (world up, predicted in the body frame)
 *   e       = (a_m / |a_m|) x v_hat                    (correction axis)
 *   b_int  <- clamp(b_int - ki * w * e * dt, +-bias_limit) (optional integral term, anti-windup;
 *                                              weighted like the correction, off during start-up)
 *   q      <- q (x) exp(0.5 * (w_hat + k * e) * dt)    (exact exponential-map integration)
 *
 * with k = kp_startup during the first startup_s, kp afterwards, times an accelerometer weight in
 * [0, 1] that drops when |a_m| is far from g (the vehicle accelerates, or is shaken) or far from the
 * specific force the commanded thrust implies (contact, tether pull, collision). An optional
 * first-order low-pass on a_m (acc_lpf_hz) removes flapping vibration from the correction only.
 *
 * World-frame accelerometer filter (acc_world_lpf_hz > 0, after the start-up window): instead of
 * the per-sample direction a/|a|, the correction uses a low-pass of the specific force expressed
 * in the world frame, whose mean is gravity whatever the vehicle does as long as its velocity
 * stays bounded (f = dv/dt + g e_z):
 *   a'      = a_c + (w_hat (dt - tau_c)) x a_c        (a_c, the accelerometer after acc_lpf_hz's
 *                                                       low-pass of lag tau_c, rotated to the
 *                                                       attitude it describes: the end of this
 *                                                       step minus tau_c, so gyro and accelerometer
 *                                                       align; without this the filter loses
 *                                                       ~0.05 deg on BROAD)
 *   f      <- f + alpha (R(q) a' - f),  alpha = c dt / (1 + c dt),  c = 2 pi acc_world_lpf_hz
 *   e       = R(q)^T (f_y, -f_x, 0) / |f|              (= (f/|f|) x e_z seen in the body frame)
 * With the proportional gain this is a second-order low-pass of the inclination (natural
 * frequency sqrt(kp c), damping 1 / (2 sqrt(kp / c))) that averages linear acceleration out
 * instead of rejecting samples: the |a| gates act only in the start-up window then (a weight that
 * drops the high-acceleration half of every manoeuvre would bias the average), acc_weight = 1,
 * and the start-up window (fast gain, per-sample correction) ends early when the drive starts.
 * In flight the accelerometer reads the thrust axis at every instant, but its world-frame mean is
 * still gravity, so the same filter holds on the robot.
 *
 * Rest detection and bias learning at rest (rest_bias_hz > 0; after VQF, Laidig & Seel 2023):
 *   w_lp, a_lp  low-passes (rest_lpf_hz) of the raw gyro and accelerometer, drive off (held on)
 *   at rest     when |w_m - w_lp| < rest_gyro_rads and |a_m - a_lp| < rest_acc_ms2 have held
 *               for rest_min_s, and the drive is off (specific_thrust = 0)
 *   b_rest     <- b_rest + k w_hat,  k = min(1, 2 pi rest_bias_hz dt)   (a running mean of the
 *               bias each sample shows, w_m - b_prior - b_int = b_rest + w_hat), only while that
 *               value is inside |.| < bias_limit (a turntable at a steady rate is still, not at
 *               rest); the integral term is frozen at rest
 * b_rest is subtracted only while the drive is off: flapping shifts the bias, so in flight the
 * flight-calibrated prior (plus the integral term) applies, not the bias measured on the bench.
 *
 * No magnetometer: yaw is integrated gyro and drifts with the residual yaw-gyro bias.
 * A non-finite sample is skipped (counted); a non-finite q, accelerometer low-pass or bias
 * re-initialises from the sample at hand (learned biases forgotten); a non-finite low-pass of the
 * world filter or the rest detector restarts from the sample in place.
 *
 * Cost (Cortex-M4F, -O2, QEMU instruction count of this call over a BROAD segment, rest then
 * motion, and a simulated hover): paper configuration ~300 instructions per update, hoverfly
 * ~470 (max ~490, on samples at rest).
 */
#ifndef HOVERFLY_ATTITUDE_H
#define HOVERFLY_ATTITUDE_H

#include "hoverfly/hf_math.h"

typedef struct {
    float kp;               /* rad/s per unit error: proportional correction gain */
    float ki;               /* integral gain (0 disables the online bias estimate) */
    float kp_startup;       /* fast gain while converging after init */
    float startup_s;
    float bias_limit_rads;  /* anti-windup clamp on each integral bias component */
    float acc_gate_g_frac;  /* weight -> 0 when ||a|-g| reaches this fraction of g; 0 = off */
    float acc_gate_thrust_frac; /* weight -> 0 when ||a|-T/m| reaches this fraction of g; 0 = off */
    float acc_lpf_hz;       /* low-pass on the accelerometer used for correction; 0 = off */
    float max_dt_s;         /* longer gaps between samples are clamped (a stall is not rotation) */
    float acc_world_lpf_hz; /* world-frame low-pass of the specific force for the correction; 0 = off */
    float rest_lpf_hz;      /* rest detection: low-pass of gyro and accelerometer */
    float rest_gyro_rads;   /* rest: |w - w_lp| below this ... */
    float rest_acc_ms2;     /* ... and |a - a_lp| below this ... */
    float rest_min_s;       /* ... for this long */
    float rest_bias_hz;     /* bandwidth of the bias learning at rest; 0 = no rest detection */
} hf_attitude_params_t;

typedef struct {
    hf_attitude_params_t p;
    hf_quat_t q;            /* body-to-world */
    hf_vec3_t rate_rads;    /* bias-corrected body rate (output) */
    hf_vec3_t bias_int_rads;/* integral-term bias estimate (added to the prior bias) */
    hf_vec3_t bias_prior_rads;
    hf_vec3_t acc_filt_ms2;
    hf_vec3_t error;        /* last correction axis e */
    float acc_weight;       /* last accelerometer weight in [0, 1] */
    float time_s;           /* time since init */
    uint32_t last_t_us;
    uint32_t rejected_samples;
    bool initialized;       /* q set from a first accelerometer sample */
    bool has_last_t;
    bool at_rest;           /* rest detected (rest_bias_hz > 0) */
    hf_vec3_t acc_world_ms2;/* world-frame low-pass of the specific force (acc_world_lpf_hz) */
    hf_vec3_t gyro_lp_rads; /* rest detector low-passes */
    hf_vec3_t acc_lp_ms2;
    hf_vec3_t bias_rest_rads; /* bias learned at rest, subtracted while the drive is off */
    float rest_s;           /* how long the rest conditions have held */
} hf_attitude_t;

void hf_attitude_params_default(hf_attitude_params_t *p);
void hf_attitude_init(hf_attitude_t *s, const hf_attitude_params_t *p, hf_vec3_t bias_prior_rads);
/* One IMU sample. specific_thrust_ms2: commanded thrust / mass (0 when not flying, disables that
 * gate). Returns false when the sample was rejected. */
bool hf_attitude_update(hf_attitude_t *s, uint32_t t_us, hf_vec3_t gyro_rads, hf_vec3_t acc_ms2,
                        float specific_thrust_ms2);
/* Keep q and the bias, restart the fast-gain window (e.g. after landing). */
void hf_attitude_restart_convergence(hf_attitude_t *s);

#endif
