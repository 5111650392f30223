/* altitude.c — 2-state altitude Kalman filter; equations in altitude.h. */
#include "hoverfly/altitude.h"

#include <string.h>

HF_COLD void hf_altitude_params_default(hf_altitude_params_t *p) {
    p->accel_noise_ms2 = 2.0f; /* assumption: thrust-command vs real lift mismatch, ground effect,
                                  tether: ~20 % of g unmodelled vertical acceleration */
    p->gate_sigma = 0.0f;      /* paper: no gating */
    p->step_confirm = 3.0f;
    p->step_tolerance_m = 0.01f;
    p->stale_s = 0.3f;         /* ~9 missed ToF readings at 30 Hz */
    p->use_lag = 0.0f;
    p->p0_z_m2 = 1e-4f;
    p->p0_v_m2s2 = 1e-4f;
}

void hf_altitude_reset(hf_altitude_t *s, float z_m) {
    s->z_m = z_m;
    s->zdot_ms = 0.0f;
    s->P[0][0] = s->p.p0_z_m2;
    s->P[0][1] = 0.0f;
    s->P[1][0] = 0.0f;
    s->P[1][1] = s->p.p0_v_m2s2;
    s->step_count = 0;
    s->since_update_s = 0.0f;
    s->last_accel_ms2 = 0.0f;
    s->valid = true;
}

HF_COLD void hf_altitude_init(hf_altitude_t *s, const hf_altitude_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    hf_altitude_reset(s, 0.0f);
    s->valid = false;
}

void hf_altitude_predict(hf_altitude_t *s, float dt, float accel) {
    s->last_accel_ms2 = accel;
    s->z_m += s->zdot_ms * dt + 0.5f * accel * dt * dt;
    s->zdot_ms += accel * dt;
    /* P = F P F^T + Q, F = [1 dt; 0 1] */
    float p00 = s->P[0][0], p01 = s->P[0][1], p11 = s->P[1][1];
    float q = s->p.accel_noise_ms2 * s->p.accel_noise_ms2;
    float dt2 = dt * dt;
    float n00 = p00 + dt * (2.0f * p01 + dt * p11) + q * dt2 * dt2 * 0.25f;
    float n01 = p01 + dt * p11 + q * dt2 * dt * 0.5f;
    float n11 = p11 + q * dt2;
    s->P[0][0] = n00;
    s->P[0][1] = n01;
    s->P[1][0] = n01;
    s->P[1][1] = n11;
    s->since_update_s += dt;
    if (s->since_update_s > s->p.stale_s) s->valid = false;
}

bool hf_altitude_update(hf_altitude_t *s, const hf_tof_measurement_t *m, float lag_s) {
    s->last_status = m->status;
    if (m->status != HF_TOF_OK) {
        s->rejected++;
        return false;
    }
    float lag = s->p.use_lag > 0.5f ? hf_clampf(lag_s, 0.0f, 0.2f) : 0.0f;
    float h0 = 1.0f, h1 = -lag;
    float nu = m->z_m - (s->z_m + h1 * s->zdot_ms);
    /* PH^T and S = H P H^T + R */
    float ph0 = s->P[0][0] * h0 + s->P[0][1] * h1;
    float ph1 = s->P[1][0] * h0 + s->P[1][1] * h1;
    float S = h0 * ph0 + h1 * ph1 + m->sigma_m * m->sigma_m;
    s->last_innovation_m = nu;
    if (s->p.gate_sigma > 0.0f && nu * nu > s->p.gate_sigma * s->p.gate_sigma * S) {
        /* step detector: consecutive rejections that agree mean the surface moved */
        if (s->step_count == 0 || (nu > 0.0f) != (s->step_sum_m > 0.0f)) {
            s->step_count = 0;
            s->step_sum_m = 0.0f;
            s->step_min_m = nu;
            s->step_max_m = nu;
        }
        s->step_count++;
        s->step_sum_m += nu;
        if (nu < s->step_min_m) s->step_min_m = nu;
        if (nu > s->step_max_m) s->step_max_m = nu;
        if (s->step_max_m - s->step_min_m > s->p.step_tolerance_m) {
            /* disagreeing outliers: restart the run from this one */
            s->step_count = 1;
            s->step_sum_m = nu;
            s->step_min_m = nu;
            s->step_max_m = nu;
        }
        if ((float)s->step_count >= s->p.step_confirm) {
            s->z_m += s->step_sum_m / (float)s->step_count; /* re-anchor on the new surface */
            s->step_count = 0;
            s->step_sum_m = 0.0f;
            s->surface_steps++;
            s->since_update_s = 0.0f;
            s->valid = true;
            s->accepted++;
            return true;
        }
        s->rejected++;
        return false;
    }
    s->step_count = 0;
    s->step_sum_m = 0.0f;
    float k0 = ph0 / S, k1 = ph1 / S;
    s->z_m += k0 * nu;
    s->zdot_ms += k1 * nu;
    /* P = (I - K H) P, then symmetrised (float32 keeps it positive over long flights) */
    float p00 = s->P[0][0] - k0 * ph0;
    float p01 = s->P[0][1] - k0 * ph1;
    float p11 = s->P[1][1] - k1 * ph1;
    if (p00 < 1e-10f) p00 = 1e-10f;
    if (p11 < 1e-10f) p11 = 1e-10f;
    s->P[0][0] = p00;
    s->P[0][1] = p01;
    s->P[1][0] = p01;
    s->P[1][1] = p11;
    s->since_update_s = 0.0f;
    s->valid = true;
    s->accepted++;
    return true;
}
