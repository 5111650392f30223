/* hf_math.c — see hf_math.h (the small vector/quaternion helpers are inline there). Only +, -, *,
 * / and sqrtf, so every IEEE 754 build gives the same bits (with -ffp-contract=off). Polynomials
 * are truncated Taylor series on reduced ranges; the truncation error is far below float32
 * resolution there (noted at each). */
#include "hoverfly/hf_math.h"

#include <math.h>

#define HF_PI_2_HI 1.5707963705062866211f      /* float(pi/2) */
#define HF_PI_2_LO (-4.3711388286737928865e-8f) /* pi/2 - HF_PI_2_HI */
#define HF_2_OVER_PI 0.63661977236758134308f

/* sin and cos on |r| <= pi/4: next Taylor terms are r^11/11! < 2e-9 and r^12/12! < 1.2e-10. */
static float sin_poly(float r) {
    float r2 = r * r;
    return r + r * r2 * (-1.0f / 6.0f + r2 * (1.0f / 120.0f + r2 * (-1.0f / 5040.0f + r2 * (1.0f / 362880.0f))));
}
static float cos_poly(float r) {
    float r2 = r * r;
    return 1.0f + r2 * (-0.5f + r2 * (1.0f / 24.0f + r2 * (-1.0f / 720.0f + r2 * (1.0f / 40320.0f + r2 * (-1.0f / 3628800.0f)))));
}

void hf_sincosf(float x, float *s, float *c) {
    if (!hf_isfinitef(x)) {
        *s = x - x;
        *c = x - x;
        return;
    }
    float ax = fabsf(x); /* VABS: one instruction (and the same comparisons) */
    if (ax > 1.0e5f) { /* far outside flight angles: reduce coarsely, still deterministic */
        float turns = x / (2.0f * HF_PI);
        float k = (float)(int32_t)turns;
        x = (turns - k) * (2.0f * HF_PI);
    }
    float kf = x * HF_2_OVER_PI;
    int32_t k = (int32_t)(kf + (kf >= 0.0f ? 0.5f : -0.5f));
    float fk = (float)k;
    float r = (x - fk * HF_PI_2_HI) - fk * HF_PI_2_LO; /* Cody-Waite reduction */
    float sr = sin_poly(r), cr = cos_poly(r);
    switch ((uint32_t)k & 3u) {
    case 0: *s = sr; *c = cr; break;
    case 1: *s = cr; *c = -sr; break;
    case 2: *s = -sr; *c = -cr; break;
    default: *s = -cr; *c = sr; break;
    }
}

float hf_sinf(float x) {
    float s, c;
    hf_sincosf(x, &s, &c);
    return s;
}

float hf_cosf(float x) {
    float s, c;
    hf_sincosf(x, &s, &c);
    return c;
}

/* atan on [0, 1]: above tan(pi/12) shift by pi/6 so |t| <= 0.268; next term t^13/13 < 3e-9. */
static float atan_unit(float t) {
    const float tan_pi_12 = 0.26794919243112270647f;
    const float sqrt3 = 1.7320508075688772935f;
    float offset = 0.0f;
    if (t > tan_pi_12) {
        t = (t * sqrt3 - 1.0f) / (t + sqrt3);
        offset = HF_PI / 6.0f;
    }
    float t2 = t * t;
    float p = t * (1.0f + t2 * (-1.0f / 3.0f + t2 * (1.0f / 5.0f + t2 * (-1.0f / 7.0f + t2 * (1.0f / 9.0f + t2 * (-1.0f / 11.0f))))));
    return offset + p;
}

float hf_atan2f(float y, float x) {
    if (!hf_isfinitef(x) || !hf_isfinitef(y)) return (x - x) + (y - y);
    float ax = fabsf(x), ay = fabsf(y); /* +0 where x < 0 ? -x : x kept -0: atan_unit(+-0) is +0 */
    if (ax == 0.0f && ay == 0.0f) return 0.0f;
    float a;
    if (ay <= ax) {
        a = atan_unit(ay / ax);
    } else {
        a = HF_PI_2_HI - atan_unit(ax / ay);
    }
    if (x < 0.0f) a = HF_PI - a;
    return y < 0.0f ? -a : a;
}

float hf_asinf(float x) {
    x = hf_clampf(x, -1.0f, 1.0f);
    return hf_atan2f(x, hf_sqrtf((1.0f - x) * (1.0f + x)));
}

float hf_wrap_pi(float a) {
    if (!hf_isfinitef(a)) return 0.0f;
    const float two_pi = 2.0f * HF_PI;
    if (a >= HF_PI || a < -HF_PI) {
        float turns = (a + HF_PI) / two_pi;
        float k = (float)(int32_t)turns;
        if (turns < 0.0f && k != turns) k -= 1.0f; /* floor */
        a = a - k * two_pi;
        if (a >= HF_PI) a -= two_pi;
        if (a < -HF_PI) a += two_pi;
    }
    return a;
}

hf_quat_t hf_q_from_rotvec(hf_vec3_t w) {
    float angle = hf_v3_norm(w);
    float half = 0.5f * angle;
    float s_over_angle, c;
    if (half < 0.01f) {
        /* sin(h)/(2h) and cos(h) by series: next terms h^6/5040 and h^6/720 are below 2e-15 */
        float h2 = half * half;
        s_over_angle = 0.5f * (1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f)));
        c = 1.0f - h2 * (0.5f - h2 * (1.0f / 24.0f));
    } else {
        float s;
        hf_sincosf(half, &s, &c);
        s_over_angle = s / angle;
    }
    hf_quat_t q = {c, w.x * s_over_angle, w.y * s_over_angle, w.z * s_over_angle};
    return q;
}

HF_COLD hf_quat_t hf_q_from_euler(float roll, float pitch, float yaw) { /* init and restarts only */
    float sr, cr, sp, cp, sy, cy;
    hf_sincosf(0.5f * roll, &sr, &cr);
    hf_sincosf(0.5f * pitch, &sp, &cp);
    hf_sincosf(0.5f * yaw, &sy, &cy);
    hf_quat_t q;
    q.w = cr * cp * cy + sr * sp * sy;
    q.x = sr * cp * cy - cr * sp * sy;
    q.y = cr * sp * cy + sr * cp * sy;
    q.z = cr * cp * sy - sr * sp * cy;
    return q;
}

void hf_q_to_euler(hf_quat_t q, float *roll, float *pitch, float *yaw) {
    *roll = hf_atan2f(2.0f * (q.w * q.x + q.y * q.z), 1.0f - 2.0f * (q.x * q.x + q.y * q.y));
    *pitch = hf_asinf(2.0f * (q.w * q.y - q.z * q.x));
    *yaw = hf_q_yaw(q);
}

float hf_q_yaw(hf_quat_t q) { return hf_atan2f(2.0f * (q.w * q.z + q.x * q.y), 1.0f - 2.0f * (q.y * q.y + q.z * q.z)); }

