/* mm_flow_measure.h — the body of hf_flow_measure (mm_flow.h), internal to firmware/src: mm_flow.c
 * wraps it as the API function, flight.c inlines it into the flow frame's second step (no
 * argument passing or result copy on the flight's heaviest tick; the same source, so the same
 * operations and bits). trig must not be NULL here. */
#ifndef HOVERFLY_MM_FLOW_MEASURE_H
#define HOVERFLY_MM_FLOW_MEASURE_H

#include "hoverfly/mm_flow.h"

static inline __attribute__((always_inline)) void hf_flow_measure_into(
    hf_flow_measurement_t *mp, const hf_flow_params_t *p, const hf_flow_trig_t *trig, const hf_calibration_t *cal,
    int16_t dx, int16_t dy, uint8_t squal, float window_s, const hf_vec3_t *w_window_p, const hf_vec3_t *w_now_p,
    float z_m, const hf_quat_t *q_p) {
    static const hf_flow_measurement_t zero; /* a struct copy, not a memset call */
    *mp = zero;
    hf_flow_measurement_t *const m_ = mp;
    const hf_vec3_t w_window_rad = *w_window_p, w_now = *w_now_p;
    const hf_quat_t q = *q_p;
    m_->sigma_ms = 1.0f;
    if (!(window_s > 1e-4f) || window_s > p->max_window_s) {
        m_->status = HF_FLOW_REJECT_WINDOW;
        return;
    }
    if (!(hf_fin_d(z_m) + hf_q_fin_d(q) + hf_v3_fin_d(w_window_rad) + hf_v3_fin_d(w_now) == 0.0f)) { /* all finite */
        m_->status = HF_FLOW_REJECT_VALUE;
        return;
    }
    /* raw sensor axes -> body axes, counts -> rad (the one place the mirror/sign is fixed) */
    float cx = (float)dx, cy = (float)dy;
    if (cal->flow_swap_xy > 0.5f) {
        float t = cx;
        cx = cy;
        cy = t;
    }
    float inv_T = 1.0f / window_s;
    m_->rate_rads[0] = cal->flow_sign_x * cal->flow_rad_per_count * cx * inv_T;
    m_->rate_rads[1] = cal->flow_sign_y * cal->flow_rad_per_count * cy * inv_T;
    hf_vec3_t w = p->use_window > 0.5f ? hf_v3_scale(w_window_rad, inv_T) : w_now;
    m_->derot_rads[0] = w.x;
    m_->derot_rads[1] = w.y;

    if ((float)squal < p->min_squal) {
        m_->status = HF_FLOW_REJECT_QUALITY;
        return;
    }
    float ar0 = fabsf(m_->rate_rads[0]), ar1 = fabsf(m_->rate_rads[1]);
    if (p->sat_frac > 0.0f) {
        /* a clamped axis reads low: keep it as a lower bound instead of a measurement */
        float lim = p->sat_frac * p->max_rate_rads;
        m_->bound_axes = (uint8_t)((ar0 >= lim ? 1u : 0u) | (ar1 >= lim ? 2u : 0u));
    } else if (ar0 > p->max_rate_rads || ar1 > p->max_rate_rads) {
        m_->status = HF_FLOW_REJECT_SATURATED;
        return;
    }
    hf_vec3_t bz = hf_q_body_z_in_world(q);
    float r33 = bz.z;
    if (r33 < trig->cos_max_tilt || !(r33 > 0.1f)) {
        m_->status = HF_FLOW_REJECT_TILT;
        return;
    }
    hf_vec3_t r = hf_v3(p->lever_m[0], p->lever_m[1], p->lever_m[2]);
    float h_cam = z_m + hf_q_rotate(q, r).z;
    if (h_cam < p->min_height_m || h_cam > p->max_height_m || !(h_cam > 1e-3f)) {
        m_->status = HF_FLOW_REJECT_HEIGHT;
        return;
    }
    float D = h_cam / r33;
    hf_vec3_t wr = p->use_lever_arm > 0.5f ? hf_v3_cross(w, r) : hf_v3(0.0f, 0.0f, 0.0f);
    m_->v_body_ms[0] = D * (m_->rate_rads[0] + w.y) - wr.x;
    m_->v_body_ms[1] = D * (m_->rate_rads[1] - w.x) - wr.y;
    /* quantisation: one count over the window, uniform -> scale/sqrt(12); plus texture noise */
    float q_rads = cal->flow_rad_per_count * inv_T * 0.288675f;
    m_->sigma_ms = D * (p->noise_rads + q_rads);
    m_->status = HF_FLOW_OK;
    return;
}

#endif
