/* allocate.c — wrench -> module lifts with attitude-first saturation (allocate.h). */
#include "hoverfly/allocate.h"

#include <string.h>

HF_COLD void hf_allocate_params_default(hf_allocate_params_t *p) {
    /* assumption until the robot description sets them: modules 0..3 at front-left, rear-left,
     * rear-right, front-right, 11 mm from the centre on each axis; stroke planes tilted +-10 deg
     * about the radial axis, alternating, for yaw: arm = 15.6 mm * sin(10 deg) = 2.7 mm */
    const float xs[HF_NUM_MODULES] = {0.011f, -0.011f, -0.011f, 0.011f};
    const float ys[HF_NUM_MODULES] = {0.011f, 0.011f, -0.011f, -0.011f};
    const float ks[HF_NUM_MODULES] = {0.0027f, -0.0027f, 0.0027f, -0.0027f};
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        p->module_x_m[i] = xs[i];
        p->module_y_m[i] = ys[i];
        p->yaw_arm_m[i] = ks[i];
    }
    p->min_lift_n = 0.0f;
    p->max_lift_n = 600e-6f * HF_GRAVITY_MS2; /* paper: 600 mg max lift per module */
}

static void build_m(const hf_allocate_params_t *p, float M[4][HF_NUM_MODULES]) {
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        M[0][i] = 1.0f;
        M[1][i] = p->module_y_m[i];
        M[2][i] = -p->module_x_m[i];
        M[3][i] = p->yaw_arm_m[i];
    }
}

void hf_allocate_forward(const hf_allocate_params_t *p, const float lift[HF_NUM_MODULES], float wrench[4]) {
    /* M L row by row (build_m's rows, read from the parameters directly: the same products in the
     * same order, without copying M every tick) */
    float t = 0.0f, tx = 0.0f, ty = 0.0f, tz = 0.0f;
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        t += 1.0f * lift[i];
        tx += p->module_y_m[i] * lift[i];
        ty += -p->module_x_m[i] * lift[i];
        tz += p->yaw_arm_m[i] * lift[i];
    }
    wrench[0] = t;
    wrench[1] = tx;
    wrench[2] = ty;
    wrench[3] = tz;
}

/* Gauss-Jordan with partial pivoting on a 4x4; false if (near) singular. */
HF_COLD static bool invert4(const float A[4][4], float inv[4][4]) {
    float a[4][8];
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 8; ++c) a[r][c] = c < 4 ? A[r][c] : (c - 4 == r ? 1.0f : 0.0f);
    for (int c = 0; c < 4; ++c) {
        int piv = c;
        float best = a[c][c] < 0.0f ? -a[c][c] : a[c][c];
        for (int r = c + 1; r < 4; ++r) {
            float v = a[r][c] < 0.0f ? -a[r][c] : a[r][c];
            if (v > best) {
                best = v;
                piv = r;
            }
        }
        if (!(best > 1e-12f)) return false;
        if (piv != c)
            for (int k = 0; k < 8; ++k) {
                float t = a[c][k];
                a[c][k] = a[piv][k];
                a[piv][k] = t;
            }
        float d = 1.0f / a[c][c];
        for (int k = 0; k < 8; ++k) a[c][k] *= d;
        for (int r = 0; r < 4; ++r) {
            if (r == c) continue;
            float f = a[r][c];
            for (int k = 0; k < 8; ++k) a[r][k] -= f * a[c][k];
        }
    }
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) inv[r][c] = a[r][c + 4];
    return true;
}

HF_COLD bool hf_allocate_init(hf_allocate_t *s, const hf_allocate_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    float M[4][HF_NUM_MODULES];
    build_m(p, M);
    s->ok = invert4(M, s->Minv);
    /* the collective direction must raise every module, or thrust-vs-torque priority is undefined */
    for (int i = 0; i < HF_NUM_MODULES && s->ok; ++i)
        if (!(s->Minv[i][0] > 0.0f)) s->ok = false;
    if (!(p->max_lift_n > p->min_lift_n)) s->ok = false;
    return s->ok;
}

/* Feasible collective interval [lo, hi] for lifts base + t u (u > 0). */
static void collective_interval(const hf_allocate_t *s, const float base[HF_NUM_MODULES], float *lo, float *hi) {
    float lo_ = -1e30f, hi_ = 1e30f;
#pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        float u = s->Minv[i][0];
        float l = (s->p.min_lift_n - base[i]) / u, h = (s->p.max_lift_n - base[i]) / u;
        if (l > lo_) lo_ = l;
        if (h < hi_) hi_ = h;
    }
    *lo = lo_;
    *hi = hi_;
}

/* Roll/pitch saturates: the largest alpha (< 1) for which base = alpha rp leaves a feasible
 * collective, by bisection (feasibility is monotone in alpha); base and [lo, hi] for it. Rare:
 * out of line and optimised for size (HF_COLD), the same arithmetic. */
HF_COLD __attribute__((noinline)) static void rp_bisect(const hf_allocate_t *s, const float rp[HF_NUM_MODULES],
                                                        float base[HF_NUM_MODULES], float *lo, float *hi) {
    float a0 = 0.0f, a1 = 1.0f;
    for (int it = 0; it < 20; ++it) {
        float am = 0.5f * (a0 + a1);
        for (int i = 0; i < HF_NUM_MODULES; ++i) base[i] = am * rp[i];
        collective_interval(s, base, lo, hi);
        if (*lo <= *hi) a0 = am; else a1 = am;
    }
    for (int i = 0; i < HF_NUM_MODULES; ++i) base[i] = a0 * rp[i]; /* a0 < 1 */
    collective_interval(s, base, lo, hi);
}

void hf_allocate_update(hf_allocate_t *s, float thrust, hf_vec3_t tau) {
    s->saturation = 0;
    if (!s->ok || !(hf_fin_d(thrust) + hf_v3_fin_d(tau) == 0.0f)) { /* all finite */
        for (int i = 0; i < HF_NUM_MODULES; ++i) s->lift_n[i] = 0.0f;
        memset(s->achieved, 0, sizeof(s->achieved));
        return;
    }
    float rp[HF_NUM_MODULES], yaw[HF_NUM_MODULES], base[HF_NUM_MODULES];
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        rp[i] = s->Minv[i][1] * tau.x + s->Minv[i][2] * tau.y;
        yaw[i] = s->Minv[i][3] * tau.z;
    }
    /* 1. roll/pitch first: the largest fraction alpha of it that some collective can carry
     * (alpha = 1: base = 1 * rp = rp, and its interval is the one just computed) */
    float lo, hi;
    const float *b0 = rp;
    collective_interval(s, rp, &lo, &hi);
    if (lo > hi) {
        rp_bisect(s, rp, base, &lo, &hi);
        b0 = base;
        s->saturation |= 2u;
    }
    /* 2. then the collective, moved to the nearest feasible value */
    float t = thrust;
    if (t < lo || t > hi) {
        t = t < lo ? lo : hi;
        s->saturation |= 1u;
    }
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) base[i] = b0[i] + t * s->Minv[i][0];
    /* 3. yaw into what is left */
    float beta = 1.0f;
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        float lim = 1.0f;
        if (yaw[i] > 0.0f) lim = (s->p.max_lift_n - base[i]) / yaw[i];
        else if (yaw[i] < 0.0f) lim = (s->p.min_lift_n - base[i]) / yaw[i];
        if (lim < beta) beta = lim;
    }
    if (beta < 1.0f) s->saturation |= 4u;
    if (beta < 0.0f) beta = 0.0f;
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i)
        s->lift_n[i] = hf_clampf(base[i] + beta * yaw[i], s->p.min_lift_n, s->p.max_lift_n);
    hf_allocate_forward(&s->p, s->lift_n, s->achieved);
}
