"""mm_flow — optical-flow counts -> body-frame velocity, and the gyro history for derotation;
mm_flow.h / mm_flow.c.

Calibration maps raw counts to body-axis angles:
    phi_x = sign_x * scale * (swap ? dy : dx),   phi_y = sign_y * scale * (swap ? dx : dy)
and for a camera at body position r looking along body -z at distance D = h_cam / R33
(h_cam = z + (R r)_z) the flow rate over the window T is
    phi_x / T = (v_x + (w x r)_x) / D - w_y,    phi_y / T = (v_y + (w x r)_y) / D + w_x
so  v_x = D (phi_x/T + w_y) - (w x r)_x,   v_y = D (phi_y/T - w_x) - (w x r)_y,
with w the gyro integral over the latency-shifted window / T (use_window) or the current rate.
Gates, in this order: window, non-finite, quality, saturation, tilt, camera height.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import hf_math as m
from .params import section, vec

GYRO_HISTORY = 48  # HF_GYRO_HISTORY: 100 ms at 480 Hz

(FLOW_OK, FLOW_REJECT_VALUE, FLOW_REJECT_QUALITY, FLOW_REJECT_SATURATED, FLOW_REJECT_HEIGHT,
 FLOW_REJECT_TILT, FLOW_REJECT_WINDOW) = range(7)


@dataclass
class GyroHistory:
    """hf_gyro_history_t: a ring of the last GYRO_HISTORY bias-corrected rates, each covering
    (t_us - dt_s, t_us]."""
    t_us: list = field(default_factory=lambda: [0] * GYRO_HISTORY)
    dt_s: list = field(default_factory=lambda: [0.0] * GYRO_HISTORY)
    rate: list = field(default_factory=lambda: [m.ZERO3] * GYRO_HISTORY)
    angle_rad: list = field(default_factory=lambda: [m.ZERO3] * GYRO_HISTORY)  # rate * dt_s at push
    head: int = 0   # index of the newest sample
    count: int = 0

    def push(self, t_us: int, dt_s: float, rate_rads: m.Vec3) -> None:
        self.head = (self.head + 1) % GYRO_HISTORY
        self.t_us[self.head] = m.u32(t_us)
        self.dt_s[self.head] = dt_s
        self.rate[self.head] = tuple(rate_rads)
        self.angle_rad[self.head] = m.v3_scale(self.rate[self.head], dt_s)
        if self.count < GYRO_HISTORY:
            self.count += 1

    def integrate(self, t_start_us: int, t_end_us: int) -> m.Vec3:
        """Integral of the rate over [t_start, t_end] (rad), piecewise constant per sample; outside
        the stored span the nearest sample's rate is extended."""
        total = m.ZERO3
        if self.count == 0:
            return total
        # times in seconds relative to t_end (<= 0 inside the window)
        w0, w1 = m.us_diff_s(t_start_us, t_end_us), 0.0
        if not (w0 < w1):
            return total
        newest_end = oldest_start = 0.0
        for k in range(self.count):
            i = (self.head + GYRO_HISTORY - k) % GYRO_HISTORY
            e = m.us_diff_s(self.t_us[i], t_end_us)
            s = e - self.dt_s[i]
            if k == 0:
                newest_end = e
            oldest_start = s
            if s >= w0 and e <= w1:
                total = m.v3_add(total, self.angle_rad[i])  # wholly inside: its increment
            else:
                o = _overlap(s, e, w0, w1)
                if o > 0.0:
                    total = m.v3_add(total, m.v3_scale(self.rate[i], o))
            if s <= w0:
                break  # older samples lie before the window
        newest = self.head
        oldest = (self.head + GYRO_HISTORY - (self.count - 1)) % GYRO_HISTORY
        after = _overlap(newest_end, 1e9, w0, w1)
        if after > 0.0:
            total = m.v3_add(total, m.v3_scale(self.rate[newest], after))
        if oldest_start > w0:
            before = _overlap(-1e9, oldest_start, w0, w1)
            if before > 0.0:
                total = m.v3_add(total, m.v3_scale(self.rate[oldest], before))
        return total


def _overlap(a0: float, a1: float, b0: float, b1: float) -> float:
    lo = a0 if a0 > b0 else b0
    hi = a1 if a1 < b1 else b1
    return hi - lo if hi > lo else 0.0


@dataclass
class FlowParams:
    lever_m: tuple = vec(3)
    latency_s: float
    min_squal: float
    max_rate_rads: float
    min_height_m: float
    max_height_m: float
    max_tilt_rad: float
    max_window_s: float
    noise_rads: float
    use_lever_arm: float
    use_window: float
    sat_frac: float

    @classmethod
    def from_flat(cls, flat, prefix="flow"):
        return section(cls, flat, prefix)


@dataclass
class FlowTrig:
    """hf_flow_trig_t: the parameters' trigonometry, computed once (hf_flow_trig_init)."""
    cos_max_tilt: float = 1.0

    @classmethod
    def init(cls, p: "FlowParams") -> "FlowTrig":
        return cls(cos_max_tilt=m.sincos(p.max_tilt_rad)[1])


@dataclass
class FlowMeasurement:
    """hf_flow_measurement_t."""
    v_body_ms: list = field(default_factory=lambda: [0.0, 0.0])
    sigma_ms: float = 0.0
    rate_rads: list = field(default_factory=lambda: [0.0, 0.0])
    derot_rads: list = field(default_factory=lambda: [0.0, 0.0])
    status: int = FLOW_OK
    bound_axes: int = 0   # bit i: axis i clamped, v_body_ms[i] a bound in the sign of rate_rads[i]


def measure(p: FlowParams, cal, dx: int, dy: int, squal: int, window_s: float, w_window_rad: m.Vec3,
            w_now_rads: m.Vec3, z_m: float, q: m.Quat, trig: FlowTrig | None = None) -> FlowMeasurement:
    """window_s: T; w_window_rad: gyro integral over the shifted window (rad); w_now_rads: the
    current rate; z_m: estimated height of the body origin; cal: calibration.Calibration; trig:
    FlowTrig.init(p) (None: computed here), as hf_flow_measure's trig argument."""
    if trig is None:
        trig = FlowTrig.init(p)
    meas = FlowMeasurement(sigma_ms=1.0)
    if not (window_s > 1e-4) or window_s > p.max_window_s:
        meas.status = FLOW_REJECT_WINDOW
        return meas
    if not m.isfinite(z_m) or not m.q_isfinite(q) or not m.v3_isfinite(w_window_rad) or not m.v3_isfinite(w_now_rads):
        meas.status = FLOW_REJECT_VALUE
        return meas
    # raw sensor axes -> body axes, counts -> rad
    cx, cy = float(dx), float(dy)
    if cal.flow_swap_xy > 0.5:
        cx, cy = cy, cx
    inv_T = 1.0 / window_s
    meas.rate_rads = [cal.flow_sign_x * cal.flow_rad_per_count * cx * inv_T,
                      cal.flow_sign_y * cal.flow_rad_per_count * cy * inv_T]
    w = m.v3_scale(w_window_rad, inv_T) if p.use_window > 0.5 else tuple(w_now_rads)
    meas.derot_rads = [w[0], w[1]]

    if float(squal) < p.min_squal:
        meas.status = FLOW_REJECT_QUALITY
        return meas
    ar0, ar1 = abs(meas.rate_rads[0]), abs(meas.rate_rads[1])
    if p.sat_frac > 0.0:
        # a clamped axis reads low: keep it as a lower bound instead of a measurement
        lim = p.sat_frac * p.max_rate_rads
        meas.bound_axes = (1 if ar0 >= lim else 0) | (2 if ar1 >= lim else 0)
    elif ar0 > p.max_rate_rads or ar1 > p.max_rate_rads:
        meas.status = FLOW_REJECT_SATURATED
        return meas
    r33 = m.q_body_z_in_world(q)[2]
    if r33 < trig.cos_max_tilt or not (r33 > 0.1):
        meas.status = FLOW_REJECT_TILT
        return meas
    r = p.lever_m
    h_cam = z_m + m.q_rotate(q, r)[2]
    if h_cam < p.min_height_m or h_cam > p.max_height_m or not (h_cam > 1e-3):
        meas.status = FLOW_REJECT_HEIGHT
        return meas
    D = h_cam / r33
    wr = m.v3_cross(w, r) if p.use_lever_arm > 0.5 else m.ZERO3
    meas.v_body_ms = [D * (meas.rate_rads[0] + w[1]) - wr[0],
                      D * (meas.rate_rads[1] - w[0]) - wr[1]]
    # quantisation: one count over the window, uniform -> scale/sqrt(12); plus texture noise
    q_rads = cal.flow_rad_per_count * inv_T * 0.288675
    meas.sigma_ms = D * (p.noise_rads + q_rads)
    meas.status = FLOW_OK
    return meas
