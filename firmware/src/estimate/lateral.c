/* lateral.c — 2-state lateral-velocity Kalman filter and position integration (lateral.h). */
#include "hoverfly/lateral.h"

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
}

static bool has_bias(const hf_lateral_t *s) { return s->p.bias_noise_ms2 > 0.0f; }

static float clamp_bias(const hf_lateral_t *s, float b) {
    const float m = s->p.max_bias_ms2;
    return b > m ? m : (b < -m ? -m : b);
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
    float d2 = damp * damp;
    s->P[0][0] = s->P[0][0] * d2 + q * q;
    s->P[0][1] = s->P[0][1] * d2;
    s->P[1][0] = s->P[0][1];
    s->P[1][1] = s->P[1][1] * d2 + q * q;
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
    s->since_update_s += dt;
    if (s->since_update_s > s->p.stale_s) s->valid = false;
}

/* A frame with a clamped axis (mm_flow.h, bound_axes): one scalar update per axis, in order x, y
 * (with R = sigma^2 I the sequential updates are the joint one). A measured axis is gated as the
 * joint update is; a bound is used only where the estimate violates it, as a measurement at the
 * bound (the estimate is moved to where the sensor says the robot at least is; a satisfied bound
 * counts as an accepted, consistent frame) and is not gated:
 * a clamped reading is not an outlier, and during a long saturation the model error it corrects
 * can exceed any gate. Neither path counts towards the gate's lock-out run. */
static bool update_bounded(hf_lateral_t *s, const hf_flow_measurement_t *m, hf_vec3_t bx, hf_vec3_t by,
                           float vz) {
    /* the filter's state in locals for the two scalar updates (the stores through s would make
     * the compiler reload them after every store; the same operations in the same order) */
    const float r = m->sigma_ms * m->sigma_ms;
    const bool bias = has_bias(s);
    const float gate = s->p.gate_sigma, gate2 = gate * gate;
    float v0 = s->v_ms[0], v1 = s->v_ms[1];
    float p00 = s->P[0][0], p01 = s->P[0][1], p10 = s->P[1][0], p11 = s->P[1][1];
    bool used = false, changed = false;
    for (int i = 0; i < 2; ++i) {
        const hf_vec3_t b = i == 0 ? bx : by;
        const float h0 = b.x, h1 = b.y;
        const float nu = m->v_body_ms[i] - (h0 * v0 + h1 * v1 + b.z * vz);
        s->last_innovation_ms[i] = nu;
        const float ph0 = p00 * h0 + p01 * h1; /* P h^T */
        const float ph1 = p10 * h0 + p11 * h1;
        const float S = h0 * ph0 + h1 * ph1 + r;
        if (!(S > 0.0f)) continue;
        if ((m->bound_axes >> i) & 1u) {
            const float sgn = m->rate_rads[i] < 0.0f ? -1.0f : 1.0f;
            if (!(sgn * nu > 0.0f)) { /* the estimate already satisfies the bound: consistent */
                used = true;
                continue;
            }
        } else if (gate > 0.0f && nu * nu > gate2 * S) {
            continue;
        }
        const float k0 = ph0 / S, k1 = ph1 / S;
        if (bias) {
            const float bh0 = s->Pvb[0][0] * h0 + s->Pvb[1][0] * h1; /* Pvb^T h^T */
            const float bh1 = s->Pvb[0][1] * h0 + s->Pvb[1][1] * h1;
            const float kb0 = bh0 / S, kb1 = bh1 / S;
            s->bias_ms2[0] = clamp_bias(s, s->bias_ms2[0] + kb0 * nu);
            s->bias_ms2[1] = clamp_bias(s, s->bias_ms2[1] + kb1 * nu);
            s->Pvb[0][0] -= k0 * bh0;
            s->Pvb[0][1] -= k0 * bh1;
            s->Pvb[1][0] -= k1 * bh0;
            s->Pvb[1][1] -= k1 * bh1;
            const float b01 = s->Pbb[0][1] - kb0 * bh1;
            s->Pbb[0][0] -= kb0 * bh0;
            s->Pbb[1][1] -= kb1 * bh1;
            s->Pbb[0][1] = b01;
            s->Pbb[1][0] = b01;
        }
        v0 += k0 * nu;
        v1 += k1 * nu;
        float n00 = p00 - k0 * ph0;
        float n01 = p01 - k0 * ph1;
        float n11 = p11 - k1 * ph1;
        if (n00 < 1e-10f) n00 = 1e-10f;
        if (n11 < 1e-10f) n11 = 1e-10f;
        p00 = n00;
        p01 = n01;
        p10 = n01;
        p11 = n11;
        used = true;
        changed = true;
    }
    if (changed) {
        s->v_ms[0] = v0;
        s->v_ms[1] = v1;
        s->P[0][0] = p00;
        s->P[0][1] = p01;
        s->P[1][0] = p10;
        s->P[1][1] = p11;
    }
    if (!used) {
        s->rejected++;
        return false;
    }
    s->since_update_s = 0.0f;
    s->valid = true;
    s->accepted++;
    return true;
}

bool hf_lateral_update(hf_lateral_t *s, const hf_flow_measurement_t *m, hf_quat_t q, float vz) {
    s->last_status = m->status;
    if (m->status != HF_FLOW_OK) {
        s->rejected++;
        return false;
    }
    /* rows of R^T: body x and y axes expressed in the world frame */
    hf_vec3_t bx = hf_q_body_x_in_world(q); /* hf_q_rotate(q, e_x), its zero products left out */
    hf_vec3_t by = hf_q_body_y_in_world(q);
    if (has_bias(s)) { /* the heading frame of the bias: the body x axis, levelled */
        const float n2 = bx.x * bx.x + bx.y * bx.y;
        if (n2 > 0.01f) {
            const float inv = 1.0f / hf_sqrtf(n2);
            s->heading_cs[0] = bx.x * inv;
            s->heading_cs[1] = bx.y * inv;
        }
    }
    if (m->bound_axes != 0u) return update_bounded(s, m, bx, by, vz);
    float H[2][2] = {{bx.x, bx.y}, {by.x, by.y}};
    float nu0 = m->v_body_ms[0] - (H[0][0] * s->v_ms[0] + H[0][1] * s->v_ms[1] + bx.z * vz);
    float nu1 = m->v_body_ms[1] - (H[1][0] * s->v_ms[0] + H[1][1] * s->v_ms[1] + by.z * vz);
    /* PH^T (2x2) and S = H P H^T + R */
    float PHt[2][2];
    for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2; ++j) PHt[i][j] = s->P[i][0] * H[j][0] + s->P[i][1] * H[j][1];
    float r = m->sigma_ms * m->sigma_ms;
    float S00 = H[0][0] * PHt[0][0] + H[0][1] * PHt[1][0] + r;
    float S01 = H[0][0] * PHt[0][1] + H[0][1] * PHt[1][1];
    float S11 = H[1][0] * PHt[0][1] + H[1][1] * PHt[1][1] + r;
    float det = S00 * S11 - S01 * S01;
    s->last_innovation_ms[0] = nu0;
    s->last_innovation_ms[1] = nu1;
    if (!(det > 0.0f)) {
        s->last_status = HF_FLOW_REJECT_VALUE;
        s->rejected++;
        return false;
    }
    float i00 = S11 / det, i01 = -S01 / det, i11 = S00 / det;
    if (s->p.gate_sigma > 0.0f) {
        float d2 = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1);
        if (d2 > s->p.gate_sigma * s->p.gate_sigma) {
            s->gate_run++;
            float det_h = H[0][0] * H[1][1] - H[0][1] * H[1][0];
            if (s->p.gate_reset_after > 0.0f && (float)s->gate_run >= s->p.gate_reset_after &&
                (det_h > 0.1f || det_h < -0.1f)) {
                /* locked out: start again from what the sensor says */
                float y0 = m->v_body_ms[0] - bx.z * vz, y1 = m->v_body_ms[1] - by.z * vz;
                s->v_ms[0] = (H[1][1] * y0 - H[0][1] * y1) / det_h;
                s->v_ms[1] = (H[0][0] * y1 - H[1][0] * y0) / det_h;
                s->P[0][0] = r;
                s->P[0][1] = 0.0f;
                s->P[1][0] = 0.0f;
                s->P[1][1] = r;
                memset(s->Pvb, 0, sizeof(s->Pvb));
                s->gate_run = 0;
                s->gate_resets++;
                s->since_update_s = 0.0f;
                s->valid = true;
                s->accepted++;
                return true;
            }
            s->rejected++;
            return false;
        }
    }
    s->gate_run = 0;
    /* K = P H^T S^-1 */
    float K[2][2];
    for (int i = 0; i < 2; ++i) {
        K[i][0] = PHt[i][0] * i00 + PHt[i][1] * i01;
        K[i][1] = PHt[i][0] * i01 + PHt[i][1] * i11;
    }
    if (has_bias(s)) {
        /* Kb = Pvb^T H^T S^-1; Pvb -= K (H Pvb); Pbb -= Kb (H Pvb), with H Pvb = BHt^T */
        float BHt[2][2], Kb[2][2];
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) BHt[i][j] = s->Pvb[0][i] * H[j][0] + s->Pvb[1][i] * H[j][1];
        for (int i = 0; i < 2; ++i) {
            Kb[i][0] = BHt[i][0] * i00 + BHt[i][1] * i01;
            Kb[i][1] = BHt[i][0] * i01 + BHt[i][1] * i11;
        }
        s->bias_ms2[0] = clamp_bias(s, s->bias_ms2[0] + Kb[0][0] * nu0 + Kb[0][1] * nu1);
        s->bias_ms2[1] = clamp_bias(s, s->bias_ms2[1] + Kb[1][0] * nu0 + Kb[1][1] * nu1);
        for (int i = 0; i < 2; ++i)
            for (int j = 0; j < 2; ++j) s->Pvb[i][j] -= K[i][0] * BHt[j][0] + K[i][1] * BHt[j][1];
        const float b00 = s->Pbb[0][0] - (Kb[0][0] * BHt[0][0] + Kb[0][1] * BHt[0][1]);
        const float b01 = s->Pbb[0][1] - (Kb[0][0] * BHt[1][0] + Kb[0][1] * BHt[1][1]);
        const float b11 = s->Pbb[1][1] - (Kb[1][0] * BHt[1][0] + Kb[1][1] * BHt[1][1]);
        s->Pbb[0][0] = b00 < 1e-10f ? 1e-10f : b00;
        s->Pbb[0][1] = b01;
        s->Pbb[1][0] = b01;
        s->Pbb[1][1] = b11 < 1e-10f ? 1e-10f : b11;
    }
    s->v_ms[0] += K[0][0] * nu0 + K[0][1] * nu1;
    s->v_ms[1] += K[1][0] * nu0 + K[1][1] * nu1;
    /* P = P - K (P H^T)^T, symmetrised */
    float n00 = s->P[0][0] - (K[0][0] * PHt[0][0] + K[0][1] * PHt[0][1]);
    float n01 = s->P[0][1] - (K[0][0] * PHt[1][0] + K[0][1] * PHt[1][1]);
    float n11 = s->P[1][1] - (K[1][0] * PHt[1][0] + K[1][1] * PHt[1][1]);
    if (n00 < 1e-10f) n00 = 1e-10f;
    if (n11 < 1e-10f) n11 = 1e-10f;
    s->P[0][0] = n00;
    s->P[0][1] = n01;
    s->P[1][0] = n01;
    s->P[1][1] = n11;
    s->since_update_s = 0.0f;
    s->valid = true;
    s->accepted++;
    return true;
}

void hf_lateral_integrate(hf_lateral_t *s, float dt) {
    s->pos_m[0] += s->v_ms[0] * dt;
    s->pos_m[1] += s->v_ms[1] * dt;
}
