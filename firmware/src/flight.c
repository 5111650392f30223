/* flight.c — the 480 Hz tick (flight.h): sensors -> estimate -> command -> control -> outputs. */
#include "hoverfly/flight.h"

#include <string.h>

#include "hoverfly/port.h" /* HF_STAGE(): stage-profiling marks, empty unless a port profiles */
#include "estimate/lateral_update.h"   /* hf_lateral_update_inline, inlined in flow_update */
#include "estimate/mm_flow_measure.h" /* hf_flow_measure_into, inlined in flow_update */

/* nav_source 1 (external pose): the velocity is a finite difference of consecutive samples through
 * a first-order low-pass of this time constant (the paper gives no detail; 20 ms: the difference
 * of 0.3 mm mocap noise at 200 Hz is ~8 cm/s raw, and the controller reacting to it shook the
 * robot (est. rate error 1.25 deg/s at 10 ms, 1.02 at 20 ms in mocap_feedback), while the lag
 * stays well under the position loop's); a gap longer than HF_EXT_MAX_GAP_S between samples resets
 * it to 0. Onboard velocity was not used: without flow it drifts, and the position loop would then
 * fly an offset. */
#define HF_EXT_VEL_TAU_S 0.02f
#define HF_EXT_MAX_GAP_S 0.1f
/* ticks a ToF sample waits at most for a free tick (at 100 Hz flow, 50 Hz radio and 480 Hz
 * ticks one comes within two, or three behind a flow step that waited its limit) */
#define HF_TOF_MAX_WAIT 4u
/* busy ticks a flow frame's steps wait at most (both together: 10 ms between frames at 100 Hz
 * leave ~5 ticks for its arrival and two steps) */
#define HF_FLOW_MAX_WAIT 1u

HF_COLD void hf_flight_params_default(hf_flight_params_t *p, hf_stack_t stack) {
    memset(p, 0, sizeof(*p));
    p->stack = (float)stack;
    hf_attitude_params_default(&p->attitude);
    hf_tof_params_default(&p->tof);
    hf_altitude_params_default(&p->altitude);
    hf_flow_params_default(&p->flow);
    hf_lateral_params_default(&p->lateral);
    hf_commander_params_default(&p->commander);
    hf_position_control_params_default(&p->position);
    hf_attitude_control_params_default(&p->attitude_control);
    hf_allocate_params_default(&p->allocate);
    hf_drive_params_default(&p->drive);
    hf_calibration_default(&p->cal);
    p->safety.max_tilt_rad = 1.0f;          /* ~57 deg: well past any commanded tilt (20 deg) */
    p->safety.max_dt_s = 0.01f;
    p->safety.thrust_min_airborne = 0.9f;
    p->outer_ticks = 1.0f;                  /* the paper: the whole controller at 480 Hz */

    if (stack == HF_STACK_HOVERFLY) {
        /* attitude: online bias trim, vibration-filtered accelerometer averaged in the world frame
         * (second-order inclination low-pass: sqrt(kp c) = 0.4 rad/s, damping 0.4), gates during
         * start-up, bias learned at rest with the drive off (docs/real-data.md: BROAD, the sim) */
        p->attitude.kp = 0.5f;
        p->attitude.ki = 0.015f;            /* kp / ki = 33 s */
        p->attitude.acc_gate_g_frac = 0.25f;
        p->attitude.acc_gate_thrust_frac = 0.4f;
        p->attitude.acc_lpf_hz = 20.0f;     /* flapping (330/660 Hz, aliased 150/180 Hz) is far above */
        p->attitude.acc_world_lpf_hz = 0.05f;
        p->attitude.rest_bias_hz = 0.1f;
        /* altitude: delayed-measurement update, innovation gate + step detector. Tilt model: d*R33
         * (the paper's) — the simulated histogram-peak sensor (sim/src/sensors/tof.c) reads
         * close to the axis distance at flight heights (5-10 cm, the cone spans < 3 pulse widths),
         * where the cone model under-corrects by 1-2.5 mm; the cone model is for ranges of ~1 m. */
        p->tof.tilt_model = (float)HF_TOF_TILT_AXIS;
        p->tof.min_reliability = 10.0f;
        p->altitude.gate_sigma = 5.0f;
        p->altitude.use_lag = 1.0f;
        /* lateral: window derotation with latency, lever arm, quality/saturation/focus gating,
         * drag in the process model */
        p->flow.use_window = 1.0f;
        p->flow.use_lever_arm = 1.0f;
        p->flow.latency_s = 0.004f;         /* assumption: half a frame at ~120 fps */
        p->flow.min_squal = 2.0f;           /* featureless or lost: squal near 0. At 15 the simulated
                                               PAA3905 below its 80 mm focus (squal ~20-45 at 5 cm)
                                               was gated often: hover_5cm 3.8 -> 2.1 cm at 5; at 5 the
                                               defocused frames of lift-off (camera ~1-2 cm up, squal
                                               2-8) were: hover_5cm est. lateral 0.52 / 0.46 / 0.43 /
                                               0.43 / 0.43 cm at 5 / 4 / 3 / 2 / 1, 2 the middle of
                                               the plateau */
        p->flow.max_rate_rads = 7.4f;       /* PAA3905 datasheet max flow */
        p->flow.sat_frac = 0.85f;           /* a clamped axis reads down to ~0.9 of the limit here (one
                                               tick of report jitter on a 10 ms frame: -17 %; the
                                               count limit floors; scale error): keep it as a bound */
        p->flow.min_height_m = 0.003f;      /* camera practically on the floor: the image is meaningless */
        p->lateral.drag_per_s = p->position.drag_per_s;
        p->lateral.gate_sigma = 5.0f;
        p->lateral.gate_reset_after = 10.0f; /* 0.1 s of rejected good flow at 100 fps */
        /* tilt-bias states: the IMU's tilt against the thrust axis, which the attitude filter
         * cannot see, learned from the flow (lateral.h). Prior 0.3 m/s^2 (1.75 deg: zero-g offset
         * and mounting of a hand-assembled board); a slow random walk (thermal drift), 0.03
         * m/s^2/sqrt(s); hover_5cm moves < 2 % over 0.01-0.1 */
        p->lateral.bias_noise_ms2 = 0.03f;
        p->lateral.p0_bias_ms2 = 0.3f;
        p->lateral.max_bias_ms2 = 1.0f;      /* ~6 deg: beyond any plausible board tilt */
        /* the covariance propagated once before each flow update, over the time since, not on
         * every tick (~100 instructions a tick; the same process noise, the damping over the sum) */
        p->lateral.cov_lazy = 1.0f;
        /* lift-off: the floor holds the robot laterally through friction, mu (W - T), which is
         * gone once the thrust nears the weight; the ToF sees the 2 mm rise (airborne) ~0.1 s
         * later, while the gust already moves the robot. Released at the airborne detector's
         * thrust fraction, the flow follows the lift-off: hover_5cm est. lateral 0.43 -> 0.37 cm
         * (seeds 0-4, with flow.min_squal 2), docs/experiments.md */
        p->lateral.release_thrust_frac = 0.9f;
        /* position integral: what rejects the real robot's slow lateral disturbance (the trim
         * tilt it flies with until the integral has learned it). Tuned on hover_5cm only (seeds
         * 0-4, lateral RMS 1.48 / 0.95 / 0.70 / 0.59 / 0.59 / 0.60 cm at ki 3 / 6 / 10 / 15 / 20 /
         * 30): the smallest gain on the plateau, kp / ki = 0.8 s, well inside the Routh bound
         * kp kd = 72 > ki */
        p->position.ki_xy = 15.0f;
        /* the commander and the position controller at 48 Hz, on ticks with room (the budgeted
         * schedule, below; between its runs the thrust follows the attitude, see
         * hf_position_control_thrust), while the attitude loop stays at 480 Hz. The robot
         * description's lateral gains (60 / 15: ~8 rad/s) see a 21 ms hold, ~10 deg of lag: the
         * hoverfly stack tracks a little worse for it (docs/firmware-port.md, the tenth round,
         * measured). It is what brings the worst tick under 3,000 instructions: at 80 Hz a flow
         * frame's three steps and the outer loop's two fill the ticks, too few are left for the
         * recorder's block close; at 40 Hz (before the per-tick vertical loop) the autonomous
         * landings crashed more often. outer_ticks 1: the whole controller at 480 Hz again */
        p->outer_ticks = 10.0f;
    }
}

HF_COLD bool hf_flight_init(hf_flight_t *f, const hf_flight_params_t *p) {
    memset(f, 0, sizeof(*f));
    f->params = *p;
    hf_vec3_t bias = hf_v3(p->cal.gyro_bias_rads[0], p->cal.gyro_bias_rads[1], p->cal.gyro_bias_rads[2]);
    hf_attitude_init(&f->att, &p->attitude, bias);
    hf_gyro_history_init(&f->gyro_hist);
    hf_altitude_init(&f->alt, &p->altitude);
    hf_lateral_init(&f->lat, &p->lateral);
    hf_commander_init(&f->cmd, &p->commander);
    hf_position_control_init(&f->pos_ctl, &p->position);
    hf_attitude_control_init(&f->att_ctl, &p->attitude_control);
    hf_drive_init(&f->drive, &p->drive);
    hf_drive_set_table(&f->drive, &p->cal);
    hf_tof_trig_init(&f->tof_trig, &p->tof);
    hf_flow_trig_init(&f->flow_trig, &p->flow);
    f->cos_max_tilt = hf_cosf(p->safety.max_tilt_rad);
    f->q_trim = hf_q_from_euler(p->cal.trim_roll_rad, p->cal.trim_pitch_rad, 0.0f);
    f->q_thrust = f->q_trim;
    f->outer_every = (uint8_t)(p->outer_ticks >= 2.0f ? (p->outer_ticks < 16.0f ? (uint32_t)p->outer_ticks : 16u) : 1u);
    f->cmd.deferred = f->outer_every > 1u;
    bool ok = hf_allocate_init(&f->alloc, &p->allocate);
    if (!ok) f->fault = HF_FAULT_ALLOCATION;
    return ok;
}

HF_COLD __attribute__((noinline)) static void reinit_estimators(hf_flight_t *f) {
    hf_vec3_t bias = f->att.bias_prior_rads;
    hf_attitude_init(&f->att, &f->params.attitude, bias);
    hf_gyro_history_init(&f->gyro_hist);
    hf_altitude_init(&f->alt, &f->params.altitude);
    hf_lateral_init(&f->lat, &f->params.lateral);
    f->has_last_flow = false;
    f->flow_stage = 0u;
}

/* A flow frame is processed in steps on later ticks (the bounded work per tick,
 * docs/firmware-port.md). 1: the window since the previous frame and the gyro integral over it
 * (shifted by the latency), both from the frames' own time stamps. Then, with that tick's
 * attitude, rate, height and vertical velocity: the paper stack, the measurement and the lateral
 * update together (flow_update); the budgeted schedule, the measurement (flow_measure) and the
 * lateral update (flow_lateral_update) on ticks of their own. */
static void flow_integrate(hf_flight_t *f, bool on_ground) {
    const hf_flight_params_t *p = &f->params;
    const uint32_t t_us = f->pending_flow_t_us;
    f->flow_stage = 0u;
    if (f->has_last_flow && !on_ground) {
        uint32_t lat_us = (uint32_t)(hf_clampf(p->flow.latency_s, 0.0f, 0.05f) * 1e6f + 0.5f); /* rounded */
        f->pending_flow_window_s = (float)(int32_t)(t_us - f->last_flow_t_us) * 1e-6f;
        f->pending_flow_w_int = hf_gyro_history_integrate(&f->gyro_hist, f->last_flow_t_us - lat_us, t_us - lat_us);
        f->flow_stage = 2u;
    }
    f->last_flow_t_us = t_us;
    f->has_last_flow = true;
}

/* step 2 of the budgeted schedule: the measurement, with that tick's rate, height and attitude */
static void flow_measure(hf_flight_t *f, bool on_ground, hf_quat_t q_imu) {
    const hf_flight_params_t *p = &f->params;
    f->flow_stage = 0u;
    if (on_ground) return;
    /* the covariance brought up to now (cov_lazy; the update a tick or two later works from it,
     * the predicts between are propagated with the next frame's) */
    hf_lateral_propagate(&f->lat);
    hf_flow_measure_into(&f->flow_meas, &p->flow, &f->flow_trig, &p->cal, f->pending_flow_dx, f->pending_flow_dy,
                         f->pending_flow_squal, f->pending_flow_window_s, &f->pending_flow_w_int, &f->att.rate_rads,
                         f->alt.z_m, &q_imu);
    f->flow_stage = 3u;
}

/* step 3: the lateral update */
static void flow_lateral_update(hf_flight_t *f, bool on_ground, hf_quat_t q_imu) {
    f->flow_stage = 0u;
    if (on_ground) return;
    (void)hf_lateral_update_inline(&f->lat, &f->flow_meas, &q_imu, f->alt.zdot_ms);
}

/* the paper stack's step 2: the measurement and the update together */
static void flow_update(hf_flight_t *f, bool on_ground, hf_quat_t q_imu) {
    flow_measure(f, on_ground, q_imu);
    if (f->flow_stage == 3u) flow_lateral_update(f, on_ground, q_imu);
}

/* --- the tick's deferrable work with params.outer_ticks > 1 (docs/firmware-port.md) ---
 * Besides its fixed work (the attitude filter, the predictions, attitude control, allocation, the
 * drive and the output guards, the recorder's usual coding), a tick takes at most one item of
 * deferrable work: a flow frame's step (the gyro integral; the measurement and the lateral
 * update), a ToF sample, a command's request, the commander's state machine or the position
 * controller (these two every outer_ticks ticks, the controller after the commander). An item
 * goes on a tick where its cost and the recorder's coding of what arrived fit HF_TICK_BUDGET
 * (flight.h); the recorder fits its own deferred work into what the tick leaves
 * (hf_flight_t.tick_load). Costs: each item's worst instruction count on the Cortex-M4 beyond a
 * flying tick without an item, measured on the four simulator streams (bench/bench_m4_cost.py
 * prints the measurement beside these); the budget is 3,000 less that tick's ~2,475 and a
 * margin. An item that has waited its limit runs on the next tick whatever the budget, so every
 * latency is bounded. */
enum {
    /* an arrival's own work beyond a flying tick's, the flight's and the recorder's coding of it
     * (a heartbeat, a fresh command with the same body, is in the fixed work: 0) */
    HF_COST_FLOW_IN = 60u, HF_COST_TOF_IN = 260u, HF_COST_FRESH_IN = 0u, HF_COST_CHANGED_IN = 440u,
    /* the items */
    HF_COST_FLOW_INTEGRATE = 380u, HF_COST_FLOW_MEASURE = 420u, HF_COST_FLOW_UPDATE = 370u, HF_COST_TOF = 210u,
    HF_COST_REQUEST = 330u, HF_COST_COMMANDER = 380u, HF_COST_POSITION = 370u,
};
/* the ticks an item waits at most (then it runs on the next tick, whatever the budget) */
#define HF_WAIT_FLOW 1u     /* since the frame arrived (frames are ~5 ticks apart at 100 Hz) */
#define HF_WAIT_TOF 4u
#define HF_WAIT_REQUEST 2u
#define HF_WAIT_OUTER 3u    /* the commander past its period, the controller after the commander */
#define HF_RESERVE_TICKS 8u

/* the pending flow frame's next step */
static void flow_next_step(hf_flight_t *f, bool on_ground, hf_quat_t q_imu) {
    if (f->flow_stage == 1u) flow_integrate(f, on_ground);
    else if (f->flow_stage == 3u) flow_lateral_update(f, on_ground, q_imu);
    else if (f->outer_every > 1u) flow_measure(f, on_ground, q_imu);
    else flow_update(f, on_ground, q_imu);
}

/* The changed fields of a command whose body differs from the last fresh one (command_changed):
 * bit k for field k of hf_command_t, which is word k (the recorder's command coding, recorder.c),
 * words 0 and 5 to their u8 field (request, traj_kind). Out of line: only on a change (rare;
 * unrolled: a changed command's tick is one of the tightest). */
__attribute__((noinline)) static uint32_t command_fields(const hf_command_t *c, const hf_command_t *last) {
    const uint8_t *a = (const uint8_t *)c, *b = (const uint8_t *)last;
    uint32_t mask = 0u;
#pragma GCC unroll 19
    for (size_t k = 0u; k < sizeof(hf_command_t) / 4u; ++k) {
        uint32_t wa, wb;
        memcpy(&wa, a + 4u * k, 4u);
        memcpy(&wb, b + 4u * k, 4u);
        uint32_t x = wa ^ wb;
        if (k == 0u) x &= 0x0000FF00u;
        if (k == 5u) x &= 0x000000FFu;
        mask |= (uint32_t)(x != 0u) << k;
    }
    return mask;
}

/* A fresh command's changed fields against the last fresh body (0: the same): one pass of word
 * compares (the fresh byte and the padding beside the u8s are not fields), the fields' mask only
 * on a change. A changed body is kept for the next compare. */
static uint32_t command_changed(hf_flight_t *f, const hf_command_t *c) {
    const uint8_t *a = (const uint8_t *)c, *b = (const uint8_t *)&f->cmd_last;
    uint32_t wa, wb, d;
    memcpy(&wa, a, 4u);
    memcpy(&wb, b, 4u);
    d = (wa ^ wb) & 0x0000FF00u;
    memcpy(&wa, a + 20u, 4u);
    memcpy(&wb, b + 20u, 4u);
    d |= (wa ^ wb) & 0x000000FFu;
#pragma GCC unroll 18
    for (size_t k = 4u; k < sizeof(hf_command_t); k += 4u) {
        if (k == 20u) continue;
        memcpy(&wa, a + k, 4u);
        memcpy(&wb, b + k, 4u);
        d |= wa ^ wb;
    }
    if (d == 0u) return 0u;
    const uint32_t mask = command_fields(c, &f->cmd_last);
    memcpy(&f->cmd_last, c, sizeof f->cmd_last);
    return mask;
}

static uint32_t arrivals_load(const hf_input_t *in, uint32_t fresh_cost) {
    return (in->flow_new ? HF_COST_FLOW_IN : 0u) + (in->tof_new ? HF_COST_TOF_IN : 0u) + fresh_cost;
}

static uint32_t item_cost(uint32_t item, uint32_t stage) {
    switch (item) {
    case HF_WORK_FLOW:
        return stage == 1u ? HF_COST_FLOW_INTEGRATE : stage == 2u ? HF_COST_FLOW_MEASURE : HF_COST_FLOW_UPDATE;
    case HF_WORK_TOF: return HF_COST_TOF;
    case HF_WORK_REQUEST: return HF_COST_REQUEST;
    case HF_WORK_COMMANDER: return HF_COST_COMMANDER;
    case HF_WORK_POSITION: return HF_COST_POSITION;
    default: return 0u;
    }
}

/* The item of a tick with the budgeted schedule (HF_WORK_*, 0 for none). In this order: an item
 * that waited its limit (the flow frame, the ToF sample, the request, the commander, the
 * controller); then the first that fits beside what arrived: the flow frame's next step (the
 * lateral estimate's latency), the ToF sample (the vertical loop's only measurement), the
 * request, the commander, the controller. */
static uint32_t plan_item(const hf_flight_t *f, const hf_input_t *in, bool request_in, uint32_t load) {
    const uint32_t every = f->outer_every;
    /* the frame the step would be for: an arriving frame replaces a finished one; one whose
     * lateral update is still to do has that as this tick's item, beside the arrival (the new
     * frame's first step then on the next tick); one whose measurement is still to do is finished
     * first, unbudgeted (a 100 Hz sensor never lets it happen) */
    if (in->flow_new && f->flow_stage == 3u) return HF_WORK_FLOW;
    const uint32_t stage = in->flow_new ? 1u : f->flow_stage;
    const bool cmd_due = f->outer_since >= every, req = f->req_pending && !request_in;
    /* a tick with a changed command (the flight's compare and the recorder's coding of it) defers
     * even those, by one tick for each changed tick in a row up to two (a request and its clearing
     * on the next packet) */
    const uint32_t x = f->chg_run;
    /* a frame's steps one a tick from the tick after its arrival at the latest: done three ticks
     * after it, before the next (frames >= 4 ticks apart) */
    if (stage != 0u && !in->flow_new && (stage == 1u || f->flow_wait >= HF_WAIT_FLOW + x)) return HF_WORK_FLOW;
    if (f->tof_pending && f->tof_wait >= HF_WAIT_TOF + x) return HF_WORK_TOF;
    if (req && f->req_wait >= HF_WAIT_REQUEST + x) return HF_WORK_REQUEST;
    if (cmd_due && f->outer_since >= every + HF_WAIT_OUTER + x) return HF_WORK_COMMANDER;
    if (f->pos_due && f->pos_wait >= HF_WAIT_OUTER + x) return HF_WORK_POSITION;
    /* every HF_RESERVE_TICKS-th tick only those: the recorder's block close (~350) or a
     * snapshot's copy (~340) needs a tick nearly empty, which a greedy schedule would rarely leave */
    if (load >= HF_TICK_BUDGET || f->ticks % HF_RESERVE_TICKS == 0u) return 0u;
    const uint32_t room = HF_TICK_BUDGET - load;
    if (stage != 0u && item_cost(HF_WORK_FLOW, stage) <= room) return HF_WORK_FLOW;
    if (f->tof_pending && HF_COST_TOF <= room) return HF_WORK_TOF;
    if (req && HF_COST_REQUEST <= room) return HF_WORK_REQUEST;
    if (cmd_due && HF_COST_COMMANDER <= room) return HF_WORK_COMMANDER;
    if (f->pos_due && HF_COST_POSITION <= room) return HF_WORK_POSITION;
    return 0u;
}


/* nav_source 1: a new external pose sample (its velocity a finite difference of consecutive
 * samples, low-passed: first order, HF_EXT_VEL_TAU_S; reset to 0 on the first sample or after a
 * gap), and the attitude the controller flies: the latest external sample (the body, i.e. thrust
 * frame), as the IMU attitude it implies (times conj(q_trim)), propagated from its capture time
 * to the newest IMU sample with the bias-corrected gyro (the gyro history), then back to the
 * thrust frame. Out of line and for size: the onboard stack never calls it. */
HF_COLD __attribute__((noinline)) static void external_pose(hf_flight_t *f, const hf_input_t *in) {
    if (in->ext_new) {
        hf_quat_t qe = {in->ext_quat[0], in->ext_quat[1], in->ext_quat[2], in->ext_quat[3]};
        bool finite = hf_q_fin_d(qe) + hf_fin_d(in->ext_pos_m[0]) + hf_fin_d(in->ext_pos_m[1]) +
                          hf_fin_d(in->ext_pos_m[2]) == 0.0f;
        if (finite) {
            qe = hf_q_normalize(qe);
            float sdt = f->has_ext ? (float)(int32_t)(in->ext_t_us - f->ext_t_us) * 1e-6f : 0.0f;
            for (int i = 0; i < 3; ++i) {
                if (sdt > 0.0f && sdt < HF_EXT_MAX_GAP_S) {
                    float v = (in->ext_pos_m[i] - f->ext_pos_m[i]) / sdt;
                    f->ext_vel_ms[i] += (v - f->ext_vel_ms[i]) * (sdt / (sdt + HF_EXT_VEL_TAU_S));
                } else if (sdt > 0.0f) {
                    f->ext_vel_ms[i] = 0.0f; /* a gap: start again (first sample, out of order: kept) */
                }
                f->ext_pos_m[i] = in->ext_pos_m[i];
            }
            f->ext_quat = qe;
            f->ext_t_us = in->ext_t_us;
            f->has_ext = true;
        } else {
            f->nonfinite_inputs++;
        }
    }
    if (f->has_ext) {
        hf_vec3_t w_int = hf_gyro_history_integrate(&f->gyro_hist, f->ext_t_us, f->att.last_t_us);
        f->ext_q_now = hf_q_normalize(hf_q_mul(hf_q_mul(f->ext_quat, hf_q_conj(f->q_trim)), hf_q_from_rotvec(w_int)));
        f->q_thrust = hf_q_mul(f->ext_q_now, f->q_trim);
    }
}

/* The take-off request was accepted: the lateral origin here, integrators empty, faults cleared
 * (no fast-gain restart: in flight the accelerometer sees the thrust axis, not gravity). Once a
 * flight: out of line, for size. */
HF_COLD __attribute__((noinline)) static void start_takeoff(hf_flight_t *f) {
    hf_lateral_reset(&f->lat, 0.0f, 0.0f);
    f->nav.pos_m[0] = 0.0f;
    f->nav.pos_m[1] = 0.0f;
    if (f->has_ext) {
        f->ext_origin_m[0] = f->ext_pos_m[0];
        f->ext_origin_m[1] = f->ext_pos_m[1];
    }
    hf_position_control_reset(&f->pos_ctl);
    f->pos_ctl.q_des = f->q_thrust; /* until the controller's first run (budgeted: a few ticks) */
    f->fault = HF_FAULT_NONE;
}

/* one compare for all (hf_fin_d: 0 exactly when every value is finite) */
static bool state_finite(const hf_flight_t *f) {
    const float d = hf_q_fin_d(f->att.q) + hf_fin_d(f->alt.z_m) + hf_fin_d(f->alt.zdot_ms) +
                    hf_fin_d(f->lat.v_ms[0]) + hf_fin_d(f->lat.v_ms[1]) + hf_fin_d(f->lat.pos_m[0]) +
                    hf_fin_d(f->lat.pos_m[1]) + hf_fin_d(f->pos_ctl.thrust_n) + hf_v3_fin_d(f->att_ctl.torque_nm) +
                    hf_fin_d(f->alt.P[0][0]) + hf_fin_d(f->lat.P[0][0]) + hf_fin_d(f->lat.P[1][1]);
    return d == 0.0f;
}

/* noinline: a port calls it between two timer reads (the cost harness); with link-time optimisation
 * it could otherwise be inlined into the port's loop and its code scheduled across them */
__attribute__((noinline)) void hf_flight_step(hf_flight_t *f, const hf_input_t *in, const hf_command_t *command,
                                              hf_output_t *out) {
    HF_STAGE(HF_STAGE_ATTITUDE);
    const hf_flight_params_t *p = &f->params;
    float dt = 0.0f;
    if (f->has_last_t) dt = (float)(int32_t)(in->t_us - f->last_t_us) * 1e-6f;
    dt = hf_clampf(dt, 0.0f, p->safety.max_dt_s);
    f->last_t_us = in->t_us;
    f->has_last_t = true;
    f->dt_s = dt;
    f->time_s += dt;
    f->ticks++;
    const float mass = p->position.mass_kg;
    const float thrust_prev = f->thrust_cmd_n;
    const bool drive_was_on = f->drive.amplitude_v[0] > 0.0f || f->drive.amplitude_v[1] > 0.0f ||
                              f->drive.amplitude_v[2] > 0.0f || f->drive.amplitude_v[3] > 0.0f;

    /* --- attitude --- */
    if (in->imu_new) {
        hf_vec3_t g = hf_v3(in->gyro_rads[0], in->gyro_rads[1], in->gyro_rads[2]);
        hf_vec3_t a = hf_v3(in->acc_ms2[0], in->acc_ms2[1], in->acc_ms2[2]);
        uint32_t t_prev = f->att.last_t_us;
        bool had_prev = f->att.has_last_t;
        if (hf_attitude_update(&f->att, in->imu_t_us, g, a, drive_was_on ? thrust_prev / mass : 0.0f)) {
            float imu_dt = had_prev ? (float)(int32_t)(in->imu_t_us - t_prev) * 1e-6f : 0.0f;
            hf_gyro_history_push(&f->gyro_hist, in->imu_t_us, hf_clampf(imu_dt, 0.0f, p->attitude.max_dt_s),
                                 f->att.rate_rads);
        } else {
            f->nonfinite_inputs++;
        }
    }
    hf_quat_t q_imu = f->att.q;
    f->q_thrust = hf_q_mul(q_imu, f->q_trim);
    /* --- external pose: only with nav_source 1, the only use of it (nav_source is a parameter:
     * the onboard stack skips a motion-capture stream's ~130 instructions a sample; the recorder
     * does not store the samples either) --- */
    if (p->nav_source > 0.5f) external_pose(f, in);
    const bool use_ext = p->nav_source > 0.5f && f->has_ext;
    hf_vec3_t thrust_axis = hf_q_body_z_in_world(f->q_thrust);
    bool on_ground = hf_commander_on_ground(&f->cmd);
    /* the lateral estimate's ground hold: on the gear, until the take-off's thrust nears the
     * weight (lateral.release_thrust_frac > 0; 0: until airborne) */
    bool lat_ground = on_ground;
    if (lat_ground && f->cmd.mode == HF_MODE_TAKEOFF && p->lateral.release_thrust_frac > 0.0f &&
        thrust_prev > p->lateral.release_thrust_frac * mass * HF_GRAVITY_MS2)
        lat_ground = false;

    /* --- the tick's deferrable work: the paper stack's schedule (outer_ticks 1) or the budgeted
     * one (plan_item, above). The paper's: the outer loop on every tick; no measurement step on a
     * tick the recorder has more to code (a ToF sample or flow frame arrives, a radio packet), and
     * one a tick otherwise: a ToF sample on the next free tick (its own arrival tick counts as
     * free), a flow frame's two steps (flow_integrate, flow_update) on the free ticks after that;
     * a flow frame whose steps waited HF_FLOW_MAX_WAIT ticks goes first, on any tick, and a ToF
     * sample that waited HF_TOF_MAX_WAIT ticks runs on any tick. Each sample keeps its own time:
     * the altitude update's lag is from it, the flow window and gyro integral from the frames'
     * stamps. */
    const bool fresh_in = command != NULL && command->fresh;
    const bool busy_in = in->tof_new || in->flow_new || fresh_in;
    if (in->tof_new) {
        if (!f->tof_pending) f->tof_wait = 0u;
        f->tof_pending = true; /* a newer sample replaces one still waiting (faster than any ToF) */
        f->pending_tof_t_us = in->tof_t_us;
        f->pending_tof_distance_m = in->tof_distance_m;
        f->pending_tof_reliability = in->tof_reliability;
    }
    const bool scheduled = f->outer_every > 1u;
    f->outer_dt_s += dt;
    f->pos_dt_s += dt;
    if (f->outer_since < 255u) f->outer_since++;
    bool tof_now, flow_step, outer_now = true, pos_now = true, req_now = false;
    f->cmd_changed = fresh_in ? command_changed(f, command) : 0u;
    f->chg_run = f->cmd_changed == 0u ? 0u : f->chg_run < 2u ? (uint8_t)(f->chg_run + 1u) : 2u;
    const uint32_t load = arrivals_load(in, !fresh_in ? 0u : f->cmd_changed != 0u && scheduled ? HF_COST_CHANGED_IN : HF_COST_FRESH_IN);
    if (!scheduled) {
        const bool flow_forced = f->flow_stage != 0u && f->flow_wait >= HF_FLOW_MAX_WAIT;
        /* the ToF sample first (the vertical loop's only measurement), unless a flow frame has
         * waited long enough; it may run on its own arrival tick: its coding and processing
         * together are less than a flow step */
        tof_now = f->tof_pending && ((!in->flow_new && !flow_forced) || f->tof_wait >= HF_TOF_MAX_WAIT);
        flow_step = f->flow_stage != 0u && (flow_forced || (!busy_in && !tof_now));
        if (f->flow_stage != 0u && !flow_step) f->flow_wait++;
        if (f->tof_pending && !tof_now) f->tof_wait++;
        f->tick_work = (uint8_t)((flow_step ? HF_WORK_FLOW : 0u) | (tof_now ? HF_WORK_TOF : 0u));
        f->tick_load = (uint16_t)(load + (flow_step ? (f->flow_stage == 1u ? HF_COST_FLOW_INTEGRATE : HF_COST_FLOW_MEASURE + HF_COST_FLOW_UPDATE) : 0u) +
                                  (tof_now ? HF_COST_TOF : 0u));
    } else {
        /* a command's request on a tick with room (its arrival tick's coding is long): its body
         * latched; the heartbeat (the link watchdog) and a disarm at once, and nothing of a
         * request latched before the disarm */
        const bool request_in = fresh_in && command->request != HF_REQ_NONE && command->request != HF_REQ_DISARM;
        if (fresh_in && command->request == HF_REQ_DISARM) f->req_pending = false;
        if (request_in) {
            if (f->req_pending) hf_commander_request(&f->cmd, &f->req_cmd, &f->nav, f->req_t_us); /* never two */
            memcpy(&f->req_cmd, command, sizeof f->req_cmd);
            f->req_t_us = in->t_us;
            f->req_pending = true;
            f->req_wait = 0u;
        }
        const uint32_t item = plan_item(f, in, request_in, load);
        flow_step = item == HF_WORK_FLOW;
        tof_now = item == HF_WORK_TOF;
        req_now = item == HF_WORK_REQUEST;
        outer_now = item == HF_WORK_COMMANDER;
        pos_now = item == HF_WORK_POSITION;
        f->tick_work = (uint8_t)item;
        f->tick_load = (uint16_t)(load + item_cost(item, in->flow_new && f->flow_stage != 3u ? 1u : f->flow_stage));
        if (f->tof_pending && !tof_now) f->tof_wait++;
        if (f->req_pending && !req_now && !request_in) f->req_wait++;
        if (f->pos_due && !pos_now) f->pos_wait++;
    }
    const float outer_dt = f->outer_dt_s, pos_dt = f->pos_dt_s;
    if (outer_now) {
        f->outer_since = 0u;
        f->outer_dt_s = 0.0f;
        if (scheduled) f->pos_due = true;
    }
    if (pos_now) {
        f->pos_dt_s = 0.0f;
        f->pos_due = false;
        f->pos_wait = 0u;
    }

    /* --- altitude --- */
    HF_STAGE(HF_STAGE_ALTITUDE);
    if (tof_now) {
        f->tof_pending = false;
        f->tof_meas = hf_tof_measure(&p->tof, &f->tof_trig, f->pending_tof_distance_m, p->cal.tof_offset_m,
                                     f->pending_tof_reliability, q_imu);
        if (f->tof_meas.status == HF_TOF_REJECT_VALUE) f->nonfinite_inputs++;
    }
    bool resting = f->cmd.mode == HF_MODE_DISARMED || f->cmd.mode == HF_MODE_LANDED;
    if (resting) {
        /* on the gear, unpowered: the process model (thrust vs weight) does not hold; track the
         * reading */
        if (tof_now && f->tof_meas.status == HF_TOF_OK) hf_altitude_reset(&f->alt, f->tof_meas.z_m);
        f->alt.zdot_ms = 0.0f;
    } else {
        hf_altitude_predict(&f->alt, dt, thrust_axis.z * thrust_prev / mass - HF_GRAVITY_MS2);
        if (tof_now) {
            float lag = (float)(int32_t)(in->t_us - f->pending_tof_t_us) * 1e-6f;
            hf_altitude_update(&f->alt, &f->tof_meas, lag);
        }
        if (on_ground && f->alt.z_m < f->cmd.ground_z_m) {
            /* spinning up on the gear: the floor pushes back but never pulls, so the filter
             * predicts the climb the moment thrust exceeds the weight (no wait for a ToF sample
             * to show the rise, which made the take-off overshoot) */
            f->alt.z_m = f->cmd.ground_z_m;
            if (f->alt.zdot_ms < 0.0f) f->alt.zdot_ms = 0.0f;
        }
    }

    /* --- lateral --- */
    HF_STAGE(HF_STAGE_LATERAL);
    if (lat_ground) {
        float x = f->lat.pos_m[0], y = f->lat.pos_m[1];
        hf_lateral_reset(&f->lat, x, y); /* velocity 0, position kept until the next take-off */
    } else {
        hf_lateral_predict(&f->lat, dt, thrust_axis.x * thrust_prev / mass, thrust_axis.y * thrust_prev / mass);
    }
    /* the flow frame in flight: its next step; with the budgeted schedule a step planned on a
     * frame's arrival tick is the new frame's integral (or the previous frame's update, which the
     * loop below finishes) */
    const bool flow_new_step = flow_step && scheduled && in->flow_new && f->flow_stage != 3u;
    if (flow_step && !(scheduled && in->flow_new)) flow_next_step(f, lat_ground, q_imu);
    if (in->flow_new) {
        /* a new frame before the previous one is done (frames faster than any optical-flow
         * sensor's, or busy ticks throughout): the previous one is finished first */
        while (f->flow_stage != 0u) flow_next_step(f, lat_ground, q_imu);
        f->pending_flow_t_us = in->flow_t_us;
        f->pending_flow_dx = in->flow_dx;
        f->pending_flow_dy = in->flow_dy;
        f->pending_flow_squal = in->flow_squal;
        f->flow_stage = 1u; /* its first step on a later tick */
        f->flow_wait = 0u;
        if (flow_new_step) flow_integrate(f, lat_ground); /* or now */
    } else if (scheduled && f->flow_stage != 0u) {
        f->flow_wait++; /* ticks since the frame arrived */
    }
    if (!lat_ground) hf_lateral_integrate(&f->lat, dt);

    /* --- commander --- */
    HF_STAGE(HF_STAGE_COMMANDER);
    f->nav.pos_m[0] = f->lat.pos_m[0];
    f->nav.pos_m[1] = f->lat.pos_m[1];
    f->nav.pos_m[2] = f->alt.z_m;
    f->nav.vel_ms[0] = f->lat.v_ms[0];
    f->nav.vel_ms[1] = f->lat.v_ms[1];
    f->nav.vel_ms[2] = f->alt.zdot_ms;
    if (use_ext) {
        /* nav_source 1: position from the external pose (x/y relative to the take-off origin),
         * velocity its filtered finite difference; the estimators above ran unchanged */
        f->nav.pos_m[0] = f->ext_pos_m[0] - f->ext_origin_m[0];
        f->nav.pos_m[1] = f->ext_pos_m[1] - f->ext_origin_m[1];
        f->nav.pos_m[2] = f->ext_pos_m[2];
        for (int i = 0; i < 3; ++i) f->nav.vel_ms[i] = f->ext_vel_ms[i];
    }
    /* the yaw only where the commander reads it (an atan2): roll/pitch hosts derive from q_thrust */
    if (outer_now || req_now || (fresh_in && !scheduled)) f->nav.yaw_rad = hf_q_yaw(f->q_thrust);
    uint8_t mode_before = f->cmd.mode;
    if (!scheduled) {
        hf_commander_receive(&f->cmd, command, &f->nav, in->t_us);
    } else {
        if (fresh_in) hf_commander_heartbeat(&f->cmd, in->t_us);
        if (fresh_in && command->request == HF_REQ_DISARM) hf_commander_request(&f->cmd, command, &f->nav, in->t_us);
        if (req_now) {
            hf_commander_request(&f->cmd, &f->req_cmd, &f->nav, f->req_t_us);
            f->req_pending = false;
        }
    }
    if (outer_now) hf_commander_advance(&f->cmd, &f->nav, outer_dt, in->t_us);
    if (f->cmd.mode == HF_MODE_TAKEOFF && mode_before != HF_MODE_TAKEOFF) start_takeoff(f);

    /* --- control --- */
    HF_STAGE(HF_STAGE_POSITION);
    uint8_t mode = f->cmd.mode;
    bool in_air = mode == HF_MODE_TAKEOFF || mode == HF_MODE_FLYING || mode == HF_MODE_LANDING;
    float lift[HF_NUM_MODULES]; /* set on both branches (an initialiser here was a memset call) */
    if (in_air) {
        bool lateral = f->cmd.lateral_engaged;
        bool integrate = lateral && mode != HF_MODE_LANDING;
        if (pos_now) hf_position_control_update(&f->pos_ctl, &f->cmd.sp, &f->nav, f->q_thrust, lateral, integrate, pos_dt);
        else hf_position_control_thrust(&f->pos_ctl, &f->cmd.sp, &f->nav, thrust_axis); /* its vertical loop now */
        HF_STAGE(HF_STAGE_ATTITUDE_CONTROL);
        /* a zero (+0) yaw rate rotates to exactly +0 for any finite attitude: skip the rotation */
        const float yr = f->cmd.sp.yaw_rate_rads;
        uint32_t yr_bits;
        memcpy(&yr_bits, &yr, sizeof yr_bits);
        hf_vec3_t w_des = yr_bits == 0u ? hf_v3(0.0f, 0.0f, 0.0f) : hf_q_rotate_inv_z(f->q_thrust, yr);
        hf_attitude_control_update(&f->att_ctl, f->q_thrust, f->att.rate_rads, f->pos_ctl.q_des, w_des);
        hf_vec3_t tau = hf_v3_add(f->att_ctl.torque_nm,
                                  hf_v3(p->cal.torque_trim_nm[0], p->cal.torque_trim_nm[1], p->cal.torque_trim_nm[2]));
        HF_STAGE(HF_STAGE_ALLOCATION);
        hf_allocate_update(&f->alloc, f->pos_ctl.thrust_n, tau);
        #pragma GCC unroll 4
        for (int i = 0; i < HF_NUM_MODULES; ++i) lift[i] = f->alloc.lift_n[i];
        if (mode == HF_MODE_TAKEOFF && !f->cmd.airborne && f->tof_meas.status == HF_TOF_OK &&
            f->tof_meas.z_m > f->cmd.ground_z_m + p->commander.liftoff_m &&
            f->alloc.achieved[0] > p->safety.thrust_min_airborne * mass * HF_GRAVITY_MS2)
            f->cmd.airborne = true; /* thrust near the weight and the ToF sees the rise: fly the filters */
    } else {
        hf_position_control_reset(&f->pos_ctl);
        memset(f->alloc.lift_n, 0, sizeof(f->alloc.lift_n));
        memset(f->alloc.achieved, 0, sizeof(f->alloc.achieved));
        #pragma GCC unroll 4
        for (int i = 0; i < HF_NUM_MODULES; ++i) lift[i] = 0.0f;
    }

    /* --- safety floor --- */
    HF_STAGE(HF_STAGE_OUTPUT);
    if (in_air && thrust_axis.z < f->cos_max_tilt) {
        f->fault = HF_FAULT_TILT;
        hf_commander_disarm(&f->cmd);
    }
    if (!state_finite(f)) {
        f->fault = HF_FAULT_NONFINITE;
        hf_commander_disarm(&f->cmd);
        reinit_estimators(f);
        hf_position_control_reset(&f->pos_ctl);
    }
    if (!f->alloc.ok) f->fault = HF_FAULT_ALLOCATION;
    bool enabled = in_air && f->cmd.mode != HF_MODE_DISARMED && f->alloc.ok;
    if (!enabled)
        for (int i = 0; i < HF_NUM_MODULES; ++i) lift[i] = 0.0f;
    hf_drive_update(&f->drive, &p->cal, lift, enabled, dt);
    f->thrust_cmd_n = enabled ? f->alloc.achieved[0] : 0.0f;

    /* --- outputs: finite and in range, whatever happened above --- */
    float amp_max = 0.5f * p->drive.max_peak_v;
    if (!(amp_max > 0.0f) || !hf_isfinitef(amp_max)) amp_max = 0.0f;
    #pragma GCC unroll 4
    for (int i = 0; i < HF_NUM_MODULES; ++i) {
        float a = enabled ? hf_clampf(f->drive.amplitude_v[i], 0.0f, amp_max) : 0.0f;
        out->amplitude_v[i] = a;
        out->offset_v[i] = a;
        out->lift_n[i] = enabled ? hf_clampf(lift[i], 0.0f, p->allocate.max_lift_n) : 0.0f;
    }
    out->phase_rad = hf_clampf(f->drive.phase_rad, 0.0f, 2.0f * HF_PI);
    out->mode = (uint8_t)f->cmd.mode;
    out->fault = f->fault;
    out->drive_enabled = enabled;
    HF_STAGE(HF_STAGE_STEP_END);
}
