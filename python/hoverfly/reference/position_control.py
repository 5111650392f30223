"""position_control — setpoint + estimate -> collective thrust and desired attitude;
position_control.h / position.c.

    a_des = a_ff + kp (p_sp - p) + kd (v_sp - v) + ki int(p_sp - p) + c_drag v_sp   (xy)
    a_des = a_ff + kp (p_sp - p) + kd (v_sp - v) + ki int(p_sp - p)                 (z)
The integrals run only while `integrate` is set and the last output was not saturated, clamped at
i_limit; the lateral terms (and lateral integrals) are zero until `lateral`. Then |a_xy| and
|a_z| are limited, f = m (a_des + g e_z) with f_z >= 0.1 g, |f_h| <= f_z tan(max_tilt),
T = f . (R e_z) clamped to [0, max_thrust]; the desired attitude has body z along f and the
setpoint yaw.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import hf_math as m
from .commander import Nav, Setpoint
from .params import section


@dataclass
class PositionControlParams:
    mass_kg: float
    kp_xy: float
    kd_xy: float
    ki_xy: float
    i_limit_xy_ms2: float
    kp_z: float
    kd_z: float
    ki_z: float
    i_limit_z_ms2: float
    max_tilt_rad: float
    max_accel_xy_ms2: float
    max_accel_z_ms2: float
    drag_per_s: float
    max_thrust_n: float

    @classmethod
    def from_flat(cls, flat, prefix="position"):
        return section(cls, flat, prefix)


@dataclass
class PositionControl:
    """hf_position_control_t."""
    p: PositionControlParams
    integral: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acc_des_ms2: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    thrust_n: float = 0.0
    q_des: m.Quat = m.IDENTITY
    saturated: bool = False
    sin_max_tilt: float = 0.0  # of p.max_tilt_rad, computed once at init
    cos_max_tilt: float = 1.0
    # sin/cos of half the yaw setpoint yaw_sp_rad (the C code caches them; here computed each tick)
    yaw_sp_rad: float = 0.0
    sin_half_yaw: float = 0.0
    cos_half_yaw: float = 1.0
    f_des: tuple = (0.0, 0.0, 0.0)  # the last update's desired specific force (thrust() between updates)

    @classmethod
    def init(cls, p: PositionControlParams) -> "PositionControl":
        st, ct = m.sincos(p.max_tilt_rad)
        return cls(p=p, sin_max_tilt=st, cos_max_tilt=ct)

    def reset(self) -> None:
        """Integrators and outputs to zero (q_des is kept, as in C)."""
        self.integral = [0.0, 0.0, 0.0]
        self.acc_des_ms2 = [0.0, 0.0, 0.0]
        self.thrust_n = 0.0
        self.saturated = False
        self.f_des = (0.0, 0.0, 0.0)

    def thrust(self, sp: Setpoint, nav: Nav, bz) -> None:
        """hf_position_control_thrust: between updates, the vertical loop on this tick's estimate
        and the thrust for the current attitude (the horizontal force and q_des the update's)."""
        p = self.p
        az = sp.acc_ms2[2] + p.kp_z * (sp.pos_m[2] - nav.pos_m[2]) + p.kd_z * (sp.vel_ms[2] - nav.vel_ms[2]) + self.integral[2]
        az = m.clampf(az, -p.max_accel_z_ms2, p.max_accel_z_ms2)
        fz = max(az + m.GRAVITY_MS2, 0.1 * m.GRAVITY_MS2)
        thrust = p.mass_kg * (self.f_des[0] * bz[0] + self.f_des[1] * bz[1] + fz * bz[2])
        self.thrust_n = m.clampf(thrust, 0.0, p.max_thrust_n)

    def update(self, sp: Setpoint, nav: Nav, q: m.Quat, lateral: bool, integrate: bool, dt: float) -> None:
        p = self.p
        e = [sp.pos_m[i] - nav.pos_m[i] for i in range(3)]
        ev = [sp.vel_ms[i] - nav.vel_ms[i] for i in range(3)]
        # conditional integration: only in flight and not while the last output saturated
        if integrate and not self.saturated:
            for i in range(2):
                self.integral[i] = m.clampf(self.integral[i] + p.ki_xy * e[i] * dt, -p.i_limit_xy_ms2, p.i_limit_xy_ms2)
            self.integral[2] = m.clampf(self.integral[2] + p.ki_z * e[2] * dt, -p.i_limit_z_ms2, p.i_limit_z_ms2)
        a = [0.0, 0.0, 0.0]
        if lateral:
            for i in range(2):
                a[i] = (sp.acc_ms2[i] + p.kp_xy * e[i] + p.kd_xy * ev[i] + self.integral[i]
                        + p.drag_per_s * sp.vel_ms[i])
        else:
            self.integral[0] = 0.0
            self.integral[1] = 0.0
        a[2] = sp.acc_ms2[2] + p.kp_z * e[2] + p.kd_z * ev[2] + self.integral[2]
        sat = False
        ah = m.sqrt(a[0] * a[0] + a[1] * a[1])
        if ah > p.max_accel_xy_ms2:
            k = m.div(p.max_accel_xy_ms2, ah)
            a[0] *= k
            a[1] *= k
            sat = True
        if a[2] > p.max_accel_z_ms2 or a[2] < -p.max_accel_z_ms2:
            a[2] = m.clampf(a[2], -p.max_accel_z_ms2, p.max_accel_z_ms2)
            sat = True
        self.acc_des_ms2 = list(a)
        fx, fy, fz = a[0], a[1], a[2] + m.GRAVITY_MS2
        if fz < 0.1 * m.GRAVITY_MS2:  # never ask to fly upside down
            fz = 0.1 * m.GRAVITY_MS2
            sat = True
        # tilt limit: |f_h| <= f_z tan(max_tilt)
        st, ct = self.sin_max_tilt, self.cos_max_tilt
        fh = m.sqrt(fx * fx + fy * fy)
        fh_max = m.div(fz * st, ct)
        if fh > fh_max:
            k = m.div(fh_max, fh)
            fx *= k
            fy *= k
            sat = True
        f = (fx, fy, fz)
        self.f_des = f
        thrust = p.mass_kg * m.v3_dot(f, m.q_body_z_in_world(q))
        if thrust > p.max_thrust_n or thrust < 0.0:
            thrust = m.clampf(thrust, 0.0, p.max_thrust_n)
            sat = True
        self.thrust_n = thrust
        self.saturated = sat
        # desired attitude: yaw about world z, then the shortest tilt taking e_z to f (yaw frame)
        sy, cy = m.sincos(0.5 * sp.yaw_rad)
        self.yaw_sp_rad, self.sin_half_yaw, self.cos_half_yaw = sp.yaw_rad, sy, cy
        # q_rotate_inv(q_yaw, f/|f|) and q_mul(q_yaw, q_tilt) for q_yaw = (cy, 0, 0, sy) and q_tilt's
        # zero z, the products of zero components left out, as firmware/src/control/position.c does
        v = m.v3_scale(f, m.div(1.0, m.v3_norm(f)))
        tx, ty = 2.0 * (sy * v[1]), 2.0 * -(sy * v[0])
        b3 = ((v[0] + tx * cy) + sy * ty, (v[1] + ty * cy) - sy * tx, v[2])
        qt = m.q_normalize((1.0 + b3[2], -b3[1], b3[0], 0.0))
        self.q_des = (cy * qt[0], cy * qt[1] - sy * qt[2], cy * qt[2] + sy * qt[1], sy * qt[0])
