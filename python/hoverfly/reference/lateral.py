"""lateral — Kalman filter on x = [vx, vy] (world-frame horizontal velocity) and position by
integrating it; lateral.h / lateral.c.

Predict:  v = (1 - c dt) v + a_xy dt,   P = (1 - c dt)^2 P + (q dt)^2 I
Update with a flow-derived body velocity y (mm_flow):
    y = H v + R^T[0:2, 2] vz,   H = R^T[0:2, 0:2],   S = H P H^T + sigma^2 I,   K = P H^T S^-1
Gate (gate_sigma > 0): nu^T S^-1 nu > gate^2 rejects; det(S) <= 0 rejects.
Position: x += vx dt.
Tilt-bias states (bias_noise_ms2 > 0): b (heading frame) added to the model's acceleration,
F = [[d I, dt Rz], [0, I]], Pvb and Pbb beside P (lateral.h).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import hf_math as m
from .mm_flow import FLOW_OK, FLOW_REJECT_VALUE, FlowMeasurement
from .params import section


@dataclass
class LateralParams:
    accel_noise_ms2: float
    drag_per_s: float
    gate_sigma: float
    stale_s: float
    p0_v_m2s2: float
    gate_reset_after: float
    bias_noise_ms2: float
    p0_bias_ms2: float
    max_bias_ms2: float
    cov_lazy: float = 0.0  # 1: predict leaves the covariance to propagate() (lateral.h)
    release_thrust_frac: float = 0.0  # the take-off's ground hold ends at this thrust / weight (flight.c)

    @classmethod
    def from_flat(cls, flat, prefix="lateral"):
        return section(cls, flat, prefix)


@dataclass
class Lateral:
    """hf_lateral_t."""
    p: LateralParams
    v_ms: list = field(default_factory=lambda: [0.0, 0.0])
    pos_m: list = field(default_factory=lambda: [0.0, 0.0])
    P: list = field(default_factory=lambda: [[0.0, 0.0], [0.0, 0.0]])
    last_innovation_ms: list = field(default_factory=lambda: [0.0, 0.0])
    since_update_s: float = 0.0
    accepted: int = 0
    rejected: int = 0
    last_status: int = FLOW_OK
    valid: bool = False
    gate_run: int = 0
    gate_resets: int = 0
    bias_ms2: list = field(default_factory=lambda: [0.0, 0.0])
    Pvb: list = field(default_factory=lambda: [[0.0, 0.0], [0.0, 0.0]])
    Pbb: list = field(default_factory=lambda: [[0.0, 0.0], [0.0, 0.0]])
    heading_cs: list = field(default_factory=lambda: [1.0, 0.0])
    cov_dt_s: float = 0.0  # cov_lazy: the time the covariance has not been propagated over
    cov_q2: float = 0.0    # and those predicts' process noise, (accel_noise_ms2 dt)^2 each

    @classmethod
    def init(cls, p: LateralParams) -> "Lateral":
        s = cls(p=p)
        s.reset(0.0, 0.0)
        s.valid = False
        pb = p.p0_bias_ms2 * p.p0_bias_ms2
        s.Pbb = [[pb, 0.0], [0.0, pb]]
        s.heading_cs = [1.0, 0.0]
        return s

    def _has_bias(self) -> bool:
        return self.p.bias_noise_ms2 > 0.0

    def _clamp_bias(self, b: float) -> float:
        mx = self.p.max_bias_ms2
        return mx if b > mx else (-mx if b < -mx else b)

    def reset(self, x_m: float, y_m: float) -> None:
        self.v_ms = [0.0, 0.0]
        self.pos_m = [x_m, y_m]
        self.P = [[self.p.p0_v_m2s2, 0.0], [0.0, self.p.p0_v_m2s2]]
        self.Pvb = [[0.0, 0.0], [0.0, 0.0]]  # the bias and Pbb are kept
        self.cov_dt_s = 0.0
        self.cov_q2 = 0.0
        self.since_update_s = 0.0
        self.valid = True

    def _propagate_cov(self, dt: float, damp: float, q2: float) -> None:
        """propagate_cov in lateral.c: the covariance over dt, damping damp, process noise q2."""
        c, sn = self.heading_cs
        d2 = damp * damp
        p01 = self.P[0][1] * d2
        self.P = [[self.P[0][0] * d2 + q2, p01], [p01, self.P[1][1] * d2 + q2]]
        if self._has_bias():
            Pvb, Pbb = self.Pvb, self.Pbb
            M = [[Pvb[i][0] * c - Pvb[i][1] * sn, Pvb[i][0] * sn + Pvb[i][1] * c] for i in range(2)]
            N = [[c * Pbb[0][j] - sn * Pbb[1][j] for j in range(2)],
                 [sn * Pbb[0][j] + c * Pbb[1][j] for j in range(2)]]
            W = [[N[i][0] * c - N[i][1] * sn, N[i][0] * sn + N[i][1] * c] for i in range(2)]
            ddt, dt2 = damp * dt, dt * dt
            P = self.P
            p00 = P[0][0] + (ddt * (M[0][0] + M[0][0]) + dt2 * W[0][0])
            p01 = P[0][1] + (ddt * (M[0][1] + M[1][0]) + dt2 * W[0][1])
            p11 = P[1][1] + (ddt * (M[1][1] + M[1][1]) + dt2 * W[1][1])
            self.P = [[p00, p01], [p01, p11]]
            self.Pvb = [[damp * Pvb[i][j] + dt * N[i][j] for j in range(2)] for i in range(2)]
            qb2 = self.p.bias_noise_ms2 * self.p.bias_noise_ms2 * dt
            self.Pbb = [[Pbb[0][0] + qb2, Pbb[0][1]], [Pbb[1][0], Pbb[1][1] + qb2]]

    def predict(self, dt: float, ax: float, ay: float) -> None:
        damp = 1.0 - self.p.drag_per_s * dt
        c, sn = self.heading_cs
        if self._has_bias():
            b = self.bias_ms2
            ax += c * b[0] - sn * b[1]
            ay += sn * b[0] + c * b[1]
        self.v_ms = [self.v_ms[0] * damp + ax * dt, self.v_ms[1] * damp + ay * dt]
        q = self.p.accel_noise_ms2 * dt
        if self.p.cov_lazy > 0.5:
            self.cov_dt_s += dt
            self.cov_q2 += q * q
        else:
            self._propagate_cov(dt, damp, q * q)
        self.since_update_s += dt
        if self.since_update_s > self.p.stale_s:
            self.valid = False

    def propagate(self) -> None:
        """hf_lateral_propagate: the covariance over the predicts since the last propagation, as
        one step of their summed time with their summed process noise (cov_lazy)."""
        if not self.cov_dt_s > 0.0:
            return
        dt = self.cov_dt_s
        self._propagate_cov(dt, 1.0 - self.p.drag_per_s * dt, self.cov_q2)
        self.cov_dt_s = 0.0
        self.cov_q2 = 0.0

    def update(self, meas: FlowMeasurement, q: m.Quat, vz_ms: float) -> bool:
        self.last_status = meas.status
        if meas.status != FLOW_OK:
            self.rejected += 1
            return False
        # rows of R^T: body x and y axes expressed in the world frame
        bx = m.q_body_x_in_world(q)
        by = m.q_body_y_in_world(q)
        if self._has_bias():  # the heading frame of the bias: the body x axis, levelled
            n2 = bx[0] * bx[0] + bx[1] * bx[1]
            if n2 > 0.01:
                inv = 1.0 / m.sqrt(n2)
                self.heading_cs = [bx[0] * inv, bx[1] * inv]
        if meas.bound_axes:
            return self._update_bounded(meas, bx, by, vz_ms)
        H = ((bx[0], bx[1]), (by[0], by[1]))
        v, P = self.v_ms, self.P
        nu0 = meas.v_body_ms[0] - (H[0][0] * v[0] + H[0][1] * v[1] + bx[2] * vz_ms)
        nu1 = meas.v_body_ms[1] - (H[1][0] * v[0] + H[1][1] * v[1] + by[2] * vz_ms)
        PHt = [[P[i][0] * H[j][0] + P[i][1] * H[j][1] for j in range(2)] for i in range(2)]
        r = meas.sigma_ms * meas.sigma_ms
        S00 = H[0][0] * PHt[0][0] + H[0][1] * PHt[1][0] + r
        S01 = H[0][0] * PHt[0][1] + H[0][1] * PHt[1][1]
        S11 = H[1][0] * PHt[0][1] + H[1][1] * PHt[1][1] + r
        det = S00 * S11 - S01 * S01
        self.last_innovation_ms = [nu0, nu1]
        if not (det > 0.0):
            self.last_status = FLOW_REJECT_VALUE
            self.rejected += 1
            return False
        i00, i01, i11 = S11 / det, -S01 / det, S00 / det
        if self.p.gate_sigma > 0.0:
            d2 = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1)
            if d2 > self.p.gate_sigma * self.p.gate_sigma:
                self.gate_run += 1
                det_h = H[0][0] * H[1][1] - H[0][1] * H[1][0]
                if (self.p.gate_reset_after > 0.0 and self.gate_run >= self.p.gate_reset_after
                        and abs(det_h) > 0.1):
                    # locked out: start again from what the sensor says
                    y0 = meas.v_body_ms[0] - bx[2] * vz_ms
                    y1 = meas.v_body_ms[1] - by[2] * vz_ms
                    self.v_ms = [(H[1][1] * y0 - H[0][1] * y1) / det_h, (H[0][0] * y1 - H[1][0] * y0) / det_h]
                    self.P = [[r, 0.0], [0.0, r]]
                    self.Pvb = [[0.0, 0.0], [0.0, 0.0]]
                    self.gate_run = 0
                    self.gate_resets += 1
                    self.since_update_s = 0.0
                    self.valid = True
                    self.accepted += 1
                    return True
                self.rejected += 1
                return False
        self.gate_run = 0
        K = [[PHt[i][0] * i00 + PHt[i][1] * i01, PHt[i][0] * i01 + PHt[i][1] * i11] for i in range(2)]
        if self._has_bias():
            Pvb, Pbb, b = self.Pvb, self.Pbb, self.bias_ms2
            BHt = [[Pvb[0][i] * H[j][0] + Pvb[1][i] * H[j][1] for j in range(2)] for i in range(2)]
            Kb = [[BHt[i][0] * i00 + BHt[i][1] * i01, BHt[i][0] * i01 + BHt[i][1] * i11] for i in range(2)]
            self.bias_ms2 = [self._clamp_bias(b[0] + Kb[0][0] * nu0 + Kb[0][1] * nu1),
                             self._clamp_bias(b[1] + Kb[1][0] * nu0 + Kb[1][1] * nu1)]
            self.Pvb = [[Pvb[i][j] - (K[i][0] * BHt[j][0] + K[i][1] * BHt[j][1]) for j in range(2)]
                        for i in range(2)]
            b00 = Pbb[0][0] - (Kb[0][0] * BHt[0][0] + Kb[0][1] * BHt[0][1])
            b01 = Pbb[0][1] - (Kb[0][0] * BHt[1][0] + Kb[0][1] * BHt[1][1])
            b11 = Pbb[1][1] - (Kb[1][0] * BHt[1][0] + Kb[1][1] * BHt[1][1])
            self.Pbb = [[max(b00, 1e-10), b01], [b01, max(b11, 1e-10)]]
        self.v_ms = [v[0] + K[0][0] * nu0 + K[0][1] * nu1, v[1] + K[1][0] * nu0 + K[1][1] * nu1]
        n00 = P[0][0] - (K[0][0] * PHt[0][0] + K[0][1] * PHt[0][1])
        n01 = P[0][1] - (K[0][0] * PHt[1][0] + K[0][1] * PHt[1][1])
        n11 = P[1][1] - (K[1][0] * PHt[1][0] + K[1][1] * PHt[1][1])
        n00 = max(n00, 1e-10)
        n11 = max(n11, 1e-10)
        self.P = [[n00, n01], [n01, n11]]
        self.since_update_s = 0.0
        self.valid = True
        self.accepted += 1
        return True

    def _update_bounded(self, meas: FlowMeasurement, bx, by, vz_ms: float) -> bool:
        """A frame with a clamped axis: one scalar update per axis, x then y; a measured axis
        gated, a bound used (ungated) only where the estimate violates it (lateral.c)."""
        r = meas.sigma_ms * meas.sigma_ms
        used = False
        for i, b in enumerate((bx, by)):
            h0, h1 = b[0], b[1]
            v, P = self.v_ms, self.P
            nu = meas.v_body_ms[i] - (h0 * v[0] + h1 * v[1] + b[2] * vz_ms)
            self.last_innovation_ms[i] = nu
            ph0 = P[0][0] * h0 + P[0][1] * h1
            ph1 = P[1][0] * h0 + P[1][1] * h1
            S = h0 * ph0 + h1 * ph1 + r
            if not (S > 0.0):
                continue
            if (meas.bound_axes >> i) & 1:
                sgn = -1.0 if meas.rate_rads[i] < 0.0 else 1.0
                if not (sgn * nu > 0.0):  # the estimate already satisfies the bound: consistent
                    used = True
                    continue
            elif self.p.gate_sigma > 0.0 and nu * nu > self.p.gate_sigma * self.p.gate_sigma * S:
                continue
            k0, k1 = ph0 / S, ph1 / S
            if self._has_bias():
                Pvb, Pbb, bb = self.Pvb, self.Pbb, self.bias_ms2
                bh0 = Pvb[0][0] * h0 + Pvb[1][0] * h1
                bh1 = Pvb[0][1] * h0 + Pvb[1][1] * h1
                kb0, kb1 = bh0 / S, bh1 / S
                self.bias_ms2 = [self._clamp_bias(bb[0] + kb0 * nu), self._clamp_bias(bb[1] + kb1 * nu)]
                self.Pvb = [[Pvb[0][0] - k0 * bh0, Pvb[0][1] - k0 * bh1],
                            [Pvb[1][0] - k1 * bh0, Pvb[1][1] - k1 * bh1]]
                b01 = Pbb[0][1] - kb0 * bh1
                self.Pbb = [[Pbb[0][0] - kb0 * bh0, b01], [b01, Pbb[1][1] - kb1 * bh1]]
            self.v_ms = [v[0] + k0 * nu, v[1] + k1 * nu]
            n00 = max(P[0][0] - k0 * ph0, 1e-10)
            n01 = P[0][1] - k0 * ph1
            n11 = max(P[1][1] - k1 * ph1, 1e-10)
            self.P = [[n00, n01], [n01, n11]]
            used = True
        if not used:
            self.rejected += 1
            return False
        self.since_update_s = 0.0
        self.valid = True
        self.accepted += 1
        return True

    def integrate(self, dt: float) -> None:
        self.pos_m = [self.pos_m[0] + self.v_ms[0] * dt, self.pos_m[1] + self.v_ms[1] * dt]
