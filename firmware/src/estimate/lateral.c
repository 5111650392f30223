/* lateral.c — 2-state lateral-velocity Kalman filter and position integration (lateral.h). */
#include "hoverfly/lateral.h"

#include "lateral_update.h"

#include <string.h>

HF_COLD void hf_lateral_params_default(hf_lateral_params_t *p) {
    p->accel_noise_ms2 = 1.0f; /* assumption: unmodelled lateral acceleration (tilt error,
                                  module mismatch, tether) */
    p->drag_per_s = 0.0f;      /* paper: no damping model in the filter */
    p->gate_sigma = 0.0f;
    p->stale_s = 0.5f;
    p->p0_v_m2s2 = 1e-4f;
    p->gate_reset_after = 0.0f;
    p->bias_noise_ms2 = 0.0f;  /* paper: no bias states */
    p->p0_bias_ms2 = 0.0f;
    p->max_bias_ms2 = 1.0f;
    p->cov_lazy = 0.0f;
    p->release_thrust_frac = 0.0f; /* paper: held until airborne */
}


void hf_lateral_reset(hf_lateral_t *s, float x_m, float y_m) {
    s->v_ms[0] = 0.0f;
    s->v_ms[1] = 0.0f;
    s->pos_m[0] = x_m;
    s->pos_m[1] = y_m;
    s->P[0][0] = s->p.p0_v_m2s2;
    s->P[0][1] = 0.0f;
    s->P[1][0] = 0.0f;
    s->P[1][1] = s->p.p0_v_m2s2;
    memset(s->Pvb, 0, sizeof(s->Pvb)); /* the bias (a property of the robot) and Pbb are kept */
    s->cov_dt_s = 0.0f;
    s->cov_q2 = 0.0f;
    s->since_update_s = 0.0f;
    s->valid = true;
}

HF_COLD void hf_lateral_init(hf_lateral_t *s, const hf_lateral_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    hf_lateral_reset(s, 0.0f, 0.0f);
    s->valid = false;
    s->Pbb[0][0] = s->p.p0_bias_ms2 * s->p.p0_bias_ms2;
    s->Pbb[1][1] = s->Pbb[0][0];
    s->heading_cs[0] = 1.0f;
}

/* the covariance over dt with the velocity's damping damp and the process noise q2 */
static void propagate_cov(hf_lateral_t *s, float dt, float damp, float q2) {
    const float c = s->heading_cs[0], sn = s->heading_cs[1];
    float d2 = damp * damp;
    s->P[0][0] = s->P[0][0] * d2 + q2;
    s->P[0][1] = s->P[0][1] * d2;
    s->P[1][0] = s->P[0][1];
    s->P[1][1] = s->P[1][1] * d2 + q2;
    if (has_bias(s)) {
        /* F P F^T, F = [[d I, dt Rz], [0, I]], from the old Pvb and Pbb */
        float M[2][2], N[2][2], W[2][2];
        for (int i = 0; i < 2; ++i) {
            M[i][0] = s->Pvb[i][0] * c - s->Pvb[i][1] * sn; /* Pvb Rz^T */
            M[i][1] = s->Pvb[i][0] * sn + s->Pvb[i][1] * c;
        }
        for (int j = 0; j < 2; ++j) {
            N[0][j] = c * s->Pbb[0][j] - sn * s->Pbb[1][j]; /* Rz Pbb */
            N[1][j] = sn * s->Pbb[0][j] + c * s->Pbb[1][j];
        }
        for (int i = 0; i < 2; ++i) {
            W[i][0] = N[i][0] * c - N[i][1] * sn; /* Rz Pbb Rz^T */
            W[i][1] = N[i][0] * sn + N[i][1] * c;
        }
        const float ddt = damp * dt, dt2 = dt * dt;
        s->P[0][0] += ddt * (M[0][0] + M[0][0]) + dt2 * W[0][0];
        s->P[0][1] += ddt * (M[0][1] + M[1][0]) + dt2 * W[0][1];
        s->P[1][1] += ddt * (M[1][1] + M[1][1]) + dt2 * W[1][1];
        s->P[1][0] = s->P[0][1];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) s->Pvb[i][j] = damp * s->Pvb[i][j] + dt * N[i][j];
        const float qb2 = s->p.bias_noise_ms2 * s->p.bias_noise_ms2 * dt;
        s->Pbb[0][0] += qb2;
        s->Pbb[1][1] += qb2;
    }
}

void hf_lateral_predict(hf_lateral_t *s, float dt, float ax, float ay) {
    float damp = 1.0f - s->p.drag_per_s * dt;
    const float c = s->heading_cs[0], sn = s->heading_cs[1];
    if (has_bias(s)) { /* the model's acceleration plus the bias, turned into the world frame */
        ax += c * s->bias_ms2[0] - sn * s->bias_ms2[1];
        ay += sn * s->bias_ms2[0] + c * s->bias_ms2[1];
    }
    s->v_ms[0] = s->v_ms[0] * damp + ax * dt;
    s->v_ms[1] = s->v_ms[1] * damp + ay * dt;
    float q = s->p.accel_noise_ms2 * dt;
    if (s->p.cov_lazy > 0.5f) {
        s->cov_dt_s += dt;
        s->cov_q2 += q * q;
    } else {
        propagate_cov(s, dt, damp, q * q);
    }
    s->since_update_s += dt;
    if (s->since_update_s > s->p.stale_s) s->valid = false;
}

void hf_lateral_propagate(hf_lateral_t *s) {
    if (!(s->cov_dt_s > 0.0f)) return;
    const float dt = s->cov_dt_s;
    propagate_cov(s, dt, 1.0f - s->p.drag_per_s * dt, s->cov_q2);
    s->cov_dt_s = 0.0f;
    s->cov_q2 = 0.0f;
}

bool hf_lateral_update(hf_lateral_t *s, const hf_flow_measurement_t *m, hf_quat_t q, float vz) {
    return hf_lateral_update_inline(s, m, &q, vz);
}

void hf_lateral_integrate(hf_lateral_t *s, float dt) {
    s->pos_m[0] += s->v_ms[0] * dt;
    s->pos_m[1] += s->v_ms[1] * dt;
}
