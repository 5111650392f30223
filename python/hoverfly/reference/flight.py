"""flight — one 480 Hz tick of the flight software, in float64; flight.h / flight.c.

    sensors -> attitude (Mahony) -> altitude KF -> lateral KF -> position
            -> commander -> position control -> attitude control -> allocation -> DEA drive
            -> safety floor -> outputs

Same order of operations, gating, state machine, clamps and integer time arithmetic as
hf_flight_step; state fields carry the C names, so `Flight.get("att.q")` and the recorder of
`Flight.run` use the names of the binding's STATE table (firmware/ports/host/introspect.c).

    f = Flight(hoverfly.firmware.default_params("hoverfly"))
    out = f.step({"t_us": ..., "imu_new": True, ...}, {"fresh": True, "request": 1, ...})
    cols = f.run(inputs, commands, record=["att.q", "alt.z_m"])
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from . import hf_math as m
from .allocate import Allocate, AllocateParams
from .altitude import Altitude, AltitudeParams
from .attitude import Attitude, AttitudeParams
from .attitude_control import AttitudeControl, AttitudeControlParams
from .calibration import NUM_MODULES, Calibration
from .commander import (MODE_DISARMED, MODE_FLYING, MODE_LANDED, MODE_LANDING, MODE_TAKEOFF, REQ_DISARM, REQ_NONE,
                        Command, Commander, CommanderParams, Nav)
from .drive import Drive, DriveParams
from .lateral import Lateral, LateralParams
from .mm_flow import FlowMeasurement, FlowParams, FlowTrig, GyroHistory
from .mm_flow import measure as flow_measure
from .mm_tof import TOF_OK, TOF_REJECT_VALUE, TofMeasurement, TofParams, TofTrig
from .mm_tof import measure as tof_measure
from .params import complete, section
from .position_control import PositionControl, PositionControlParams
from .sensors import INPUT_FIELDS, Input, fields_from_mapping

# nav_source 1: velocity = finite difference of external samples through a first-order low-pass of
# this time constant; a gap longer than EXT_MAX_GAP_S resets it (flight.c HF_EXT_VEL_TAU_S/_GAP_S)
EXT_VEL_TAU_S = 0.02
EXT_MAX_GAP_S = 0.1
FLOW_MAX_WAIT = 1  # HF_FLOW_MAX_WAIT: busy ticks a flow frame's steps wait at most
TOF_MAX_WAIT = 4  # HF_TOF_MAX_WAIT: ticks a ToF sample waits at most for a free tick

# The budgeted schedule (params.outer_ticks > 1, flight.c plan_item): a tick's deferrable work and
# its cost in Cortex-M4 instructions beyond a usual tick's (flight.h HF_WORK_*, HF_TICK_BUDGET;
# flight.c HF_COST_*, HF_WAIT_*): the same integers, so the twin takes the same decisions.
WORK_FLOW, WORK_TOF, WORK_COMMANDER, WORK_POSITION, WORK_REQUEST = 1, 2, 4, 8, 16
TICK_BUDGET = 500
COST_FLOW_IN, COST_TOF_IN, COST_FRESH_IN, COST_CHANGED_IN = 60, 260, 0, 440
COST_FLOW_INTEGRATE, COST_FLOW_MEASURE, COST_FLOW_UPDATE, COST_TOF = 380, 420, 370, 210
COST_REQUEST, COST_COMMANDER, COST_POSITION = 330, 380, 370
WAIT_FLOW, WAIT_TOF, WAIT_REQUEST, WAIT_OUTER = 1, 4, 2, 3
RESERVE_TICKS = 8  # HF_RESERVE_TICKS: every this many ticks only the items that waited their limit

STACK_PAPER, STACK_HOVERFLY = 0, 1
FAULT_NONE, FAULT_TILT, FAULT_NONFINITE, FAULT_ALLOCATION = 0, 1, 2, 3

# (name, kind, count): the hf_command_t table of introspect.c
COMMAND_FIELDS = (
    ("fresh", "bool", 1), ("request", "u8", 1), ("target_m", "f32", 3), ("target_yaw_rad", "f32", 1),
    ("traj_kind", "u8", 1), ("traj_a_m", "f32", 3), ("traj_b_m", "f32", 3), ("traj_period_s", "f32", 1),
    ("traj_transition_s", "f32", 1), ("traj_yaw_per_rev", "f32", 1), ("rate", "f32", 4),
)
# hf_output_t
OUTPUT_FIELDS = (
    ("amplitude_v", "f32", NUM_MODULES), ("offset_v", "f32", NUM_MODULES), ("phase_rad", "f32", 1),
    ("lift_n", "f32", NUM_MODULES), ("mode", "u8", 1), ("fault", "u8", 1), ("drive_enabled", "bool", 1),
)


@dataclass
class SafetyParams:
    max_tilt_rad: float
    max_dt_s: float
    thrust_min_airborne: float

    @classmethod
    def from_flat(cls, flat, prefix="safety"):
        return section(cls, flat, prefix)


@dataclass
class FlightParams:
    """hf_flight_params_t, one dataclass per section."""
    stack: float
    attitude: AttitudeParams
    tof: TofParams
    altitude: AltitudeParams
    flow: FlowParams
    lateral: LateralParams
    commander: CommanderParams
    position: PositionControlParams
    attitude_control: AttitudeControlParams
    allocate: AllocateParams
    drive: DriveParams
    safety: SafetyParams
    cal: Calibration
    nav_source: float = 0.0  # 0 onboard estimates, 1 external pose
    outer_ticks: float = 1.0  # ticks per run of the commander and the position controller (flight.c)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any]) -> "FlightParams":
        return cls(stack=float(np.asarray(flat["stack"]).ravel()[0]),
                   attitude=AttitudeParams.from_flat(flat), tof=TofParams.from_flat(flat),
                   altitude=AltitudeParams.from_flat(flat), flow=FlowParams.from_flat(flat),
                   lateral=LateralParams.from_flat(flat), commander=CommanderParams.from_flat(flat),
                   position=PositionControlParams.from_flat(flat),
                   attitude_control=AttitudeControlParams.from_flat(flat),
                   allocate=AllocateParams.from_flat(flat), drive=DriveParams.from_flat(flat),
                   safety=SafetyParams.from_flat(flat), cal=Calibration.from_flat(flat),
                   nav_source=float(np.asarray(flat.get("nav_source", 0.0)).ravel()[0]),
                   outer_ticks=float(np.asarray(flat.get("outer_ticks", 1.0)).ravel()[0]))


@dataclass
class Output:
    """hf_output_t."""
    amplitude_v: list = field(default_factory=lambda: [0.0] * NUM_MODULES)
    offset_v: list = field(default_factory=lambda: [0.0] * NUM_MODULES)
    phase_rad: float = 0.0
    lift_n: list = field(default_factory=lambda: [0.0] * NUM_MODULES)
    mode: int = MODE_DISARMED
    fault: int = FAULT_NONE
    drive_enabled: bool = False

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name, _, _ in OUTPUT_FIELDS}


def command_from_mapping(values: Mapping[str, Any] | None) -> Command | None:
    if values is None:
        return None
    kw = fields_from_mapping(values, COMMAND_FIELDS)
    for k, v in kw.items():
        if isinstance(v, tuple):
            kw[k] = list(v)
    return Command(**kw)


class Flight:
    """hf_flight_t plus hf_flight_init / hf_flight_step, in double precision.

    params: the binding's flat dict (hoverfly.firmware.default_params(stack), edited as wanted);
    keys that are missing are filled from the C defaults of params["stack"] (or of `stack` when
    params is None). Values are rounded to float32, as the C struct stores them, so the twin and
    the C code run on the same numbers."""

    def __init__(self, params: Mapping[str, Any] | None = None, *, stack: Any = "hoverfly"):
        flat = complete(params) if params is not None else complete(None, stack)
        self.params = {k: _f32_param(v) for k, v in flat.items()}
        self.reset()

    def reset(self) -> None:
        """hf_flight_init with the same parameters."""
        p = self.p = FlightParams.from_flat(self.params)
        bias = tuple(p.cal.gyro_bias_rads)
        self.att = Attitude.init(p.attitude, bias)
        self.gyro_hist = GyroHistory()
        self.alt = Altitude.init(p.altitude)
        self.tof_meas = TofMeasurement()
        self.lat = Lateral.init(p.lateral)
        self.flow_meas = FlowMeasurement()
        self.cmd = Commander.init(p.commander)
        self.pos_ctl = PositionControl.init(p.position)
        self.att_ctl = AttitudeControl.init(p.attitude_control)
        self.drive = Drive.init(p.drive)
        self.drive.set_table(p.cal)
        self.nav = Nav()
        # the parameters' trigonometry, computed once (hf_flight_init)
        self.tof_trig = TofTrig.init(p.tof)
        self.flow_trig = FlowTrig.init(p.flow)
        self.cos_max_tilt = m.sincos(p.safety.max_tilt_rad)[1]
        self.q_trim = m.q_from_euler(p.cal.trim_roll_rad, p.cal.trim_pitch_rad, 0.0)
        self.q_thrust = self.q_trim
        self.thrust_cmd_n = 0.0
        self.time_s = 0.0
        self.dt_s = 0.0
        self.last_t_us = 0
        self.last_flow_t_us = 0
        self.ticks = 0
        self.nonfinite_inputs = 0
        self.fault = FAULT_NONE
        self.has_last_t = False
        self.has_last_flow = False
        # the flow frame being processed over two ticks: 0 none, 1 integral due, 2 update due
        self.flow_stage = 0
        self.flow_wait = 0
        self.pending_flow_window_s = 0.0
        self.pending_flow_w_int = (0.0, 0.0, 0.0)
        # a ToF sample waiting for a tick without a flow step; this tick's measurement work
        self.tof_pending = False
        self.tof_wait = 0
        self.pending_tof_reliability = 0
        self.pending_tof_t_us = 0
        self.pending_tof_distance_m = 0.0
        self.tick_work = 0
        self.tick_load = 0
        # the budgeted schedule (outer_ticks > 1): the commander's and the controller's clocks, a
        # latched request
        ot = p.outer_ticks
        self.outer_every = (int(ot) if ot < 16.0 else 16) if ot >= 2.0 else 1
        self.cmd.deferred = self.outer_every > 1
        self.outer_since = 0
        self.outer_dt_s = 0.0
        self.pos_due = False
        self.pos_wait = 0
        self.pos_dt_s = 0.0
        self.req_pending = False
        self.req_wait = 0
        self.req_t_us = 0
        self.req_cmd = Command()
        self.cmd_last = Command()  # the last fresh command's body (command_changed in flight.c)
        self.cmd_changed = 0  # the changed fields' mask (flight.c)
        self.chg_run = 0  # ticks in a row with a changed command (up to 2)
        self.pending_flow_squal = 0
        self.pending_flow_dx = 0
        self.pending_flow_dy = 0
        self.pending_flow_t_us = 0
        # external pose (nav_source 1; flight.c)
        self.ext_pos_m = [0.0, 0.0, 0.0]
        self.ext_quat = (0.0, 0.0, 0.0, 0.0)
        self.ext_origin_m = [0.0, 0.0]
        self.ext_vel_ms = [0.0, 0.0, 0.0]
        self.ext_q_now = (0.0, 0.0, 0.0, 0.0)
        self.ext_t_us = 0
        self.has_ext = False
        self.alloc = Allocate.init(p.allocate)
        self.ok = self.alloc.ok  # hf_flight_init's return value
        if not self.ok:
            self.fault = FAULT_ALLOCATION

    @property
    def euler_rad(self) -> list:
        """Roll, pitch, yaw of q_thrust: not computed on board any more (only the yaw is used, as
        nav.yaw_rad); hosts derive it from q_thrust, as the binding does."""
        return list(m.q_to_euler(self.q_thrust))

    # --- helpers (static functions in flight.c) ---

    def _reinit_estimators(self) -> None:
        bias = self.att.bias_prior_rads
        self.att = Attitude.init(self.p.attitude, bias)
        self.gyro_hist = GyroHistory()
        self.alt = Altitude.init(self.p.altitude)
        self.lat = Lateral.init(self.p.lateral)
        self.has_last_flow = False
        self.flow_stage = 0

    def _flow_integrate(self, on_ground: bool) -> None:
        """flow_integrate in flight.c: step 1 of a flow frame, its window and gyro integral."""
        p = self.p
        t_us = self.pending_flow_t_us
        self.flow_stage = 0
        if self.has_last_flow and not on_ground:
            lat_us = m.seconds_to_us_round(m.clampf(p.flow.latency_s, 0.0, 0.05))
            self.pending_flow_window_s = m.us_diff_s(t_us, self.last_flow_t_us)
            self.pending_flow_w_int = self.gyro_hist.integrate(m.u32(self.last_flow_t_us - lat_us), m.u32(t_us - lat_us))
            self.flow_stage = 2
        self.last_flow_t_us = t_us
        self.has_last_flow = True

    def _flow_measure(self, on_ground: bool, q_imu) -> None:
        """flow_measure in flight.c: the budgeted schedule's step 2, the measurement (the lateral
        covariance brought up to now first)."""
        p = self.p
        self.flow_stage = 0
        if on_ground:
            return
        self.lat.propagate()
        self.flow_meas = flow_measure(p.flow, p.cal, self.pending_flow_dx, self.pending_flow_dy,
                                      self.pending_flow_squal, self.pending_flow_window_s, self.pending_flow_w_int,
                                      self.att.rate_rads, self.alt.z_m, q_imu, trig=self.flow_trig)
        self.flow_stage = 3

    def _flow_lateral_update(self, on_ground: bool, q_imu) -> None:
        """flow_lateral_update in flight.c: step 3, the lateral update."""
        self.flow_stage = 0
        if on_ground:
            return
        self.lat.update(self.flow_meas, q_imu, self.alt.zdot_ms)

    def _flow_update(self, on_ground: bool, q_imu) -> None:
        """flow_update in flight.c: the paper stack's step 2, the measurement and the update."""
        self._flow_measure(on_ground, q_imu)
        if self.flow_stage == 3:
            self._flow_lateral_update(on_ground, q_imu)

    def _command_changed(self, c: Command) -> int:
        """command_changed in flight.c: the fields (all but fresh) that differ from the last fresh
        body's, as a mask: bit k for word k of hf_command_t (each element of an array its own word,
        request and traj_kind one word each); 0 when the body is the same."""
        def words(x: Command) -> list:
            out = []
            for k, v in vars(x).items():
                if k != "fresh":
                    out.extend(v if isinstance(v, (list, tuple)) else [v])
            return out

        mask = 0
        for k, (a, b) in enumerate(zip(words(c), words(self.cmd_last))):
            if a != b:
                mask |= 1 << k
        if mask:
            self.cmd_last = Command(**{k: (list(v) if isinstance(v, list) else v) for k, v in vars(c).items()})
        return mask

    def _flow_next_step(self, on_ground: bool, q_imu) -> None:
        """flow_next_step in flight.c: the pending frame's next step."""
        if self.flow_stage == 1:
            self._flow_integrate(on_ground)
        elif self.flow_stage == 3:
            self._flow_lateral_update(on_ground, q_imu)
        elif self.outer_every > 1:
            self._flow_measure(on_ground, q_imu)
        else:
            self._flow_update(on_ground, q_imu)

    @staticmethod
    def _item_cost(item: int, stage: int) -> int:
        """item_cost in flight.c."""
        if item == WORK_FLOW:
            return COST_FLOW_INTEGRATE if stage == 1 else COST_FLOW_MEASURE if stage == 2 else COST_FLOW_UPDATE
        return {WORK_TOF: COST_TOF, WORK_REQUEST: COST_REQUEST, WORK_COMMANDER: COST_COMMANDER,
                WORK_POSITION: COST_POSITION}.get(item, 0)

    def _plan_item(self, inp: Input, request_in: bool, load: int) -> int:
        """plan_item in flight.c: the tick's one deferrable item (WORK_*, 0 for none): the previous
        frame's lateral update on a frame's arrival, an item that waited its limit (longer after
        changed commands), then (but on every RESERVE_TICKS-th tick) the first that fits the budget
        beside what arrived."""
        if inp.flow_new and self.flow_stage == 3:
            return WORK_FLOW
        every = self.outer_every
        stage = 1 if inp.flow_new else self.flow_stage
        cmd_due = self.outer_since >= every
        req = self.req_pending and not request_in
        x = self.chg_run
        if stage != 0 and not inp.flow_new and (stage == 1 or self.flow_wait >= WAIT_FLOW + x):
            return WORK_FLOW
        if self.tof_pending and self.tof_wait >= WAIT_TOF + x:
            return WORK_TOF
        if req and self.req_wait >= WAIT_REQUEST + x:
            return WORK_REQUEST
        if cmd_due and self.outer_since >= every + WAIT_OUTER + x:
            return WORK_COMMANDER
        if self.pos_due and self.pos_wait >= WAIT_OUTER + x:
            return WORK_POSITION
        if load >= TICK_BUDGET or self.ticks % RESERVE_TICKS == 0:
            return 0
        room = TICK_BUDGET - load
        if stage != 0 and self._item_cost(WORK_FLOW, stage) <= room:
            return WORK_FLOW
        if self.tof_pending and COST_TOF <= room:
            return WORK_TOF
        if req and COST_REQUEST <= room:
            return WORK_REQUEST
        if cmd_due and COST_COMMANDER <= room:
            return WORK_COMMANDER
        if self.pos_due and COST_POSITION <= room:
            return WORK_POSITION
        return 0

    def _state_finite(self) -> bool:
        fin = m.isfinite
        return (m.q_isfinite(self.att.q) and fin(self.alt.z_m) and fin(self.alt.zdot_ms)
                and fin(self.lat.v_ms[0]) and fin(self.lat.v_ms[1]) and fin(self.lat.pos_m[0])
                and fin(self.lat.pos_m[1]) and fin(self.pos_ctl.thrust_n) and m.v3_isfinite(self.att_ctl.torque_nm)
                and fin(self.alt.P[0][0]) and fin(self.lat.P[0][0]) and fin(self.lat.P[1][1]))

    # --- the tick ---

    def step_struct(self, inp: Input, command: Command | None) -> Output:
        """hf_flight_step on already-converted structs."""
        p = self.p
        dt = m.us_diff_s(inp.t_us, self.last_t_us) if self.has_last_t else 0.0
        dt = m.clampf(dt, 0.0, p.safety.max_dt_s)
        self.last_t_us = inp.t_us
        self.has_last_t = True
        self.dt_s = dt
        self.time_s += dt
        self.ticks += 1
        mass = p.position.mass_kg
        thrust_prev = self.thrust_cmd_n
        drive_was_on = any(a > 0.0 for a in self.drive.amplitude_v)

        # --- attitude ---
        if inp.imu_new:
            t_prev = self.att.last_t_us
            had_prev = self.att.has_last_t
            if self.att.update(inp.imu_t_us, inp.gyro_rads, inp.acc_ms2, m.div(thrust_prev, mass) if drive_was_on else 0.0):
                imu_dt = m.us_diff_s(inp.imu_t_us, t_prev) if had_prev else 0.0
                self.gyro_hist.push(inp.imu_t_us, m.clampf(imu_dt, 0.0, p.attitude.max_dt_s), self.att.rate_rads)
            else:
                self.nonfinite_inputs += 1
        q_imu = self.att.q
        self.q_thrust = m.q_mul(q_imu, self.q_trim)
        # --- external pose: only with nav_source 1, its only use (flight.c) ---
        if inp.ext_new and p.nav_source > 0.5:
            if m.q_isfinite(tuple(inp.ext_quat)) and all(m.isfinite(v) for v in inp.ext_pos_m):
                qe = m.q_normalize(tuple(inp.ext_quat))
                sdt = m.us_diff_s(inp.ext_t_us, self.ext_t_us) if self.has_ext else 0.0
                for i in range(3):
                    if 0.0 < sdt < EXT_MAX_GAP_S:
                        v = (inp.ext_pos_m[i] - self.ext_pos_m[i]) / sdt
                        self.ext_vel_ms[i] += (v - self.ext_vel_ms[i]) * (sdt / (sdt + EXT_VEL_TAU_S))
                    elif sdt > 0.0:
                        self.ext_vel_ms[i] = 0.0
                    self.ext_pos_m[i] = inp.ext_pos_m[i]
                self.ext_quat = qe
                self.ext_t_us = inp.ext_t_us
                self.has_ext = True
            else:
                self.nonfinite_inputs += 1
        use_ext = p.nav_source > 0.5 and self.has_ext
        if use_ext:
            w_int = self.gyro_hist.integrate(self.ext_t_us, self.att.last_t_us)
            self.ext_q_now = m.q_normalize(m.q_mul(m.q_mul(self.ext_quat, m.q_conj(self.q_trim)), m.q_from_rotvec(w_int)))
            self.q_thrust = m.q_mul(self.ext_q_now, self.q_trim)
        thrust_axis = m.q_body_z_in_world(self.q_thrust)
        on_ground = self.cmd.on_ground()
        # the lateral estimate's ground hold: on the gear, until the take-off's thrust nears the
        # weight (lateral.release_thrust_frac > 0; 0: until airborne), as flight.c
        lat_ground = on_ground
        rf = p.lateral.release_thrust_frac
        if lat_ground and self.cmd.mode == MODE_TAKEOFF and rf > 0.0 and thrust_prev > rf * mass * m.GRAVITY_MS2:
            lat_ground = False

        # --- the tick's deferrable work (flight.c): the paper stack's schedule (outer_ticks 1: a
        # flow frame's step or a ToF sample per tick, a ToF sample waits for a tick without a flow
        # step, the outer loop every tick) or the budgeted one (plan_item)
        fresh_in = command is not None and bool(command.fresh)
        busy_in = inp.tof_new or inp.flow_new or fresh_in
        if inp.tof_new:
            if not self.tof_pending:
                self.tof_wait = 0
            self.tof_pending = True
            self.pending_tof_t_us = inp.tof_t_us
            self.pending_tof_distance_m = inp.tof_distance_m
            self.pending_tof_reliability = inp.tof_reliability
        scheduled = self.outer_every > 1
        self.outer_dt_s += dt
        self.pos_dt_s += dt
        if self.outer_since < 255:
            self.outer_since += 1
        fresh_cost = 0
        self.cmd_changed = self._command_changed(command) if fresh_in else 0
        self.chg_run = 0 if not self.cmd_changed else min(self.chg_run + 1, 2)
        if fresh_in:
            fresh_cost = COST_CHANGED_IN if scheduled and self.cmd_changed else COST_FRESH_IN
        load = (COST_FLOW_IN if inp.flow_new else 0) + (COST_TOF_IN if inp.tof_new else 0) + fresh_cost
        outer_now = pos_now = True
        req_now = False
        if not scheduled:
            # the ToF sample first, unless a flow frame has waited long enough; a ToF sample may
            # run on its own arrival tick
            flow_forced = self.flow_stage != 0 and self.flow_wait >= FLOW_MAX_WAIT
            tof_now = self.tof_pending and ((not inp.flow_new and not flow_forced) or self.tof_wait >= TOF_MAX_WAIT)
            flow_step = self.flow_stage != 0 and (flow_forced or (not busy_in and not tof_now))
            if self.flow_stage != 0 and not flow_step:
                self.flow_wait += 1
            if self.tof_pending and not tof_now:
                self.tof_wait += 1
            self.tick_work = (WORK_FLOW if flow_step else 0) | (WORK_TOF if tof_now else 0)
            self.tick_load = (load + ((COST_FLOW_INTEGRATE if self.flow_stage == 1 else COST_FLOW_MEASURE + COST_FLOW_UPDATE)
                                      if flow_step else 0) + (COST_TOF if tof_now else 0))
        else:
            # a request latched for a tick with room; the heartbeat and a disarm at once, and
            # nothing of a request latched before the disarm
            request_in = fresh_in and command.request not in (REQ_NONE, REQ_DISARM)
            if fresh_in and command.request == REQ_DISARM:
                self.req_pending = False
            if request_in:
                if self.req_pending:
                    self.cmd.request(self.req_cmd, self.nav, self.req_t_us)  # never two
                self.req_cmd = Command(**{k: (list(v) if isinstance(v, list) else v)
                                          for k, v in vars(command).items()})
                self.req_t_us = inp.t_us
                self.req_pending = True
                self.req_wait = 0
            item = self._plan_item(inp, request_in, load)
            flow_step = item == WORK_FLOW
            tof_now = item == WORK_TOF
            req_now = item == WORK_REQUEST
            outer_now = item == WORK_COMMANDER
            pos_now = item == WORK_POSITION
            self.tick_work = item
            self.tick_load = load + self._item_cost(item, 1 if inp.flow_new and self.flow_stage != 3 else self.flow_stage)
            if self.tof_pending and not tof_now:
                self.tof_wait += 1
            if self.req_pending and not req_now and not request_in:
                self.req_wait += 1
            if self.pos_due and not pos_now:
                self.pos_wait += 1
        outer_dt, pos_dt = self.outer_dt_s, self.pos_dt_s
        if outer_now:
            self.outer_since = 0
            self.outer_dt_s = 0.0
            if scheduled:
                self.pos_due = True
        if pos_now:
            self.pos_dt_s = 0.0
            self.pos_due = False
            self.pos_wait = 0

        # --- altitude ---
        if tof_now:
            self.tof_pending = False
            self.tof_meas = tof_measure(p.tof, self.pending_tof_distance_m, p.cal.tof_offset_m,
                                        self.pending_tof_reliability, q_imu, trig=self.tof_trig)
            if self.tof_meas.status == TOF_REJECT_VALUE:
                self.nonfinite_inputs += 1
        resting = self.cmd.mode in (MODE_DISARMED, MODE_LANDED)
        if resting:
            # on the gear, unpowered: the process model (thrust vs weight) does not hold; track
            # the reading
            if tof_now and self.tof_meas.status == TOF_OK:
                self.alt.reset(self.tof_meas.z_m)
            self.alt.zdot_ms = 0.0
        else:
            self.alt.predict(dt, m.div(thrust_axis[2] * thrust_prev, mass) - m.GRAVITY_MS2)
            if tof_now:
                lag = m.us_diff_s(inp.t_us, self.pending_tof_t_us)
                self.alt.update(self.tof_meas, lag)
            if on_ground and self.alt.z_m < self.cmd.ground_z_m:
                # spinning up on the gear: the floor pushes back but never pulls
                self.alt.z_m = self.cmd.ground_z_m
                if self.alt.zdot_ms < 0.0:
                    self.alt.zdot_ms = 0.0

        # --- lateral ---
        if lat_ground:
            self.lat.reset(self.lat.pos_m[0], self.lat.pos_m[1])  # velocity 0, position kept
        else:
            self.lat.predict(dt, m.div(thrust_axis[0] * thrust_prev, mass), m.div(thrust_axis[1] * thrust_prev, mass))
        # a flow frame over two ticks (flight.c): its first or second step (with the budgeted
        # schedule, of the frame arriving on this tick when one does)
        flow_new_step = flow_step and scheduled and inp.flow_new and self.flow_stage != 3
        if flow_step and not (scheduled and inp.flow_new):
            self._flow_next_step(lat_ground, q_imu)
        if inp.flow_new:
            # a new frame before the previous one is done: the previous one is finished first
            while self.flow_stage != 0:
                self._flow_next_step(lat_ground, q_imu)
            self.pending_flow_t_us = inp.flow_t_us
            self.pending_flow_dx = inp.flow_dx
            self.pending_flow_dy = inp.flow_dy
            self.pending_flow_squal = inp.flow_squal
            self.flow_stage = 1  # its first step on a later tick
            self.flow_wait = 0
            if flow_new_step:
                self._flow_integrate(lat_ground)  # or now
        elif scheduled and self.flow_stage != 0:
            self.flow_wait += 1  # ticks since the frame arrived
        if not lat_ground:
            self.lat.integrate(dt)

        # --- commander ---
        nav = self.nav
        nav.pos_m = [self.lat.pos_m[0], self.lat.pos_m[1], self.alt.z_m]
        nav.vel_ms = [self.lat.v_ms[0], self.lat.v_ms[1], self.alt.zdot_ms]
        if use_ext:
            nav.pos_m = [self.ext_pos_m[0] - self.ext_origin_m[0], self.ext_pos_m[1] - self.ext_origin_m[1],
                         self.ext_pos_m[2]]
            nav.vel_ms = list(self.ext_vel_ms)
        # the yaw only where the commander reads it; roll/pitch: derived on the host (euler_rad)
        if outer_now or req_now or (fresh_in and not scheduled):
            nav.yaw_rad = m.q_yaw(self.q_thrust)
        mode_before = self.cmd.mode
        if not scheduled:
            self.cmd.receive(command, nav, inp.t_us)
        else:
            if fresh_in:
                self.cmd.heartbeat(inp.t_us)
            if fresh_in and command.request == REQ_DISARM:
                self.cmd.request(command, nav, inp.t_us)
            if req_now:
                self.cmd.request(self.req_cmd, nav, self.req_t_us)
                self.req_pending = False
        if outer_now:
            self.cmd.advance(nav, outer_dt, inp.t_us)
        if self.cmd.mode == MODE_TAKEOFF and mode_before != MODE_TAKEOFF:
            # take-off: lateral origin here, integrators empty, faults cleared (no fast-gain
            # restart: in flight the accelerometer sees the thrust axis, not gravity)
            self.lat.reset(0.0, 0.0)
            nav.pos_m[0] = 0.0
            nav.pos_m[1] = 0.0
            if self.has_ext:
                self.ext_origin_m = [self.ext_pos_m[0], self.ext_pos_m[1]]
            self.pos_ctl.reset()
            self.pos_ctl.q_des = self.q_thrust  # until the controller's first run
            self.fault = FAULT_NONE

        # --- control ---
        mode = self.cmd.mode
        in_air = mode in (MODE_TAKEOFF, MODE_FLYING, MODE_LANDING)
        lift = [0.0] * NUM_MODULES
        if in_air:
            lateral = self.cmd.lateral_engaged
            integrate = lateral and mode != MODE_LANDING
            if pos_now:
                self.pos_ctl.update(self.cmd.sp, nav, self.q_thrust, lateral, integrate, pos_dt)
            else:
                self.pos_ctl.thrust(self.cmd.sp, nav, thrust_axis)  # its vertical loop now
            w_des = m.q_rotate_inv_z(self.q_thrust, self.cmd.sp.yaw_rate_rads)
            self.att_ctl.update(self.q_thrust, self.att.rate_rads, self.pos_ctl.q_des, w_des)
            tau = m.v3_add(self.att_ctl.torque_nm, tuple(p.cal.torque_trim_nm))
            self.alloc.update(self.pos_ctl.thrust_n, tau)
            lift = list(self.alloc.lift_n)
            if (mode == MODE_TAKEOFF and not self.cmd.airborne and self.tof_meas.status == TOF_OK
                    and self.tof_meas.z_m > self.cmd.ground_z_m + p.commander.liftoff_m
                    and self.alloc.achieved[0] > p.safety.thrust_min_airborne * mass * m.GRAVITY_MS2):
                self.cmd.airborne = True  # thrust near the weight and the ToF sees the rise: fly the filters
        else:
            self.pos_ctl.reset()
            self.alloc.lift_n = [0.0] * NUM_MODULES
            self.alloc.achieved = [0.0] * 4

        # --- safety floor ---
        if in_air and thrust_axis[2] < self.cos_max_tilt:
            self.fault = FAULT_TILT
            self.cmd.disarm()
        if not self._state_finite():
            self.fault = FAULT_NONFINITE
            self.cmd.disarm()
            self._reinit_estimators()
            self.pos_ctl.reset()
        if not self.alloc.ok:
            self.fault = FAULT_ALLOCATION
        enabled = in_air and self.cmd.mode != MODE_DISARMED and self.alloc.ok
        if not enabled:
            lift = [0.0] * NUM_MODULES
        self.drive.update(p.cal, lift, enabled, dt)
        self.thrust_cmd_n = self.alloc.achieved[0] if enabled else 0.0

        # --- outputs: finite and in range, whatever happened above ---
        out = Output()
        amp_max = 0.5 * p.drive.max_peak_v
        if not (amp_max > 0.0) or not m.isfinite(amp_max):
            amp_max = 0.0
        out.amplitude_v = [m.clampf(a, 0.0, amp_max) if enabled else 0.0 for a in self.drive.amplitude_v]
        out.offset_v = list(out.amplitude_v)
        out.lift_n = [m.clampf(lift[i], 0.0, p.allocate.max_lift_n) if enabled else 0.0 for i in range(NUM_MODULES)]
        out.phase_rad = m.clampf(self.drive.phase_rad, 0.0, 2.0 * m.PI)
        out.mode = self.cmd.mode
        out.fault = self.fault
        out.drive_enabled = enabled
        return out

    def step(self, input: Mapping[str, Any], command: Mapping[str, Any] | None = None) -> dict:
        """One tick from dicts of C field names (missing fields are zero); returns the hf_output_t
        fields as a dict. command None: no packet this tick (the C code's NULL command)."""
        return self.step_struct(Input(**fields_from_mapping(input, INPUT_FIELDS)),
                                command_from_mapping(command)).as_dict()

    # --- state by C name ---

    def get(self, name: str):
        """A state field by its C path ("att.q", "cmd.sp.pos_m", "euler_rad", ...), or a
        parameter as "params.<name>"."""
        if name.startswith("params.") and name[7:] in self.params:
            return self.params[name[7:]]
        obj: Any = self
        for part in name.split("."):
            if part == "p" or part.startswith("_"):
                obj = None  # the params copies inside sub-structs are not state fields
                break
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if obj is None or callable(obj) or isinstance(obj, (FlightParams, dict)):
            raise KeyError(f"unknown state field {name!r}")
        return obj

    def run(self, inputs: Mapping[str, Any], commands: Mapping[str, Any] | None = None,
            record: Iterable[str] = ()) -> dict:
        """Step through N ticks, like hoverfly.firmware.Flight.run.

        inputs / commands: {field: array} with one row per tick (an array field as (N, count), or
        per element as "gyro_rads[0]"), scalars broadcast, missing fields 0; N comes from the
        inputs. Returns {output field and recorded state field: (N,) or (N, count) float64 array};
        a recorded state field that shares an output's name is returned as "state.<name>"."""
        in_cols, n = _columns(inputs, INPUT_FIELDS, "inputs", None)
        cmd_cols, _ = _columns(commands or {}, COMMAND_FIELDS, "commands", n)
        if isinstance(record, str):
            record = [record]
        record = list(dict.fromkeys(record))
        widths = {name: len(_flatten(self.get(name))) for name in record}  # unknown names fail here
        out_rows = {name: [] for name, _, _ in OUTPUT_FIELDS}
        rec_rows = {name: [] for name in record}
        for k in range(n):
            inp = Input(**{name: col[k] for name, col in in_cols.items()})
            cmd = Command(**{name: (list(col[k]) if isinstance(col[k], tuple) else col[k])
                             for name, col in cmd_cols.items()})
            out = self.step_struct(inp, cmd)
            for name, rows in out_rows.items():
                rows.append(getattr(out, name))
            for name, rows in rec_rows.items():
                rows.append(_flatten(self.get(name)))
        result = {}
        for name, _, count in OUTPUT_FIELDS:
            result[name] = np.asarray(out_rows[name], dtype=np.float64).reshape((n,) if count == 1 else (n, count))
        out_names = {name for name, _, _ in OUTPUT_FIELDS}
        for name in record:
            w = widths[name]
            arr = np.asarray(rec_rows[name], dtype=np.float64).reshape((n,) if w == 1 else (n, w))
            result["state." + name if name in out_names else name] = arr
        return result


def _f32_param(v):
    a = np.asarray(v, dtype=np.float64)
    r = a.astype(np.float32).astype(np.float64)
    return float(r) if r.ndim == 0 else r.ravel().tolist()


def _columns(cols: Mapping[str, Any], table, what: str, n: int | None):
    """The columns of one struct as per-row Python values of the C field types (hf_field_set
    conversion), from {field or "field[i]": array or scalar}; missing fields are zero."""
    from .sensors import convert

    spec = {name: (kind, count) for name, kind, count in table}
    full = {name: np.zeros(count) for name, (_, count) in spec.items()}  # per-field default rows
    given = {}
    for key, value in cols.items():
        name, idx = key, None
        if key not in spec:
            base, _, rest = key.partition("[")
            if base in spec and rest.endswith("]") and rest[:-1].isdigit() and int(rest[:-1]) < spec[base][1]:
                name, idx = base, int(rest[:-1])
            else:
                raise KeyError(f"{what}: unknown field {key!r} (see hoverfly.reference.INPUT_FIELDS / COMMAND_FIELDS)")
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim > 0:
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ValueError(f"{what}[{key!r}] has {arr.shape[0]} rows, expected N = {n}")
        given.setdefault(name, []).append((idx, arr))
    if n is None:
        raise ValueError(f"{what}: cannot tell N (the number of ticks): give at least one array")
    out = {}
    for name, parts in given.items():
        kind, count = spec[name]
        a = np.broadcast_to(full[name], (n, count)).copy()
        for idx, arr in parts:
            if idx is None:
                a[:] = arr.reshape(n, count) if arr.ndim > 0 else arr
            else:
                a[:, idx] = arr.reshape(n) if arr.ndim > 0 else arr
        if kind == "f32":
            rows = a.astype(np.float32).astype(np.float64).tolist()
        else:
            rows = [[convert(x, kind) for x in r] for r in a.tolist()]
        out[name] = [r[0] for r in rows] if count == 1 else [tuple(r) for r in rows]
    return out, n


def _flatten(v) -> list:
    """A state value as a flat list of numbers (tuples, lists, 2-D lists row-major)."""
    if isinstance(v, (list, tuple)):
        flat = []
        for x in v:
            flat.extend(_flatten(x))
        return flat
    return [float(v)]
