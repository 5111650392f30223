"""attitude — Mahony explicit complementary filter (gyro + accelerometer); attitude.h / attitude.c.

    w_hat   = w_m - b_prior - b_int                    (bias-corrected body rate)
    v_hat   = R(q)^T e_z                               (world up, predicted in the body frame)
    e       = (a_m / |a_m|) x v_hat                    (correction axis)
    b_int  <- clamp(b_int - ki * w * e * dt, +-bias_limit)   (after the startup window only)
    q      <- normalize(q (x) exp(0.5 * (w_hat + k * w * e) * dt))

k = kp_startup during the first startup_s, kp afterwards; w in [0, 1] is the accelerometer
weight (gates on | |a| - g | and | |a| - T/m |). The correction uses an optional first-order
low-pass of a_m (alpha = dt / (tau + dt)). A non-finite sample is rejected; a non-finite state
restarts from the next accelerometer sample.

World-frame accelerometer filter (acc_world_lpf_hz > 0, after the start-up window):
    a'  = a_c + (w_hat * (dt - tau_acc)) x a_c    (a_c's attitude: the step's end, minus its lag)
    f  <- f + g (R(q) a' - f),          g = c dt / (1 + c dt),  c = 2 pi acc_world_lpf_hz
    e   = R(q)^T (f_y, -f_x, 0) / |f|,  w = 1 (the gates act during start-up only, which ends
                                        when the drive starts)
Rest detection (rest_bias_hz > 0): low-passes w_lp, a_lp (rest_lpf_hz) of the raw samples with the
drive off (held with it on); at rest
when |w - w_lp| < rest_gyro_rads and |a - a_lp| < rest_acc_ms2 held for rest_min_s with the drive
off; then b_rest <- b_rest + k w_hat, k = min(1, 2 pi rest_bias_hz dt), if |b_rest + w_hat| (the bias
this sample shows) is inside bias_limit; the integral frozen; b_rest is subtracted only while the
drive is off. A corrupted q, accelerometer low-pass or bias restarts from the sample; corrupted
low-passes of the world filter and the rest detector restart in place.
"""
from __future__ import annotations

from dataclasses import dataclass

from . import hf_math as m
from .params import section


@dataclass
class AttitudeParams:
    kp: float
    ki: float
    kp_startup: float
    startup_s: float
    bias_limit_rads: float
    acc_gate_g_frac: float
    acc_gate_thrust_frac: float
    acc_lpf_hz: float
    max_dt_s: float
    acc_world_lpf_hz: float
    rest_lpf_hz: float
    rest_gyro_rads: float
    rest_acc_ms2: float
    rest_min_s: float
    rest_bias_hz: float

    @classmethod
    def from_flat(cls, flat, prefix="attitude"):
        return section(cls, flat, prefix)


@dataclass
class Attitude:
    """hf_attitude_t (field names as in C, so the recorder finds "att.q", "att.rate_rads", ...)."""
    p: AttitudeParams
    q: m.Quat = m.IDENTITY
    rate_rads: m.Vec3 = m.ZERO3
    bias_int_rads: m.Vec3 = m.ZERO3
    bias_prior_rads: m.Vec3 = m.ZERO3
    acc_filt_ms2: m.Vec3 = m.ZERO3
    error: m.Vec3 = m.ZERO3
    acc_weight: float = 1.0
    time_s: float = 0.0
    last_t_us: int = 0
    rejected_samples: int = 0
    initialized: bool = False
    has_last_t: bool = False
    at_rest: bool = False
    acc_world_ms2: m.Vec3 = m.ZERO3
    gyro_lp_rads: m.Vec3 = m.ZERO3
    acc_lp_ms2: m.Vec3 = m.ZERO3
    bias_rest_rads: m.Vec3 = m.ZERO3
    rest_s: float = 0.0

    @classmethod
    def init(cls, p: AttitudeParams, bias_prior_rads: m.Vec3) -> "Attitude":
        return cls(p=p, bias_prior_rads=tuple(bias_prior_rads))

    def restart_convergence(self) -> None:
        self.time_s = 0.0

    def _start(self, gyro: m.Vec3, acc: m.Vec3) -> None:
        """(Re)start from one sample: tilt from the accelerometer, zero yaw, the memories on it."""
        self.q = quat_from_accel(acc)
        self.acc_filt_ms2 = tuple(acc)
        self.acc_world_ms2 = m.q_rotate(self.q, acc)
        self.gyro_lp_rads = tuple(gyro)
        self.acc_lp_ms2 = tuple(acc)
        self.rest_s = 0.0
        self.at_rest = False
        self.initialized = True
        self.time_s = 0.0
        self.rate_rads = m.v3_sub(gyro, self.bias_prior_rads)

    def _recover(self, gyro: m.Vec3, acc: m.Vec3) -> None:
        """A corrupted state: forget the learned biases, restart from this sample."""
        self.bias_int_rads = m.ZERO3
        self.bias_rest_rads = m.ZERO3
        self._start(gyro, acc)

    def update(self, t_us: int, gyro: m.Vec3, acc: m.Vec3, specific_thrust_ms2: float) -> bool:
        """One IMU sample; returns False when it was rejected (non-finite)."""
        p = self.p
        if not m.v3_isfinite(gyro) or not m.v3_isfinite(acc):
            self.rejected_samples += 1
            return False
        # q and the accelerometer low-pass are checked here, the biases through the rate below
        corrupt = not m.q_isfinite(self.q) or not m.v3_isfinite(self.acc_filt_ms2)
        dt = m.us_diff_s(t_us, self.last_t_us) if self.has_last_t else 0.0
        self.last_t_us = m.u32(t_us)
        self.has_last_t = True
        dt = m.clampf(dt, 0.0, p.max_dt_s)

        if corrupt:
            self._recover(gyro, acc)
            return True
        if not self.initialized:
            self._start(gyro, acc)
            return True

        tau_acc = 0.0
        if p.acc_lpf_hz > 0.0:
            tau_acc = 1.0 / (2.0 * m.PI * p.acc_lpf_hz)
            alpha = dt / (tau_acc + dt)
            self.acc_filt_ms2 = m.v3_add(self.acc_filt_ms2, m.v3_scale(m.v3_sub(acc, self.acc_filt_ms2), alpha))
        else:
            self.acc_filt_ms2 = tuple(acc)

        flying = specific_thrust_ms2 > 0.0
        rate = m.v3_sub(m.v3_sub(gyro, self.bias_prior_rads), self.bias_int_rads)
        if not flying:
            rate = m.v3_sub(rate, self.bias_rest_rads)
        if not m.v3_isfinite(rate):  # a corrupted bias (the samples are finite)
            self._recover(gyro, acc)
            return True
        self.rate_rads = rate

        if p.rest_bias_hz > 0.0:
            if flying:
                # never at rest with the drive on: the low-passes hold, the deviations are
                # skipped; a corrupted low-pass restarts on the first drive-off sample
                self.rest_s = 0.0
                self.at_rest = False
            else:
                g_rest = lpf_gain(p.rest_lpf_hz, dt)
                self.gyro_lp_rads = m.v3_add(self.gyro_lp_rads, m.v3_scale(m.v3_sub(gyro, self.gyro_lp_rads), g_rest))
                self.acc_lp_ms2 = m.v3_add(self.acc_lp_ms2, m.v3_scale(m.v3_sub(acc, self.acc_lp_ms2), g_rest))
                dg = m.v3_sub(gyro, self.gyro_lp_rads)
                da = m.v3_sub(acc, self.acc_lp_ms2)
                dg2, da2 = m.v3_dot(dg, dg), m.v3_dot(da, da)
                if not m.isfinite(dg2 + da2):  # a corrupted low-pass restarts from this sample
                    self.gyro_lp_rads = tuple(gyro)
                    self.acc_lp_ms2 = tuple(acc)
                    dg2 = da2 = 0.0
                    self.rest_s = 0.0
                still = dg2 < p.rest_gyro_rads * p.rest_gyro_rads and da2 < p.rest_acc_ms2 * p.rest_acc_ms2
                self.rest_s = self.rest_s + dt if still else 0.0
                self.at_rest = still and self.rest_s >= p.rest_min_s
            if self.at_rest:
                # the bias this sample shows (b_rest + rate), learned if inside the bias limit
                target = m.v3_add(self.bias_rest_rads, rate)
                if m.v3_dot(target, target) < p.bias_limit_rads * p.bias_limit_rads:
                    k = min(2.0 * m.PI * p.rest_bias_hz * dt, 1.0)
                    self.bias_rest_rads = m.v3_add(self.bias_rest_rads, m.v3_scale(rate, k))

        q = self.q
        a = self.acc_filt_ms2
        e = m.ZERO3
        w = 0.0
        world = p.acc_world_lpf_hz > 0.0
        # the fast start-up gain on the bench only: with the world filter it ends when the drive starts
        startup = self.time_s < p.startup_s and not (world and flying)
        if world:
            # the sample where the attitude was when it was taken: the end of this step, minus the
            # accelerometer low-pass's lag
            a_then = m.v3_add(a, m.v3_cross(m.v3_scale(rate, dt - tau_acc), a))
            a_w = m.q_rotate(q, a_then)
            if startup or not m.v3_isfinite(self.acc_world_ms2):
                self.acc_world_ms2 = a_w
            else:
                g_w = lpf_gain(p.acc_world_lpf_hz, dt)
                self.acc_world_ms2 = m.v3_add(self.acc_world_ms2, m.v3_scale(m.v3_sub(a_w, self.acc_world_ms2), g_w))
        if world and not startup:
            f = self.acc_world_ms2
            fn = m.v3_norm(f)
            if fn > 1e-3:
                inv = 1.0 / fn
                e = m.q_rotate_inv(q, (f[1] * inv, -f[0] * inv, 0.0))
                w = 1.0
        else:
            an = m.v3_norm(a)
            if an > 1e-3:
                w = gate_weight(abs(an - m.GRAVITY_MS2), p.acc_gate_g_frac)
                if specific_thrust_ms2 > 0.0:
                    w *= gate_weight(abs(an - specific_thrust_ms2), p.acc_gate_thrust_frac)
                v_hat = m.q_world_up_in_body(q)
                e = m.v3_cross(m.v3_scale(a, 1.0 / an), v_hat)
        self.error = e
        self.acc_weight = w

        kp = p.kp_startup if startup else p.kp
        if p.ki > 0.0 and not startup and not self.at_rest:
            b = m.v3_sub(self.bias_int_rads, m.v3_scale(e, p.ki * w * dt))
            self.bias_int_rads = clamp_v3(b, p.bias_limit_rads)

        omega = m.v3_add(rate, m.v3_scale(e, kp * w))
        self.q = m.q_normalize(m.q_mul(q, m.q_from_rotvec(m.v3_scale(omega, dt))))
        self.time_s += dt
        return True


def quat_from_accel(a: m.Vec3) -> m.Quat:
    """Tilt that maps body "up" (the normalised specific force) to world z, zero yaw."""
    n = m.v3_norm(a)
    if not (n > 1e-3):
        return m.IDENTITY
    u = m.v3_scale(a, 1.0 / n)
    roll = m.atan2(u[1], u[2])
    pitch = m.atan2(-u[0], m.sqrt(u[1] * u[1] + u[2] * u[2]))
    return m.q_from_euler(roll, pitch, 0.0)


def clamp_v3(v: m.Vec3, lim: float) -> m.Vec3:
    return (m.clampf(v[0], -lim, lim), m.clampf(v[1], -lim, lim), m.clampf(v[2], -lim, lim))


def lpf_gain(hz: float, dt: float) -> float:
    """First-order low-pass gain c dt / (1 + c dt), c = 2 pi hz (the C code's lpf_gain)."""
    cdt = 2.0 * m.PI * hz * dt
    return cdt / (1.0 + cdt)


def gate_weight(deviation: float, frac: float) -> float:
    """1 - deviation / (frac g), clamped to [0, 1]; frac <= 0 switches the gate off."""
    if not (frac > 0.0):
        return 1.0
    return m.clampf(1.0 - deviation / (frac * m.GRAVITY_MS2), 0.0, 1.0)
