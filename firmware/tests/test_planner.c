/* Planner (planner.h) on synthetic observations: a toy world in this file (a floor, a flower head
 * disc, a curved bump), the real commander (commander.c) turning the planner's commands into
 * setpoints, a robot that follows its setpoint with a lag and holds its height above whatever
 * its altitude filter believes is below (terrain following, second order within 3 m/s^2, switching surface 3 samples after a
 * step, as altitude.c's step detector does), a nav estimate offset from the truth (the drift the
 * planner must not trust), and a 24-degree-cone ToF that reads the nearer surface once it fills
 * 30 % of the cone (the simulator's histogram-peak behaviour, docs/sensors.md). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hf_test.h"
#include "hoverfly/commander.h"
#include "hoverfly/planner.h"

/* ---- the toy world ------------------------------------------------------------------------ */
typedef struct {
    double head_x, head_y, head_r, head_top; /* head_r 0: no flower */
    double bump_x, bump_r;                   /* a half-cylinder across the way (bump_r 0: none) */
} world_t;

static double surface(const world_t *w, double x, double y) {
    double h = 0.0;
    if (w->bump_r > 0.0 && fabs(x - w->bump_x) < w->bump_r)
        h = sqrt(w->bump_r * w->bump_r - (x - w->bump_x) * (x - w->bump_x));
    if (w->head_r > 0.0 && hypot(x - w->head_x, y - w->head_y) < w->head_r && w->head_top > h) h = w->head_top;
    return h;
}

static unsigned long lcg = 12345u;
static double noise(void) { /* uniform in [-1, 1] */
    lcg = lcg * 1103515245u + 12345u;
    return (double)((lcg >> 8) & 0xFFFFu) / 32767.5 - 1.0;
}

/* The cone's reading: rays over the 24-degree cone hit the head disc (at its own distance) or
 * what lies below; the highest surface hit by >= 30 % of the rays wins. */
static double cone_surface(const world_t *w, double x, double y, double height) {
    enum { N = 37 };
    double hs[N];
    int k = 0;
    for (int ring = 0; ring <= 3; ++ring)
        for (int j = 0; j < (ring == 0 ? 1 : 12); ++j) {
            double a = 2.0 * 3.14159265358979 * j / 12.0 + ring;
            double tn = tan(0.2094 * ring / 3.0);
            double h = 0.0;
            if (w->head_r > 0.0 && height > w->head_top) {
                double d = (height - w->head_top) * tn;
                if (hypot(x + d * cos(a) - w->head_x, y + d * sin(a) - w->head_y) < w->head_r) h = w->head_top;
            }
            if (h == 0.0) h = surface(w, x + height * tn * cos(a), y + height * tn * sin(a));
            hs[k++] = h;
        }
    double best = 0.0;
    for (int i = 0; i < N; ++i) {
        int c = 0;
        for (int j = 0; j < N; ++j) c += hs[j] >= hs[i] - 0.01;
        if (c >= 0.3 * N && hs[i] > best) best = hs[i];
    }
    return best;
}

typedef struct {
    world_t w;
    hf_commander_t cmd;
    double x, y, H;         /* truth: position, height above the floor plane */
    double believed;        /* the surface the altitude filter holds height above */
    double seen_prev;
    int disagree;
    double drift_x, drift_y, drift_rate; /* nav = truth + drift (+ rate t along x) */
    double t;
    int side_hits;          /* ticks spent inside the head's rim below its top */
    bool bad_command;
} sim_t;

#define DT 0.01

static void sim_init(sim_t *s, const world_t *w) {
    memset(s, 0, sizeof *s);
    s->w = *w;
    hf_commander_params_t cp;
    hf_commander_params_default(&cp);
    hf_commander_init(&s->cmd, &cp);
    s->H = 0.01; /* the gear */
}

static void nav_of(const sim_t *s, hf_nav_t *nav, double vx, double vy, double vz) {
    nav->pos_m[0] = (float)(s->x + s->drift_x + s->drift_rate * s->t);
    nav->pos_m[1] = (float)(s->y + s->drift_y);
    nav->pos_m[2] = (float)(s->H - s->believed);
    nav->vel_ms[0] = (float)(vx + s->drift_rate);
    nav->vel_ms[1] = (float)vy;
    nav->vel_ms[2] = (float)vz;
    nav->yaw_rad = 0.0f;
}

static bool finite_cmd(const hf_command_t *c) {
    for (int i = 0; i < 3; ++i)
        if (!isfinite(c->target_m[i])) return false;
    for (int i = 0; i < 4; ++i)
        if (!isfinite(c->rate[i])) return false;
    return isfinite(c->target_yaw_rad) && c->request <= HF_REQ_OPERATOR;
}

typedef struct {
    bool done;
    uint8_t phase, failure;
    double err_m;    /* touchdown to head centre, truth */
    double t_s;
    uint8_t mode;
    double head_est_m[2]; /* the planner's head estimate at the end (nav frame) */
} result_t;

static float g_drift_fraction = -1.0f; /* >= 0: overrides the default for the next fly() */
/* The toy's nav has no scale transient over the head's edges (its velocity is the truth's), so its
 * chord middles are unbiased: edge_lag_s 0 unless a test sets it (test_edge_shift). */
static float g_edge_lag_s = 0.0f;

static result_t fly(sim_t *s, const hf_flower_prior_t *prior, double t_max) {
    hf_planner_params_t pp;
    hf_planner_params_default(&pp);
    if (g_drift_fraction >= 0.0f) pp.drift_fraction = g_drift_fraction;
    pp.edge_lag_s = g_edge_lag_s;
    static hf_planner_t pl;
    hf_planner_init(&pl, &pp, prior);
    static hf_planner_input_t in;
    memset(&in, 0, sizeof in);
    hf_command_t pending;
    memset(&pending, 0, sizeof pending);
    bool have_pending = false;
    double vx = 0, vy = 0, vz = 0, next_tof = 0.0, next_plan = 0.5;
    result_t r = {0};
    hf_nav_t nav;
    for (int tick = 0; s->t < t_max; ++tick) {
        s->t = tick * DT;
        nav_of(s, &nav, vx, vy, vz);
        hf_command_t c;
        memset(&c, 0, sizeof c);
        if (have_pending) {
            c = pending;
            have_pending = false;
        }
        hf_commander_update(&s->cmd, &c, &nav, (float)DT, (uint32_t)tick * 10000u + 1000u);
        if (s->cmd.mode == HF_MODE_TAKEOFF && !s->cmd.airborne && s->cmd.sp.pos_m[2] > s->cmd.ground_z_m + 0.003f)
            s->cmd.airborne = true; /* flight.c: thrust near the weight and the ToF sees the rise */
        /* the robot: follows its setpoint (lag 0.15 s laterally, 0.25 s in height) */
        bool flying = s->cmd.mode != HF_MODE_DISARMED && s->cmd.mode != HF_MODE_LANDED;
        if (flying) {
            double sx = (double)s->cmd.sp.pos_m[0] - s->drift_x - s->drift_rate * s->t, sy = (double)s->cmd.sp.pos_m[1] - s->drift_y;
            vx = (sx - s->x) / 0.15;
            vy = (sy - s->y) / 0.15;
            /* height: critically damped (5 rad/s), acceleration within 3 m/s^2 (thrust margin) */
            double hz = s->believed + (double)s->cmd.sp.pos_m[2];
            double az = 25.0 * (hz - s->H) - 10.0 * vz;
            if (az > 3.0) az = 3.0;
            if (az < -3.0) az = -3.0;
            vz += az * DT;
            s->x += vx * DT;
            s->y += vy * DT;
            s->H += vz * DT;
        } else {
            vx = vy = vz = 0.0;
        }
        double ground = surface(&s->w, s->x, s->y);
        if (s->H < ground + 0.01) { /* the gear stands on it */
            s->H = ground + 0.01;
            if (vz < 0.0) vz = 0.0;
        }
        /* the body's edge (2 cm) inside the head's rim while below its top: it flew into the head */
        if (flying && s->w.head_r > 0.0) {
            double dh = hypot(s->x - s->w.head_x, s->y - s->w.head_y);
            if (dh > s->w.head_r && dh < s->w.head_r + 0.02 && s->H < s->w.head_top) s->side_hits++;
        }
        /* 30 Hz ToF */
        if (s->t >= next_tof) {
            next_tof += 1.0 / 30.0;
            double range = s->H - 0.0005; /* aperture */
            double seen = cone_surface(&s->w, s->x, s->y, range);
            range = s->H - seen + 0.001 * noise();
            /* the altitude filter's step detector: 3 agreeing samples move the surface */
            if (fabs(seen - s->believed) > 0.02) {
                if (++s->disagree >= 3) {
                    s->believed = seen;
                    s->disagree = 0;
                }
            } else {
                s->disagree = 0;
                s->believed = seen; /* smooth changes: followed (the filter tracks them) */
            }
            if (in.n_tof < HF_PLANNER_MAX_TOF) {
                hf_planner_range_t *m = &in.tof[in.n_tof++];
                m->t_s = (float)s->t;
                m->range_m = (float)range;
                m->status = (lcg & 63u) == 7u ? 0.0f : 40.0f; /* a few dropouts */
                if (m->status == 0.0f) m->range_m = 0.0f;
            }
        }
        if (s->t >= next_plan - 1e-9) {
            next_plan += 0.5;
            nav_of(s, &nav, vx, vy, vz);
            in.t_s = (float)s->t;
            for (int i = 0; i < 3; ++i) {
                in.nav_pos_m[i] = nav.pos_m[i];
                in.nav_vel_ms[i] = nav.vel_ms[i];
                in.sp_pos_m[i] = s->cmd.sp.pos_m[i];
            }
            in.alt_z_m = nav.pos_m[2];
            in.alt_zdot_ms = nav.vel_ms[2];
            in.alt_valid = true;
            in.lat_valid = true;
            in.mode = s->cmd.mode;
            in.airborne = s->cmd.airborne;
            hf_planner_output_t out;
            uint8_t before = pl.phase;
            hf_planner_update(&pl, &in, &out);
            in.n_tof = 0;
            if (getenv("HF_PLANNER_TRACE") && (pl.phase != before || out.cmd.request != HF_REQ_NONE))
                printf("    t %6.2f %-8s -> %-8s req %u mode %u sp %.3f %.3f %.3f nav %.3f %.3f truth %.3f %.3f H %.3f elev %.3f\n",
                       s->t, hf_planner_phase_name(before), hf_planner_phase_name(pl.phase), out.cmd.request,
                       s->cmd.mode, (double)s->cmd.sp.pos_m[0], (double)s->cmd.sp.pos_m[1], (double)s->cmd.sp.pos_m[2],
                       (double)nav.pos_m[0], (double)nav.pos_m[1], s->x, s->y, s->H, (double)pl.elev_m);
            if (!finite_cmd(&out.cmd)) s->bad_command = true;
            if (out.send) {
                pending = out.cmd;
                have_pending = true;
            }
            if (out.done) {
                r.done = true;
                break;
            }
        }
    }
    r.phase = pl.phase;
    r.failure = pl.failure;
    r.err_m = hypot(s->x - s->w.head_x, s->y - s->w.head_y);
    r.t_s = s->t;
    r.mode = s->cmd.mode;
    r.head_est_m[0] = pl.head_m[0];
    r.head_est_m[1] = pl.head_m[1];
    return r;
}

static world_t course(void) {
    world_t w = {.head_x = 0.95, .head_y = 0.06, .head_r = 0.04, .head_top = 0.20, .bump_x = 0.35, .bump_r = 0.06};
    return w;
}

/* Prior 8 cm off the head and a nav estimate 5 cm off the truth: the planner lands on the head.
 * Bound 1.0 cm: in this world the chord ends are found to a ToF sample (2 mm at 6 cm/s), the
 * cone bias cancels between entry and exit, and the robot's lag is symmetric; the drift here is
 * a constant offset the planner works inside of, so anything near the prior+drift (8-13 cm) means
 * it trusted the prior or the estimate. */
static void test_lands_on_head_despite_prior_and_drift(void) {
    world_t w = course();
    sim_t s;
    sim_init(&s, &w);
    s.drift_x = 0.03;
    s.drift_y = -0.04;
    hf_flower_prior_t prior = {{0.95f - 0.05f, 0.06f + 0.06f, 0.20f}, 0.05f, 0.04f};
    result_t r = fly(&s, &prior, 120.0);
    CHECK(r.done);
    CHECK_EQ(r.phase, HF_PLAN_DONE);
    CHECK(r.mode == HF_MODE_DISARMED || r.mode == HF_MODE_LANDED); /* cut at touchdown, or landed */
    CHECK(r.err_m < 0.010);
    CHECK(!s.bad_command);
    /* cruise above the head: never beside it below its top (the toy has no side contact) */
    CHECK_EQ(s.side_hits, 0);
    printf("  landed %.1f mm from the head centre after %.1f s\n", r.err_m * 1e3, r.t_s);
}

/* A steadily drifting estimate (2 mm/s along x, all mission long; the paper quotes ~5 mm/s for
 * its robot). With the fixes' drift rate applied (drift_fraction 1, the model for a steady drift)
 * it lands within 1 cm: the two u fixes measure the rate, and what is left is the 6 mm of the
 * fixed case plus the rate's error over the ~10 s from the last u fix to touchdown. With the
 * default (0: the twin's current stack has no steady rate, docs/planner.md) the latest fix holds,
 * and the drift from the last u fix to touchdown (~10 s, 2 cm) is not corrected: bound 2.6 cm,
 * that plus the fixed case's 6 mm. The steady-drift model must do better than without it. */
static void test_drifting_estimate(void) {
    world_t w = course();
    hf_flower_prior_t prior = {{0.90f, 0.0f, 0.20f}, 0.05f, 0.04f};
    sim_t s;
    sim_init(&s, &w);
    s.drift_rate = 0.002;
    g_drift_fraction = 1.0f;
    result_t with_rate = fly(&s, &prior, 120.0);
    sim_init(&s, &w);
    s.drift_rate = 0.002;
    g_drift_fraction = -1.0f;
    result_t latest_fix = fly(&s, &prior, 120.0);
    CHECK(with_rate.done && latest_fix.done);
    CHECK_EQ(with_rate.phase, HF_PLAN_DONE);
    CHECK_EQ(latest_fix.phase, HF_PLAN_DONE);
    CHECK(with_rate.err_m < 0.010);
    CHECK(latest_fix.err_m < 0.026);
    CHECK(with_rate.err_m < latest_fix.err_m);
    printf("  drifting estimate: landed %.1f mm (drift rate applied) / %.1f mm (latest fix) from the head centre\n",
           with_rate.err_m * 1e3, latest_fix.err_m * 1e3);
}

/* The edge shift (edge_lag_s): every chord middle is moved back along its line's way out by
 * edge_lag_s x speed x (zs / (zs - h) + (zs - h) / zs - 2). For the toy's 0.20 m head searched from
 * 0.28 m at 10 cm/s and edge_lag_s 0.1 that is 1.79 cm: the u lines run along -x (the fix moves
 * +x), the cross lines along +y (it moves -y). The toy's nav is its truth (no drift here), so the
 * head estimate without the shift lies on the head's centre and with it (+1.79, -1.79) cm off.
 * Bound 5 mm per axis: a chord end is found within one 30 Hz sample (3.3 mm at 10 cm/s), plus the
 * toy's ToF noise and the cone's partial fill at the rim (1-2 mm). */
static void test_edge_shift(void) {
    world_t w = course();
    hf_flower_prior_t prior = {{0.90f, 0.0f, 0.20f}, 0.05f, 0.04f};
    sim_t a, b;
    sim_init(&a, &w);
    result_t ra = fly(&a, &prior, 120.0);
    sim_init(&b, &w);
    g_edge_lag_s = 0.1f;
    result_t rb = fly(&b, &prior, 120.0);
    g_edge_lag_s = 0.0f;
    CHECK_EQ(ra.phase, HF_PLAN_DONE);
    CHECK_EQ(rb.phase, HF_PLAN_DONE);
    double zs = 0.28, c = 0.08, shift = 0.1 * 0.1 * (zs / c + c / zs - 2.0);
    CHECK(fabs(ra.head_est_m[0] - w.head_x) < 0.005);
    CHECK(fabs(ra.head_est_m[1] - w.head_y) < 0.005);
    CHECK(fabs(rb.head_est_m[0] - (w.head_x + shift)) < 0.005);
    CHECK(fabs(rb.head_est_m[1] - (w.head_y - shift)) < 0.005);
    printf("  edge shift %.1f mm: estimate off the centre by (%.1f, %.1f) mm without, (%.1f, %.1f) mm with\n",
           shift * 1e3, (ra.head_est_m[0] - w.head_x) * 1e3, (ra.head_est_m[1] - w.head_y) * 1e3,
           (rb.head_est_m[0] - w.head_x) * 1e3, (rb.head_est_m[1] - w.head_y) * 1e3);
}

/* No flower where the prior says: the planner searches the whole region (and its retries), gives
 * up with head_not_found and lands; every command finite. */
static void test_no_flower_gives_up(void) {
    world_t w = course();
    w.head_r = 0.0;
    sim_t s;
    sim_init(&s, &w);
    hf_flower_prior_t prior = {{0.95f, 0.06f, 0.20f}, 0.03f, 0.04f};
    result_t r = fly(&s, &prior, 300.0);
    CHECK(r.done);
    CHECK_EQ(r.phase, HF_PLAN_FAILED);
    CHECK(r.failure == HF_PLAN_FAIL_NOT_FOUND || r.failure == HF_PLAN_FAIL_TIMEOUT);
    CHECK_EQ(r.mode, HF_MODE_LANDED);
    CHECK(!s.bad_command);
}

/* Surface tracking alone: a step up of 15 cm, a lone outlier, a step back down. */
static void test_surface_steps(void) {
    hf_planner_params_t pp;
    hf_planner_params_default(&pp);
    hf_flower_prior_t prior = {{1.0f, 0.0f, 0.15f}, 0.05f, 0.04f};
    hf_planner_t pl;
    hf_planner_init(&pl, &pp, &prior);
    static hf_planner_input_t in;
    memset(&in, 0, sizeof in);
    const float ranges[] = {0.30f, 0.301f, 0.302f, 0.15f, 0.151f, 0.152f, 0.40f, 0.152f, 0.153f, 0.30f, 0.301f};
    in.n_tof = sizeof ranges / sizeof ranges[0];
    for (uint32_t k = 0; k < in.n_tof; ++k) {
        in.tof[k].t_s = 0.033f * (float)k;
        in.tof[k].range_m = ranges[k];
        in.tof[k].status = 40.0f;
    }
    in.t_s = 0.5f;
    in.mode = HF_MODE_DISARMED;
    in.alt_valid = true; /* resting on the gear: the take-off waits for this */
    in.alt_z_m = 0.012f;
    hf_planner_output_t out;
    hf_planner_update(&pl, &in, &out);
    /* up 0.302 -> 0.150, down 0.153 -> 0.300 (0.40: an outlier): 0.005 from the levels; the jumps
     * are measured against the range predicted from its rate (1 mm per sample here), which moves
     * each by at most a sample's worth: 3 mm */
    CHECK_NEAR(pl.elev_m, 0.005, 0.003);
    CHECK_EQ(pl.steps, 2u);
    CHECK_EQ(out.cmd.request, HF_REQ_TAKEOFF); /* on the ground, idle: take off */
}

/* Feed ranges(t) at 30 Hz in 0.5 s updates, flying, the height setpoint sp_z(t). */
static void feed(hf_planner_t *pl, double t_end, double (*range)(double), double (*sp_z)(double)) {
    static hf_planner_input_t in;
    for (double t0 = 0.0; t0 < t_end - 1e-9; t0 += 0.5) {
        memset(&in, 0, sizeof in);
        in.n_tof = 15;
        for (uint32_t k = 0; k < in.n_tof; ++k) {
            double t = t0 + (double)k / 30.0;
            in.tof[k].t_s = (float)t;
            in.tof[k].range_m = (float)(range(t) + 0.003 * noise()); /* the twin's ~2-3 mm on a level floor */
            in.tof[k].status = 63.0f;
        }
        in.t_s = (float)(t0 + 0.5);
        in.mode = HF_MODE_FLYING;
        in.airborne = true;
        in.alt_valid = true;
        in.alt_z_m = 0.15f;
        in.sp_pos_m[2] = (float)sp_z(t0 + 0.5);
        hf_planner_output_t out;
        hf_planner_update(pl, &in, &out);
    }
}

/* A small head's edge as the twin's ToF shows it (head and floor inside the pulse width: the
 * reading slides over 0.25 s instead of jumping), then the terrain following's climb back to the
 * held height, as on the twin (course2, 2.5-2.7 cm heads). */
static double slide_range(double t) {
    double r = 0.150;
    if (t > 2.0) r -= 0.025 * fmin((t - 2.0) / 0.25, 1.0);       /* the head slides in */
    if (t > 2.3) r += 0.025 * fmin((t - 2.3) / 0.4, 1.0);        /* the robot climbs over it */
    return r;
}
static double level_range(double t) { (void)t; return 0.150; }
static double sp_const(double t) { (void)t; return 0.155; }
/* the robot's own descent: setpoint and range fall 5 cm together over 0.5 s */
static double descent_range(double t) { return 0.150 - 0.05 * fmin(fmax((t - 2.0) / 0.5, 0.0), 1.0); }
static double sp_descent(double t) { return 0.155 - 0.05 * fmin(fmax((t - 2.0) / 0.5, 0.0), 1.0); }

static void test_ramp_edge(void) {
    hf_planner_params_t pp;
    hf_planner_params_default(&pp);
    hf_flower_prior_t prior = {{1.0f, 0.0f, 0.035f}, 0.05f, 0.04f}; /* course 2's prior: step 1.4 cm */
    static hf_planner_t pl;
    /* the slide: no step (3.3 mm per sample against a 1.4 cm threshold), one ramp, and the climb
     * after it is not read as the head's end (it is not level before it). The level rises by what
     * had slid when the threshold was crossed: at least the 1.4 cm threshold, at most the 2.5 cm
     * head + 3 mm of noise */
    hf_planner_init(&pl, &pp, &prior);
    feed(&pl, 5.0, slide_range, sp_const);
    CHECK_EQ(pl.steps, 0u);
    CHECK_EQ(pl.ramps, 1u);
    CHECK(pl.elev_m >= 0.014f && pl.elev_m <= 0.028f);
    /* without the ramp test (window 0) the slide is invisible: the test is not vacuous */
    pp.ramp_window_s = 0.0f;
    hf_planner_init(&pl, &pp, &prior);
    feed(&pl, 5.0, slide_range, sp_const);
    CHECK_EQ(pl.ramps, 0u);
    CHECK_NEAR(pl.elev_m, 0.0, 0.001);
    hf_planner_params_default(&pp);
    /* a level floor with the twin's noise for 30 s: nothing (1.4 cm is > 6 sigma of the mean
     * difference) */
    hf_planner_init(&pl, &pp, &prior);
    feed(&pl, 30.0, level_range, sp_const);
    CHECK_EQ(pl.ramps + pl.steps, 0u);
    /* the robot's own descent with its setpoint (5 cm in 0.5 s): not the surface */
    hf_planner_init(&pl, &pp, &prior);
    feed(&pl, 5.0, descent_range, sp_descent);
    CHECK_EQ(pl.ramps, 0u);
}

/* Non-finite estimates: no command carries a NaN; in flight the planner asks for a hold. */
static void test_nonfinite_input(void) {
    hf_planner_params_t pp;
    hf_planner_params_default(&pp);
    hf_flower_prior_t prior = {{1.0f, 0.0f, 0.15f}, 0.05f, 0.04f};
    hf_planner_t pl;
    hf_planner_init(&pl, &pp, &prior);
    static hf_planner_input_t in;
    memset(&in, 0, sizeof in);
    in.mode = HF_MODE_FLYING;
    in.t_s = 1.0f;
    in.nav_pos_m[0] = NAN;
    hf_planner_output_t out;
    hf_planner_update(&pl, &in, &out);
    CHECK(finite_cmd(&out.cmd));
    CHECK_EQ(out.cmd.request, HF_REQ_HOLD);
    in.n_tof = 1000u; /* more than the buffer: read only HF_PLANNER_MAX_TOF */
    in.nav_pos_m[0] = 0.0f;
    in.t_s = 1.5f;
    hf_planner_update(&pl, &in, &out);
    CHECK(finite_cmd(&out.cmd));
}

int main(void) {
    RUN_TEST(test_surface_steps);
    RUN_TEST(test_nonfinite_input);
    RUN_TEST(test_ramp_edge);
    RUN_TEST(test_lands_on_head_despite_prior_and_drift);
    RUN_TEST(test_drifting_estimate);
    RUN_TEST(test_edge_shift);
    RUN_TEST(test_no_flower_gives_up);
    return hf_test_finish();
}
