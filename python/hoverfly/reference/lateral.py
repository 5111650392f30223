"""lateral — Kalman filter on x = [vx, vy] (world-frame horizontal velocity) and position by
integrating it; lateral.h / lateral.c.

Predict:  v = (1 - c dt) v + a_xy dt,   P = (1 - c dt)^2 P + (q dt)^2 I
Update with a flow-derived body velocity y (mm_flow):
    y = H v + R^T[0:2, 2] vz,   H = R^T[0:2, 0:2],   S = H P H^T + sigma^2 I,   K = P H^T S^-1
Gate (gate_sigma > 0): nu^T S^-1 nu > gate^2 rejects; det(S) <= 0 rejects.
Position: x += vx dt.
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

    @classmethod
    def init(cls, p: LateralParams) -> "Lateral":
        s = cls(p=p)
        s.reset(0.0, 0.0)
        s.valid = False
        return s

    def reset(self, x_m: float, y_m: float) -> None:
        self.v_ms = [0.0, 0.0]
        self.pos_m = [x_m, y_m]
        self.P = [[self.p.p0_v_m2s2, 0.0], [0.0, self.p.p0_v_m2s2]]
        self.since_update_s = 0.0
        self.valid = True

    def predict(self, dt: float, ax: float, ay: float) -> None:
        damp = 1.0 - self.p.drag_per_s * dt
        self.v_ms = [self.v_ms[0] * damp + ax * dt, self.v_ms[1] * damp + ay * dt]
        q = self.p.accel_noise_ms2 * dt
        d2 = damp * damp
        p01 = self.P[0][1] * d2
        self.P = [[self.P[0][0] * d2 + q * q, p01], [p01, self.P[1][1] * d2 + q * q]]
        self.since_update_s += dt
        if self.since_update_s > self.p.stale_s:
            self.valid = False

    def update(self, meas: FlowMeasurement, q: m.Quat, vz_ms: float) -> bool:
        self.last_status = meas.status
        if meas.status != FLOW_OK:
            self.rejected += 1
            return False
        # rows of R^T: body x and y axes expressed in the world frame
        bx = m.q_rotate(q, (1.0, 0.0, 0.0))
        by = m.q_rotate(q, (0.0, 1.0, 0.0))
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
