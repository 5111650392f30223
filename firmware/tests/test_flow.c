/* Optical-flow measurement model, gyro-window derotation and the lateral filter. */
#include <math.h>
#include <string.h>

#include "hf_test.h"
#include "hoverfly/flight.h"

#define DT_US 2083u
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* Body rate of a wobbling robot: pitch rate 3 rad/s * sin(2 pi 4 t) (a 4 Hz, ~7 deg wobble). */
static hf_vec3_t wobble(double t) { return hf_v3(0.0f, (float)(3.0 * sin(2.0 * M_PI * 4.0 * t)), 0.0f); }


/* Fly a level robot at height h with body velocity v and the wobble, accumulate the flow the
 * sensor sees over each 10 ms frame exposed `latency` before it is reported, and return the RMS
 * velocity error of hf_flow_measure over 1 s. Level attitude keeps D = h_cam exactly. */
static double flow_rms_error(const hf_flow_params_t *p, double vx, double h_origin, double *rms_rate) {
    hf_calibration_t cal;
    hf_calibration_default(&cal);
    hf_gyro_history_t hist;
    hf_gyro_history_init(&hist);
    const double dt = DT_US * 1e-6, frame = 0.010, lat = 0.004;
    double r[3] = {(double)p->lever_m[0], (double)p->lever_m[1], (double)p->lever_m[2]};
    double acc_phi = 0.0, next_frame = frame, sum = 0.0, sum_rate = 0.0;
    int n = 0;
    uint32_t last_flow_us = 0;
    double carry = 0.0;
    for (int k = 1; k <= 480; ++k) {
        double t = k * dt;
        hf_vec3_t w = wobble(t);
        hf_gyro_history_push(&hist, ((uint32_t)k * DT_US), (float)dt, w);
        /* the image integrates motion `lat` earlier than the gyro clock says */
        hf_vec3_t we = wobble(t - lat);
        double wx_r = (double)we.y * r[2]; /* (w x r)_x for w = (0, wy, 0) */
        double h_cam = h_origin + r[2];
        acc_phi += ((vx + wx_r) / h_cam - (double)we.y) * dt;
        if (t + 1e-9 >= next_frame) {
            double counts = floor((acc_phi + carry) / (double)cal.flow_rad_per_count + 0.5);
            carry = acc_phi + carry - counts * (double)cal.flow_rad_per_count;
            acc_phi = 0.0;
            uint32_t now_us = ((uint32_t)k * DT_US);
            if (last_flow_us != 0) {
                uint32_t lat_us = (uint32_t)(p->latency_s * 1e6f);
                hf_vec3_t wi = hf_gyro_history_integrate(&hist, last_flow_us - lat_us, now_us - lat_us);
                float window = (float)(now_us - last_flow_us) * 1e-6f;
                hf_flow_measurement_t m = hf_flow_measure(p, NULL, &cal, (int16_t)counts, 0, 100, window, wi, w,
                                                          (float)h_origin, hf_q_identity());
                CHECK(m.status == HF_FLOW_OK);
                double e = (double)m.v_body_ms[0] - vx;
                sum += e * e;
                sum_rate += (double)m.rate_rads[0] * (double)m.rate_rads[0];
                n++;
            }
            last_flow_us = now_us;
            next_frame += frame;
        }
    }
    *rms_rate = sqrt(sum_rate / n);
    return sqrt(sum / n);
}

static void test_derotation_cancels_rotation(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    double rate_rms;
    /* pure rotation (no translation) at 5 cm: the measured rotational flow is large ... */
    double e_window = flow_rms_error(&fp.flow, 0.0, 0.05, &rate_rms);
    hf_flight_params_t pp;
    hf_flight_params_default(&pp, HF_STACK_PAPER);
    pp.flow.lever_m[2] = fp.flow.lever_m[2];
    double rate2, e_inst = flow_rms_error(&pp.flow, 0.0, 0.05, &rate2);
    printf("pure 4 Hz wobble at 5 cm: flow %.2f rad/s RMS; velocity error %.2f cm/s (window, latency, "
           "lever arm) vs %.2f cm/s (instantaneous gyro, paper)\n",
           rate_rms, e_window * 100, e_inst * 100);
    /* ... and cancels to the quantisation floor: one count per 10 ms frame at D = 4.4 cm is
     * 0.94 cm/s, uniform -> 0.27 cm/s RMS; piecewise-constant gyro integration adds a little.
     * Bound 0.5 cm/s; the instantaneous-rate derotation misses by several cm/s. */
    CHECK(rate_rms > 1.0);
    CHECK(e_window < 0.005);
    CHECK(e_inst > 3.0 * e_window);
}

static void test_recovers_velocity_with_lever_arm(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    fp.flow.lever_m[2] = -0.01f; /* a long lever arm: 1 cm at 5 cm is 20 % of rotational flow */
    double rate_rms;
    double e = flow_rms_error(&fp.flow, 0.10, 0.05, &rate_rms);
    fp.flow.use_lever_arm = 0.0f;
    double e_nolever = flow_rms_error(&fp.flow, 0.10, 0.05, &rate_rms);
    printf("10 cm/s + wobble, 1 cm lever arm: error %.2f cm/s with lever arm model, %.2f without\n", e * 100,
           e_nolever * 100);
    CHECK(e < 0.005); /* the same quantisation floor as above */
    CHECK(e_nolever > 2.0 * e);
}

static void test_gyro_history_integral(void) {
    hf_gyro_history_t h;
    hf_gyro_history_init(&h);
    /* rate 1 rad/s for samples ending at 1000..10000 us, each covering 1000 us */
    for (uint32_t t = 1000; t <= 10000; t += 1000) hf_gyro_history_push(&h, t, 1e-3f, hf_v3(1, 2, 3));
    hf_vec3_t i = hf_gyro_history_integrate(&h, 2500, 7500);
    CHECK_NEAR(i.x, 0.005, 1e-7);
    CHECK_NEAR(i.z, 0.015, 1e-7);
    /* beyond the newest sample the newest rate is extended */
    i = hf_gyro_history_integrate(&h, 9000, 12000);
    CHECK_NEAR(i.x, 0.003, 1e-7);
    /* timestamps that wrap around 2^32 work the same */
    hf_gyro_history_init(&h);
    uint32_t t0 = 0xFFFFF000u;
    for (uint32_t k = 0; k < 10; ++k) hf_gyro_history_push(&h, t0 + k * 1000u, 1e-3f, hf_v3(1, 0, 0));
    i = hf_gyro_history_integrate(&h, t0 + 2000u, t0 + 6000u);
    CHECK_NEAR(i.x, 0.004, 1e-7);
}

/* The gyro-history integral as it was before the latency's newest samples were skipped without
 * the overlap (the walk over every sample from the newest): the reference it must equal. */
static float ref_overlap(float a0, float a1, float b0, float b1) {
    float lo = a0 > b0 ? a0 : b0;
    float hi = a1 < b1 ? a1 : b1;
    return hi > lo ? hi - lo : 0.0f;
}

static hf_vec3_t ref_integrate(const hf_gyro_history_t *h, uint32_t t_start_us, uint32_t t_end_us) {
    hf_vec3_t sum = hf_v3(0.0f, 0.0f, 0.0f);
    if (h->count == 0) return sum;
    float w0 = (float)(int32_t)(t_start_us - t_end_us) * 1e-6f, w1 = 0.0f;
    if (!(w0 < w1)) return sum;
    uint32_t i = h->head;
    float e = (float)(int32_t)(h->t_us[i] - t_end_us) * 1e-6f, s;
    const float newest_end = e;
    for (uint32_t k = 1;; ++k) {
        s = e - h->dt_s[i];
        float o = ref_overlap(s, e, w0, w1);
        if (o > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[i], o));
        if (s <= w0 || k >= h->count) break;
        i = i > 0u ? i - 1u : HF_GYRO_HISTORY - 1u;
        e = (float)(int32_t)(h->t_us[i] - t_end_us) * 1e-6f;
    }
    const float oldest_start = s;
    uint32_t oldest = (h->head + HF_GYRO_HISTORY - (h->count - 1u)) % HF_GYRO_HISTORY;
    float after = ref_overlap(newest_end, 1e9f, w0, w1);
    if (after > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[h->head], after));
    if (oldest_start > w0) {
        float before = ref_overlap(-1e9f, oldest_start, w0, w1);
        if (before > 0.0f) sum = hf_v3_add(sum, hf_v3_scale(h->rate[oldest], before));
    }
    return sum;
}

static uint32_t lcg(uint32_t *x) { return *x = *x * 1664525u + 1013904223u; }

static bool same_bits(float a, float b) {
    uint32_t ua, ub;
    memcpy(&ua, &a, 4);
    memcpy(&ub, &b, 4);
    return ua == ub;
}

/* Bound: |integrate - reference| <= 2^-16 * (the same window's integral of |rate|) + 1e-12 rad per
 * axis on 20,000 windows. A sample wholly inside the window now adds its increment rate * dt_s
 * stored at push, where the reference scales the rate by the overlap e - s; the two lengths differ
 * only by the rounding of e and s (times up to ~0.16 s: ulp 1.5e-8 s against dt >= 2.07e-3 s, a
 * relative 7.2e-6 < 2^-17), plus the sums' own rounding (<= 15 adds of 2^-24 each): 2^-16 holds
 * both with margin, while a sample counted twice or left out (a relative error ~ dt / window,
 * >= 2070/30000 of the |rate| integral) fails it. Jittered tick times, part-filled and wrapped
 * rings, windows after the newest sample, before the oldest, around 2^32. */
static void test_gyro_history_integral_matches_reference(void) {
    uint32_t x = 12345u, outside = 0u, differ = 0u;
    for (int run = 0; run < 200; ++run) {
        hf_gyro_history_t h, habs;
        hf_gyro_history_init(&h);
        hf_gyro_history_init(&habs);
        uint32_t t = 0xFFF00000u + (lcg(&x) >> 8);
        const uint32_t n = 1u + (lcg(&x) >> 8) % 70u; /* < and > HF_GYRO_HISTORY */
        for (uint32_t k = 0; k < n; ++k) {
            const uint32_t dt_us = 2070u + (lcg(&x) >> 8) % 30u;
            t += dt_us;
            const float r0 = (float)((int32_t)(lcg(&x) >> 16) - 32768) * 1e-3f;
            hf_gyro_history_push(&h, t, (float)dt_us * 1e-6f, hf_v3(r0, -r0 * 0.5f, 0.25f));
            hf_gyro_history_push(&habs, t, (float)dt_us * 1e-6f, hf_v3(fabsf(r0), fabsf(r0) * 0.5f, 0.25f));
        }
        for (int w = 0; w < 100; ++w) {
            const uint32_t lat = (lcg(&x) >> 8) % 12000u, len = (lcg(&x) >> 8) % 30000u;
            const uint32_t t_end = t + 3000u - lat - (w % 10 == 0 ? 120000u : 0u);
            const hf_vec3_t a = hf_gyro_history_integrate(&h, t_end - len, t_end);
            const hf_vec3_t b = ref_integrate(&h, t_end - len, t_end);
            const hf_vec3_t m = ref_integrate(&habs, t_end - len, t_end);
            const float tol = 1.0f / 65536.0f;
            if (fabsf(a.x - b.x) > tol * m.x + 1e-12f || fabsf(a.y - b.y) > tol * m.y + 1e-12f ||
                fabsf(a.z - b.z) > tol * m.z + 1e-12f) outside++;
            if (!same_bits(a.x, b.x) || !same_bits(a.y, b.y) || !same_bits(a.z, b.z)) differ++;
        }
    }
    CHECK(outside == 0u);
    CHECK(differ > 0u); /* the increments path is the one taken (it rounds differently) */
}

static void test_flow_gates(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_calibration_t cal;
    hf_calibration_default(&cal);
    hf_vec3_t z = hf_v3(0, 0, 0);
    hf_quat_t q = hf_q_identity();
    /* the quality gate (min_squal 2): squal 1 (a featureless image) is rejected, 2 is not */
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 1, 0.01f, z, z, 0.05f, q).status == HF_FLOW_REJECT_QUALITY);
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 2, 0.01f, z, z, 0.05f, q).status == HF_FLOW_OK);
    /* 40 counts in 10 ms = 8.5 rad/s > 7.4 rad/s: the sensor saturates. The hoverfly stack keeps
     * the clamped axis as a bound (bit 0), the other axis as a measurement; with sat_frac 0 the
     * frame is rejected */
    hf_flow_measurement_t ms = hf_flow_measure(&fp.flow, NULL, &cal, 40, 0, 100, 0.01f, z, z, 0.05f, q);
    CHECK(ms.status == HF_FLOW_OK && ms.bound_axes == 1u);
    /* 31 counts = 6.6 rad/s: at >= 0.85 x 7.4 = 6.29 rad/s, a reading a clamped axis gives */
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 0, -31, 100, 0.01f, z, z, 0.05f, q).bound_axes == 2u);
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 29, 0, 100, 0.01f, z, z, 0.05f, q).bound_axes == 0u);
    fp.flow.sat_frac = 0.0f;
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 40, 0, 100, 0.01f, z, z, 0.05f, q).status == HF_FLOW_REJECT_SATURATED);
    fp.flow.sat_frac = 0.85f;
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 100, 0.01f, z, z, 0.007f, q).status == HF_FLOW_REJECT_HEIGHT);
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 100, 0.0f, z, z, 0.05f, q).status == HF_FLOW_REJECT_WINDOW);
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 100, 0.01f, z, z, NAN, q).status == HF_FLOW_REJECT_VALUE);
    CHECK(hf_flow_measure(&fp.flow, NULL, &cal, 5, 0, 100, 0.01f, z, z, 0.05f, hf_q_from_euler(1.2f, 0, 0)).status ==
          HF_FLOW_REJECT_TILT);
    /* axis mapping: swap + sign, fixed once in the calibration */
    cal.flow_swap_xy = 1.0f;
    cal.flow_sign_x = -1.0f;
    hf_flow_measurement_t m = hf_flow_measure(&fp.flow, NULL, &cal, 3, 7, 100, 0.01f, z, z, 0.05f, q);
    CHECK_NEAR(m.rate_rads[0], -7.0 * 2.13e-3 / 0.01, 1e-4);
    CHECK_NEAR(m.rate_rads[1], 3.0 * 2.13e-3 / 0.01, 1e-4);
}

static void test_lateral_filter_coast(void) {
    hf_lateral_params_t p;
    hf_lateral_params_default(&p);
    p.drag_per_s = 1.5f;
    hf_lateral_t s;
    hf_lateral_init(&s, &p);
    hf_lateral_reset(&s, 0, 0);
    /* constant tilt acceleration, no flow: velocity approaches a/c (terminal speed) */
    for (int k = 0; k < 480 * 5; ++k) {
        hf_lateral_predict(&s, 1.0f / 480.0f, 0.3f, 0.0f);
        hf_lateral_integrate(&s, 1.0f / 480.0f);
    }
    CHECK_NEAR(s.v_ms[0], 0.3 / 1.5, 0.002);
    CHECK(!s.valid);
    CHECK(s.P[0][0] > p.p0_v_m2s2);
    /* a flow measurement of a tilted robot maps through R^T: 10 deg yaw rotates the body axes */
    hf_lateral_reset(&s, 0, 0);
    hf_quat_t q = hf_q_from_euler(0.0f, 0.0f, 0.5f);
    hf_flow_measurement_t m;
    memset(&m, 0, sizeof(m));
    m.status = HF_FLOW_OK;
    m.sigma_ms = 0.001f;
    m.v_body_ms[0] = 0.1f; /* moving along the body x axis, which points at yaw 0.5 rad */
    for (int k = 0; k < 50; ++k) hf_lateral_update(&s, &m, q, 0.0f);
    CHECK_NEAR(s.v_ms[0], 0.1 * cos(0.5), 1e-3);
    CHECK_NEAR(s.v_ms[1], 0.1 * sin(0.5), 1e-3);
}

static void test_lateral_gate_cannot_lock_out(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_lateral_t s;
    hf_lateral_init(&s, &fp.lateral);
    hf_lateral_reset(&s, 0, 0);
    hf_flow_measurement_t m;
    memset(&m, 0, sizeof(m));
    m.status = HF_FLOW_OK;
    m.sigma_ms = 0.005f;
    m.v_body_ms[0] = 0.4f; /* the robot really moves at 40 cm/s; the filter believes 0 */
    int n = 0;
    while (s.gate_resets == 0 && n < 100) {
        hf_lateral_update(&s, &m, hf_q_identity(), 0.0f);
        n++;
    }
    /* rejected by the 5-sigma gate until gate_reset_after (10) consecutive rejections, then
     * re-initialised from the measurement, exactly */
    CHECK(n == (int)fp.lateral.gate_reset_after);
    CHECK(s.gate_resets == 1);
    CHECK_NEAR(s.v_ms[0], 0.4, 1e-6);
    CHECK_NEAR(s.P[0][0], 0.005 * 0.005, 1e-9);
    /* afterwards the same measurement is accepted normally */
    CHECK(hf_lateral_update(&s, &m, hf_q_identity(), 0.0f));
    CHECK(s.gate_run == 0);
}

/* A clamped axis is a lower bound: it moves an estimate that violates it (to the bound, as a
 * measurement there: the estimate ends between the prior and the bound, never beyond it), leaves
 * one that satisfies it alone, and the other axis is still a measurement. */
static void test_lateral_saturated_axis_is_a_bound(void) {
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    hf_lateral_t s;
    hf_lateral_init(&s, &fp.lateral);
    hf_lateral_reset(&s, 0, 0);
    s.v_ms[0] = 0.1f;
    s.v_ms[1] = 0.0f;
    s.P[0][0] = s.P[1][1] = 0.01f * 0.01f;
    hf_flow_measurement_t m;
    memset(&m, 0, sizeof(m));
    m.status = HF_FLOW_OK;
    m.sigma_ms = 0.01f;
    m.bound_axes = 1u;
    m.rate_rads[0] = 7.0f;   /* clamped forward: the robot moves at least 0.3 m/s along body x */
    m.v_body_ms[0] = 0.3f;
    m.v_body_ms[1] = 0.05f;  /* y measured */
    CHECK(hf_lateral_update(&s, &m, hf_q_identity(), 0.0f));
    /* scalar updates with P = sigma^2: half way from the prior to the bound / the measurement.
     * A bound 20 sigma away is used (ungated); the joint update would have rejected the frame */
    CHECK_NEAR(s.v_ms[0], 0.2, 1e-5);
    CHECK_NEAR(s.v_ms[1], 0.025, 1e-5);
    CHECK(s.gate_run == 0);
    /* an estimate beyond the bound: the bound says nothing, the estimate stays */
    s.v_ms[0] = 0.5f;
    CHECK(hf_lateral_update(&s, &m, hf_q_identity(), 0.0f));
    CHECK_NEAR(s.v_ms[0], 0.5, 1e-6);
    /* the sign of the clamped rate gives the bound's direction: -0.3 bounds from below in -x */
    m.rate_rads[0] = -7.0f;
    m.v_body_ms[0] = -0.3f;
    s.v_ms[0] = -0.5f;
    CHECK(hf_lateral_update(&s, &m, hf_q_identity(), 0.0f));
    CHECK_NEAR(s.v_ms[0], -0.5, 1e-6);
    s.v_ms[0] = 0.0f;
    hf_lateral_update(&s, &m, hf_q_identity(), 0.0f);
    CHECK(s.v_ms[0] < -0.01f && s.v_ms[0] > -0.3f);
}

/* The tilt-bias states learn an acceleration the model misses. The robot hovers (true v = 0) while
 * the model, fed a level thrust axis, is off by a 1.4 deg tilt the attitude filter cannot see:
 * predicted a = 0 but the flow shows no motion only because the real tilt is commanded to cancel
 * it. Here the equivalent: the model predicts 0.25 m/s^2 that is not there (bias -0.25 cancels it),
 * flow at 100 Hz says v = 0. Within 10 s the bias is -0.25 to 2 %, the velocity error under
 * 0.3 mm/s; with the bias states off the filter sits at the steady offset a dt (1 - K) / K (1.8
 * mm/s here, 1.8 cm of drift in 10 s: a hover's slow drift). The heading frame: yawed 90 deg,
 * the same world error is learned on the other bias axis (b_heading = Rz^T b_world). */
static void test_lateral_bias_states_learn_a_tilt(void) {
    for (int yawed = 0; yawed < 2; ++yawed) {
        hf_flight_params_t fp;
        hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
        hf_lateral_t s;
        hf_lateral_init(&s, &fp.lateral);
        hf_lateral_reset(&s, 0, 0);
        hf_quat_t q = hf_q_from_euler(0.0f, 0.0f, yawed ? 1.5707963f : 0.0f);
        hf_flow_measurement_t m;
        memset(&m, 0, sizeof(m));
        m.status = HF_FLOW_OK;
        m.sigma_ms = 0.005f;
        for (int k = 0; k < 4800; ++k) {
            hf_lateral_predict(&s, 1.0f / 480.0f, 0.25f, 0.0f);
            if (k % 5 == 4) {
                hf_lateral_propagate(&s); /* the hoverfly stack's lazy covariance (flight.c's order) */
                hf_lateral_update(&s, &m, q, 0.0f);
            }
        }
        CHECK_NEAR(s.bias_ms2[yawed ? 1 : 0], yawed ? 0.25 : -0.25, 0.005);
        CHECK_NEAR(s.bias_ms2[yawed ? 0 : 1], 0.0, 0.005);
        CHECK(fabs(s.v_ms[0]) < 0.0003 && fabs(s.v_ms[1]) < 0.0003);
    }
    hf_flight_params_t fp;
    hf_flight_params_default(&fp, HF_STACK_HOVERFLY);
    fp.lateral.bias_noise_ms2 = 0.0f;
    hf_lateral_t s;
    hf_lateral_init(&s, &fp.lateral);
    hf_lateral_reset(&s, 0, 0);
    hf_flow_measurement_t m;
    memset(&m, 0, sizeof(m));
    m.status = HF_FLOW_OK;
    m.sigma_ms = 0.005f;
    for (int k = 0; k < 4800; ++k) {
        hf_lateral_predict(&s, 1.0f / 480.0f, 0.25f, 0.0f);
        if (k % 5 == 4) {
            hf_lateral_propagate(&s);
            hf_lateral_update(&s, &m, hf_q_identity(), 0.0f);
        }
    }
    CHECK(s.v_ms[0] > 0.0015f && s.bias_ms2[0] == 0.0f);
}

int main(void) {
    RUN_TEST(test_lateral_bias_states_learn_a_tilt);
    RUN_TEST(test_lateral_saturated_axis_is_a_bound);
    RUN_TEST(test_lateral_gate_cannot_lock_out);
    RUN_TEST(test_derotation_cancels_rotation);
    RUN_TEST(test_recovers_velocity_with_lever_arm);
    RUN_TEST(test_gyro_history_integral);
    RUN_TEST(test_gyro_history_integral_matches_reference);
    RUN_TEST(test_flow_gates);
    RUN_TEST(test_lateral_filter_coast);
    return hf_test_finish();
}
