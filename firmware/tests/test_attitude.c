/* Mahony attitude filter on analytic cases. */
#include <math.h>
#include <string.h>

#include "hf_test.h"
#include "hoverfly/flight.h"

#define DT_US 2083u /* 480 Hz */
#define G 9.80665f

static float angle_between(hf_quat_t a, hf_quat_t b) {
    hf_quat_t d = hf_q_mul(hf_q_conj(a), b);
    float w = d.w < 0.0f ? -d.w : d.w;
    if (w > 1.0f) w = 1.0f;
    return 2.0f * acosf(w);
}

static hf_vec3_t gravity_in_body(hf_quat_t q) { return hf_v3_scale(hf_q_world_up_in_body(q), G); }

static void converge_from_30deg(hf_stack_t stack) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, stack);
    hf_attitude_t s;
    hf_attitude_init(&s, &fp.attitude, hf_v3(0, 0, 0));
    /* the filter starts level (first sample level), then the true attitude is 30 deg away */
    uint32_t t = 0;
    hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 0.0f);
    hf_quat_t truth = hf_q_from_euler(30.0f * HF_PI / 180.0f, 0.0f, 0.0f);
    float err_05 = 0.0f, err_3 = 0.0f;
    for (int k = 1; k <= 480 * 3; ++k) {
        t += DT_US;
        hf_attitude_update(&s, t, hf_v3(0, 0, 0), gravity_in_body(truth), 0.0f);
        if (k == 240) err_05 = angle_between(s.q, truth);
    }
    err_3 = angle_between(s.q, truth);
    printf("stack %d: 30 deg error -> %.3f deg after 0.5 s, %.4f deg after 3 s\n", (int)stack,
           (double)err_05 * 57.29578, (double)err_3 * 57.29578);
    /* start-up gain 10 rad/s: e^-5 of 30 deg after 0.5 s is 0.2 deg (the error decays a little
     * slower than exponential at large angles, sin(e) < e) -> bound 1 deg; after 3 s the
     * proportional gain leaves it at float resolution -> bound 0.05 deg */
    CHECK(err_05 * 57.29578f < 1.0f);
    CHECK(err_3 * 57.29578f < 0.05f);
}

static void test_converges_from_30deg(void) {
    converge_from_30deg(HF_STACK_PAPER);
    converge_from_30deg(HF_STACK_HOVERFLY);
}

static void test_pure_rotation_exact(void) {
    /* no correction: constant body rate about a skew axis integrates to exp(w t) exactly */
    hf_attitude_params_t p;
    hf_attitude_params_default(&p);
    p.kp = 0.0f;
    p.kp_startup = 0.0f;
    hf_attitude_t s;
    hf_attitude_init(&s, &p, hf_v3(0, 0, 0));
    hf_vec3_t w = hf_v3(1.2f, -0.7f, 2.5f); /* rad/s, ~160 deg/s */
    uint32_t t = 0;
    hf_attitude_update(&s, t, w, hf_v3(0, 0, G), 0.0f); /* init: level */
    for (int k = 1; k <= 480; ++k) {
        t += DT_US;
        hf_attitude_update(&s, t, w, hf_v3(0, 0, G), 0.0f);
    }
    double T = 480.0 * 2083e-6;
    hf_quat_t expect = hf_q_from_rotvec(hf_v3_scale(w, (float)T));
    float err = angle_between(s.q, expect);
    printf("pure rotation over %.3f s (%.0f deg): error %.2e rad\n", T, (double)hf_v3_norm(w) * T * 57.3, (double)err);
    /* 480 float32 quaternion products: rounding walks ~sqrt(480) * 6e-8 ~ 1.3e-6; bound 1e-5 */
    CHECK(err < 1e-5f);
}

static void test_prior_bias_removed(void) {
    hf_attitude_params_t p;
    hf_attitude_params_default(&p);
    hf_vec3_t bias = hf_v3(0.02f, -0.015f, 0.01f);
    hf_attitude_t s;
    hf_attitude_init(&s, &p, bias);
    uint32_t t = 0;
    for (int k = 0; k < 480 * 10; ++k, t += DT_US) hf_attitude_update(&s, t, bias, hf_v3(0, 0, G), 0.0f);
    /* gyro reads only the bias: the corrected rate is zero and nothing rotates, yaw included */
    CHECK_NEAR(s.rate_rads.x, 0.0, 1e-7);
    CHECK_NEAR(s.rate_rads.z, 0.0, 1e-7);
    CHECK(angle_between(s.q, hf_q_identity()) < 1e-4f);
}

static void test_integral_learns_unknown_bias(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    fp.attitude.rest_bias_hz = 0.0f; /* the integral path alone (at rest the rest learner takes over:
                                        test_rest_learns_bias_drive_off) */
    hf_attitude_t s;
    hf_attitude_init(&s, &fp.attitude, hf_v3(0, 0, 0));
    hf_vec3_t bias = hf_v3(0.01f, -0.008f, 0.005f); /* not in the prior */
    uint32_t t = 0;
    for (int k = 0; k < 480 * 120; ++k, t += DT_US) hf_attitude_update(&s, t, bias, hf_v3(0, 0, G), 0.0f);
    printf("learned bias %.5f %.5f %.5f (true %.5f %.5f %.5f)\n", (double)s.bias_int_rads.x,
           (double)s.bias_int_rads.y, (double)s.bias_int_rads.z, (double)bias.x, (double)bias.y, (double)bias.z);
    /* roll/pitch bias is observable through gravity: within 5 % after 120 s (time constant
     * kp/ki = 33 s: e^-3.6 = 3 % left; measured 2.5 %) */
    CHECK_NEAR(s.bias_int_rads.x, bias.x, 0.05 * 0.01);
    CHECK_NEAR(s.bias_int_rads.y, bias.y, 0.05 * 0.008);
    /* yaw bias is not (no magnetometer): level, e has no z component, so nothing is learned and
     * yaw drifts at the bias rate — documented behaviour. (With the world-frame accelerometer
     * filter e is perpendicular to the *estimated* up, which the roll/pitch bias tilts by ~0.02 rad
     * at first: a z leak of 3.6e-6 rad/s, 0.07 % of the yaw bias, hence 1e-5.) */
    CHECK_NEAR(s.bias_int_rads.z, 0.0, 1e-5);
    float r, pch, y;
    hf_q_to_euler(s.q, &r, &pch, &y);
    CHECK_NEAR(y, hf_wrap_pi(0.005f * 120.0f), 0.01);
}

static void test_rest_learns_bias_drive_off(void) {
    /* hoverfly: still on the bench with the drive off, the rest detector learns all three bias
     * axes (yaw included, which the integral term cannot) within seconds; the integral is frozen */
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_attitude_t s;
    hf_vec3_t prior = hf_v3(0.002f, 0.001f, -0.003f);
    hf_attitude_init(&s, &fp.attitude, prior);
    hf_vec3_t bias = hf_v3(0.01f, -0.008f, 0.005f);
    uint32_t t = 0;
    for (int k = 0; k < 480 * 30; ++k, t += DT_US) hf_attitude_update(&s, t, bias, hf_v3(0, 0, G), 0.0f);
    printf("rest-learned bias %.5f %.5f %.5f (true %.5f %.5f %.5f minus the prior)\n", (double)s.bias_rest_rads.x,
           (double)s.bias_rest_rads.y, (double)s.bias_rest_rads.z, (double)bias.x, (double)bias.y, (double)bias.z);
    CHECK(s.at_rest);
    /* 1.5 s to detect rest, then a 0.1 Hz first-order learner: e^-(2 pi 0.1 28.5) ~ 1.7e-8 left of
     * what the integral term had not taken in the 0.5 s between start-up and rest (it is frozen
     * at rest): the sum is the bias, to float resolution */
    hf_vec3_t learned_total = hf_v3_add(s.bias_rest_rads, s.bias_int_rads);
    CHECK_NEAR(learned_total.x, bias.x - prior.x, 1e-6);
    CHECK_NEAR(learned_total.y, bias.y - prior.y, 1e-6);
    CHECK_NEAR(learned_total.z, bias.z - prior.z, 1e-6);
    CHECK_NEAR(s.rate_rads.x, 0.0, 1e-6);
    CHECK_NEAR(s.rate_rads.z, 0.0, 1e-6);
    CHECK(hf_v3_norm(s.bias_int_rads) < 2e-4f);
    /* yaw stopped drifting: it turned at the 0.008 rad/s unknown yaw bias for the 1.5 s of
     * detection plus the learner's time constant (1.6 s): 0.0248 rad expected and measured;
     * bound 0.008 rad/s * 3.5 s */
    float r, pch, y;
    hf_q_to_euler(s.q, &r, &pch, &y);
    printf("yaw turned %.4f rad before the bias was learned\n", (double)y);
    CHECK(y < 0.008f * 3.5f && y > 0.0f);
    /* flying (drive on): the rest bias is not subtracted (flapping shifts the bias; the flight
     * prior applies), and no rest is detected */
    CHECK(hf_attitude_update(&s, t, bias, hf_v3(0, 0, G), 9.8f));
    CHECK(!s.at_rest);
    CHECK_NEAR(s.rate_rads.x, bias.x - prior.x - s.bias_int_rads.x, 1e-7);
    /* motion: no rest, no learning */
    hf_vec3_t learned = s.bias_rest_rads;
    for (int k = 0; k < 480 * 5; ++k) {
        t += DT_US;
        float ph = 2.0f * HF_PI * 1.0f * (float)k / 480.0f;
        hf_attitude_update(&s, t, hf_v3(0.5f * hf_sinf(ph), 0.0f, 0.0f), hf_v3(0, 0, G), 0.0f);
        CHECK(!s.at_rest || k < 10);
    }
    CHECK(hf_v3_norm(hf_v3_sub(s.bias_rest_rads, learned)) < 1e-4f);
}

static void test_nonfinite_sample_recovery(void) {
    hf_attitude_params_t p;
    hf_attitude_params_default(&p);
    hf_attitude_t s;
    hf_attitude_init(&s, &p, hf_v3(0, 0, 0));
    uint32_t t = 0;
    hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 0.0f);
    t += DT_US;
    CHECK(!hf_attitude_update(&s, t, hf_v3(NAN, 0, 0), hf_v3(0, 0, G), 0.0f));
    CHECK(!hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, INFINITY, G), 0.0f));
    CHECK(s.rejected_samples == 2);
    CHECK(hf_q_isfinite(s.q));
    /* a corrupted state (e.g. a bit flip) re-initialises from the next accelerometer sample */
    s.q.w = NAN;
    hf_quat_t tilt = hf_q_from_euler(0.2f, -0.1f, 0.0f);
    t += DT_US;
    CHECK(hf_attitude_update(&s, t, hf_v3(0, 0, 0), gravity_in_body(tilt), 0.0f));
    CHECK(hf_q_isfinite(s.q));
    float r, pch, y;
    hf_q_to_euler(s.q, &r, &pch, &y);
    CHECK_NEAR(r, 0.2, 1e-5);
    CHECK_NEAR(pch, -0.1, 1e-5);
}

/* hoverfly: a corrupted rest-detector low-pass (a bit flip) while flying never reaches the
 * attitude (q and the rate stay finite, no rest is declared: with the drive on the deviations
 * are not computed), and the first sample with the drive off restarts it from that sample
 * (exactly the sample: the bound is equality), then the bench detects rest again after the
 * 1.5 s hold (bound: at_rest within 2 s, i.e. the hold plus margin, and not before 1.5 s). */
static void test_rest_lowpass_corrupted_in_flight(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_attitude_t s;
    hf_attitude_init(&s, &fp.attitude, hf_v3(0, 0, 0));
    uint32_t t = 0;
    for (int k = 0; k < 480; ++k, t += DT_US) hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 9.8f);
    s.gyro_lp_rads.y = NAN;
    for (int k = 0; k < 480; ++k, t += DT_US) {
        CHECK(hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 9.8f));
        CHECK(!s.at_rest);
    }
    CHECK(hf_q_isfinite(s.q));
    CHECK(hf_v3_isfinite(s.rate_rads));
    const hf_vec3_t g0 = hf_v3(0.001f, 0.0f, 0.0f);
    CHECK(hf_attitude_update(&s, t, g0, hf_v3(0, 0, G), 0.0f));
    t += DT_US;
    CHECK(s.gyro_lp_rads.x == g0.x && s.gyro_lp_rads.y == 0.0f && s.gyro_lp_rads.z == 0.0f);
    int rest_at = -1;
    for (int k = 1; k <= 480 * 2 && rest_at < 0; ++k, t += DT_US) {
        hf_attitude_update(&s, t, g0, hf_v3(0, 0, G), 0.0f);
        if (s.at_rest) rest_at = k;
    }
    CHECK(rest_at >= 700 && rest_at <= 960); /* 1.5 s = 720 samples of 2.083 ms */
}

static void test_accel_gate(void) {
    /* shaken: |a| = 1.5 g is far from g -> the hoverfly gate gives zero weight, no correction */
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_attitude_t s;
    hf_attitude_init(&s, &fp.attitude, hf_v3(0, 0, 0));
    uint32_t t = 0;
    hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 0.0f);
    for (int k = 0; k < 480; ++k) {
        t += DT_US;
        hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0.5f * G, 0.0f, 1.4f * G), 0.0f);
    }
    CHECK(s.acc_weight == 0.0f);
    float gated = angle_between(s.q, hf_q_identity());
    printf("1.5 g disturbance for 1 s: hoverfly moved %.4f rad", (double)gated);
    /* only the ~25 ms while the 20 Hz low-pass crosses the gate band can leak a correction:
     * at most kp_startup * 25 ms * sin(20 deg) ~ 0.09 rad; measured far less -> bound 0.03 */
    CHECK(gated < 0.03f);
    /* the paper's filter has no gate and is pulled toward the disturbed direction */
    hf_flight_params_default(&fp, HF_STACK_PAPER);
    hf_attitude_init(&s, &fp.attitude, hf_v3(0, 0, 0));
    t = 0;
    hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0, 0, G), 0.0f);
    for (int k = 0; k < 480; ++k) {
        t += DT_US;
        hf_attitude_update(&s, t, hf_v3(0, 0, 0), hf_v3(0.5f * G, 0.0f, 1.4f * G), 0.0f);
    }
    float ungated = angle_between(s.q, hf_q_identity());
    printf(", paper moved %.4f rad\n", (double)ungated);
    CHECK(ungated > 0.3f); /* pulled most of the way to the 20 deg disturbed direction */
}

int main(void) {
    RUN_TEST(test_converges_from_30deg);
    RUN_TEST(test_pure_rotation_exact);
    RUN_TEST(test_prior_bias_removed);
    RUN_TEST(test_integral_learns_unknown_bias);
    RUN_TEST(test_rest_learns_bias_drive_off);
    RUN_TEST(test_nonfinite_sample_recovery);
    RUN_TEST(test_rest_lowpass_corrupted_in_flight);
    RUN_TEST(test_accel_gate);
    return hf_test_finish();
}
