/* planner.c — the onboard high-level planner (planner.h). */
#include "hoverfly/planner.h"

#include <string.h>

#include "hoverfly/hf_math.h"

void hf_planner_params_default(hf_planner_params_t *p) {
    p->cruise_clearance_m = 0.05f;    /* the feet ~4 cm above the tallest obstacle */
    p->max_obstacle_height_m = 0.26f; /* environment assumption: the courses' tallest plant, 25 cm */
    p->land_from_m = 0.02f;           /* LAND from 2 cm above the rest height: down in ~0.4 s */
    p->descend_speed_ms = 0.15f;      /* a quick descent onto the head (the operator: 0.2) */
    p->disarm_height_m = 0.006f;      /* feet down: within 6 mm of the rest height, cut the drive */
    p->scan_speed_ms = 0.10f;         /* cross/refine lines: 3.3 mm between 30 Hz samples */
    p->search_speed_ms = 0.10f;       /* raster lines (15 cm/s measured worse: 94 % / 78 % vs 95 % / 81 %) */
    p->transit_speed_ms = 0.15f;      /* the commander's goto speed */
    p->climb_speed_ms = 0.10f;
    p->search_clearance_m = 0.08f;    /* 8 cm above the head top (was 12): in the draft nav errs less lower (course2 dev 13 -> 20 of 40) */
    p->search_sigmas = 2.0f;          /* +-10 cm for the 5 cm prior: the courses' uniform +-10 cm */
    p->search_min_half_m = 0.05f;
    p->line_spacing_radii = 1.6f;     /* every centre within 0.8 R of a line: chords >= 1.2 R */
    p->cross_margin_m = 0.035f;
    p->step_m = 0.012f;               /* 6x the ToF's 1-sigma at 0.15 m (1 mm + 0.5 %) */
    p->step_fraction = 0.4f;          /* 3.6 cm for a 9 cm head, 1.2 cm (step_m) for a 3 cm one */
    p->head_level_fraction = 0.4f;    /* 1.4 cm for the 3.5 cm prior: a 2.5 cm head's partial edge */
    p->min_reliability = 10.0f;
    p->min_chord_m = 0.01f;
    p->max_chord_radii = 3.5f;        /* 2 radii + the cone footprint at cruise, with margin */
    p->update_period_s = 0.5f;        /* 2 Hz */
    p->steer_gain = 0.8f;
    p->arrive_m = 0.003f;
    p->settle_tol_m = 0.02f;
    p->settle_s = 1.0f;
    p->move_timeout_s = 15.0f;
    p->estimate_timeout_s = 2.0f;
    p->mission_timeout_s = 110.0f;
    p->retries = 2.0f;
    p->along_lead_fraction = 0.0f;    /* re-measured with the stiffer hoverfly gains: nav -0.3 cm (std 1-1.5) at the first line (was 0.04: +4.4 cm) */
    p->ramp_window_s = 0.3f;          /* a small head's edge slides in over ~0.25 s */
    p->descent_lead_per_m = 0.015f;   /* re-measured, stiffer gains: +1.9 / +1.8 mm (std 2.4-3.6) over 0.15 / 0.10 m (was 0.033: +5.5 / +4.2 mm) */
    p->runup_m = 0.03f;              /* course 2 dev seeds 7/11/21/31: 114 -> 119 of 120; course 1 seeds 7/11: 60 -> 59 */
    p->edge_lag_s = 0.1f;             /* chord middles 0.4-0.7 cm (course 1) / 0.1-0.3 cm (course 2) along the way out (dev seeds) */
    p->drift_fraction = 0.0f;         /* the stiffer hoverfly gains: nav's error wanders (0.5-0.7 cm per line), no steady rate to extrapolate */
}

const char *hf_planner_phase_name(uint8_t phase) {
    static const char *const names[] = {"idle",    "takeoff",  "climb",   "transit", "search",
                                        "cross",   "refine",   "recross", "approach", "descend",
                                        "land",    "done",     "failed"};
    return phase < sizeof names / sizeof names[0] ? names[phase] : "?";
}

const char *hf_planner_failure_name(uint8_t failure) {
    static const char *const names[] = {"none", "head_not_found", "timeout", "estimate_invalid",
                                        "lost_head", "grounded"};
    return failure < sizeof names / sizeof names[0] ? names[failure] : "?";
}

/* ---- small helpers ------------------------------------------------------------------------ */
static float head_height(const hf_planner_t *s) { return s->prior.pos_m[2]; }

static void set_phase(hf_planner_t *s, uint8_t phase, float t_s) {
    s->phase = phase;
    s->t_phase_s = t_s;
    s->moving = false;
    s->settling = false;
}

static void cmd_base(hf_planner_output_t *out, uint8_t request) {
    memset(&out->cmd, 0, sizeof out->cmd);
    out->send = true;
    out->cmd.fresh = true;
    out->cmd.request = request;
}

static void cmd_rates(hf_planner_output_t *out, float vx, float vy, float vz) {
    cmd_base(out, HF_REQ_OPERATOR);
    out->cmd.rate[0] = vx;
    out->cmd.rate[1] = vy;
    out->cmd.rate[2] = vz;
}

static void cmd_goto(hf_planner_output_t *out, const float target_m[3], float yaw_rad) {
    cmd_base(out, HF_REQ_GOTO);
    for (int i = 0; i < 3; ++i) out->cmd.target_m[i] = target_m[i];
    out->cmd.target_yaw_rad = yaw_rad;
}

static bool in_air(uint8_t mode) { return mode == HF_MODE_TAKEOFF || mode == HF_MODE_FLYING; }

/* Nav position at time t from the previous and current updates (cubic Hermite on position and
 * velocity; outside the interval, constant velocity from the nearer end, at most 0.2 s). */
static void nav_at(const hf_planner_t *s, const hf_planner_input_t *in, float t, float xy[2]) {
    float t1 = in->t_s;
    if (!s->have_prev || t >= t1 || t1 - s->prev_t_s < 1e-3f) {
        float dt = hf_clampf(t - t1, -0.2f, 0.2f);
        for (int i = 0; i < 2; ++i) xy[i] = in->nav_pos_m[i] + in->nav_vel_ms[i] * dt;
        return;
    }
    float t0 = s->prev_t_s;
    if (t <= t0) {
        float dt = hf_clampf(t - t0, -0.2f, 0.0f);
        for (int i = 0; i < 2; ++i) xy[i] = s->prev_pos_m[i] + s->prev_vel_ms[i] * dt;
        return;
    }
    float h = t1 - t0, u = (t - t0) / h;
    float u2 = u * u, u3 = u2 * u;
    float h00 = 2.0f * u3 - 3.0f * u2 + 1.0f, h10 = u3 - 2.0f * u2 + u;
    float h01 = -2.0f * u3 + 3.0f * u2, h11 = u3 - u2;
    for (int i = 0; i < 2; ++i)
        xy[i] = h00 * s->prev_pos_m[i] + h10 * h * s->prev_vel_ms[i] + h01 * in->nav_pos_m[i] +
                h11 * h * in->nav_vel_ms[i];
}

/* The height-time integral at sample time t (inside the interval since the last update). */
static float ht_at(const hf_planner_t *s, float t) {
    float dt = s->have_prev ? hf_clampf(t - s->prev_t_s, 0.0f, 1.0f) : 0.0f;
    return s->ht_ms + s->prev_alt_z_m * dt;
}

/* ---- lines -------------------------------------------------------------------------------- */
/* A line from centre c (nav frame) along unit d, half-length half, run in direction d. */
static void line_start(hf_planner_t *s, uint8_t kind, const float c[2], const float d[2], float half) {
    hf_plan_line_t *l = &s->line;
    memset(l, 0, sizeof *l);
    l->kind = kind;
    for (int i = 0; i < 2; ++i) {
        l->dir[i] = d[i];
        l->start_m[i] = c[i] - d[i] * half;
    }
    l->length_m = 2.0f * half;
    l->max_progress_m = 2.0f * half;
    l->min_elev_m = s->elev_m;
    s->line_active = false; /* first fly to its start */
}

static float along(const float p[2], const float o[2], const float d[2]) {
    return (p[0] - o[0]) * d[0] + (p[1] - o[1]) * d[1];
}

/* A surface this far above the floor is the head: within head_level_fraction of the prior's head
 * height either way (plus 2 cm for the head's tilt and the +-1 cm of its height). A plant's top
 * or a leaf well above the head is not the head. */
static bool is_head_level(const hf_planner_t *s, float rel_m) {
    float h = head_height(s), f = s->p.head_level_fraction;
    return rel_m > f * h && rel_m < (2.0f - f) * h + 0.02f;
}

/* The surface below changed (a confirmed step, or a slide) at time t (the first sample on the new
 * surface), the range by jump_m: note where the head begins on this leg. A rise by about the
 * head's height is the head beginning whatever the level says: the level sums every step and
 * slide since the line began, and a partial one (a small head's edge is part step, part slide)
 * leaves it off by a centimetre -- 2 mm short of the threshold missed a 2.7 cm head. */
static void line_surface(hf_planner_t *s, const hf_planner_input_t *in, float t, float jump_m) {
    hf_plan_line_t *l = &s->line;
    if (!s->line_active || l->have_chord) return;
    if (s->elev_m < l->min_elev_m) l->min_elev_m = s->elev_m;
    float h = head_height(s), f = s->p.head_level_fraction;
    bool rise = -jump_m >= s->step_m && -jump_m < (2.0f - f) * h + 0.02f;
    bool head = is_head_level(s, s->elev_m - l->min_elev_m) || rise;
    if (head && (!l->in_head || rise)) {
        if (l->leg == 0 && !l->have_entry) {
            nav_at(s, in, t, l->entry_m);
            l->entry_at_ms = ht_at(s, t);
            l->have_entry = true;
        } else if (l->leg == 1 && !l->have_back_entry) {
            nav_at(s, in, t, l->back_entry_m);
            l->back_entry_at_ms = ht_at(s, t);
            l->have_back_entry = true;
            float dx = l->back_entry_m[0] - l->entry_m[0], dy = l->back_entry_m[1] - l->entry_m[1];
            float len = hf_sqrtf(dx * dx + dy * dy);
            l->chord_m = len;
            if (len >= s->p.min_chord_m && len <= s->p.max_chord_radii * s->prior.head_radius_m) {
                l->have_chord = true;
                s->chords++;
            }
        }
    }
    l->in_head = head;
}

/* ---- surface tracking --------------------------------------------------------------------- */
/* Recent ranges (a ring, the oldest overwritten) as integers, ms and 0.1 mm: the M0+ has no FPU,
 * and every comparison and sum of the ramp test below is then one instruction rather than a
 * soft-float call (in float it cost ~3 200 instructions per sample, 130 000 in the worst update).
 * k = 0 is the newest. */
static void ring_push(hf_planner_t *s, float t, float r) {
    s->ring_head = s->ring_head + 1u >= HF_PLANNER_RING ? 0u : s->ring_head + 1u;
    s->ring_t_ms[s->ring_head] = (int32_t)(hf_clampf(t, -1.0e6f, 1.0e6f) * 1000.0f);
    s->ring_r_dmm[s->ring_head] = (int32_t)(hf_clampf(r, 0.0f, 100.0f) * 10000.0f);
    if (s->ring_n < HF_PLANNER_RING) s->ring_n++;
}

static uint32_t ring_index(const hf_planner_t *s, uint32_t k) {
    return s->ring_head >= k ? s->ring_head - k : s->ring_head + HF_PLANNER_RING - k;
}

static int32_t iabs32(int32_t v) { return v < 0 ? -v : v; }

/* A small head's edge is not always a step: when the head and the floor lie within the sensor's
 * pulse width (~3 cm) their returns merge and the reading slides from one to the other over
 * ~0.25 s, a rate the step test takes for the robot's own motion, and the terrain following then
 * climbs it away. But with the height setpoint constant the robot hovers level (its altitude
 * wanders ~0.25 cm), so a range that was level for 0.4 s and then slides by more than the step
 * threshold within ramp_window_s is the surface changing: the same event as a step. The robot's
 * own response (the climb after the head's edge) follows an event, inside the quiet time after
 * it, and is never level before. */
static void ramp_test(hf_planner_t *s, const hf_planner_input_t *in, float t) {
    float w = s->p.ramp_window_s;
    if (w <= 0.0f || s->ring_n < HF_PLANNER_RING) return;
    /* the setpoint constant (and 0.5 s for the robot to follow it) and no event in the span */
    float t_first_s = t - w - 0.4f;
    if (s->sp_z_since_s > t_first_s - 0.5f || s->last_event_t_s > t_first_s) return;
    /* cheap first look (run per sample): a newest sample half a threshold off the one 11 samples
     * (~0.37 s) back, else nothing slid */
    int32_t thr = (int32_t)(s->step_m * 10000.0f);
    int32_t r_back = s->ring_r_dmm[ring_index(s, 11u)], moved = 0;
    for (uint32_t k = 0; k < 4u; ++k) {
        int32_t d = iabs32(s->ring_r_dmm[ring_index(s, k)] - r_back);
        if (d > moved) moved = d;
    }
    if (2 * moved < thr) return;
    /* windows (ms): before [t_first, t_before), mid [t_before, t_mid), now [t_mid, t] */
    int32_t t_now = s->ring_t_ms[s->ring_head];
    int32_t t_mid = t_now - (int32_t)(w * 1000.0f), t_before = t_mid - 150, t_first = t_before - 250;
    int32_t sum_b = 0, n_b = 0, sum_m = 0, n_m = 0, pair_hi = INT32_MIN, pair_lo = INT32_MAX;
    uint32_t n_now = 0;
    for (uint32_t k = 0; k < HF_PLANNER_RING; ++k) {
        uint32_t i = ring_index(s, k);
        int32_t tk = s->ring_t_ms[i], rk = s->ring_r_dmm[i];
        if (tk >= t_mid) {
            if (k > 0u) { /* a pair (two consecutive samples: one noisy sample is not a slide) */
                int32_t pair = rk + s->ring_r_dmm[ring_index(s, k - 1u)];
                if (pair > pair_hi) pair_hi = pair;
                if (pair < pair_lo) pair_lo = pair;
            }
            n_now++;
        } else if (tk >= t_before) {
            sum_m += rk;
            n_m++;
        } else if (tk >= t_first) {
            sum_b += rk;
            n_b++;
        } else {
            break;
        }
    }
    if (n_b < 3 || n_m < 3 || n_now < 2u) return;
    int32_t before = sum_b / n_b, mid = sum_m / n_m;
    if (2 * iabs32(before - mid) > thr) return; /* not level before: the robot moving */
    /* the extreme pair against the level (doubled: pairs are sums of two) */
    int32_t d_hi = pair_hi - 2 * mid, d_lo = pair_lo - 2 * mid;
    int32_t best2 = iabs32(d_hi) > iabs32(d_lo) ? d_hi : d_lo;
    int32_t max2 = 2 * (int32_t)(((2.0f - s->p.head_level_fraction) * head_height(s) + 0.02f) * 10000.0f);
    if (iabs32(best2) < 2 * thr || iabs32(best2) > max2) return;
    /* when it slid past half way: the first such sample (oldest first) */
    int32_t t_event = t_now;
    for (uint32_t k = n_now; k-- > 0u;) {
        uint32_t i = ring_index(s, k);
        int32_t d4 = 4 * (s->ring_r_dmm[i] - mid);
        if ((best2 < 0 && d4 < best2) || (best2 > 0 && d4 > best2)) {
            t_event = s->ring_t_ms[i];
            break;
        }
    }
    float best_m = (float)best2 * 0.5e-4f;
    s->elev_m -= best_m;
    s->ramps++;
    s->last_event_t_s = t;
    line_surface(s, in, (float)t_event * 0.001f, best_m);
}

/* The robot's own height changes smoothly (its vertical speed is continuous: thrust limits the
 * acceleration to a few m/s^2, a few mm of curvature between 30 Hz samples), so each sample is
 * predicted from the last one and the range's rate; a miss by more than step_m is a candidate
 * surface step, confirmed when the next sample continues from the new level (a lone outlier
 * returns to the old one). The rate is kept across a step: the robot does not change speed
 * because the surface below did. */
static void track_sample(hf_planner_t *s, const hf_planner_input_t *in, const hf_planner_range_t *m) {
    if (!hf_isfinitef(m->range_m) || !hf_isfinitef(m->t_s) || m->range_m <= 0.0f ||
        m->status < s->p.min_reliability)
        return;
    float r = m->range_m, t = m->t_s;
    ring_push(s, t, r);
    if (!s->have_range) {
        s->have_range = true;
        s->last_range_m = r;
        s->last_range_t_s = t;
        s->range_rate_ms = 0.0f;
        return;
    }
    float step = s->step_m;
    float dt = hf_clampf(t - s->last_range_t_s, 0.0f, 0.5f);
    float pred_old = s->last_range_m + s->range_rate_ms * dt;
    if (s->step_pending) {
        float dtp = hf_clampf(t - s->pending_t_s, 0.0f, 0.5f);
        float pred_new = s->pending_range_m + s->range_rate_ms * dtp;
        float to_new = r - pred_new, to_old = r - pred_old;
        if (to_new < 0.0f) to_new = -to_new;
        if (to_old < 0.0f) to_old = -to_old;
        if (to_new < step) { /* confirmed: the surface moved by minus the jump */
            s->elev_m -= s->pending_jump_m;
            s->steps++;
            s->step_pending = false;
            s->last_event_t_s = s->pending_t_s;
            line_surface(s, in, s->pending_t_s, s->pending_jump_m);
            s->last_range_m = r;
            s->last_range_t_s = t;
            return;
        }
        s->step_pending = false;
        float level = r - s->pending_range_m;
        if (level < 0.0f) level = -level;
        if (to_old >= step && level < 0.5f * step) {
            /* neither level predicts it, but it stays at the pending sample's: the rate was wrong
             * (after flying over leaves, or a hard stop), not the surface; without this a wrong
             * rate makes every later sample a "step". Rate from the two, no step. */
            if (dtp > 1e-3f) s->range_rate_ms = hf_clampf((r - s->pending_range_m) / dtp, -1.0f, 1.0f);
            s->last_range_m = r;
            s->last_range_t_s = t;
            return;
        }
        if (to_old >= step) { /* another jump: take the pending one as real, look at this afresh */
            s->elev_m -= s->pending_jump_m;
            s->steps++;
            s->last_event_t_s = s->pending_t_s;
            line_surface(s, in, s->pending_t_s, s->pending_jump_m);
            s->last_range_m = s->pending_range_m;
            s->last_range_t_s = s->pending_t_s;
            dt = hf_clampf(t - s->last_range_t_s, 0.0f, 0.5f);
            pred_old = s->last_range_m + s->range_rate_ms * dt;
        } /* else: a lone outlier, dropped */
    }
    float jump = r - pred_old;
    if (jump > step || jump < -step) {
        s->step_pending = true;
        s->pending_range_m = r;
        s->pending_jump_m = jump;
        s->pending_t_s = t;
        return;
    }
    /* smooth: the robot moved, not the surface; follow the rate (low-passed: ToF noise / dt) */
    if (dt > 1e-3f) {
        float rate = (r - s->last_range_m) / dt;
        s->range_rate_ms += 0.5f * (rate - s->range_rate_ms);
        s->range_rate_ms = hf_clampf(s->range_rate_ms, -1.0f, 1.0f);
    }
    s->last_range_m = r;
    s->last_range_t_s = t;
    ramp_test(s, in, t);
}

static bool head_below(const hf_planner_t *s) { return is_head_level(s, s->elev_m - s->floor_elev_m); }

/* Before landing: something at least head_level_fraction of the head's height above the last
 * line's floor is below (no upper bound, unlike is_head_level: over the predicted centre inside
 * the clearing nothing else stands, and the summed level runs high after the approach's steps --
 * 8.6 cm over a 2.7 cm head seen -- which rejected landings 1-2 cm from the centre). */
static bool landing_on_head(const hf_planner_t *s) {
    return s->elev_m - s->floor_elev_m > s->p.head_level_fraction * head_height(s);
}

/* ---- steering ----------------------------------------------------------------------------- */
/* Move the setpoint toward target with operator rates (re-sent each update: the link watchdog
 * never freezes it for longer than a tick), the last few millimetres with a short goto. Returns
 * true once the setpoint is there and the estimate has settled near it. */
static bool steer(hf_planner_t *s, const hf_planner_input_t *in, const float target[3], float speed,
                  hf_planner_output_t *out) {
    if (!s->moving) {
        s->moving = true;
        s->settling = false;
        s->t_move_s = in->t_s;
    }
    float d[3], dist2 = 0.0f;
    for (int i = 0; i < 3; ++i) {
        d[i] = target[i] - in->sp_pos_m[i];
        dist2 += d[i] * d[i];
    }
    float dist = hf_sqrtf(dist2);
    if (dist > s->p.arrive_m && !s->settling) {
        if (dist < 0.02f) {
            cmd_goto(out, target, in->nav_yaw_rad);
            s->settling = true; /* a 2 cm goto ends within 0.15 s */
            s->t_settle_s = in->t_s;
            return false;
        }
        float v = s->p.steer_gain * dist / s->p.update_period_s;
        if (v > speed) v = speed;
        float k = v / dist;
        cmd_rates(out, d[0] * k, d[1] * k, d[2] * k);
        return false;
    }
    if (!s->settling) {
        s->settling = true;
        s->t_settle_s = in->t_s;
        cmd_base(out, HF_REQ_HOLD);
        return false;
    }
    cmd_base(out, HF_REQ_NONE); /* heartbeat */
    float ex = in->nav_pos_m[0] - target[0], ey = in->nav_pos_m[1] - target[1];
    bool near = ex * ex + ey * ey < s->p.settle_tol_m * s->p.settle_tol_m;
    float since = in->t_s - s->t_settle_s;
    if ((near && since >= s->p.update_period_s) || since >= s->p.settle_s ||
        in->t_s - s->t_move_s > s->p.move_timeout_s) {
        s->moving = false;
        s->settling = false;
        return true;
    }
    return false;
}

/* ---- the search plan ---------------------------------------------------------------------- */
/* Where a line along u may go at most toward the near edge (u relative to the prior, negative):
 * the region's near edge + 1 cm. Whatever is on the way in (plants beside the path) lies behind
 * it, so the lines along u are flown from the far side toward it and turn back at the latest
 * there (the lateral estimate has drifted by then: every centimetre kept from it counts). */
static float near_limit_u(const hf_planner_t *s) { return s->lead_m - s->search_half_m - 0.01f; }

static float rel_along(const hf_planner_t *s, const float p[2], const float axis[2]);

/* The distance along the current line (from its start) to the near limit, for lines along -u. */
static void line_set_near_limit(hf_planner_t *s) {
    hf_plan_line_t *l = &s->line;
    float start_u = rel_along(s, l->start_m, s->axis_u);
    float to_limit = start_u - near_limit_u(s);
    l->max_progress_m = to_limit < l->max_progress_m ? to_limit : l->max_progress_m;
}

/* Raster line k at offsets (in line spacings) 0, +1, -1, +2, -2 ... (odd count) or +0.5, -0.5,
 * +1.5, -1.5 ... (even count): the middle first. Every line is flown along -u, from the far
 * edge of the region toward the way in, and ends where the far rim of any head it could cross
 * has been passed (a centre at u >= -(search_half - R) within half a spacing of the line has its
 * far rim at u >= -(search_half - R) + sqrt(R^2 - (spacing/2)^2)), 1 cm further; with the head
 * found, it goes on past it to the near limit at most. */
/* Lines in this pass: a re-search (the pass found nothing) flies the other parity, its lines
 * half a spacing from the last pass's, over the same region: what the drifting estimate put
 * between two lines, or at the edge of one, lies on a line now. */
static int32_t pass_lines(const hf_planner_t *s) { return s->raster_lines + (int32_t)(s->raster_pass % 2u); }

static void raster_line(hf_planner_t *s) {
    int32_t k = s->raster_index, n = pass_lines(s);
    float m = (n % 2 == 1) ? (float)((k + 1) / 2) : (float)(k / 2) + 0.5f;
    bool plus = (n % 2 == 1) ? (k % 2 == 1) : (k % 2 == 0);
    float off = (plus ? m : -m) * s->line_spacing_m;
    float r = s->prior.head_radius_m, hs = 0.5f * s->line_spacing_m;
    float half_chord = r * r > hs * hs ? hf_sqrtf(r * r - hs * hs) : 0.0f;
    float u_end = s->lead_m - (s->search_half_m - r) + half_chord - 0.01f;
    float c[2], d[2];
    for (int i = 0; i < 2; ++i) {
        c[i] = s->prior.pos_m[i] + s->axis_w[i] * off + s->axis_u[i] * s->lead_m;
        d[i] = -s->axis_u[i];
    }
    line_start(s, HF_PLAN_SEARCH, c, d, s->search_half_m);
    /* a run-up beyond the far edge: a small head's edge is a slide that the ramp test sees only
     * after 0.4 s of level range at speed, so a head near the far edge needs the line to be
     * under way before its rim */
    for (int i = 0; i < 2; ++i) s->line.start_m[i] -= d[i] * s->p.runup_m;
    s->line.length_m = s->lead_m + s->search_half_m - u_end + s->p.runup_m;
    s->line.max_progress_m += s->p.runup_m;
    line_set_near_limit(s);
}

/* Cross/refine lines: from just off the head's rim (the cone reads the head from ~1 cm outside
 * it) to just off the other side, no further: the flower's clearing may be small. */
static float chord_half(const hf_planner_t *s) {
    return s->prior.head_radius_m + s->p.cross_margin_m;
}

static void next_raster_or_fail(hf_planner_t *s, float t) {
    s->raster_index++;
    if (s->raster_index >= pass_lines(s)) {
        if (s->retries_left > 0) {
            s->retries_left--;
            s->raster_index = 0;
            s->raster_pass++;
        } else {
            s->failure = HF_PLAN_FAIL_NOT_FOUND;
            set_phase(s, HF_PLAN_FAILED, t);
            return;
        }
    }
    raster_line(s);
    set_phase(s, HF_PLAN_SEARCH, t);
}

/* Run the current line: fly to its start, then out along it at scan speed until its end, or
 * until 2 head radii + margin past where the head began; then back until the head begins again
 * (the chord's far end) or the line's start. Returns true when the line is over. */
static bool run_line(hf_planner_t *s, const hf_planner_input_t *in, hf_planner_output_t *out) {
    hf_plan_line_t *l = &s->line;
    /* the raster looks for the head: fast; the cross/refine lines measure it: slow */
    float v = l->kind == HF_PLAN_SEARCH ? s->p.search_speed_ms : s->p.scan_speed_ms;
    if (!s->line_active) {
        /* to the start at the height it is at (cruise on the way in: over the obstacles), then
         * down (or up) to the search height there */
        if (!l->at_start) {
            if (!s->moving) s->target_m[2] = in->sp_pos_m[2];
            float tgt[3] = {l->start_m[0], l->start_m[1], s->target_m[2]};
            if (steer(s, in, tgt, s->p.transit_speed_ms, out)) l->at_start = true;
            return false;
        }
        float tgt[3] = {l->start_m[0], l->start_m[1], s->search_z_m};
        if (steer(s, in, tgt, s->p.climb_speed_ms, out)) {
            if (head_below(s) && !l->extended) {
                /* the line starts on the head (it lies at the region's edge): start it further
                 * back, where the floor is, so the head has an entry on the way out */
                float back = 2.0f * s->prior.head_radius_m + s->p.cross_margin_m;
                for (int i = 0; i < 2; ++i) l->start_m[i] -= l->dir[i] * back;
                l->length_m += back;
                l->max_progress_m += back;
                l->extended = true;
                l->at_start = false;
                return false;
            }
            s->line_active = true;
            l->leg = 0;
            l->min_elev_m = s->elev_m;
            l->in_head = false;
            l->have_entry = l->have_back_entry = l->have_chord = false;
            cmd_rates(out, l->dir[0] * v, l->dir[1] * v, 0.0f);
        }
        return false;
    }
    float sp[2] = {in->sp_pos_m[0], in->sp_pos_m[1]};
    float progress = along(sp, l->start_m, l->dir);
    if (l->leg == 0) {
        bool past = l->have_entry &&
                    progress >= along(l->entry_m, l->start_m, l->dir) + 2.0f * s->prior.head_radius_m + 0.02f;
        if ((!l->have_entry && progress >= l->length_m) ||
            (l->have_entry && (past || progress >= l->max_progress_m))) {
            if (!l->have_entry) { /* nothing on this line */
                cmd_base(out, HF_REQ_HOLD);
                s->line_active = false;
                s->floor_elev_m = l->min_elev_m;
                return true;
            }
            /* stop, and let the height settle before coming back: just off the head the terrain
             * following is still moving the robot down, and a back entry read while the range's
             * rate changes comes as a ramp, not a step */
            if (!l->turning) {
                l->turning = true;
                l->turn_t_s = in->t_s;
                cmd_base(out, HF_REQ_HOLD);
                return false;
            }
            float waited = in->t_s - l->turn_t_s;
            float zdot = in->alt_zdot_ms < 0.0f ? -in->alt_zdot_ms : in->alt_zdot_ms;
            /* settle_s (1 s: 2 updates), up to twice that while the height still moves */
            if (waited < s->p.settle_s || (zdot > 0.02f && waited < 2.0f * s->p.settle_s)) {
                cmd_base(out, HF_REQ_NONE);
                return false;
            }
            /* the turn is 2 R + 2 cm past the entry (or at the near limit): off the head, over
             * the floor. Take what is below as the floor again: the robot's quick drop after
             * leaving the head (the terrain following re-anchoring) can pass for a surface
             * step up, and a tracker that thinks it is on the head sees no back entry. */
            l->leg = 1;
            if (past) l->min_elev_m = s->elev_m;
            l->in_head = is_head_level(s, s->elev_m - l->min_elev_m);
            cmd_rates(out, -l->dir[0] * v, -l->dir[1] * v, 0.0f);
            return false;
        }
        cmd_rates(out, l->dir[0] * v, l->dir[1] * v, 0.0f);
        return false;
    }
    /* back: until the head begins again (+ a sample period), or back before the entry point */
    bool back_before_entry = progress < along(l->entry_m, l->start_m, l->dir) - s->p.cross_margin_m;
    if (l->have_back_entry || back_before_entry || progress <= 0.0f) {
        cmd_base(out, HF_REQ_HOLD);
        s->line_active = false;
        s->floor_elev_m = l->min_elev_m;
        return true;
    }
    cmd_rates(out, -l->dir[0] * v, -l->dir[1] * v, 0.0f);
    return false;
}

static void chord_middle(const hf_plan_line_t *l, float mid[2]) {
    mid[0] = 0.5f * (l->entry_m[0] + l->back_entry_m[0]);
    mid[1] = 0.5f * (l->entry_m[1] + l->back_entry_m[1]);
}

/* ---- the head estimate: fixes along u and w, drift per height-time ------------------------ */
static float rel_along(const hf_planner_t *s, const float p[2], const float axis[2]) {
    return (p[0] - s->prior.pos_m[0]) * axis[0] + (p[1] - s->prior.pos_m[1]) * axis[1];
}

static void add_fix(hf_plan_fix_t fix[2], uint8_t *n, float *drift, float coord, float at) {
    hf_plan_fix_t f = {coord, at};
    if (*n == 0u) fix[0] = f;
    fix[1] = f;
    if (*n < 2u) (*n)++;
    float da = fix[1].at_ms - fix[0].at_ms;
    if (*n >= 2u && da > 0.3f) /* 0.3 m s: ~1 s at cruise, enough to see a mm/s drift */
        *drift = hf_clampf((fix[1].coord_m - fix[0].coord_m) / da, -0.05f, 0.05f);
}

/* Where the chord's middle lies ahead of the head centre along the way out (measured on the
 * twin, docs/planner.md): crossing onto the head the height under the flow sensor drops from the
 * search height zs to zs - h before the altitude filter re-anchors, so for a moment nav scales the
 * flow by zs / (zs - h) (runs ahead), and stepping off by (zs - h) / zs (lags); the two do not
 * cancel, and the out leg's pair lies between the chord's two ends: its middle is off by
 * edge_lag_s x speed x (zs / (zs - h) + (zs - h) / zs - 2) along the way out (0.6 cm for course
 * 1's 9 cm heads from 17 cm, 0.13 cm for course 2's 3.5 cm from 11.5 cm). */
static float edge_shift_m(const hf_planner_t *s, float speed_ms) {
    float zs = s->search_z_m, h = head_height(s), c = zs - h;
    if (c < 0.01f || h <= 0.0f) return 0.0f;
    float g = zs / c + c / zs - 2.0f;
    return hf_clampf(s->p.edge_lag_s * speed_ms * g, 0.0f, 0.02f);
}

/* The chord of the line just flown fixes the head along the line's axis. */
static void take_fix(hf_planner_t *s) {
    const hf_plan_line_t *l = &s->line;
    float mid[2];
    chord_middle(l, mid);
    float b = edge_shift_m(s, l->kind == HF_PLAN_SEARCH ? s->p.search_speed_ms : s->p.scan_speed_ms);
    mid[0] -= b * l->dir[0];
    mid[1] -= b * l->dir[1];
    float at = 0.5f * (l->entry_at_ms + l->back_entry_at_ms);
    if (l->kind == HF_PLAN_CROSS || l->kind == HF_PLAN_RECROSS) {
        add_fix(s->fix_w, &s->n_fix_w, &s->drift_w, rel_along(s, mid, s->axis_w), at);
    } else {
        add_fix(s->fix_u, &s->n_fix_u, &s->drift_u, rel_along(s, mid, s->axis_u), at);
        if (s->n_fix_w == 0u) s->w_guess_m = rel_along(s, mid, s->axis_w);
    }
}

/* The head centre predicted now (nav frame) from the latest fixes and the drift rates. */
static void predict_head(hf_planner_t *s) {
    if (s->n_fix_u == 0u) return;
    float k = s->p.drift_fraction;
    float u = s->fix_u[1].coord_m + k * s->drift_u * (s->ht_ms - s->fix_u[1].at_ms);
    float w = s->n_fix_w ? s->fix_w[1].coord_m + k * s->drift_w * (s->ht_ms - s->fix_w[1].at_ms) : s->w_guess_m;
    for (int i = 0; i < 2; ++i) s->head_m[i] = s->prior.pos_m[i] + u * s->axis_u[i] + w * s->axis_w[i];
}

static void head_line(hf_planner_t *s, uint8_t kind) {
    predict_head(s);
    if (kind == HF_PLAN_CROSS || kind == HF_PLAN_RECROSS) {
        line_start(s, kind, s->head_m, s->axis_w, chord_half(s));
        return;
    }
    float d[2] = {-s->axis_u[0], -s->axis_u[1]}; /* from the far side, as the raster */
    line_start(s, kind, s->head_m, d, chord_half(s));
    line_set_near_limit(s);
}

/* Shift everything stored in the nav frame (the flight software resets the lateral origin to
 * the robot's position at each take-off); fixes are relative to the prior and move with it. */
static void shift_frame(hf_planner_t *s, float dx, float dy) {
    s->prior.pos_m[0] -= dx;
    s->prior.pos_m[1] -= dy;
    s->head_m[0] -= dx;
    s->head_m[1] -= dy;
}

static void start_takeoff(hf_planner_t *s, const hf_planner_input_t *in, hf_planner_output_t *out) {
    cmd_base(out, HF_REQ_TAKEOFF);
    if (s->takeoffs > 0u) shift_frame(s, in->nav_pos_m[0], in->nav_pos_m[1]);
    s->takeoffs++;
    set_phase(s, HF_PLAN_TAKEOFF, in->t_s);
}

/* ---- API ---------------------------------------------------------------------------------- */
void hf_planner_init(hf_planner_t *s, const hf_planner_params_t *p, const hf_flower_prior_t *prior) {
    memset(s, 0, sizeof *s);
    s->p = *p;
    s->prior = *prior;
    float r = prior->head_radius_m > 0.005f ? prior->head_radius_m : 0.005f;
    s->prior.head_radius_m = r;
    float sig = prior->sigma_m > 0.0f ? prior->sigma_m : 0.0f;
    float top = prior->pos_m[2] > p->max_obstacle_height_m ? prior->pos_m[2] : p->max_obstacle_height_m;
    s->cruise_m = top + p->cruise_clearance_m;
    /* lower over the search region (assumed clear: the flower's clearing): the head fills the
     * cone from closer, and the lateral drift, proportional to the height, is smaller */
    s->search_z_m = prior->pos_m[2] + p->search_clearance_m;
    if (s->search_z_m > s->cruise_m) s->search_z_m = s->cruise_m;
    s->search_half_m = p->search_sigmas * sig + r;
    if (s->search_half_m < p->search_min_half_m) s->search_half_m = p->search_min_half_m;
    s->line_spacing_m = p->line_spacing_radii * r;
    s->step_m = p->step_fraction * prior->pos_m[2];
    if (s->step_m < p->step_m) s->step_m = p->step_m;
    /* as few lines as put every centre within search_half - r of the prior (the courses' +-10
     * cm) within half a spacing of one: 4 at 1.6 R spacing for R 4 cm */
    float cover = 2.0f * (s->search_half_m - r) / s->line_spacing_m;
    s->raster_lines = (int32_t)cover;
    if ((float)s->raster_lines < cover - 1e-3f) s->raster_lines++;
    if (s->raster_lines < 1) s->raster_lines = 1;
    s->retries_left = (int32_t)p->retries;
    s->axis_u[0] = 1.0f;
    s->axis_w[1] = 1.0f;
    s->phase = HF_PLAN_IDLE;
}

void hf_planner_update(hf_planner_t *s, const hf_planner_input_t *in, hf_planner_output_t *out) {
    memset(out, 0, sizeof *out);
    cmd_base(out, HF_REQ_NONE); /* by default a heartbeat */
    bool finite = hf_isfinitef(in->t_s);
    for (int i = 0; i < 3; ++i)
        finite = finite && hf_isfinitef(in->nav_pos_m[i]) && hf_isfinitef(in->nav_vel_ms[i]) &&
                 hf_isfinitef(in->sp_pos_m[i]);
    s->updates++;
    if (!finite) { /* hold where the setpoint is; never pass a NaN on */
        if (in->mode == HF_MODE_FLYING) cmd_base(out, HF_REQ_HOLD);
        out->phase = s->phase;
        return;
    }
    if (!s->started) {
        s->started = true;
        s->t_start_s = in->t_s;
    }

    /* since when the height setpoint is constant (the ramp test looks only then) */
    float dz_sp = in->sp_pos_m[2] - s->sp_z_m;
    if (dz_sp > 0.001f || dz_sp < -0.001f || !in_air(in->mode)) {
        s->sp_z_m = in->sp_pos_m[2];
        s->sp_z_since_s = in->t_s;
    }
    uint32_t n = in->n_tof < HF_PLANNER_MAX_TOF ? in->n_tof : HF_PLANNER_MAX_TOF;
    for (uint32_t k = 0; k < n; ++k) track_sample(s, in, &in->tof[k]);

    float t = in->t_s;
    s->invalid_s = in->alt_valid ? 0.0f : s->invalid_s + s->p.update_period_s;
    bool flying = in->mode == HF_MODE_FLYING;
    uint8_t ph = s->phase;
    if (ph != HF_PLAN_DONE && ph != HF_PLAN_FAILED && ph != HF_PLAN_LAND) {
        if (t - s->t_start_s > s->p.mission_timeout_s) {
            s->failure = HF_PLAN_FAIL_TIMEOUT;
            set_phase(s, HF_PLAN_FAILED, t);
        } else if (s->invalid_s > s->p.estimate_timeout_s) {
            s->failure = HF_PLAN_FAIL_ESTIMATE;
            set_phase(s, HF_PLAN_FAILED, t);
        } else if (ph > HF_PLAN_TAKEOFF && !in_air(in->mode)) {
            s->failure = HF_PLAN_FAIL_GROUNDED;
            set_phase(s, HF_PLAN_FAILED, t);
        }
    }

    switch (s->phase) {
    case HF_PLAN_IDLE:
        /* on the pad: wait for the height estimate at rest (the gear height the commander takes as
         * its ground height at the take-off request), then go */
        if ((in->mode == HF_MODE_DISARMED || in->mode == HF_MODE_LANDED) &&
            ((in->alt_valid && in->alt_z_m > 0.003f) || t - s->t_start_s > 3.0f)) {
            s->ground_z_m = hf_clampf(in->alt_z_m, 0.0f, 0.1f);
            start_takeoff(s, in, out);
        }
        break;
    case HF_PLAN_TAKEOFF:
        if (flying) {
            set_phase(s, HF_PLAN_CLIMB, t);
        } else if (!in_air(in->mode) && t - s->t_phase_s > 1.0f) { /* the commander aborted */
            s->failure = HF_PLAN_FAIL_GROUNDED;
            set_phase(s, HF_PLAN_FAILED, t);
        }
        break;
    case HF_PLAN_CLIMB: {
        if (!flying) break;
        if (!s->moving) { /* hold x, y where the setpoint is */
            s->target_m[0] = in->sp_pos_m[0];
            s->target_m[1] = in->sp_pos_m[1];
            s->target_m[2] = s->cruise_m;
        }
        if (steer(s, in, s->target_m, s->p.climb_speed_ms, out)) {
            if (s->have_head) { /* a re-take-off after landing beside the head: look again there */
                head_line(s, HF_PLAN_RECROSS);
                set_phase(s, HF_PLAN_RECROSS, t);
            } else {
                set_phase(s, HF_PLAN_TRANSIT, t);
            }
        }
        break;
    }
    case HF_PLAN_TRANSIT: {
        /* the raster frame: u along the way in, w across */
        float dx = s->prior.pos_m[0] - in->nav_pos_m[0], dy = s->prior.pos_m[1] - in->nav_pos_m[1];
        float dn = hf_sqrtf(dx * dx + dy * dy);
        if (dn > 0.01f) {
            s->axis_u[0] = dx / dn;
            s->axis_u[1] = dy / dn;
        }
        s->axis_w[0] = -s->axis_u[1];
        s->axis_w[1] = s->axis_u[0];
        /* nav runs ahead of the truth along the way in (measured, docs/planner.md): where the
         * prior's region is, nav reads this much further; the raster is shifted by it */
        s->lead_m = hf_clampf(s->p.along_lead_fraction * dn, 0.0f, 0.1f);
        s->raster_index = 0;
        raster_line(s);
        set_phase(s, HF_PLAN_SEARCH, t);
        (void)run_line(s, in, out);
        break;
    }
    case HF_PLAN_SEARCH:
        if (run_line(s, in, out)) {
            if (s->line.have_chord) {
                take_fix(s);
                head_line(s, HF_PLAN_CROSS);
                set_phase(s, HF_PLAN_CROSS, t);
            } else {
                next_raster_or_fail(s, t);
            }
        }
        break;
    case HF_PLAN_CROSS:
        if (run_line(s, in, out)) {
            if (s->line.have_chord) {
                take_fix(s);
                s->have_head = true;
                head_line(s, HF_PLAN_REFINE);
                set_phase(s, HF_PLAN_REFINE, t);
            } else if (s->retries_left > 0) {
                s->retries_left--;
                head_line(s, HF_PLAN_CROSS);
            } else {
                next_raster_or_fail(s, t);
            }
        }
        break;
    case HF_PLAN_REFINE:
        if (run_line(s, in, out)) {
            if (s->line.have_chord) take_fix(s);
            head_line(s, HF_PLAN_RECROSS);
            set_phase(s, HF_PLAN_RECROSS, t);
        }
        break;
    case HF_PLAN_RECROSS:
        if (run_line(s, in, out)) {
            if (s->line.have_chord) take_fix(s);
            set_phase(s, HF_PLAN_APPROACH, t);
        }
        break;
    case HF_PLAN_APPROACH: {
        /* over the predicted centre at the height it is at; no check here: from cruise height the
         * head may fill less than 30 % of the cone; it is checked at approach height */
        predict_head(s);
        float tgt[3] = {s->head_m[0], s->head_m[1], s->cruise_m};
        if (!s->moving) s->target_m[2] = in->sp_pos_m[2];
        tgt[2] = s->target_m[2];
        if (steer(s, in, tgt, s->p.transit_speed_ms, out)) {
            set_phase(s, HF_PLAN_DESCEND, t);
            s->descend_top_m = in->sp_pos_m[2];
        }
        break;
    }
    case HF_PLAN_DESCEND: {
        /* quickly down over the predicted centre (the flow sensor is defocused close to the
         * florets: no hovering there), to land_from_m above the ground height */
        predict_head(s);
        float z_end = s->ground_z_m + s->p.land_from_m;
        /* nav runs ahead along the way in while the robot descends (measured, docs/planner.md):
         * aim that much further in nav, growing as it goes down, so the feet meet the centre */
        float down = hf_clampf(s->descend_top_m - in->sp_pos_m[2], 0.0f, 0.5f);
        float lead = s->p.descent_lead_per_m * down;
        float dx = s->head_m[0] + s->axis_u[0] * lead - in->sp_pos_m[0];
        float dy = s->head_m[1] + s->axis_u[1] * lead - in->sp_pos_m[1];
        float k = s->p.steer_gain / s->p.update_period_s;
        if (in->sp_pos_m[2] > z_end + 0.002f) {
            float dz = z_end - in->sp_pos_m[2];
            float vz = s->p.descend_speed_ms;
            if (-dz < vz * s->p.update_period_s) vz = -dz / s->p.update_period_s;
            cmd_rates(out, dx * k, dy * k, -vz);
            break;
        }
        if (landing_on_head(s)) { /* the head is under the feet: land, cut the drive at touchdown */
            cmd_base(out, HF_REQ_LAND);
            set_phase(s, HF_PLAN_LAND, t);
        } else if (s->retries_left > 0) {
            s->retries_left--;
            s->target_m[0] = in->sp_pos_m[0];
            s->target_m[1] = in->sp_pos_m[1];
            /* back up to the search height (the clearing is free up to it; at cruise the drift is
             * 2.5x and the climb twice as long), then cross again around the estimate */
            s->target_m[2] = s->search_z_m;
            set_phase(s, HF_PLAN_CLIMB, t);
            s->moving = true;
            s->t_move_s = t;
        } else {
            s->failure = HF_PLAN_FAIL_LOST_HEAD;
            set_phase(s, HF_PLAN_FAILED, t);
        }
        break;
    }
    case HF_PLAN_LAND:
        if (in->mode == HF_MODE_LANDING || in->mode == HF_MODE_FLYING) {
            /* the operator's kill switch: once the feet are down, cut the drive so the robot does
             * not skate on the head while the commander's touchdown detector waits */
            float above = in->alt_z_m - s->ground_z_m;
            if (above < s->p.disarm_height_m || (t - s->t_phase_s > 1.2f && above < 2.0f * s->p.land_from_m)) {
                cmd_base(out, HF_REQ_DISARM);
                s->disarmed = true;
            } else if (in->mode == HF_MODE_FLYING) {
                cmd_base(out, HF_REQ_LAND);
            }
        } else if (in->mode == HF_MODE_LANDED || in->mode == HF_MODE_DISARMED) {
            if (landing_on_head(s)) {
                set_phase(s, HF_PLAN_DONE, t);
            } else if (s->retries_left > 0 && t - s->t_start_s < s->p.mission_timeout_s) {
                s->retries_left--;
                start_takeoff(s, in, out); /* down beside the head: up and look again */
            } else {
                s->failure = HF_PLAN_FAIL_LOST_HEAD;
                set_phase(s, HF_PLAN_FAILED, t);
            }
        }
        break;
    case HF_PLAN_FAILED:
        if (in_air(in->mode)) cmd_base(out, HF_REQ_LAND);
        break;
    default: break;
    }

    if (s->have_prev && in_air(in->mode)) {
        float dt = hf_clampf(in->t_s - s->prev_t_s, 0.0f, 1.0f);
        s->ht_ms += 0.5f * (s->prev_alt_z_m + in->alt_z_m) * dt;
    }
    s->prev_alt_z_m = hf_isfinitef(in->alt_z_m) ? hf_clampf(in->alt_z_m, 0.0f, 3.0f) : s->prev_alt_z_m;
    s->have_prev = true;
    s->prev_t_s = in->t_s;
    for (int i = 0; i < 2; ++i) {
        s->prev_pos_m[i] = in->nav_pos_m[i];
        s->prev_vel_ms[i] = in->nav_vel_ms[i];
    }
    out->phase = s->phase;
    out->done = (s->phase == HF_PLAN_DONE || s->phase == HF_PLAN_FAILED) && !in_air(in->mode) &&
                in->mode != HF_MODE_LANDING;
}
