/* mm_tof.c — ToF distance -> height of the body origin above the surface below (see mm_tof.h). */
#include "hoverfly/mm_tof.h"

#include <string.h>

HF_COLD void hf_tof_params_default(hf_tof_params_t *p) {
    p->lever_m[0] = 0.0f; /* assumption: on the bottom board under the CoM (paper Fig. 1E) */
    p->lever_m[1] = 0.0f;
    p->lever_m[2] = -0.006f; /* assumption: bottom board ~6 mm below the CoM */
    p->fov_rad = 24.0f * HF_PI / 180.0f; /* TMF8806 datasheet: ~24 deg field of view */
    p->tilt_model = (float)HF_TOF_TILT_AXIS;
    p->min_range_m = 0.005f;  /* TMF8806: 1 cm specified minimum; keep readings on the ground */
    p->max_range_m = 2.5f;    /* indoor short-range mode; 5 m needs the long-range mode */
    p->max_tilt_rad = 0.6f;
    p->min_reliability = 0.0f;
    p->noise_m = 0.001f;      /* TMF8806: 1 mm resolution; ~1 mm 1-sigma at short range (assumption) */
    p->noise_per_m = 0.005f;  /* assumption: noise grows with range (photon budget) */
}

HF_COLD void hf_tof_trig_init(hf_tof_trig_t *t, const hf_tof_params_t *p) {
    t->cos_max_tilt = hf_cosf(p->max_tilt_rad);
    hf_sincosf(0.5f * p->fov_rad, &t->sin_half_fov, &t->cos_half_fov);
}

hf_tof_measurement_t hf_tof_measure(const hf_tof_params_t *p, const hf_tof_trig_t *trig, float distance_m,
                                    float offset_m, uint8_t reliability, hf_quat_t q) {
    hf_tof_trig_t own;
    if (!trig) {
        hf_tof_trig_init(&own, p);
        trig = &own;
    }
    hf_tof_measurement_t m;
    memset(&m, 0, sizeof m);
    m.z_m = 0.0f;
    m.sigma_m = 1.0f;
    if (!(hf_fin_d(distance_m) + hf_q_fin_d(q) == 0.0f)) { /* all finite */
        m.status = HF_TOF_REJECT_VALUE;
        return m;
    }
    if ((float)reliability < p->min_reliability) {
        m.status = HF_TOF_REJECT_RELIABILITY;
        return m;
    }
    if (distance_m < p->min_range_m || distance_m > p->max_range_m) {
        m.status = HF_TOF_REJECT_RANGE;
        return m;
    }
    hf_vec3_t bz = hf_q_body_z_in_world(q);
    float cos_tilt = hf_clampf(bz.z, -1.0f, 1.0f);
    if (cos_tilt < trig->cos_max_tilt) {
        m.status = HF_TOF_REJECT_TILT;
        return m;
    }
    float c = 1.0f;
    int model = (int)p->tilt_model;
    if (model == HF_TOF_TILT_AXIS) {
        c = cos_tilt;
    } else if (model == HF_TOF_TILT_CONE) {
        /* cos(max(0, theta - fov/2)) = cos(theta)cos(h) + sin(theta)sin(h) when theta > h */
        const float sh = trig->sin_half_fov, ch = trig->cos_half_fov;
        if (cos_tilt < ch) {
            float sin_tilt = hf_sqrtf(hf_clampf(1.0f - cos_tilt * cos_tilt, 0.0f, 1.0f));
            c = cos_tilt * ch + sin_tilt * sh;
        }
    }
    float d = distance_m - offset_m;
    hf_vec3_t r = hf_q_rotate(q, hf_v3(p->lever_m[0], p->lever_m[1], p->lever_m[2]));
    m.z_m = d * c - r.z;
    m.sigma_m = p->noise_m + p->noise_per_m * d;
    m.status = HF_TOF_OK;
    return m;
}
