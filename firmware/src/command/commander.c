/* commander.c — arming state machine, setpoints, trajectories, operator increments (commander.h). */
#include "hoverfly/commander.h"

#include <string.h>

#include "hoverfly/hf_math.h"

HF_COLD void hf_commander_params_default(hf_commander_params_t *p) {
    p->takeoff_height_m = 0.05f;  /* the paper's 5 cm hover */
    p->takeoff_s = 1.0f;
    p->lateral_engage_m = 0.003f; /* 3 mm off the gear: engage early, a mismatched robot tips fast */
    p->liftoff_m = 0.002f;        /* twice the ToF noise: a real rise, not a noisy reading */
    p->takeoff_abort_s = 3.0f;
    p->takeoff_tolerance_m = 0.01f;
    p->land_speed_ms = 0.05f;
    p->land_detect_m = 0.005f;
    p->land_detect_speed_ms = 0.03f;
    p->land_detect_s = 0.25f;
    p->goto_speed_ms = 0.15f;
    p->ramp_s = 1.0f;
    p->max_rate_ms = 0.3f;
    p->max_yaw_rate_rads = 3.0f;
    p->link_hold_s = 0.5f;
    p->link_land_s = 3.0f;
    p->min_height_m = 0.01f;
    p->max_height_m = 1.5f;
}

void hf_min_jerk(float u, float *s, float *ds, float *dds) {
    u = hf_clampf(u, 0.0f, 1.0f);
    float u2 = u * u, v = 1.0f - u;
    *s = u2 * u * (10.0f - 15.0f * u + 6.0f * u2);
    *ds = 30.0f * u2 * v * v;
    *dds = 60.0f * u * v * (1.0f - 2.0f * u);
}

static void sp_hold_at(hf_setpoint_t *sp, const float pos[3], float yaw) {
    const float p0 = pos[0], p1 = pos[1], p2 = pos[2]; /* pos may alias sp->pos_m */
    memset(sp, 0, sizeof(*sp));
    sp->pos_m[0] = p0;
    sp->pos_m[1] = p1;
    sp->pos_m[2] = p2;
    sp->yaw_rad = yaw;
}

HF_COLD void hf_commander_init(hf_commander_t *s, const hf_commander_params_t *p) {
    memset(s, 0, sizeof(*s));
    s->p = *p;
    s->mode = HF_MODE_DISARMED;
    s->activity = HF_REQ_HOLD;
}

void hf_commander_disarm(hf_commander_t *s) {
    s->mode = HF_MODE_DISARMED;
    s->lateral_engaged = false;
    s->airborne = false;
    s->activity = HF_REQ_HOLD;
    memset(s->operator_rate, 0, sizeof(s->operator_rate));
}

bool hf_commander_on_ground(const hf_commander_t *s) {
    return s->mode == HF_MODE_DISARMED || s->mode == HF_MODE_LANDED ||
           (s->mode == HF_MODE_TAKEOFF && !s->airborne);
}

HF_COLD __attribute__((noinline)) static void start_activity(hf_commander_t *s, uint8_t activity) {
    s->activity = activity;
    s->t_activity_s = 0.0f;
    s->activity_start_us = s->now_us;
    s->traj_phase = 0.0f;
    for (int i = 0; i < 3; ++i) s->start_m[i] = s->sp.pos_m[i];
    s->start_yaw_rad = s->sp.yaw_rad;
}

HF_COLD __attribute__((noinline)) static void start_landing(hf_commander_t *s) {
    s->mode = HF_MODE_LANDING;
    s->land_timer_s = 0.0f;
    s->activity = HF_REQ_LAND;
    for (int i = 0; i < 3; ++i) {
        s->sp.vel_ms[i] = 0.0f;
        s->sp.acc_ms2[i] = 0.0f;
    }
    s->sp.yaw_rate_rads = 0.0f;
}

static void goto_plan(hf_commander_t *s);

HF_COLD __attribute__((noinline)) static void handle_request(hf_commander_t *s, const hf_command_t *c, const hf_nav_t *nav) {
    switch (c->request) {
    case HF_REQ_DISARM: hf_commander_disarm(s); break;
    case HF_REQ_TAKEOFF:
        if (s->mode == HF_MODE_DISARMED || s->mode == HF_MODE_LANDED) {
            s->mode = HF_MODE_TAKEOFF;
            s->ground_z_m = nav->pos_m[2];
            float start[3] = {0.0f, 0.0f, nav->pos_m[2]}; /* the lateral origin is reset at take-off */
            sp_hold_at(&s->sp, start, nav->yaw_rad);
            start_activity(s, HF_REQ_TAKEOFF);
            float h = c->target_m[2] > 0.0f ? c->target_m[2] : s->p.takeoff_height_m;
            s->traj = *c;
            /* the same floor as in FLYING, so the hand-over does not jump */
            s->traj.target_m[2] = hf_clampf(h, s->ground_z_m + s->p.min_height_m, s->p.max_height_m);
            s->lateral_engaged = false;
            s->airborne = false;
            s->last_fresh_us = s->now_us;
            s->since_fresh_s = 0.0f;
            s->link_hold = false;
        }
        break;
    case HF_REQ_LAND:
        if (s->mode == HF_MODE_TAKEOFF || s->mode == HF_MODE_FLYING) start_landing(s);
        break;
    case HF_REQ_HOLD:
        if (s->mode == HF_MODE_FLYING) {
            start_activity(s, HF_REQ_HOLD);
            sp_hold_at(&s->sp, s->sp.pos_m, s->sp.yaw_rad);
        }
        break;
    case HF_REQ_GOTO:
    case HF_REQ_TRAJECTORY:
        if (s->mode == HF_MODE_FLYING) {
            start_activity(s, c->request);
            s->traj = *c;
            if (c->request == HF_REQ_GOTO) goto_plan(s);
        }
        break;
    case HF_REQ_OPERATOR:
        if (s->mode == HF_MODE_FLYING) {
            if (s->activity != HF_REQ_OPERATOR) {
                start_activity(s, HF_REQ_OPERATOR);
                memset(s->operator_rate, 0, sizeof(s->operator_rate));
                memset(s->op_pending, 0, sizeof(s->op_pending));
                s->op_t_us = s->now_us;
            } else if (s->deferred) {
                /* the rates so far up to this request's arrival (now_us: its time; negative where
                 * the setpoint already took them past it) */
                const float dt = (float)(int32_t)(s->now_us - s->op_t_us) * 1e-6f;
                for (int i = 0; i < 4; ++i) s->op_pending[i] += s->operator_rate[i] * dt;
                s->op_t_us = s->now_us;
            }
            for (int i = 0; i < 3; ++i)
                s->operator_rate[i] = hf_clampf(c->rate[i], -s->p.max_rate_ms, s->p.max_rate_ms);
            s->operator_rate[3] = hf_clampf(c->rate[3], -s->p.max_yaw_rate_rads, s->p.max_yaw_rate_rads);
        }
        break;
    default: break;
    }
}

/* Phase of a periodic trajectory whose rate ramps smoothly from 0 to omega over ramp_s. */
static void ramped_phase(float t, float omega, float ramp, float *phi, float *dphi, float *ddphi) {
    if (ramp > 1e-3f && t < ramp) {
        float u = t / ramp;
        *phi = omega * ramp * (u * u * u - 0.5f * u * u * u * u);
        *dphi = omega * (3.0f * u * u - 2.0f * u * u * u);
        *ddphi = omega * (6.0f * u - 6.0f * u * u) / ramp;
    } else {
        float r = ramp > 1e-3f ? ramp : 0.0f;
        *phi = omega * (0.5f * r + (t - r));
        *dphi = omega;
        *ddphi = 0.0f;
    }
}

static void traj_setpoint(hf_commander_t *s) {
    const hf_command_t *c = &s->traj;
    hf_setpoint_t *sp = &s->sp;
    float t = s->t_activity_s;
    float period = c->traj_period_s > 0.1f ? c->traj_period_s : 0.1f;
    float A[3], B[3];
    for (int i = 0; i < 3; ++i) {
        A[i] = s->start_m[i] + c->traj_a_m[i];
        B[i] = s->start_m[i] + c->traj_b_m[i];
    }
    sp->yaw_rad = s->start_yaw_rad;
    sp->yaw_rate_rads = 0.0f;
    if (c->traj_kind == HF_TRAJ_SETPOINTS) {
        float cycles = t / period;
        float tau = t - period * (float)(int32_t)cycles; /* time within the cycle */
        float leg = 0.5f * period;
        float ttr = hf_clampf(c->traj_transition_s, 0.05f, leg);
        const float *from = A, *to = B;
        if (tau >= leg) {
            tau -= leg;
            from = B;
            to = A;
        }
        float dwell = leg - ttr;
        float sm, dsm, ddsm;
        hf_min_jerk((tau - dwell) / ttr, &sm, &dsm, &ddsm);
        if (tau < dwell) { dsm = 0.0f; ddsm = 0.0f; }
        for (int i = 0; i < 3; ++i) {
            float d = to[i] - from[i];
            sp->pos_m[i] = from[i] + d * sm;
            sp->vel_ms[i] = d * dsm / ttr;
            sp->acc_ms2[i] = d * ddsm / (ttr * ttr);
        }
        return;
    }
    float phi, dphi, ddphi;
    ramped_phase(t, 2.0f * HF_PI / period, s->p.ramp_s, &phi, &dphi, &ddphi);
    s->traj_phase = phi;
    float sn, cs;
    hf_sincosf(phi, &sn, &cs);
    if (c->traj_kind == HF_TRAJ_FIGURE8) {
        /* the figure eight's vertical: twice the phase, by the double-angle identities (one
         * sincos less: ~90 instructions of the commander's worst run) */
        const float s2 = 2.0f * sn * cs, c2 = 1.0f - 2.0f * sn * sn;
        float hw = 0.5f * c->traj_b_m[0], hh = 0.5f * c->traj_b_m[2];
        sp->pos_m[0] = A[0] + hw * sn;
        sp->pos_m[1] = A[1];
        sp->pos_m[2] = A[2] + hh * s2;
        sp->vel_ms[0] = hw * cs * dphi;
        sp->vel_ms[1] = 0.0f;
        sp->vel_ms[2] = 2.0f * hh * c2 * dphi;
        sp->acc_ms2[0] = hw * (-sn * dphi * dphi + cs * ddphi);
        sp->acc_ms2[1] = 0.0f;
        sp->acc_ms2[2] = 2.0f * hh * (-2.0f * s2 * dphi * dphi + c2 * ddphi);
    } else { /* circle */
        float rx = 0.5f * c->traj_b_m[0], ry = 0.5f * c->traj_b_m[1];
        sp->pos_m[0] = A[0] + rx * (cs - 1.0f);
        sp->pos_m[1] = A[1] + ry * sn;
        sp->pos_m[2] = A[2];
        sp->vel_ms[0] = -rx * sn * dphi;
        sp->vel_ms[1] = ry * cs * dphi;
        sp->vel_ms[2] = 0.0f;
        sp->acc_ms2[0] = -rx * (cs * dphi * dphi + sn * ddphi);
        sp->acc_ms2[1] = ry * (-sn * dphi * dphi + cs * ddphi);
        sp->acc_ms2[2] = 0.0f;
        sp->yaw_rad = hf_wrap_pi(s->start_yaw_rad + c->traj_yaw_per_rev * phi);
        sp->yaw_rate_rads = c->traj_yaw_per_rev * dphi;
    }
}

/* The goto's constants, from its start (start_activity) and target (traj): hf_commander_t.goto_dur_s
 * and goto_dyaw_rad, as goto_setpoint computed them every tick before. */
static void goto_plan(hf_commander_t *s) {
    const hf_command_t *c = &s->traj;
    float dist2 = 0.0f;
    for (int i = 0; i < 3; ++i) {
        float d = c->target_m[i] - s->start_m[i];
        dist2 += d * d;
    }
    float speed = s->p.goto_speed_ms > 0.01f ? s->p.goto_speed_ms : 0.01f;
    float dur = hf_sqrtf(dist2) / speed;
    if (dur < 0.5f) dur = 0.5f;
    s->goto_dur_s = dur;
    s->goto_dyaw_rad = hf_wrap_pi(c->target_yaw_rad - s->start_yaw_rad);
}

static void goto_setpoint(hf_commander_t *s) {
    const hf_command_t *c = &s->traj;
    const float dur = s->goto_dur_s, dyaw = s->goto_dyaw_rad;
    float sm, dsm, ddsm;
    hf_min_jerk(s->t_activity_s / dur, &sm, &dsm, &ddsm);
#pragma GCC unroll 3
    for (int i = 0; i < 3; ++i) {
        float d = c->target_m[i] - s->start_m[i];
        s->sp.pos_m[i] = s->start_m[i] + d * sm;
        s->sp.vel_ms[i] = d * dsm / dur;
        s->sp.acc_ms2[i] = d * ddsm / (dur * dur);
    }
    s->sp.yaw_rad = hf_wrap_pi(s->start_yaw_rad + dyaw * sm);
    s->sp.yaw_rate_rads = dyaw * dsm / dur;
    if (s->t_activity_s >= dur) {
        float end[3] = {c->target_m[0], c->target_m[1], c->target_m[2]};
        float yaw = hf_wrap_pi(c->target_yaw_rad);
        start_activity(s, HF_REQ_HOLD);
        sp_hold_at(&s->sp, end, yaw);
    }
}

static void start_clock(hf_commander_t *s, uint32_t now_us) {
    if (!s->has_time) {
        s->has_time = true;
        s->last_fresh_us = now_us;
        s->activity_start_us = now_us;
    }
    s->now_us = now_us;
}

void hf_commander_heartbeat(hf_commander_t *s, uint32_t now_us) {
    start_clock(s, now_us);
    s->last_fresh_us = now_us;
    s->link_hold = false;
}

void hf_commander_request(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav, uint32_t t_us) {
    start_clock(s, t_us);
    handle_request(s, cmd, nav);
}

void hf_commander_receive(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav, uint32_t now_us) {
    if (cmd == NULL || !cmd->fresh) return;
    hf_commander_heartbeat(s, now_us);
    hf_commander_request(s, cmd, nav, now_us);
}

void hf_commander_update(hf_commander_t *s, const hf_command_t *cmd, const hf_nav_t *nav, float dt,
                         uint32_t now_us) {
    hf_commander_receive(s, cmd, nav, now_us);
    hf_commander_advance(s, nav, dt, now_us);
}

void hf_commander_advance(hf_commander_t *s, const hf_nav_t *nav, float dt, uint32_t now_us) {
    const hf_commander_params_t *p = &s->p;
    start_clock(s, now_us);
    s->since_fresh_s = (float)(int32_t)(now_us - s->last_fresh_us) * 1e-6f;
    bool in_air = s->mode == HF_MODE_TAKEOFF || s->mode == HF_MODE_FLYING;
    if (in_air && p->link_land_s > 0.0f && s->since_fresh_s > p->link_land_s) {
        start_landing(s);
    } else if (in_air && p->link_hold_s > 0.0f && s->since_fresh_s > p->link_hold_s && !s->link_hold) {
        s->link_hold = true;
        if (s->mode == HF_MODE_FLYING) {
            start_activity(s, HF_REQ_HOLD);
            sp_hold_at(&s->sp, s->sp.pos_m, s->sp.yaw_rad);
        }
    }
    s->t_activity_s = (float)(int32_t)(now_us - s->activity_start_us) * 1e-6f;

    switch (s->mode) {
    case HF_MODE_DISARMED:
    case HF_MODE_LANDED:
        sp_hold_at(&s->sp, nav->pos_m, nav->yaw_rad);
        s->lateral_engaged = false;
        s->airborne = false;
        break;
    case HF_MODE_TAKEOFF: {
        float dur = p->takeoff_s > 0.1f ? p->takeoff_s : 0.1f;
        float sm, dsm, ddsm;
        hf_min_jerk(s->t_activity_s / dur, &sm, &dsm, &ddsm);
        float dz = s->traj.target_m[2] - s->ground_z_m;
        s->sp.pos_m[2] = s->ground_z_m + dz * sm;
        s->sp.vel_ms[2] = dz * dsm / dur;
        s->sp.acc_ms2[2] = dz * ddsm / (dur * dur);
        if (s->airborne && nav->pos_m[2] > s->ground_z_m + p->lateral_engage_m) s->lateral_engaged = true;
        float err = nav->pos_m[2] - s->traj.target_m[2];
        if (err < 0.0f) err = -err;
        if (!s->airborne && s->t_activity_s >= dur + p->takeoff_abort_s) {
            s->mode = HF_MODE_LANDED; /* never left the ground: stop before anything winds up */
            s->takeoff_aborts++;
            s->lateral_engaged = false;
            break;
        }
        if (s->airborne && s->t_activity_s >= dur &&
            (err < p->takeoff_tolerance_m || s->t_activity_s >= dur + 2.0f)) {
            s->mode = HF_MODE_FLYING;
            s->lateral_engaged = true;
            start_activity(s, HF_REQ_HOLD);
            sp_hold_at(&s->sp, s->sp.pos_m, s->sp.yaw_rad);
        }
        break;
    }
    case HF_MODE_FLYING:
        if (s->activity == HF_REQ_GOTO) {
            goto_setpoint(s);
        } else if (s->activity == HF_REQ_TRAJECTORY) {
            traj_setpoint(s);
        } else if (s->activity == HF_REQ_OPERATOR && !s->link_hold) {
            /* deferred: the rates' integral up to now from their arrival times (exact for the
             * packets' piecewise-constant rates whatever the outer loop's rate) */
            float d[4];
            if (s->deferred) {
                const float dt_op = (float)(int32_t)(now_us - s->op_t_us) * 1e-6f;
                for (int i = 0; i < 4; ++i) {
                    d[i] = s->op_pending[i] + s->operator_rate[i] * dt_op;
                    s->op_pending[i] = 0.0f;
                }
                s->op_t_us = now_us;
            } else {
                for (int i = 0; i < 4; ++i) d[i] = s->operator_rate[i] * dt;
            }
            for (int i = 0; i < 3; ++i) {
                s->sp.pos_m[i] += d[i];
                s->sp.vel_ms[i] = s->operator_rate[i];
                s->sp.acc_ms2[i] = 0.0f;
            }
            s->sp.yaw_rad = hf_wrap_pi(s->sp.yaw_rad + d[3]);
            s->sp.yaw_rate_rads = s->operator_rate[3];
        } else {
            for (int i = 0; i < 3; ++i) {
                s->sp.vel_ms[i] = 0.0f;
                s->sp.acc_ms2[i] = 0.0f;
            }
            s->sp.yaw_rate_rads = 0.0f;
        }
        {
            float lo = s->ground_z_m + p->min_height_m, hi = p->max_height_m;
            if (s->sp.pos_m[2] < lo || s->sp.pos_m[2] > hi) {
                s->sp.pos_m[2] = hf_clampf(s->sp.pos_m[2], lo, hi);
                s->sp.vel_ms[2] = 0.0f;
                s->sp.acc_ms2[2] = 0.0f;
            }
        }
        break;
    case HF_MODE_LANDING: {
        float floor_z = s->ground_z_m - 0.01f; /* aim slightly below: press onto the surface */
        if (s->sp.pos_m[2] > floor_z) {
            s->sp.pos_m[2] -= p->land_speed_ms * dt;
            s->sp.vel_ms[2] = -p->land_speed_ms;
        } else {
            s->sp.pos_m[2] = floor_z;
            s->sp.vel_ms[2] = 0.0f;
        }
        float vz = fabsf(nav->vel_ms[2]);
        bool low = nav->pos_m[2] < s->ground_z_m + p->land_detect_m &&
                   s->sp.pos_m[2] < s->ground_z_m + p->land_detect_m;
        if (low && vz < p->land_detect_speed_ms) {
            s->land_timer_s += dt;
        } else {
            s->land_timer_s = 0.0f;
        }
        if (s->land_timer_s >= p->land_detect_s) {
            s->mode = HF_MODE_LANDED;
            s->lateral_engaged = false;
            s->airborne = false;
        }
        break;
    }
    }
}
