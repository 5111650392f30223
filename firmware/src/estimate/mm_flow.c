/* mm_flow.c — optical-flow counts -> body-frame velocity, and the gyro history for derotation
 * (equations in mm_flow.h). */
#include "hoverfly/mm_flow.h"

#include "mm_flow_measure.h"

#include <string.h>

HF_COLD void hf_gyro_history_init(hf_gyro_history_t *h) { memset(h, 0, sizeof(*h)); }

void hf_gyro_history_push(hf_gyro_history_t *h, uint32_t t_us, float dt_s, hf_vec3_t rate) {
    h->head = (h->head + 1u) % HF_GYRO_HISTORY;
    h->t_us[h->head] = t_us;
    h->dt_s[h->head] = dt_s;
    h->rate[h->head] = rate;
    h->angle_rad[h->head] = hf_v3_scale(rate, dt_s);
    if (h->count < HF_GYRO_HISTORY) h->count++;
}

static float overlap(float a0, float a1, float b0, float b1) {
    float lo = a0 > b0 ? a0 : b0;
    float hi = a1 < b1 ? a1 : b1;
    return hi > lo ? hi - lo : 0.0f;
}

hf_vec3_t hf_gyro_history_integrate(const hf_gyro_history_t *h, uint32_t t_start_us, uint32_t t_end_us) {
    hf_vec3_t sum = hf_v3(0.0f, 0.0f, 0.0f);
    if (h->count == 0) return sum;
    /* times in seconds relative to t_end (<= 0 inside the window) */
    float w0 = (float)(int32_t)(t_start_us - t_end_us) * 1e-6f, w1 = 0.0f;
    if (!(w0 < w1)) return sum;
    /* newest to oldest (the sum's order), until a sample starts at or before the window */
    uint32_t i = h->head;
    float e = (float)(int32_t)(h->t_us[i] - t_end_us) * 1e-6f, s;
    const float newest_end = e;
    uint32_t k = 1;
    /* the samples that start at or after the window's end (the latency's newest ones) add
     * nothing (s >= 0 = w1 and e >= s: overlap 0): skipped without the overlap */
    for (s = e - h->dt_s[i]; s >= w1 && k < h->count; ++k, s = e - h->dt_s[i]) {
        i = i > 0u ? i - 1u : HF_GYRO_HISTORY - 1u;
        e = (float)(int32_t)(h->t_us[i] - t_end_us) * 1e-6f;
    }
    for (;; ++k) {
        s = e - h->dt_s[i];
        if (s >= w0 && e <= w1) {
            sum = hf_v3_add(sum, h->angle_rad[i]); /* wholly inside: its increment */
        } else {
            float o = overlap(s, e, w0, w1);
            if (o > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[i], o));
        }
        if (s <= w0 || k >= h->count) break; /* older samples lie before the window */
        i = i > 0u ? i - 1u : HF_GYRO_HISTORY - 1u;
        e = (float)(int32_t)(h->t_us[i] - t_end_us) * 1e-6f;
    }
    const float oldest_start = s;
    uint32_t newest = h->head;
    uint32_t oldest = (h->head + HF_GYRO_HISTORY - (h->count - 1u)) % HF_GYRO_HISTORY;
    float after = overlap(newest_end, 1e9f, w0, w1);
    if (after > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[newest], after));
    if (oldest_start > w0) {
        float before = overlap(-1e9f, oldest_start, w0, w1);
        if (before > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[oldest], before));
    }
    return sum;
}

HF_COLD void hf_flow_params_default(hf_flow_params_t *p) {
    p->lever_m[0] = 0.0f;     /* assumption: camera on the bottom board under the CoM */
    p->lever_m[1] = 0.0f;
    p->lever_m[2] = -0.006f;
    p->latency_s = 0.0f;      /* paper configuration: no latency model */
    p->min_squal = 0.0f;
    p->max_rate_rads = 1000.0f; /* paper configuration: no saturation gate */
    p->min_height_m = 0.0f;
    p->max_height_m = 10.0f;
    p->max_tilt_rad = 1.0f;
    p->max_window_s = 0.1f;
    p->noise_rads = 0.05f;    /* assumption: texture-dependent flow noise besides quantisation */
    p->use_lever_arm = 0.0f;
    p->use_window = 0.0f;
    p->sat_frac = 0.0f;       /* paper configuration: no saturation model */
}

HF_COLD void hf_flow_trig_init(hf_flow_trig_t *t, const hf_flow_params_t *p) { t->cos_max_tilt = hf_cosf(p->max_tilt_rad); }

hf_flow_measurement_t hf_flow_measure(const hf_flow_params_t *p, const hf_flow_trig_t *trig,
                                      const hf_calibration_t *cal, int16_t dx, int16_t dy, uint8_t squal,
                                      float window_s, hf_vec3_t w_window_rad, hf_vec3_t w_now, float z_m,
                                      hf_quat_t q) {
    hf_flow_trig_t own;
    if (!trig) {
        hf_flow_trig_init(&own, p);
        trig = &own;
    }
    hf_flow_measurement_t m;
    hf_flow_measure_into(&m, p, trig, cal, dx, dy, squal, window_s, &w_window_rad, &w_now, z_m, &q);
    return m;
}
