/* Altitude Kalman filter and ToF measurement model on analytic cases. */
#include <math.h>
#include <string.h>

#include "hf_test.h"
#include "hoverfly/flight.h"

#define DT (1.0f / 480.0f)

static hf_tof_measurement_t meas(float z, float sigma) {
    hf_tof_measurement_t m = {0.0f, 0.0f, 0u, {0}};
    m.z_m = z;
    m.sigma_m = sigma;
    m.status = HF_TOF_OK;
    return m;
}

static void test_gain_reaches_steady_state(void) {
    /* ToF every 16th tick (30 Hz); steady-state gain of the periodic filter from iterating the
     * Riccati recursion in double (16 predictions then one update) to convergence */
    hf_altitude_params_t p;
    hf_altitude_params_default(&p);
    hf_altitude_t s;
    hf_altitude_init(&s, &p);
    hf_altitude_reset(&s, 0.05f);
    const float sigma = 0.002f;
    double P[2][2] = {{1e-4, 0}, {0, 1e-4}}, K0 = 0, K1 = 0;
    const double dt = 1.0 / 480.0, q = (double)p.accel_noise_ms2 * (double)p.accel_noise_ms2;
    for (int it = 0; it < 5000; ++it) {
        for (int k = 0; k < 16; ++k) {
            double p00 = P[0][0] + dt * (2 * P[0][1] + dt * P[1][1]) + q * dt * dt * dt * dt / 4;
            double p01 = P[0][1] + dt * P[1][1] + q * dt * dt * dt / 2;
            double p11 = P[1][1] + q * dt * dt;
            P[0][0] = p00;
            P[0][1] = P[1][0] = p01;
            P[1][1] = p11;
        }
        double S = P[0][0] + (double)sigma * (double)sigma;
        K0 = P[0][0] / S;
        K1 = P[0][1] / S;
        double n00 = P[0][0] - K0 * P[0][0], n01 = P[0][1] - K0 * P[0][1], n11 = P[1][1] - K1 * P[0][1];
        P[0][0] = n00;
        P[0][1] = P[1][0] = n01;
        P[1][1] = n11;
    }
    float k0 = 0, k1 = 0;
    for (int n = 0; n < 480 * 20; ++n) {
        hf_altitude_predict(&s, DT, 0.0f);
        if (n % 16 == 15) {
            float S = s.P[0][0] + sigma * sigma;
            k0 = s.P[0][0] / S;
            k1 = s.P[1][0] / S;
            hf_altitude_update(&s, &(hf_tof_measurement_t){0.05f, sigma, HF_TOF_OK, {0}}, 0.0f);
        }
    }
    printf("steady-state gain: filter (%.5f, %.4f), Riccati (%.5f, %.4f)\n", (double)k0, (double)k1, K0, K1);
    /* float32 covariance arithmetic over 9600 steps: 0.5 % of the gain is generous and still
     * catches a wrong Q or F term (those move the gain by tens of percent) */
    CHECK_NEAR(k0, K0, 0.005 * K0);
    CHECK_NEAR(k1, K1, 0.005 * K1);
}

static void test_tracks_ramp(void) {
    hf_altitude_params_t p;
    hf_altitude_params_default(&p);
    hf_altitude_t s;
    hf_altitude_init(&s, &p);
    hf_altitude_reset(&s, 0.02f);
    const float v = 0.05f; /* 5 cm/s climb, no acceleration input: the constant-velocity model */
    for (int n = 1; n <= 480 * 6; ++n) {
        hf_altitude_predict(&s, DT, 0.0f);
        if (n % 16 == 0) hf_altitude_update(&s, &(hf_tof_measurement_t){0.02f + v * (float)n * DT, 0.001f, HF_TOF_OK, {0}}, 0.0f);
    }
    float truth = 0.02f + v * 480.0f * 6.0f * DT;
    printf("ramp: z err %.2e m, zdot err %.2e m/s\n", (double)(s.z_m - truth), (double)(s.zdot_ms - v));
    /* a constant-velocity KF tracks a ramp without bias: residual only from float rounding */
    CHECK_NEAR(s.z_m, truth, 1e-4);
    CHECK_NEAR(s.zdot_ms, v, 1e-3);
}

static void test_delayed_measurement(void) {
    /* the ToF sample describes the middle of its window, 16 ms ago: with use_lag the filter
     * compares it with the state moved back, so a climb is not under-estimated */
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_altitude_t lag, nolag;
    hf_altitude_init(&lag, &fp.altitude);
    fp.altitude.use_lag = 0.0f;
    hf_altitude_init(&nolag, &fp.altitude);
    hf_altitude_reset(&lag, 0.02f);
    hf_altitude_reset(&nolag, 0.02f);
    const float v = 0.2f, delay = 0.016f;
    for (int n = 1; n <= 480 * 4; ++n) {
        hf_altitude_predict(&lag, DT, 0.0f);
        hf_altitude_predict(&nolag, DT, 0.0f);
        if (n % 16 == 0) {
            hf_tof_measurement_t m = meas(0.02f + v * ((float)n * DT - delay), 0.001f);
            hf_altitude_update(&lag, &m, delay);
            hf_altitude_update(&nolag, &m, delay);
        }
    }
    float truth = 0.02f + v * 4.0f;
    printf("delayed ToF, 20 cm/s climb: error with lag model %.2e m, without %.2e m\n",
           (double)(lag.z_m - truth), (double)(nolag.z_m - truth));
    CHECK_NEAR(lag.z_m, truth, 2e-4);
    CHECK(fabsf(nolag.z_m - truth) > 0.002f); /* ~v * delay = 3.2 mm behind */
}

static void test_gate_and_surface_step(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_altitude_t s;
    hf_altitude_init(&s, &fp.altitude);
    hf_altitude_reset(&s, 0.05f);
    int n = 0;
    for (; n < 480; ++n) {
        hf_altitude_predict(&s, DT, 0.0f);
        if (n % 16 == 15) hf_altitude_update(&s, &(hf_tof_measurement_t){0.05f, 0.001f, HF_TOF_OK, {0}}, 0.0f);
    }
    /* a single wild reading is rejected */
    CHECK(!hf_altitude_update(&s, &(hf_tof_measurement_t){0.2f, 0.001f, HF_TOF_OK, {0}}, 0.0f));
    CHECK_NEAR(s.z_m, 0.05, 1e-4);
    /* flying over a 3 cm obstacle: the height under the robot drops to 2 cm and stays */
    int steps_before = (int)s.surface_steps, confirm_n = 0;
    for (int k = 0; k < 6; ++k) {
        for (int j = 0; j < 16; ++j) hf_altitude_predict(&s, DT, 0.0f);
        bool used = hf_altitude_update(&s, &(hf_tof_measurement_t){0.02f, 0.001f, HF_TOF_OK, {0}}, 0.0f);
        if (used && confirm_n == 0) confirm_n = k + 1;
    }
    CHECK((int)s.surface_steps == steps_before + 1);
    CHECK(confirm_n == (int)fp.altitude.step_confirm);
    CHECK_NEAR(s.z_m, 0.02, 5e-4);
    /* the paper's filter (no gate) has no step logic: it just converges through its dynamics */
    hf_flight_params_default(&fp, HF_STACK_PAPER);
    hf_altitude_init(&s, &fp.altitude);
    hf_altitude_reset(&s, 0.05f);
    CHECK(hf_altitude_update(&s, &(hf_tof_measurement_t){0.2f, 0.001f, HF_TOF_OK, {0}}, 0.0f));
    CHECK(s.surface_steps == 0);
}

static void test_dropout_and_staleness(void) {
    hf_altitude_params_t p;
    hf_altitude_params_default(&p);
    hf_altitude_t s;
    hf_altitude_init(&s, &p);
    hf_altitude_reset(&s, 0.05f);
    hf_tof_measurement_t bad = {0.0f, 1.0f, HF_TOF_REJECT_RANGE, {0}};
    float p00 = s.P[0][0];
    for (int n = 0; n < 480; ++n) {
        hf_altitude_predict(&s, DT, 0.0f);
        if (n % 16 == 15) CHECK(!hf_altitude_update(&s, &bad, 0.0f));
    }
    CHECK(s.P[0][0] > p00); /* uncertainty grows through the dropout */
    CHECK(!s.valid);        /* 1 s > stale_s */
    CHECK(hf_isfinitef(s.z_m));
}

static void test_tof_tilt_models(void) {
    hf_tof_params_t p;
    hf_tof_params_default(&p);
    p.lever_m[2] = 0.0f;
    float tilt = 20.0f * HF_PI / 180.0f, d = 0.1f;
    hf_quat_t q = hf_q_from_euler(tilt, 0.0f, 0.0f);
    p.tilt_model = (float)HF_TOF_TILT_AXIS;
    CHECK_NEAR(hf_tof_measure(&p, NULL, d, 0.0f, 40, q).z_m, d * cosf(tilt), 1e-6);
    p.tilt_model = (float)HF_TOF_TILT_CONE; /* 20 deg > 12 deg half cone: edge of the cone */
    CHECK_NEAR(hf_tof_measure(&p, NULL, d, 0.0f, 40, q).z_m, d * cosf(tilt - 12.0f * HF_PI / 180.0f), 1e-6);
    q = hf_q_from_euler(0.1f, 0.0f, 0.0f); /* 5.7 deg, inside the half cone: perpendicular */
    CHECK_NEAR(hf_tof_measure(&p, NULL, d, 0.0f, 40, q).z_m, d, 1e-6);
    /* lever arm: sensor 6 mm below the origin, level -> origin 6 mm higher than the sensor */
    hf_tof_params_default(&p);
    CHECK_NEAR(hf_tof_measure(&p, NULL, d, 0.0f, 40, hf_q_identity()).z_m, d + 0.006f, 1e-6);
    /* offset calibration, gating */
    CHECK_NEAR(hf_tof_measure(&p, NULL, d, 0.004f, 40, hf_q_identity()).z_m, d - 0.004f + 0.006f, 1e-6);
    CHECK(hf_tof_measure(&p, NULL, NAN, 0.0f, 40, hf_q_identity()).status == HF_TOF_REJECT_VALUE);
    CHECK(hf_tof_measure(&p, NULL, 10.0f, 0.0f, 40, hf_q_identity()).status == HF_TOF_REJECT_RANGE);
    CHECK(hf_tof_measure(&p, NULL, 0.001f, 0.0f, 40, hf_q_identity()).status == HF_TOF_REJECT_RANGE);
    p.min_reliability = 10.0f;
    CHECK(hf_tof_measure(&p, NULL, d, 0.0f, 5, hf_q_identity()).status == HF_TOF_REJECT_RELIABILITY);
    CHECK(hf_tof_measure(&p, NULL, d, 0.0f, 40, hf_q_from_euler(0.8f, 0, 0)).status == HF_TOF_REJECT_TILT);
}

int main(void) {
    RUN_TEST(test_gain_reaches_steady_state);
    RUN_TEST(test_tracks_ramp);
    RUN_TEST(test_delayed_measurement);
    RUN_TEST(test_gate_and_surface_step);
    RUN_TEST(test_dropout_and_staleness);
    RUN_TEST(test_tof_tilt_models);
    return hf_test_finish();
}
