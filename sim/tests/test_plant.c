/* test_plant.c — the plant on MuJoCo: parameter table, lift tables, free fall, momentum
 * conservation, hover trim (fast and reference). Bounds are stated next to each check. */
#include <stdio.h>
#include <stdlib.h>

#include "hf_test.h"
#include "hfsim/loop.h"
#include "hfsim/plant.h"
#include "sim_fixture.h"

static void test_param_table(void) {
    size_t n = 0;
    const hfsim_field_t *f = hfsim_param_fields(&n);
    CHECK(n > 50);
    /* every double of the struct is covered exactly once, in declaration order, no gaps */
    size_t off = 0;
    for (size_t i = 0; i < n; ++i) {
        CHECK_MSG(f[i].offset == off, "field %s at %u, expected %zu", f[i].name, (unsigned)f[i].offset, off);
        off = f[i].offset + f[i].count * sizeof(double);
        CHECK(hfsim_param_find(f[i].name) == &f[i]);
    }
    CHECK_EQ(off, sizeof(hfsim_params_t));
    const hfsim_field_t *m = hfsim_param_find("module_pos_m");
    CHECK(m && m->count == 12);
    CHECK(hfsim_param_find("lift_table_n")->count == 32);
    CHECK(hfsim_param_find("no_such_field") == NULL);
    CHECK(hfsim_param_find(NULL) == NULL);
}

static void test_tables(void) {
    hfsim_params_t p;
    fixture_params(&p);
    CHECK(hfsim_table_lift(&p, 0, 0.0) == 0.0);
    CHECK(hfsim_table_lift(&p, 0, 399.9) == 0.0); /* below the threshold point: no lift */
    CHECK(hfsim_table_lift(&p, 1, 700.0) == p.lift_table_n[1][3]);
    CHECK_NEAR(hfsim_table_lift(&p, 2, 650.0), 0.5 * (p.lift_table_n[2][2] + p.lift_table_n[2][3]), 1e-15);
    CHECK(hfsim_table_lift(&p, 3, 5000.0) == p.lift_table_n[3][7]); /* held above the top */
    for (double L = 1e-4; L < 5.8e-3; L += 3.7e-4)
        CHECK_NEAR(hfsim_table_lift(&p, 0, hfsim_table_amplitude(&p, 0, L)), L, 1e-15);
}

static hfsim_plant_t pl;

/* Free fall from 0.5 m, no drive: semi-implicit Euler gives v_k = -g k h exactly and
 * z_k = z0 - g h^2 k (k + 1) / 2 = z0 - g t^2 / 2 - g t h / 2, so the bound against the
 * continuous solution is g t h / 2 (0.77 mm at 0.3 s, h = 1/1920); the discrete solution itself
 * must hold to rounding (1e-12 m). Then contact: the gear stops it at ~12 mm. */
static void test_free_fall(void) {
    hfsim_params_t p;
    fixture_params(&p);
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) == 0, "%s", err);
    const double z0 = 0.5;
    double pos[3] = {0.0, 0.0, z0};
    hfsim_plant_set_state(&pl, pos, NULL, NULL, NULL);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    double worst = 0.0, worst_discrete = 0.0;
    uint64_t k = 0;
    while (pl.t_s < 0.30) {
        hfsim_plant_begin_tick(&pl, &out);
        for (int s = 0; s < pl.substeps; ++s) {
            hfsim_plant_substep(&pl);
            k++;
            double t = pl.t_s, h = pl.h;
            double e = fabs(pl.x.pos_m[2] - (z0 - 0.5 * FIX_G * t * t));
            double ed = fabs(pl.x.pos_m[2] - (z0 - 0.5 * FIX_G * h * h * (double)k * (double)(k + 1)));
            if (e - 0.5 * FIX_G * t * h > worst) worst = e - 0.5 * FIX_G * t * h;
            if (ed > worst_discrete) worst_discrete = ed;
            CHECK(fabs(pl.x.vel_ms[2] + FIX_G * (double)k * h) < 1e-12);
            CHECK(pl.x.pos_m[0] == 0.0 && pl.x.pos_m[1] == 0.0);
        }
    }
    printf("free fall: worst excess over g t h / 2: %.3g m, worst vs discrete solution %.3g m\n", worst, worst_discrete);
    CHECK(worst <= 1e-12);
    CHECK(worst_discrete <= 1e-12);
    /* contact: at rest on the gear after a while */
    while (pl.t_s < 1.5) {
        hfsim_plant_begin_tick(&pl, &out);
        for (int s = 0; s < pl.substeps; ++s) hfsim_plant_substep(&pl);
    }
    printf("rest height %.5f m, vz %.2e\n", pl.x.pos_m[2], pl.x.vel_ms[2]);
    CHECK(fabs(pl.x.pos_m[2] - 0.012) < 1e-3);   /* soft contact: sub-mm penetration */
    CHECK(fabs(pl.x.vel_ms[2]) < 1e-3);
    hfsim_plant_free(&pl);
}

static void angular_momentum(const hfsim_plant_t *q, const double J[3], double L[3]) {
    double Jw[3] = {J[0] * q->x.omega_rads[0], J[1] * q->x.omega_rads[1], J[2] * q->x.omega_rads[2]};
    /* rotate body -> world */
    const double *Q = q->x.quat;
    double w = Q[0], x = Q[1], y = Q[2], z = Q[3];
    double R[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                   2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                   2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
    for (int i = 0; i < 3; ++i) L[i] = R[3 * i] * Jw[0] + R[3 * i + 1] * Jw[1] + R[3 * i + 2] * Jw[2];
}

/* No forces, no gravity: linear momentum is exact (nothing acts); the world angular momentum of
 * a tumbling asymmetric body drifts only by the integrator's error: MuJoCo's semi-implicit Euler
 * (first order) integrates the gyroscopic term explicitly, error per step ~ (w h)^2 relative, so
 * over 2 s at |w| = 6 rad/s, h = 1/1920: 3840 (6/1920)^2 ~ 4e-2 as a crude upper bound; we hold it
 * to 1 % (measured much less) and the kinetic energy likewise. Reference mode (h = 1/26400) must
 * be >= 10x better: the error is first order in h. */
static void momentum_run(int reference, double *dL_rel, double *dE_rel) {
    hfsim_params_t p;
    fixture_params(&p);
    p.mode = reference;
    p.inertia_kgm2[0] = 1.2e-7; /* asymmetric: a real tumble */
    p.inertia_kgm2[1] = 1.9e-7;
    p.inertia_kgm2[2] = 2.6e-7;
    p.rot_damping_nms[0] = p.rot_damping_nms[1] = p.rot_damping_nms[2] = 0.0;
    p.ge_radius_m = 0.0;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(0, 0), NULL, err, sizeof err) == 0, "%s", err);
    double pos[3] = {0, 0, 1}, v0[3] = {0.1, -0.2, 0.05}, w0[3] = {3.0, -2.0, 4.5};
    hfsim_plant_set_state(&pl, pos, NULL, v0, w0);
    double L0[3], E0 = 0.0;
    angular_momentum(&pl, p.inertia_kgm2, L0);
    for (int i = 0; i < 3; ++i) E0 += 0.5 * p.inertia_kgm2[i] * w0[i] * w0[i];
    hf_output_t out;
    memset(&out, 0, sizeof out);
    double worst_L = 0.0, worst_E = 0.0;
    double nL0 = sqrt(L0[0] * L0[0] + L0[1] * L0[1] + L0[2] * L0[2]);
    while (pl.t_s < 2.0) {
        hfsim_plant_begin_tick(&pl, &out);
        for (int s = 0; s < pl.substeps; ++s) {
            hfsim_plant_substep(&pl);
            for (int i = 0; i < 3; ++i) CHECK(fabs(pl.x.vel_ms[i] - v0[i]) < 1e-15);
        }
        double L[3], E = 0.0, d = 0.0;
        angular_momentum(&pl, p.inertia_kgm2, L);
        for (int i = 0; i < 3; ++i) {
            d += (L[i] - L0[i]) * (L[i] - L0[i]);
            E += 0.5 * p.inertia_kgm2[i] * pl.x.omega_rads[i] * pl.x.omega_rads[i];
        }
        if (sqrt(d) / nL0 > worst_L) worst_L = sqrt(d) / nL0;
        if (fabs(E - E0) / E0 > worst_E) worst_E = fabs(E - E0) / E0;
    }
    for (int i = 0; i < 3; ++i) CHECK_NEAR(pl.x.pos_m[i], pos[i] + v0[i] * pl.t_s, 1e-10); /* rounding over 52800 steps */
    hfsim_plant_free(&pl);
    *dL_rel = worst_L;
    *dE_rel = worst_E;
}

static void test_momentum(void) {
    double Lf, Ef, Lr, Er;
    momentum_run(0, &Lf, &Ef);
    momentum_run(1, &Lr, &Er);
    printf("momentum: fast |dL|/|L| %.3g, dE/E %.3g; reference %.3g, %.3g\n", Lf, Ef, Lr, Er);
    CHECK(Lf < 0.01);
    CHECK(Ef < 0.01);
    CHECK(Lr < 0.1 * Lf + 1e-12);
    CHECK(Er < 0.1 * Ef + 1e-12);
}

/* Hover trim: with the trim amplitude (TRUE table inverse at m g / (4 a_z G), G the ground-effect
 * gain at the start height) held open loop and the DEA already settled, the body must not
 * accelerate: fast mode exactly (|a| < 1e-9 m/s^2: only rounding), reference mode on average over
 * whole flapping cycles (the 330/660 Hz ripple integrates to zero over 66 cycles), up to the one
 * second-order term of the ripple that rectifies, predicted below (1e-5 g); the check is 1e-5 m/s^2
 * around the prediction. */
static void trim_run(int reference) {
    hfsim_params_t p;
    fixture_params(&p);
    p.mode = reference;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) == 0, "%s", err);
    double pos[3] = {0, 0, 0.5};
    hfsim_plant_set_state(&pl, pos, NULL, NULL, NULL);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    out.drive_enabled = true;
    hfsim_plant_begin_tick(&pl, &out); /* to get the ground-effect gains at this height */
    for (int i = 0; i < 4; ++i) {
        double L = p.mass_kg * FIX_G / (4.0 * p.module_axis[i][2] * pl.ge_gain[i]);
        out.amplitude_v[i] = (float)hfsim_table_amplitude(&p, i, L);
        /* float32 amplitude: set the DEA state to exactly what the drive will hold */
        pl.amp_v[i] = (double)out.amplitude_v[i];
    }
    /* the float32 rounding of the amplitude leaves a lift error ~1e-7 relative: use the table at
     * the float amplitude as "the trim" and compare against its own weight balance */
    double Lsum = 0.0;
    for (int i = 0; i < 4; ++i) Lsum += hfsim_table_lift(&p, i, pl.amp_v[i]) * pl.ge_gain[i] * p.module_axis[i][2];
    double a_expected = Lsum / p.mass_kg - FIX_G;
    double rectified = 0.0;
    if (reference) {
        /* start in the ripple's steady state (else the abrupt full-amplitude start leaves the
         * free body a constant velocity and pitch rate, the integration constants of the
         * sinusoidal force: physics, but not what this test is about). With equal lifts only the
         * stroke drag (along body x, at the lift centres 4 mm above the CoM) acts at phase 0:
         * v_x(0) = -F/(m w), q(0) = -F z_c/(J_y w), F = ripple_drag_frac * sum L. */
        double F = 0.0, wf = 2.0 * M_PI_ * p.flap_hz;
        for (int i = 0; i < 4; ++i) F += p.ripple_drag_frac * hfsim_table_lift(&p, i, pl.amp_v[i]) * pl.ge_gain[i];
        double v0[3] = {-F / (p.mass_kg * wf), 0.0, 0.0};
        double w0[3] = {0.0, -F * p.module_pos_m[0][2] / (p.inertia_kgm2[1] * wf), 0.0};
        hfsim_plant_set_state(&pl, NULL, NULL, v0, w0);
        /* second order, real: the stroke drag F sin(phi) rotates with the pitch oscillation it
         * drives, theta = -(alpha/w^2) sin(phi), alpha = F z_c / J_y, so its vertical component
         * -F sin(phi) sin(theta) averages to F alpha / (2 w^2) upward (fast mode has no such term) */
        double alpha = F * p.module_pos_m[0][2] / p.inertia_kgm2[1];
        rectified = F * alpha / (2.0 * wf * wf) / p.mass_kg;
    }
    double v_start = 0.0, t_start = 0.0;
    double worst_a = 0.0;
    while (pl.t_s < 0.3 - 1e-12) {
        hfsim_plant_begin_tick(&pl, &out);
        /* the drive's phase accumulator, as hf_drive_update advances it */
        out.phase_rad = (float)fmod((double)out.phase_rad + 2.0 * M_PI_ * p.flap_hz / p.tick_hz, 2.0 * M_PI_);
        for (int s = 0; s < pl.substeps; ++s) {
            hfsim_plant_substep(&pl);
            if (!reference) {
                double e = fabs(pl.x.acc_ms2[2] - a_expected);
                if (e > worst_a) worst_a = e;
                CHECK(fabs(pl.x.acc_ms2[0]) < 1e-9 && fabs(pl.x.acc_ms2[1]) < 1e-9);
                CHECK(fabs(pl.x.alpha_rads2[0]) < 1e-6 && fabs(pl.x.alpha_rads2[1]) < 1e-6 &&
                      fabs(pl.x.alpha_rads2[2]) < 1e-6);
            }
        }
        if (fabs(pl.t_s - 0.1) < 1e-9) {
            v_start = pl.x.vel_ms[2];
            t_start = pl.t_s;
        }
    }
    double a_mean = (pl.x.vel_ms[2] - v_start) / (pl.t_s - t_start);
    printf("trim (%s): float32 trim residual %.3g m/s^2, worst |a_z - residual| %.3g, mean a_z over 66 cycles "
           "%.4g m/s^2 (predicted %.4g)\n",
           reference ? "reference" : "fast", a_expected, worst_a, a_mean, a_expected + rectified);
    CHECK(fabs(a_expected) < 1e-5);
    if (!reference) CHECK(worst_a < 1e-9);
    CHECK(fabs(a_mean - a_expected - rectified) < 1e-5); /* 10 % of the rectified term */
    hfsim_plant_free(&pl);
}

static void test_trim(void) {
    trim_run(0);
    trim_run(1);
}

/* The contact-free substeps (plant.h: the constraint stage switched off when the robot's bounding
 * sphere is clear of the scene) change nothing: a tumbling drop onto the floor, a bounce and the
 * rest on the gear, with the test on and forced off, give the same state after every substep bit
 * for bit; and the test was really used (the substeps in the air) and really declined (on the
 * ground). At 480 and at 1920 Hz. */
static void contact_run(int physics_hz, int skip, double *trace, size_t cap, size_t *n, uint64_t *free_steps) {
    hfsim_params_t p;
    fixture_params(&p);
    p.physics_hz_fast = physics_hz;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) == 0, "%s", err);
    CHECK(pl.skip_ok == 1);
    if (!skip) pl.skip_ok = 0;
    const double pos[3] = {0.01, -0.02, 0.06}, q[4] = {0.995, 0.07, -0.05, 0.02};
    const double v[3] = {0.1, 0.05, -0.2}, w[3] = {3.0, -2.0, 1.0};
    hfsim_plant_set_state(&pl, pos, q, v, w);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    *n = 0;
    while (pl.t_s < 1.0 - 1e-12) {
        hfsim_plant_begin_tick(&pl, &out);
        for (int k = 0; k < pl.substeps; ++k) {
            hfsim_plant_substep(&pl);
            const hfsim_truth_t *x = &pl.x;
            const double row[13] = {x->pos_m[0], x->pos_m[1], x->pos_m[2], x->quat[0], x->quat[1],
                                    x->quat[2], x->quat[3], x->vel_ms[0], x->vel_ms[1], x->vel_ms[2],
                                    x->omega_rads[0], x->omega_rads[1], x->omega_rads[2]};
            for (int i = 0; i < 13 && *n < cap; ++i) trace[(*n)++] = row[i];
        }
    }
    *free_steps = pl.n_sub_contact_free;
    hfsim_plant_free(&pl);
}

static void test_contact_free_substeps_are_exact(void) {
    static double a[13 * 2000], b[13 * 2000];
    for (int hz = 480; hz <= 1920; hz *= 4) {
        size_t na = 0, nb = 0;
        uint64_t fa = 0, fb = 0;
        contact_run(hz, 1, a, sizeof a / sizeof a[0], &na, &fa);
        contact_run(hz, 0, b, sizeof b / sizeof b[0], &nb, &fb);
        CHECK_EQ(na, nb);
        CHECK(memcmp(a, b, na * sizeof(double)) == 0);
        const uint64_t steps = (uint64_t)(na / 13);
        printf("contact-free test at %d Hz: %llu of %llu substeps without the constraint stage, trajectories "
               "identical; final z %.5f m\n", hz, (unsigned long long)fa, (unsigned long long)steps, a[na - 13 + 2]);
        CHECK(fa > 10 && fa < steps / 2); /* in the air at first, then resting on the gear */
        CHECK(fb == 0);
        CHECK(fabs(a[na - 13 + 2] - 0.012) < 1e-3);
    }
}

/* DEA lag over a substep: the state is the exact exponential for the held command, and the lift
 * applied over the substep is the table at the substep's mean amplitude, which on one linear piece
 * of the table is the exact mean lift (checked against a 4000-point quadrature of the exponential,
 * 1e-9 relative). At 480 Hz physics (h = 2.08 ms, tau = 3 ms) the end value would be 18 % off the
 * mean of the step's change. */
static void test_dea_lag_discretisation(void) {
    hfsim_params_t p;
    fixture_params(&p);
    p.physics_hz_fast = 480.0;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(0, 0), NULL, err, sizeof err) == 0, "%s", err);
    const double pos[3] = {0.0, 0.0, 1.0};
    hfsim_plant_set_state(&pl, pos, NULL, NULL, NULL);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    out.drive_enabled = true;
    const double a0 = 710.0, cmd = 790.0; /* the 700-800 V piece of the table */
    for (int i = 0; i < 4; ++i) {
        out.amplitude_v[i] = (float)cmd;
        pl.amp_v[i] = a0;
    }
    hfsim_plant_begin_tick(&pl, &out);
    hfsim_plant_substep(&pl);
    const double h = pl.h, tau = p.dea_tau_s;
    const int nq = 4000;
    double mean_lift = 0.0;
    for (int k = 0; k < nq; ++k) { /* midpoint quadrature of table(A(t)) over the substep */
        const double t = (k + 0.5) * h / nq;
        mean_lift += hfsim_table_lift(&p, 0, cmd + (a0 - cmd) * exp(-t / tau)) / nq;
    }
    const double end_lift = hfsim_table_lift(&p, 0, cmd + (a0 - cmd) * exp(-h / tau));
    printf("DEA lag at 480 Hz: lift applied %.6e N, exact mean %.6e N (end value %.6e N); state %.6f V "
           "(exact %.6f)\n", pl.lift0_n[0], mean_lift, end_lift, pl.amp_v[0], cmd + (a0 - cmd) * exp(-h / tau));
    CHECK_NEAR(pl.lift0_n[0] / mean_lift, 1.0, 1e-9);
    CHECK_NEAR(pl.amp_v[0], cmd + (a0 - cmd) * exp(-h / tau), 1e-9);
    CHECK(fabs(end_lift / mean_lift - 1.0) > 1e-3); /* the end value would be measurably different */
    hfsim_plant_free(&pl);
}

/* Errors are clear messages, not crashes. */
static void test_errors(void) {
    hfsim_params_t p;
    fixture_params(&p);
    char err[512];
    CHECK(hfsim_plant_init(&pl, &p, "<mujoco><worldbody/></mujoco>", NULL, err, sizeof err) != 0);
    CHECK(strstr(err, "robot") != NULL);
    CHECK(hfsim_plant_init(&pl, &p, "<mujoco><worldbody", NULL, err, sizeof err) != 0);
    CHECK(strstr(err, "MJCF") != NULL);
    p.physics_hz_fast = 1000.0;
    CHECK(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) != 0);
    CHECK(strstr(err, "physics_hz_fast") != NULL);
    printf("errors: e.g. \"%s\"\n", err);
}


/* The disturbances (plant.h): first-order Gauss-Markov processes advanced once per tick.
 * Statistics over 1e6 ticks (2083 s): lift noise tau 40 ms = 19.2 ticks, so ~2.6e4 independent
 * stretches of 2 tau and the sample SD is within ~0.5 % (1 sigma) of sigma: bound 3 %; the
 * lag-tau autocorrelation (exp(-1) = 0.368) has a ~0.006 SD: tau from it within 5 %. Gust tau
 * 0.3 s = 144 ticks: ~3500 stretches, SD within ~1.2 %: bound 5 %, tau within 10 %. The mean
 * must be within 4 standard errors (SE = sigma sqrt(2 tau / T)). */
static void gm_stats(const double *x, long n, long lag, double *mean, double *sd, double *rho) {
    double m = 0.0, v = 0.0, c = 0.0;
    for (long i = 0; i < n; ++i) m += x[i];
    m /= (double)n;
    for (long i = 0; i < n; ++i) v += (x[i] - m) * (x[i] - m);
    for (long i = 0; i + lag < n; ++i) c += (x[i] - m) * (x[i + lag] - m);
    *mean = m;
    *sd = sqrt(v / (double)(n - 1));
    *rho = (c / (double)(n - lag)) / (v / (double)n);
}

static void test_disturbance_statistics(void) {
    hfsim_params_t p;
    fixture_params(&p);
    p.ge_radius_m = 0.0; /* no rays: only the disturbances matter here */
    p.lift_noise_frac = 0.05;
    p.lift_noise_tau_s = 0.04;
    p.gust_force_n = 1e-4;
    p.gust_tau_s = 0.3;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) == 0, "%s", err);
    hfsim_plant_seed(&pl, 11);
    const long n = 1000000;
    double *e = malloc(sizeof(double) * (size_t)n), *g = malloc(sizeof(double) * (size_t)n);
    CHECK(e && g);
    if (!e || !g) return;
    hf_output_t out;
    memset(&out, 0, sizeof out);
    for (long k = 0; k < n; ++k) {
        hfsim_plant_begin_tick(&pl, &out);
        e[k] = pl.lift_noise[2];
        g[k] = pl.gust_n[0];
    }
    const double tick = 1.0 / p.tick_hz;
    double m, sd, rho;
    const long lag_e = (long)floor(p.lift_noise_tau_s / tick + 0.5);
    gm_stats(e, n, lag_e, &m, &sd, &rho);
    const double tau_e = -(double)lag_e * tick / log(rho);
    printf("    lift noise: mean %.5f sd %.5f (%.5f) tau %.4f s (%.4f)\n", m, sd, p.lift_noise_frac, tau_e,
           p.lift_noise_tau_s);
    CHECK(fabs(sd / p.lift_noise_frac - 1.0) < 0.03);
    CHECK(fabs(tau_e / p.lift_noise_tau_s - 1.0) < 0.05);
    CHECK(fabs(m) < 4.0 * p.lift_noise_frac * sqrt(2.0 * p.lift_noise_tau_s / ((double)n * tick)));
    const long lag_g = (long)floor(p.gust_tau_s / tick + 0.5);
    gm_stats(g, n, lag_g, &m, &sd, &rho);
    const double tau_g = -(double)lag_g * tick / log(rho);
    printf("    gust: mean %.3g sd %.4g N (%.4g) tau %.4f s (%.4f)\n", m, sd, p.gust_force_n, tau_g, p.gust_tau_s);
    CHECK(fabs(sd / p.gust_force_n - 1.0) < 0.05);
    CHECK(fabs(tau_g / p.gust_tau_s - 1.0) < 0.10);
    CHECK(fabs(m) < 4.0 * p.gust_force_n * sqrt(2.0 * p.gust_tau_s / ((double)n * tick)));
    free(e);
    free(g);
    hfsim_plant_free(&pl);
}

/* Reproducible from the seed: the same seed gives the same values bit for bit (reset restarts
 * the seeded sequence), another seed other values. The modules' processes are independent: the
 * correlation of modules 0 and 1 over 2e5 ticks (~5200 independent stretches of 2 tau, SE of a
 * zero correlation 0.014) below 0.05 (3.6 SE). */
static void test_disturbance_seeded(void) {
    hfsim_params_t p;
    fixture_params(&p);
    p.ge_radius_m = 0.0;
    p.lift_noise_frac = 0.05;
    p.lift_noise_tau_s = 0.04;
    p.gust_force_n = 1e-4;
    p.gust_tau_s = 0.3;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(1, 1), NULL, err, sizeof err) == 0, "%s", err);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    enum { N = 2000 };
    static double a[N][6], b[N][6];
    double (*runs[2])[6] = {a, b};
    for (int r = 0; r < 2; ++r) {
        if (r == 0) hfsim_plant_seed(&pl, 5);
        else hfsim_plant_reset(&pl); /* restarts the last seed's sequence */
        for (int k = 0; k < N; ++k) {
            hfsim_plant_begin_tick(&pl, &out);
            for (int i = 0; i < 4; ++i) runs[r][k][i] = pl.lift_noise[i];
            runs[r][k][4] = pl.gust_n[0];
            runs[r][k][5] = pl.gust_n[1];
        }
    }
    CHECK(memcmp(a, b, sizeof a) == 0);
    hfsim_plant_seed(&pl, 6);
    hfsim_plant_begin_tick(&pl, &out);
    CHECK(pl.lift_noise[0] != a[0][0] && pl.gust_n[0] != a[0][4]);
    /* independence of module 0 and 1 over a long run */
    hfsim_plant_seed(&pl, 6);
    double s01 = 0.0, s00 = 0.0, s11 = 0.0;
    for (long k = 0; k < 200000; ++k) {
        hfsim_plant_begin_tick(&pl, &out);
        s01 += pl.lift_noise[0] * pl.lift_noise[1];
        s00 += pl.lift_noise[0] * pl.lift_noise[0];
        s11 += pl.lift_noise[1] * pl.lift_noise[1];
    }
    CHECK(fabs(s01 / sqrt(s00 * s11)) < 0.05);
    hfsim_plant_free(&pl);
}

/* Where the disturbances act: module i's applied lift is L0_i G_i (1 + e_i) (to rounding), the
 * counter-force keeps L0_i, and the gust is the whole horizontal force on a robot at rest with
 * equal module lifts (the tilted axes' horizontal parts cancel; no velocity, no drag; tether at
 * its anchor) -- within 1e-12 N, rounding of ~1e-3 N terms -- and absent with the drive off. */
static void test_disturbance_applied(void) {
    hfsim_params_t p;
    fixture_params(&p);
    p.gust_force_n = 1e-4;
    p.gust_tau_s = 0.3;
    char err[512];
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(0, 0), NULL, err, sizeof err) == 0, "%s", err);
    hfsim_plant_seed(&pl, 3);
    hf_output_t out;
    memset(&out, 0, sizeof out);
    hfsim_plant_begin_tick(&pl, &out);
    hfsim_plant_substep(&pl);
    CHECK(pl.force_w[0] == 0.0 && pl.force_w[1] == 0.0); /* drive off: no gust */
    hfsim_plant_reset(&pl);
    out.drive_enabled = true;
    for (int i = 0; i < 4; ++i) out.amplitude_v[i] = 800.0f;
    hfsim_plant_begin_tick(&pl, &out);
    const double gx = pl.gust_n[0], gy = pl.gust_n[1];
    hfsim_plant_substep(&pl);
    CHECK(fabs(gx) > 1e-7);
    CHECK(fabs(pl.force_w[0] - gx) < 1e-12 && fabs(pl.force_w[1] - gy) < 1e-12);
    hfsim_plant_free(&pl);

    p.gust_force_n = 0.0;
    p.lift_noise_frac = 0.05;
    p.lift_noise_tau_s = 0.04;
    CHECK_MSG(hfsim_plant_init(&pl, &p, fixture_mjcf(0, 0), NULL, err, sizeof err) == 0, "%s", err);
    hfsim_plant_seed(&pl, 3);
    hfsim_plant_begin_tick(&pl, &out);
    hfsim_plant_substep(&pl);
    int differ = 0;
    for (int i = 0; i < 4; ++i) {
        const double want = pl.lift0_n[i] * pl.ge_gain[i] * (1.0 + pl.lift_noise[i]);
        CHECK(fabs(pl.lift_n[i] - want) <= 1e-15 * want);
        CHECK(pl.lift_noise[i] != 0.0);
        if (pl.lift_noise[i] != pl.lift_noise[0]) differ = 1;
    }
    CHECK(differ);
    hfsim_plant_free(&pl);
}

int main(void) {
    RUN_TEST(test_param_table);
    RUN_TEST(test_tables);
    RUN_TEST(test_free_fall);
    RUN_TEST(test_momentum);
    RUN_TEST(test_trim);
    RUN_TEST(test_contact_free_substeps_are_exact);
    RUN_TEST(test_dea_lag_discretisation);
    RUN_TEST(test_errors);
    RUN_TEST(test_disturbance_statistics);
    RUN_TEST(test_disturbance_seeded);
    RUN_TEST(test_disturbance_applied);
    return hf_test_finish();
}
