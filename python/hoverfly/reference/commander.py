"""commander — arming state machine, setpoints, trajectories, operator increments;
commander.h / commander.c.

    DISARMED --takeoff--> TAKEOFF --reached--> FLYING --land--> LANDING --touchdown--> LANDED
    disarm (any state) -> DISARMED;  LANDED --takeoff--> TAKEOFF

TAKEOFF: the height setpoint follows a minimum-jerk climb from the ground reading to the target
over takeoff_s; lift-off ("airborne") is decided in flight.py (thrust near the weight and the ToF
liftoff_m above the ground reading); lateral feedback engages once airborne and lateral_engage_m
above the ground; FLYING once airborne, the climb is over and the height is within
takeoff_tolerance_m (or 2 s later anyway); never airborne by takeoff_s + takeoff_abort_s: abort
to LANDED.
FLYING: hold / goto (min-jerk) / trajectory (setpoints, figure eight, circle; phase rate ramped
over ramp_s) / operator rates; the height setpoint is kept in [ground + min_height, max_height].
LANDING: the setpoint descends at land_speed_ms to 1 cm below the ground reading; LANDED after
land_detect_s low (height and setpoint within land_detect_m of the ground) and slow.
Link watchdog: no fresh command for link_hold_s -> hold; for link_land_s -> land.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import hf_math as m
from .params import section

MODE_DISARMED, MODE_TAKEOFF, MODE_FLYING, MODE_LANDING, MODE_LANDED = range(5)
(REQ_NONE, REQ_TAKEOFF, REQ_LAND, REQ_DISARM, REQ_HOLD, REQ_GOTO, REQ_TRAJECTORY,
 REQ_OPERATOR) = range(8)
TRAJ_SETPOINTS, TRAJ_FIGURE8, TRAJ_CIRCLE = range(3)


@dataclass
class CommanderParams:
    takeoff_height_m: float
    takeoff_s: float
    lateral_engage_m: float
    liftoff_m: float
    takeoff_abort_s: float
    takeoff_tolerance_m: float
    land_speed_ms: float
    land_detect_m: float
    land_detect_speed_ms: float
    land_detect_s: float
    goto_speed_ms: float
    ramp_s: float
    max_rate_ms: float
    max_yaw_rate_rads: float
    link_hold_s: float
    link_land_s: float
    min_height_m: float
    max_height_m: float

    @classmethod
    def from_flat(cls, flat, prefix="commander"):
        return section(cls, flat, prefix)


@dataclass
class Command:
    """hf_command_t (what one packet from the ground station asks)."""
    fresh: bool = False
    request: int = REQ_NONE
    target_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    target_yaw_rad: float = 0.0
    traj_kind: int = TRAJ_SETPOINTS
    traj_a_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    traj_b_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    traj_period_s: float = 0.0
    traj_transition_s: float = 0.0
    traj_yaw_per_rev: float = 0.0
    rate: list = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])

    def copy(self) -> "Command":
        return Command(self.fresh, self.request, list(self.target_m), self.target_yaw_rad, self.traj_kind,
                       list(self.traj_a_m), list(self.traj_b_m), self.traj_period_s, self.traj_transition_s,
                       self.traj_yaw_per_rev, list(self.rate))


@dataclass
class Setpoint:
    """hf_setpoint_t."""
    pos_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ms: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acc_ms2: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_rad: float = 0.0
    yaw_rate_rads: float = 0.0


@dataclass
class Nav:
    """hf_nav_t: the estimate the commander and the position loop use."""
    pos_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ms: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_rad: float = 0.0


def min_jerk(u: float) -> tuple[float, float, float]:
    """s(u) = 10u^3 - 15u^4 + 6u^5 and its first two derivatives, u clamped to [0, 1]."""
    u = m.clampf(u, 0.0, 1.0)
    u2, v = u * u, 1.0 - u
    return (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * v * v, 60.0 * u * v * (1.0 - 2.0 * u))


def ramped_phase(t: float, omega: float, ramp: float) -> tuple[float, float, float]:
    """Phase of a periodic trajectory whose rate ramps smoothly from 0 to omega over ramp."""
    if ramp > 1e-3 and t < ramp:
        u = t / ramp
        return (omega * ramp * (u * u * u - 0.5 * u * u * u * u),
                omega * (3.0 * u * u - 2.0 * u * u * u),
                omega * (6.0 * u - 6.0 * u * u) / ramp)
    r = ramp if ramp > 1e-3 else 0.0
    return omega * (0.5 * r + (t - r)), omega, 0.0


@dataclass
class Commander:
    """hf_commander_t."""
    p: CommanderParams
    mode: int = MODE_DISARMED
    activity: int = REQ_HOLD
    sp: Setpoint = field(default_factory=Setpoint)
    traj: Command = field(default_factory=Command)
    t_activity_s: float = 0.0
    traj_phase: float = 0.0
    start_m: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    start_yaw_rad: float = 0.0
    goto_dur_s: float = 0.0
    goto_dyaw_rad: float = 0.0
    ground_z_m: float = 0.0
    since_fresh_s: float = 0.0
    now_us: int = 0
    activity_start_us: int = 0
    last_fresh_us: int = 0
    has_time: bool = False
    land_timer_s: float = 0.0
    operator_rate: list = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    # deferred requests (the budgeted schedule): the rates integrated from their arrival times
    deferred: bool = False
    op_t_us: int = 0
    op_pending: list = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    lateral_engaged: bool = False
    link_hold: bool = False
    airborne: bool = False
    takeoff_aborts: int = 0

    @classmethod
    def init(cls, p: CommanderParams) -> "Commander":
        return cls(p=p)

    # --- helpers (static functions in commander.c) ---

    def _hold_at(self, pos, yaw: float) -> None:
        """sp_hold_at: everything zero but the position and yaw."""
        self.sp = Setpoint(pos_m=[pos[0], pos[1], pos[2]], yaw_rad=yaw)

    def _start_activity(self, activity: int) -> None:
        self.activity = activity
        self.t_activity_s = 0.0
        self.activity_start_us = self.now_us
        self.traj_phase = 0.0
        self.start_m = list(self.sp.pos_m)
        self.start_yaw_rad = self.sp.yaw_rad

    def _start_landing(self) -> None:
        self.mode = MODE_LANDING
        self.land_timer_s = 0.0
        self.activity = REQ_LAND
        self.sp.vel_ms = [0.0, 0.0, 0.0]
        self.sp.acc_ms2 = [0.0, 0.0, 0.0]
        self.sp.yaw_rate_rads = 0.0

    def disarm(self) -> None:
        """Force DISARMED (safety floor)."""
        self.mode = MODE_DISARMED
        self.lateral_engaged = False
        self.airborne = False
        self.activity = REQ_HOLD
        self.operator_rate = [0.0, 0.0, 0.0, 0.0]

    def on_ground(self) -> bool:
        return (self.mode == MODE_DISARMED or self.mode == MODE_LANDED
                or (self.mode == MODE_TAKEOFF and not self.airborne))

    def _handle_request(self, c: Command, nav: Nav) -> None:
        p = self.p
        req = c.request
        if req == REQ_DISARM:
            self.disarm()
        elif req == REQ_TAKEOFF:
            if self.mode == MODE_DISARMED or self.mode == MODE_LANDED:
                self.mode = MODE_TAKEOFF
                self.ground_z_m = nav.pos_m[2]
                self._hold_at([0.0, 0.0, nav.pos_m[2]], nav.yaw_rad)  # lateral origin reset at take-off
                self._start_activity(REQ_TAKEOFF)
                h = c.target_m[2] if c.target_m[2] > 0.0 else p.takeoff_height_m
                self.traj = c.copy()
                self.traj.target_m[2] = m.clampf(h, self.ground_z_m + p.min_height_m, p.max_height_m)
                self.lateral_engaged = False
                self.airborne = False
                self.last_fresh_us = self.now_us
                self.since_fresh_s = 0.0
                self.link_hold = False
        elif req == REQ_LAND:
            if self.mode == MODE_TAKEOFF or self.mode == MODE_FLYING:
                self._start_landing()
        elif req == REQ_HOLD:
            if self.mode == MODE_FLYING:
                self._start_activity(REQ_HOLD)
                self._hold_at(self.sp.pos_m, self.sp.yaw_rad)
        elif req == REQ_GOTO or req == REQ_TRAJECTORY:
            if self.mode == MODE_FLYING:
                self._start_activity(req)
                self.traj = c.copy()
                if req == REQ_GOTO:
                    self._goto_plan()
        elif req == REQ_OPERATOR:
            if self.mode == MODE_FLYING:
                if self.activity != REQ_OPERATOR:
                    self._start_activity(REQ_OPERATOR)
                    self.operator_rate = [0.0, 0.0, 0.0, 0.0]
                    self.op_pending = [0.0, 0.0, 0.0, 0.0]
                    self.op_t_us = self.now_us
                elif self.deferred:
                    # the rates so far up to this request's arrival (negative past it)
                    dt = m.us_diff_s(self.now_us, self.op_t_us)
                    self.op_pending = [self.op_pending[i] + self.operator_rate[i] * dt for i in range(4)]
                    self.op_t_us = self.now_us
                self.operator_rate = [m.clampf(c.rate[i], -p.max_rate_ms, p.max_rate_ms) for i in range(3)]
                self.operator_rate.append(m.clampf(c.rate[3], -p.max_yaw_rate_rads, p.max_yaw_rate_rads))

    def _traj_setpoint(self) -> None:
        c, sp, t = self.traj, self.sp, self.t_activity_s
        period = c.traj_period_s if c.traj_period_s > 0.1 else 0.1
        A = [self.start_m[i] + c.traj_a_m[i] for i in range(3)]
        B = [self.start_m[i] + c.traj_b_m[i] for i in range(3)]
        sp.yaw_rad = self.start_yaw_rad
        sp.yaw_rate_rads = 0.0
        if c.traj_kind == TRAJ_SETPOINTS:
            cycles = t / period
            tau = t - period * float(math.trunc(cycles))  # time within the cycle ((int32_t) cast)
            leg = 0.5 * period
            ttr = m.clampf(c.traj_transition_s, 0.05, leg)
            frm, to = A, B
            if tau >= leg:
                tau -= leg
                frm, to = B, A
            dwell = leg - ttr
            sm, dsm, ddsm = min_jerk((tau - dwell) / ttr)
            if tau < dwell:
                dsm, ddsm = 0.0, 0.0
            for i in range(3):
                d = to[i] - frm[i]
                sp.pos_m[i] = frm[i] + d * sm
                sp.vel_ms[i] = d * dsm / ttr
                sp.acc_ms2[i] = d * ddsm / (ttr * ttr)
            return
        phi, dphi, ddphi = ramped_phase(t, 2.0 * m.PI / period, self.p.ramp_s)
        self.traj_phase = phi
        sn, cs = m.sincos(phi)
        s2, c2 = 2.0 * sn * cs, 1.0 - 2.0 * sn * sn  # sin and cos of 2 phi (the double angle, as commander.c)
        if c.traj_kind == TRAJ_FIGURE8:
            hw, hh = 0.5 * c.traj_b_m[0], 0.5 * c.traj_b_m[2]
            sp.pos_m = [A[0] + hw * sn, A[1], A[2] + hh * s2]
            sp.vel_ms = [hw * cs * dphi, 0.0, 2.0 * hh * c2 * dphi]
            sp.acc_ms2 = [hw * (-sn * dphi * dphi + cs * ddphi), 0.0,
                          2.0 * hh * (-2.0 * s2 * dphi * dphi + c2 * ddphi)]
        else:  # circle
            rx, ry = 0.5 * c.traj_b_m[0], 0.5 * c.traj_b_m[1]
            sp.pos_m = [A[0] + rx * (cs - 1.0), A[1] + ry * sn, A[2]]
            sp.vel_ms = [-rx * sn * dphi, ry * cs * dphi, 0.0]
            sp.acc_ms2 = [-rx * (cs * dphi * dphi + sn * ddphi), ry * (-sn * dphi * dphi + cs * ddphi), 0.0]
            sp.yaw_rad = m.wrap_pi(self.start_yaw_rad + c.traj_yaw_per_rev * phi)
            sp.yaw_rate_rads = c.traj_yaw_per_rev * dphi

    def _goto_plan(self) -> None:
        # the goto's constants, set when it starts (firmware goto_plan)
        c = self.traj
        dist2 = 0.0
        for i in range(3):
            d = c.target_m[i] - self.start_m[i]
            dist2 += d * d
        speed = self.p.goto_speed_ms if self.p.goto_speed_ms > 0.01 else 0.01
        dur = m.sqrt(dist2) / speed
        if dur < 0.5:
            dur = 0.5
        self.goto_dur_s = dur
        self.goto_dyaw_rad = m.wrap_pi(c.target_yaw_rad - self.start_yaw_rad)

    def _goto_setpoint(self) -> None:
        c = self.traj
        dur, dyaw = self.goto_dur_s, self.goto_dyaw_rad
        sm, dsm, ddsm = min_jerk(self.t_activity_s / dur)
        for i in range(3):
            d = c.target_m[i] - self.start_m[i]
            self.sp.pos_m[i] = self.start_m[i] + d * sm
            self.sp.vel_ms[i] = d * dsm / dur
            self.sp.acc_ms2[i] = d * ddsm / (dur * dur)
        self.sp.yaw_rad = m.wrap_pi(self.start_yaw_rad + dyaw * sm)
        self.sp.yaw_rate_rads = dyaw * dsm / dur
        if self.t_activity_s >= dur:
            end = list(c.target_m)
            yaw = m.wrap_pi(c.target_yaw_rad)
            self._start_activity(REQ_HOLD)
            self._hold_at(end, yaw)

    def _start_clock(self, now_us: int) -> None:
        if not self.has_time:
            self.has_time = True
            self.last_fresh_us = now_us
            self.activity_start_us = now_us
        self.now_us = now_us

    def heartbeat(self, now_us: int) -> None:
        """hf_commander_heartbeat: a packet arrived (the link watchdog)."""
        self._start_clock(now_us)
        self.last_fresh_us = now_us
        self.link_hold = False

    def request(self, cmd: Command, nav: Nav, t_us: int) -> None:
        """hf_commander_request: the command's request, as of its arrival time t_us."""
        self._start_clock(t_us)
        self._handle_request(cmd, nav)

    def receive(self, cmd: Command | None, nav: Nav, now_us: int) -> None:
        """hf_commander_receive: a fresh command's heartbeat and request (nothing otherwise)."""
        if cmd is None or not cmd.fresh:
            return
        self.heartbeat(now_us)
        self.request(cmd, nav, now_us)

    def update(self, cmd: Command | None, nav: Nav, dt: float, now_us: int) -> None:
        """Process a command (if any), advance the state machine and the setpoint to tick time
        now_us; timers are (int32)(now - start) differences of the tick clock, as in C."""
        self.receive(cmd, nav, now_us)
        self.advance(nav, dt, now_us)

    def advance(self, nav: Nav, dt: float, now_us: int) -> None:
        """hf_commander_advance: the state machine and the setpoint to now_us, dt after the last."""
        p = self.p
        self._start_clock(now_us)
        self.since_fresh_s = m.us_diff_s(now_us, self.last_fresh_us)
        in_air = self.mode == MODE_TAKEOFF or self.mode == MODE_FLYING
        if in_air and p.link_land_s > 0.0 and self.since_fresh_s > p.link_land_s:
            self._start_landing()
        elif in_air and p.link_hold_s > 0.0 and self.since_fresh_s > p.link_hold_s and not self.link_hold:
            self.link_hold = True
            if self.mode == MODE_FLYING:
                self._start_activity(REQ_HOLD)
                self._hold_at(self.sp.pos_m, self.sp.yaw_rad)
        self.t_activity_s = m.us_diff_s(now_us, self.activity_start_us)

        mode, sp = self.mode, self.sp
        if mode == MODE_DISARMED or mode == MODE_LANDED:
            self._hold_at(nav.pos_m, nav.yaw_rad)
            self.lateral_engaged = False
            self.airborne = False
        elif mode == MODE_TAKEOFF:
            dur = p.takeoff_s if p.takeoff_s > 0.1 else 0.1
            sm, dsm, ddsm = min_jerk(self.t_activity_s / dur)
            dz = self.traj.target_m[2] - self.ground_z_m
            sp.pos_m[2] = self.ground_z_m + dz * sm
            sp.vel_ms[2] = dz * dsm / dur
            sp.acc_ms2[2] = dz * ddsm / (dur * dur)
            if self.airborne and nav.pos_m[2] > self.ground_z_m + p.lateral_engage_m:
                self.lateral_engaged = True
            err = abs(nav.pos_m[2] - self.traj.target_m[2])
            if not self.airborne and self.t_activity_s >= dur + p.takeoff_abort_s:
                self.mode = MODE_LANDED  # never left the ground: stop before anything winds up
                self.takeoff_aborts += 1
                self.lateral_engaged = False
            elif self.airborne and self.t_activity_s >= dur and (err < p.takeoff_tolerance_m
                                                                 or self.t_activity_s >= dur + 2.0):
                self.mode = MODE_FLYING
                self.lateral_engaged = True
                self._start_activity(REQ_HOLD)
                self._hold_at(sp.pos_m, sp.yaw_rad)
        elif mode == MODE_FLYING:
            if self.activity == REQ_GOTO:
                self._goto_setpoint()
            elif self.activity == REQ_TRAJECTORY:
                self._traj_setpoint()
            elif self.activity == REQ_OPERATOR and not self.link_hold:
                if self.deferred:  # the rates' integral up to now from their arrival times
                    dt_op = m.us_diff_s(now_us, self.op_t_us)
                    d = [self.op_pending[i] + self.operator_rate[i] * dt_op for i in range(4)]
                    self.op_pending = [0.0, 0.0, 0.0, 0.0]
                    self.op_t_us = now_us
                else:
                    d = [self.operator_rate[i] * dt for i in range(4)]
                for i in range(3):
                    sp.pos_m[i] += d[i]
                    sp.vel_ms[i] = self.operator_rate[i]
                    sp.acc_ms2[i] = 0.0
                sp.yaw_rad = m.wrap_pi(sp.yaw_rad + d[3])
                sp.yaw_rate_rads = self.operator_rate[3]
            else:
                sp.vel_ms = [0.0, 0.0, 0.0]
                sp.acc_ms2 = [0.0, 0.0, 0.0]
                sp.yaw_rate_rads = 0.0
            sp = self.sp  # goto may have replaced it (hold at the target)
            lo, hi = self.ground_z_m + p.min_height_m, p.max_height_m
            if sp.pos_m[2] < lo or sp.pos_m[2] > hi:
                sp.pos_m[2] = m.clampf(sp.pos_m[2], lo, hi)
                sp.vel_ms[2] = 0.0
                sp.acc_ms2[2] = 0.0
        elif mode == MODE_LANDING:
            floor_z = self.ground_z_m - 0.01  # aim slightly below: press onto the surface
            if sp.pos_m[2] > floor_z:
                sp.pos_m[2] -= p.land_speed_ms * dt
                sp.vel_ms[2] = -p.land_speed_ms
            else:
                sp.pos_m[2] = floor_z
                sp.vel_ms[2] = 0.0
            vz = abs(nav.vel_ms[2])
            low = (nav.pos_m[2] < self.ground_z_m + p.land_detect_m
                   and sp.pos_m[2] < self.ground_z_m + p.land_detect_m)
            if low and vz < p.land_detect_speed_ms:
                self.land_timer_s += dt
            else:
                self.land_timer_s = 0.0
            if self.land_timer_s >= p.land_detect_s:
                self.mode = MODE_LANDED
                self.lateral_engaged = False
                self.airborne = False
