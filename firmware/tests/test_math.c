/* hf_math: our float routines against libm in double, and the quaternion algebra. */
#include <math.h>
#include <stdint.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#include "hf_test.h"
#include "hoverfly/hf_math.h"

static void test_sin_cos_atan2_asin(void) {
    double max_sc = 0.0, max_at = 0.0, max_as = 0.0;
    for (int i = -20000; i <= 20000; ++i) {
        float x = (float)i * 0.001f; /* -20 .. 20 rad */
        float s, c;
        hf_sincosf(x, &s, &c);
        double es = fabs((double)s - sin((double)x)), ec = fabs((double)c - cos((double)x));
        if (es > max_sc) max_sc = es;
        if (ec > max_sc) max_sc = ec;
    }
    for (int i = 0; i < 3600; ++i) {
        double a = -M_PI + (double)i * (2.0 * M_PI / 3600.0);
        for (int k = 1; k <= 3; ++k) {
            float y = (float)(sin(a) * k), x = (float)(cos(a) * k);
            double e = fabs((double)hf_atan2f(y, x) - atan2((double)y, (double)x));
            if (e > max_at) max_at = e;
        }
    }
    for (int i = -1000; i <= 1000; ++i) {
        float x = (float)i * 0.001f;
        double e = fabs((double)hf_asinf(x) - asin((double)x));
        if (e > max_as) max_as = e;
    }
    printf("max |err|: sin/cos %.3g, atan2 %.3g, asin %.3g\n", max_sc, max_at, max_as);
    /* float32 spacing near 1 is 6e-8 and near 20 rad the input itself is only good to 1e-6:
     * 1e-6 absolute is a few ulp of the argument, far below any use in the flight software. */
    CHECK(max_sc < 1e-6);
    CHECK(max_at < 1e-6);
    CHECK(max_as < 1e-6);
    CHECK(hf_atan2f(0.0f, 0.0f) == 0.0f);
    CHECK(!hf_isfinitef(hf_sinf(NAN)));
    CHECK(!hf_isfinitef(hf_sinf(INFINITY)));
    CHECK(!hf_isfinitef(hf_atan2f(NAN, 1.0f)));
    CHECK(hf_clampf(NAN, -1.0f, 1.0f) == -1.0f);
    CHECK_NEAR(hf_wrap_pi(7.0f), 7.0 - 2.0 * M_PI, 1e-6);
    CHECK_NEAR(hf_wrap_pi(-7.0f), -7.0 + 2.0 * M_PI, 1e-6);
    CHECK(hf_wrap_pi(HF_PI) < HF_PI);
}

static void test_quaternions(void) {
    hf_quat_t q = hf_q_from_euler(0.3f, -0.2f, 1.1f);
    float r, p, y;
    hf_q_to_euler(q, &r, &p, &y);
    CHECK_NEAR(r, 0.3, 1e-6);
    CHECK_NEAR(p, -0.2, 1e-6);
    CHECK_NEAR(y, 1.1, 1e-6);
    /* rotate then rotate back */
    hf_vec3_t v = hf_v3(0.1f, -0.7f, 0.4f);
    hf_vec3_t w = hf_q_rotate_inv(q, hf_q_rotate(q, v));
    CHECK_NEAR(w.x, 0.1, 1e-6);
    CHECK_NEAR(w.y, -0.7, 1e-6);
    CHECK_NEAR(w.z, 0.4, 1e-6);
    /* the two "third row / column" helpers agree with rotating e_z */
    hf_vec3_t bz = hf_q_rotate(q, hf_v3(0, 0, 1)), up = hf_q_rotate_inv(q, hf_v3(0, 0, 1));
    hf_vec3_t bz2 = hf_q_body_z_in_world(q), up2 = hf_q_world_up_in_body(q);
    CHECK_NEAR(bz.x, bz2.x, 1e-6);
    CHECK_NEAR(bz.y, bz2.y, 1e-6);
    CHECK_NEAR(bz.z, bz2.z, 1e-6);
    CHECK_NEAR(up.x, up2.x, 1e-6);
    CHECK_NEAR(up.y, up2.y, 1e-6);
    CHECK_NEAR(up.z, up2.z, 1e-6);
    /* exp map: a quarter turn about z maps x to y; tiny angles use the series branch */
    hf_vec3_t x = hf_q_rotate(hf_q_from_rotvec(hf_v3(0, 0, HF_PI / 2)), hf_v3(1, 0, 0));
    CHECK_NEAR(x.x, 0.0, 1e-6);
    CHECK_NEAR(x.y, 1.0, 1e-6);
    hf_quat_t qs = hf_q_from_rotvec(hf_v3(1e-3f, 0, 0));
    CHECK_NEAR(qs.w, cos(5e-4), 1e-7);
    CHECK_NEAR(qs.x, sin(5e-4), 1e-9);
    /* a zero quaternion normalises to identity rather than NaN */
    hf_quat_t z = hf_q_normalize((hf_quat_t){0, 0, 0, 0});
    CHECK(z.w == 1.0f);
}

/* The folded helpers (hf_q_body_x_in_world, hf_q_body_y_in_world, hf_q_rotate_inv_z; the finiteness sums) are the
 * generic operations with the products of zeros left out, so on any quaternion they must give
 * hf_q_rotate's float32 values exactly (bound: 0 ulp; only a zero result may differ in its sign,
 * which == ignores), and the sums must flag exactly the values hf_isfinitef flags. */
static void test_folded_helpers(void) {
    uint32_t seed = 12345u;
    int mismatches = 0;
    for (int i = 0; i < 20000; ++i) {
        float c[4];
        for (int k = 0; k < 4; ++k) {
            seed = seed * 1664525u + 1013904223u;
            c[k] = (float)(int32_t)(seed >> 8) * (1.0f / 8388608.0f) - 1.0f;
        }
        if (i % 7 == 0) c[i % 4] = 0.0f; /* exact zeros: the cases where signs of zero could matter */
        hf_quat_t q = hf_q_normalize((hf_quat_t){c[0], c[1], c[2], c[3]});
        hf_vec3_t a = hf_q_rotate(q, hf_v3(1.0f, 0.0f, 0.0f)), b = hf_q_body_x_in_world(q);
        hf_vec3_t d = hf_q_rotate(q, hf_v3(0.0f, 1.0f, 0.0f)), e = hf_q_body_y_in_world(q);
        if (a.x != b.x || a.y != b.y || a.z != b.z || d.x != e.x || d.y != e.y || d.z != e.z) mismatches++;
        const float vz = c[(i + 1) % 4] * 3.0f;
        hf_vec3_t g = hf_q_rotate_inv(q, hf_v3(0.0f, 0.0f, vz)), h = hf_q_rotate_inv_z(q, vz);
        if (g.x != h.x || g.y != h.y || g.z != h.z) mismatches++;
    }
    CHECK(mismatches == 0);
    const float bad[3] = {NAN, INFINITY, -INFINITY};
    for (int k = 0; k < 3; ++k) {
        CHECK(!hf_q_isfinite((hf_quat_t){1.0f, 0.0f, bad[k], 0.0f}));
        CHECK(!hf_v3_isfinite(hf_v3(0.0f, 0.0f, bad[k])));
        /* +inf and -inf together: their sum would be NaN too, but each x - x already is */
        CHECK(!(hf_fin_d(bad[k]) + hf_fin_d(1.0f) == 0.0f));
    }
    CHECK(hf_q_isfinite((hf_quat_t){3e38f, -3e38f, 3e38f, 1e-45f})); /* large finite values: no overflow */
    CHECK(hf_v3_isfinite(hf_v3(3e38f, 3e38f, 3e38f)));
}

int main(void) {
    RUN_TEST(test_sin_cos_atan2_asin);
    RUN_TEST(test_quaternions);
    RUN_TEST(test_folded_helpers);
    return hf_test_finish();
}
