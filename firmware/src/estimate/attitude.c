/* attitude.c — Mahony explicit complementary filter; equations in attitude.h.
 *
 * The update runs at the IMU rate on the MCU, so it is written for cost (under 500 instructions
 * per update on a Cortex-M4F for the hoverfly configuration, firmware/ports/cortex-m4): the
 * vector helpers are hf_math.h's inline ones, the exponential-map step is spelled out (the same
 * operations as hf_q_from_rotvec, hf_q_mul and hf_q_normalize, so the same bits), and the
 * state's finiteness is checked on sums instead of element by element. */
#include "hoverfly/attitude.h"

#include <string.h>

HF_COLD void hf_attitude_params_default(hf_attitude_params_t *p) {
    /* The paper's configuration: proportional correction only, the prior bias fixed. */
    p->kp = 1.0f;            /* rad/s per unit error: ~0.16 Hz crossover (tilt from accel below it) */
    p->ki = 0.0f;
    p->kp_startup = 10.0f;   /* converges a 30 deg start error in well under a second */
    p->startup_s = 1.0f;
    p->bias_limit_rads = 0.1f;
    p->acc_gate_g_frac = 0.0f;
    p->acc_gate_thrust_frac = 0.0f;
    p->acc_lpf_hz = 0.0f;
    p->max_dt_s = 0.02f;
    p->acc_world_lpf_hz = 0.0f; /* paper: the per-sample Mahony correction */
    p->rest_lpf_hz = 2.0f;      /* rest detector after VQF's: thresholds 2 deg/s and 0.5 m/s^2 */
    p->rest_gyro_rads = 0.035f; /* around low-passes of the raw samples, held 1.5 s */
    p->rest_acc_ms2 = 0.5f;
    p->rest_min_s = 1.5f;
    p->rest_bias_hz = 0.0f;     /* paper: the prior bias only */
}

static inline hf_vec3_t clamp_v3(hf_vec3_t v, float lim) {
    return hf_v3(hf_clampf(v.x, -lim, lim), hf_clampf(v.y, -lim, lim), hf_clampf(v.z, -lim, lim));
}

/* R(q)^T (x, y, 0): hf_q_rotate_inv for a horizontal world vector, its zero terms folded */
static inline hf_vec3_t rotate_inv_horizontal(hf_quat_t q, float x, float y) {
    /* u = -q_v; t = 2 u x v; v + w t + u x t */
    float tx = 2.0f * (q.z * y), ty = -2.0f * (q.z * x), tz = 2.0f * (q.y * x - q.x * y);
    return hf_v3(x + q.w * tx - (q.y * tz - q.z * ty), y + q.w * ty - (q.z * tx - q.x * tz),
              q.w * tz - (q.x * ty - q.y * tx));
}

/* first-order low-pass gain for cutoff hz over dt: c dt / (1 + c dt), c = 2 pi hz (= dt/(tau+dt)) */
static inline float lpf_gain(float hz, float dt) {
    float cdt = 2.0f * HF_PI * hz * dt;
    return cdt / (1.0f + cdt);
}

static hf_quat_t quat_from_accel(hf_vec3_t a) {
    /* Tilt that maps body "up" (the normalised specific force) to world z, zero yaw. */
    float n = hf_v3_norm(a);
    if (!(n > 1e-3f)) return hf_q_identity();
    hf_vec3_t u = hf_v3_scale(a, 1.0f / n);
    float roll = hf_atan2f(u.y, u.z);
    float pitch = hf_atan2f(-u.x, hf_sqrtf(u.y * u.y + u.z * u.z));
    return hf_q_from_euler(roll, pitch, 0.0f);
}

HF_COLD void hf_attitude_init(hf_attitude_t *s, const hf_attitude_params_t *p, hf_vec3_t bias_prior_rads) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    s->q = hf_q_identity();
    s->bias_prior_rads = bias_prior_rads;
    s->acc_weight = 1.0f;
}

void hf_attitude_restart_convergence(hf_attitude_t *s) { s->time_s = 0.0f; }

static float gate_weight(float deviation, float frac) {
    if (!(frac > 0.0f)) return 1.0f;
    float w = 1.0f - deviation / (frac * HF_GRAVITY_MS2);
    return hf_clampf(w, 0.0f, 1.0f);
}

/* (Re)start from one sample: tilt from the accelerometer, zero yaw, the filters' memories on it. */
static HF_COLD __attribute__((noinline)) void start(hf_attitude_t *s, hf_vec3_t gyro, hf_vec3_t acc) {
    s->q = quat_from_accel(acc);
    s->acc_filt_ms2 = acc;
    s->acc_world_ms2 = hf_q_rotate(s->q, acc);
    s->gyro_lp_rads = gyro;
    s->acc_lp_ms2 = acc;
    s->rest_s = 0.0f;
    s->at_rest = false;
    s->initialized = true;
    s->time_s = 0.0f;
    s->rate_rads = hf_v3_sub(gyro, s->bias_prior_rads);
}

/* A corrupted state (a bit flip, a degenerate parameter): forget the learned biases, restart. */
static HF_COLD __attribute__((noinline)) void recover(hf_attitude_t *s, hf_vec3_t gyro, hf_vec3_t acc) {
    s->bias_int_rads = hf_v3(0.0f, 0.0f, 0.0f);
    s->bias_rest_rads = hf_v3(0.0f, 0.0f, 0.0f);
    start(s, gyro, acc);
}

bool hf_attitude_update(hf_attitude_t *s, uint32_t t_us, hf_vec3_t gyro, hf_vec3_t acc,
                        float specific_thrust_ms2) {
    const hf_attitude_params_t *p = &s->p;
    if (!hf_isfinitef(gyro.x + gyro.y + gyro.z + acc.x + acc.y + acc.z)) {
        s->rejected_samples++;
        return false;
    }
    /* a non-finite state restarts from this sample: q and the accelerometer low-pass here, the
     * biases through the rate below, the other low-passes repair themselves where they are used */
    const bool corrupt = !hf_isfinitef(s->q.w + s->q.x + s->q.y + s->q.z + s->acc_filt_ms2.x + s->acc_filt_ms2.y +
                                 s->acc_filt_ms2.z);
    float dt = 0.0f;
    if (s->has_last_t) dt = (float)(int32_t)(t_us - s->last_t_us) * 1e-6f;
    s->last_t_us = t_us;
    s->has_last_t = true;
    dt = hf_clampf(dt, 0.0f, p->max_dt_s);

    if (corrupt) {
        recover(s, gyro, acc);
        return true;
    }
    if (!s->initialized) {
        start(s, gyro, acc);
        return true;
    }

    /* low-pass of the accelerometer for the correction only (first order, exact discretisation
     * replaced by dt/(tau+dt), which is stable for any dt) */
    float tau_acc = 0.0f;
    if (p->acc_lpf_hz > 0.0f) {
        tau_acc = 1.0f / (2.0f * HF_PI * p->acc_lpf_hz);
        float alpha = dt / (tau_acc + dt);
        s->acc_filt_ms2 = hf_v3_add(s->acc_filt_ms2, hf_v3_scale(hf_v3_sub(acc, s->acc_filt_ms2), alpha));
    } else {
        s->acc_filt_ms2 = acc;
    }

    const bool flying = specific_thrust_ms2 > 0.0f;
    hf_vec3_t rate = hf_v3_sub(hf_v3_sub(gyro, s->bias_prior_rads), s->bias_int_rads);
    if (!flying) rate = hf_v3_sub(rate, s->bias_rest_rads);
    if (!hf_isfinitef(rate.x + rate.y + rate.z)) { /* a corrupted bias (the samples are finite) */
        recover(s, gyro, acc);
        return true;
    }
    s->rate_rads = rate;

    if (p->rest_bias_hz > 0.0f) {
        /* rest detection on the raw samples; at rest (drive off) learn the bias directly */
        if (flying) {
            /* never at rest with the drive on (still needs !flying): the low-passes hold (they
             * pick up again with the drive off, where the 1.5 s hold follows), the deviations
             * are not needed, and a corrupted low-pass is restarted on the first sample with the
             * drive off, where it is next used */
            s->rest_s = 0.0f;
            s->at_rest = false;
        } else {
            float g_rest = lpf_gain(p->rest_lpf_hz, dt);
            s->gyro_lp_rads = hf_v3_add(s->gyro_lp_rads, hf_v3_scale(hf_v3_sub(gyro, s->gyro_lp_rads), g_rest));
            s->acc_lp_ms2 = hf_v3_add(s->acc_lp_ms2, hf_v3_scale(hf_v3_sub(acc, s->acc_lp_ms2), g_rest));
            hf_vec3_t dg = hf_v3_sub(gyro, s->gyro_lp_rads);
            hf_vec3_t da = hf_v3_sub(acc, s->acc_lp_ms2);
            float dg2 = hf_v3_dot(dg, dg), da2 = hf_v3_dot(da, da);
            if (!hf_isfinitef(dg2 + da2)) { /* a corrupted low-pass restarts from this sample */
                s->gyro_lp_rads = gyro;
                s->acc_lp_ms2 = acc;
                dg2 = 0.0f;
                da2 = 0.0f;
                s->rest_s = 0.0f;
            }
            bool still = dg2 < p->rest_gyro_rads * p->rest_gyro_rads && da2 < p->rest_acc_ms2 * p->rest_acc_ms2;
            s->rest_s = still ? s->rest_s + dt : 0.0f;
            s->at_rest = still && s->rest_s >= p->rest_min_s;
        }
        if (s->at_rest) {
            /* the bias this sample shows, w_m - b_prior - b_int = b_rest + rate (not flying), if it
             * is inside the bias limit (a turntable at a steady rate is still but not at rest):
             * b_rest <- b_rest + k rate, a running mean of such values, inside the limit too. The
             * rate above used b_rest before this step's learning. */
            hf_vec3_t target = hf_v3_add(s->bias_rest_rads, rate);
            if (hf_v3_dot(target, target) < p->bias_limit_rads * p->bias_limit_rads) {
                float k = 2.0f * HF_PI * p->rest_bias_hz * dt;
                if (k > 1.0f) k = 1.0f;
                s->bias_rest_rads = hf_v3_add(s->bias_rest_rads, hf_v3_scale(rate, k));
            }
        }
    }

    const hf_quat_t q = s->q;
    hf_vec3_t a = s->acc_filt_ms2;
    hf_vec3_t e = hf_v3(0.0f, 0.0f, 0.0f);
    float w = 0.0f;
    const bool world = p->acc_world_lpf_hz > 0.0f;
    /* the fast start-up gain runs on the bench only: with the world filter it ends when the drive
     * starts (in flight the accelerometer reads the thrust axis; a take-off inside the start-up
     * window would pull the estimate, and the slow filter would take seconds to undo it) */
    const bool startup = s->time_s < p->startup_s && !(world && flying);
    if (world) {
        /* the sample where the attitude was when it was taken: the end of this step (q (x)
         * exp(rate dt)), minus the low-pass's lag tau_acc */
        hf_vec3_t a_then = hf_v3_add(a, hf_v3_cross(hf_v3_scale(rate, dt - tau_acc), a));
        hf_vec3_t a_w = hf_q_rotate(q, a_then);
        if (startup || !hf_isfinitef(s->acc_world_ms2.x + s->acc_world_ms2.y + s->acc_world_ms2.z)) {
            s->acc_world_ms2 = a_w; /* start-up (the per-sample correction runs) or a corrupted
                                       low-pass: follow the samples */
        } else {
            float g_w = lpf_gain(p->acc_world_lpf_hz, dt);
            s->acc_world_ms2 = hf_v3_add(s->acc_world_ms2, hf_v3_scale(hf_v3_sub(a_w, s->acc_world_ms2), g_w));
        }
    }
    if (world && !startup) {
        hf_vec3_t f = s->acc_world_ms2;
        float fn = hf_sqrtf(hf_v3_dot(f, f));
        if (fn > 1e-3f) {
            float inv = 1.0f / fn;
            e = rotate_inv_horizontal(q, f.y * inv, -f.x * inv);
            w = 1.0f;
        }
    } else {
        float an = hf_sqrtf(hf_v3_dot(a, a));
        if (an > 1e-3f) {
            float dev_g = fabsf(an - HF_GRAVITY_MS2);
            w = gate_weight(dev_g, p->acc_gate_g_frac);
            if (specific_thrust_ms2 > 0.0f) {
                float dev_t = fabsf(an - specific_thrust_ms2);
                w *= gate_weight(dev_t, p->acc_gate_thrust_frac);
            }
            /* world up in the body frame (hf_q_world_up_in_body) */
            hf_vec3_t v_hat = hf_v3(2.0f * (q.x * q.z - q.w * q.y), 2.0f * (q.y * q.z + q.w * q.x),
                                 q.w * q.w - q.x * q.x - q.y * q.y + q.z * q.z);
            e = hf_v3_cross(hf_v3_scale(a, 1.0f / an), v_hat);
        }
    }
    s->error = e;
    s->acc_weight = w;

    float kp = startup ? p->kp_startup : p->kp;
    if (p->ki > 0.0f && !startup && !s->at_rest) {
        /* integral term: b_int <- b_int - ki e dt, clamped per axis (anti-windup) */
        hf_vec3_t b = hf_v3_sub(s->bias_int_rads, hf_v3_scale(e, p->ki * w * dt));
        const float lim = p->bias_limit_rads;
        /* inside the ball |b| <= lim every component is inside the clamp: skip it there */
        s->bias_int_rads = hf_v3_dot(b, b) <= lim * lim ? b : clamp_v3(b, lim);
    }

    /* q <- normalize(q (x) exp(omega dt)) (hf_q_from_rotvec, hf_q_mul, hf_q_normalize) */
    hf_vec3_t r = hf_v3_scale(hf_v3_add(rate, hf_v3_scale(e, kp * w)), dt);
    float angle = hf_sqrtf(hf_v3_dot(r, r));
    float half = 0.5f * angle;
    float so, c;
    if (half < 0.1f) {
        /* sin(h)/(2h) and cos(h) by series: the next terms, h^6/5040 and h^6/720, are below 2e-9
         * (float32's epsilon is 6e-8). h < 0.1 is |omega| < 96 rad/s at 480 Hz, beyond the gyro's
         * range: the sincos below (~130 instructions more) only on a long tick gap */
        float h2 = half * half;
        so = 0.5f * (1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f)));
        c = 1.0f - h2 * (0.5f - h2 * (1.0f / 24.0f));
    } else {
        float sn;
        hf_sincosf(half, &sn, &c);
        so = sn / angle;
    }
    const float bw = c, bx = r.x * so, by = r.y * so, bz = r.z * so;
    hf_quat_t m;
    m.w = q.w * bw - q.x * bx - q.y * by - q.z * bz;
    m.x = q.w * bx + q.x * bw + q.y * bz - q.z * by;
    m.y = q.w * by - q.x * bz + q.y * bw + q.z * bx;
    m.z = q.w * bz + q.x * by - q.y * bx + q.z * bw;
    float n = hf_sqrtf(m.w * m.w + m.x * m.x + m.y * m.y + m.z * m.z);
    if (!(n > 1e-12f) || !hf_isfinitef(n)) {
        s->q = hf_q_identity();
    } else {
        float inv = 1.0f / n;
        s->q.w = m.w * inv;
        s->q.x = m.x * inv;
        s->q.y = m.y * inv;
        s->q.z = m.z * inv;
    }
    s->time_s += dt;
    return true;
}
