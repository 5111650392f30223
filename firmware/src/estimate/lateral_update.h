/* lateral_update.h — the body of hf_lateral_update (lateral.h), internal to firmware/src: lateral.c
 * wraps it as the API function, flight.c inlines it into the flow frame's second step (no call
 * or argument passing on the flight's heaviest tick; the same source, so the same operations and
 * bits; the image keeps one copy, the wrapper is not linked where nothing calls it). */
#ifndef HOVERFLY_LATERAL_UPDATE_H
#define HOVERFLY_LATERAL_UPDATE_H

#include <string.h>

#include "hoverfly/lateral.h"

static inline bool has_bias(const hf_lateral_t *s) { return s->p.bias_noise_ms2 > 0.0f; }

static inline float clamp_bias(const hf_lateral_t *s, float b) {
    const float m = s->p.max_bias_ms2;
    return b > m ? m : (b < -m ? -m : b);
}

/* A frame with a clamped axis (mm_flow.h, bound_axes): one scalar update per axis, in order x, y
 * (with R = sigma^2 I the sequential updates are the joint one). A measured axis is gated as the
 * joint update is; a bound is used only where the estimate violates it, as a measurement at the
 * bound (the estimate is moved to where the sensor says the robot at least is; a satisfied bound
 * counts as an accepted, consistent frame) and is not gated:
 * a clamped reading is not an outlier, and during a long saturation the model error it corrects
 * can exceed any gate. Neither path counts towards the gate's lock-out run. */
static inline bool update_bounded(hf_lateral_t *s, const hf_flow_measurement_t *m, hf_vec3_t bx, hf_vec3_t by,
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

static inline __attribute__((always_inline)) bool hf_lateral_update_inline(hf_lateral_t *s, const hf_flow_measurement_t *m,
                                                                          const hf_quat_t *q_p, float vz) {
    const hf_quat_t q = *q_p;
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

#endif
