/* drive.c — lift -> DEA drive amplitude through the measured lift table (drive.h). */
#include "hoverfly/drive.h"

#include <string.h>

#include "hoverfly/hf_math.h"

HF_COLD void hf_drive_params_default(hf_drive_params_t *p) {
    p->flap_hz = 330.0f;       /* paper: 330 Hz flapping */
    p->max_peak_v = 2000.0f;   /* assumption: DEA drive ceiling (offset + amplitude) */
    p->slew_v_per_s = 20000.0f;/* assumption: ~20 ms full-range swing, above the ~100 Hz DEA lag */
}

HF_COLD void hf_drive_init(hf_drive_t *s, const hf_drive_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
}

HF_COLD void hf_drive_set_table(hf_drive_t *s, const hf_calibration_t *cal) {
    s->rising = 0u;
    for (int m = 0; m < HF_NUM_MODULES; ++m) {
        const float *L = cal->lift_table_n[m];
        bool up = true;
        for (int k = 0; k + 1 < HF_LIFT_TABLE_POINTS; ++k) up = up && L[k + 1] >= L[k]; /* false on NaN */
        if (up) s->rising = (uint8_t)(s->rising | (1u << m));
    }
}

/* hf_lift_to_amplitude for a table whose lift column never decreases: the scan's first k with
 * lift <= L[k+1] and L[k+1] > L[k] is the largest k with L[k] < lift (then L[k] < lift <= L[k+1],
 * and every earlier L[k'+1] <= L[k] < lift), found in three comparisons. */
static float lift_to_amplitude_rising(const hf_calibration_t *cal, int m, float lift) {
    const float *L = cal->lift_table_n[m];
    if (!(lift > L[0])) return 0.0f;
    _Static_assert(HF_LIFT_TABLE_POINTS == 8, "three binary-search steps");
    /* the search on a pointer into the column (a conditional add per step, no index arithmetic) */
    const float *Lk = L;
    if (Lk[4] < lift) Lk += 4;
    if (Lk[2] < lift) Lk += 2;
    if (Lk[1] < lift) Lk += 1;
    const float *Vk = cal->lift_table_v[m] + (Lk - L);
    if (Lk == L + HF_LIFT_TABLE_POINTS - 1) return *Vk; /* above the table */
    return Vk[0] + (lift - Lk[0]) * (Vk[1] - Vk[0]) / (Lk[1] - Lk[0]);
}

float hf_lift_to_amplitude(const hf_calibration_t *cal, int m, float lift) {
    const float *V = cal->lift_table_v[m], *L = cal->lift_table_n[m];
    if (!(lift > L[0])) return 0.0f; /* at or below the threshold lift: no drive */
    for (int k = 0; k + 1 < HF_LIFT_TABLE_POINTS; ++k) {
        if (lift <= L[k + 1] && L[k + 1] > L[k])
            return V[k] + (lift - L[k]) * (V[k + 1] - V[k]) / (L[k + 1] - L[k]);
    }
    return V[HF_LIFT_TABLE_POINTS - 1];
}

float hf_amplitude_to_lift(const hf_calibration_t *cal, int m, float amp) {
    const float *V = cal->lift_table_v[m], *L = cal->lift_table_n[m];
    if (!(amp > V[0])) return L[0];
    for (int k = 0; k + 1 < HF_LIFT_TABLE_POINTS; ++k) {
        if (amp <= V[k + 1] && V[k + 1] > V[k])
            return L[k] + (amp - V[k]) * (L[k + 1] - L[k]) / (V[k + 1] - V[k]);
    }
    return L[HF_LIFT_TABLE_POINTS - 1];
}

void hf_drive_update(hf_drive_t *s, const hf_calibration_t *cal, const float lift[HF_NUM_MODULES],
                     bool enabled, float dt) {
    const float two_pi = 2.0f * HF_PI;
    const float amp_max = 0.5f * s->p.max_peak_v;
    if (!enabled) {
        #pragma GCC unroll 4
        for (int i = 0; i < HF_NUM_MODULES; ++i) { /* a cut is immediate, never slewed */
            s->amplitude_v[i] = 0.0f;
            s->offset_v[i] = 0.0f;
        }
    } else {
        const float step = s->p.slew_v_per_s * dt;
        /* with amp_max > 0 a clamp to [0, amp_max] returns its own outputs unchanged: the target,
         * once clamped, needs no second clamp (a NaN or non-positive amp_max keeps it) */
        const bool amp_ok = amp_max > 0.0f;
        for (int i = 0; i < HF_NUM_MODULES; ++i) {
            float target = (s->rising >> i) & 1u ? lift_to_amplitude_rising(cal, i, lift[i])
                                                 : hf_lift_to_amplitude(cal, i, lift[i]);
            target = hf_clampf(target, 0.0f, amp_max); /* NaN -> 0 */
            float a = s->amplitude_v[i];
            if (target > a + step) {
                a = hf_clampf(a + step, 0.0f, amp_max);
            } else if (target < a - step) {
                a = hf_clampf(a - step, 0.0f, amp_max);
            } else {
                a = amp_ok ? target : hf_clampf(target, 0.0f, amp_max);
            }
            s->amplitude_v[i] = a;
            s->offset_v[i] = a; /* unipolar: 0 .. 2a */
        }
    }
    float ph = s->phase_rad + two_pi * s->p.flap_hz * hf_clampf(dt, 0.0f, 0.1f);
    while (ph >= two_pi) ph -= two_pi;
    if (!(ph >= 0.0f)) ph = 0.0f;
    s->phase_rad = ph;
}
