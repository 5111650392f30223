"""hf_math — vector/quaternion algebra and the C code's integer-time helpers, in float64.

Mirrors firmware/include/hoverfly/hf_math.h. Conventions as there: quaternions are w-first
tuples ``(w, x, y, z)`` and rotate body vectors into the world frame (v_world = q v_body q^-1);
world frame x forward, y left, z up; body frame FLU. Vectors are plain 3-tuples ``(x, y, z)``:
for 3-vectors, tuples of Python floats are both the closest match to the C structs (passed by
value) and much faster than numpy arrays.

The C code builds sin/cos/atan2/asin from + - * / and sqrtf so that every target gives the same
float32 bits; those are float32 approximations of the same functions, so here they are simply
math.sin, math.cos, ... in double precision. Branches and clamps (NaN handling included) are kept
exactly as in hf_math.c, since they decide what the algorithms do.
"""
from __future__ import annotations

import math

import numpy as np

PI = math.pi
GRAVITY_MS2 = 9.80665

Vec3 = tuple  # (x, y, z)
Quat = tuple  # (w, x, y, z)


# --- integer time, exactly as the C code does it ------------------------------------------------

U32_MASK = 0xFFFFFFFF


def u32(x: int) -> int:
    """uint32_t arithmetic: reduce modulo 2^32."""
    return int(x) & U32_MASK


def i32_diff(a: int, b: int) -> int:
    """(int32_t)(a - b) for uint32 timestamps a, b: a signed difference that survives wraparound."""
    d = (int(a) - int(b)) & U32_MASK
    return d - (1 << 32) if d >= (1 << 31) else d


def us_diff_s(a: int, b: int) -> float:
    """(float)(int32_t)(a - b) * 1e-6f: seconds between two microsecond timestamps."""
    return i32_diff(a, b) * 1e-6


def seconds_to_us_round(seconds: float) -> int:
    """(uint32_t)(seconds * 1e6f + 0.5f), with the arithmetic in float32 as in C, so that the
    integer result is identical, not merely close."""
    v = float(np.float32(np.float32(seconds) * np.float32(1e6)) + np.float32(0.5))
    return u32(int(v)) if v >= 0.0 else 0


# --- scalar functions --------------------------------------------------------------------------


def isfinite(x: float) -> bool:
    return math.isfinite(x)


def div(a: float, b: float) -> float:
    """a / b with IEEE 754 semantics (x/0 = +-inf, 0/0 = nan) where Python would raise: used where
    the C code divides without a guard, so that degenerate parameters or states propagate
    NaN/inf into the safety floor exactly as in C instead of stopping the twin."""
    if b != 0.0:
        return a / b
    if a != a or a == 0.0:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def clampf(x: float, lo: float, hi: float) -> float:
    """hf_clampf: NaN maps to lo (the first test fails for NaN)."""
    if not (x > lo):
        return lo
    if x > hi:
        return hi
    return x


def sincos(x: float) -> tuple[float, float]:
    if not math.isfinite(x):
        return math.nan, math.nan
    return math.sin(x), math.cos(x)


def atan2(y: float, x: float) -> float:
    """hf_atan2f's sign rules (atan2(+-0, x<0) = +pi, atan2(0, 0) = 0), in double."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return math.nan
    ax, ay = abs(x), abs(y)
    if ax == 0.0 and ay == 0.0:
        return 0.0
    a = math.atan2(ay, ax)
    if x < 0.0:
        a = PI - a
    return -a if y < 0.0 else a


def asin(x: float) -> float:
    """hf_asinf: the argument is clamped to [-1, 1] first (NaN -> -1)."""
    return math.asin(clampf(x, -1.0, 1.0))


def sqrt(x: float) -> float:
    return math.sqrt(x) if x >= 0.0 else math.nan


def wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi); non-finite -> 0."""
    if not math.isfinite(a):
        return 0.0
    two_pi = 2.0 * PI
    if a >= PI or a < -PI:
        k = math.floor((a + PI) / two_pi)
        a = a - k * two_pi
        if a >= PI:
            a -= two_pi
        if a < -PI:
            a += two_pi
    return a


# --- vectors ------------------------------------------------------------------------------------

ZERO3: Vec3 = (0.0, 0.0, 0.0)


def v3_add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def v3_sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def v3_scale(a: Vec3, s: float) -> Vec3:
    return (a[0] * s, a[1] * s, a[2] * s)


def v3_dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def v3_cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def v3_norm(a: Vec3) -> float:
    return sqrt(v3_dot(a, a))


def v3_isfinite(a: Vec3) -> bool:
    return math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])


# --- quaternions (w-first, body-to-world) ------------------------------------------------------

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def q_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def q_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def q_normalize(q: Quat) -> Quat:
    n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 1e-12) or not math.isfinite(n):
        return IDENTITY
    inv = 1.0 / n
    return (q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv)


def q_isfinite(q: Quat) -> bool:
    return all(math.isfinite(c) for c in q)


def q_rotate(q: Quat, v: Vec3) -> Vec3:
    """v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z): body -> world."""
    u = (q[1], q[2], q[3])
    t = v3_scale(v3_cross(u, v), 2.0)
    return v3_add(v3_add(v, v3_scale(t, q[0])), v3_cross(u, t))


def q_rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """World -> body."""
    return q_rotate(q_conj(q), v)


def q_from_rotvec(w: Vec3) -> Quat:
    """exp(w / 2): rotation by the rotation vector w (axis * angle), exactly."""
    angle = v3_norm(w)
    half = 0.5 * angle
    if half < 0.01:
        # sin(h)/(2h) and cos(h) by series, as in C (avoids 0/0; exact to double precision here)
        h2 = half * half
        s_over_angle = 0.5 * (1.0 - h2 * (1.0 / 6.0 - h2 * (1.0 / 120.0)))
        c = 1.0 - h2 * (0.5 - h2 * (1.0 / 24.0))
    else:
        s, c = sincos(half)
        s_over_angle = s / angle
    return (c, w[0] * s_over_angle, w[1] * s_over_angle, w[2] * s_over_angle)


def q_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX intrinsic: yaw about z, then pitch about y, then roll about x."""
    sr, cr = sincos(0.5 * roll)
    sp, cp = sincos(0.5 * pitch)
    sy, cy = sincos(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def q_to_euler(q: Quat) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = asin(2.0 * (w * y - z * x))
    return roll, pitch, q_yaw(q)


def q_yaw(q: Quat) -> float:
    """hf_q_yaw: the yaw of q_to_euler alone."""
    w, x, y, z = q
    return atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def q_world_up_in_body(q: Quat) -> Vec3:
    """Row 3 of R: world z seen in the body frame."""
    w, x, y, z = q
    return (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)


def q_body_x_in_world(q: Quat) -> Vec3:
    """q_rotate(q, e_x) with the zero products left out (firmware hf_q_body_x_in_world)."""
    w, x, y, z = q
    ty, tz = z * 2.0, -y * 2.0
    return (1.0 + (y * tz - z * ty), ty * w - x * tz, tz * w + x * ty)


def q_body_y_in_world(q: Quat) -> Vec3:
    """q_rotate(q, e_y) with the zero products left out (firmware hf_q_body_y_in_world)."""
    w, x, y, z = q
    tx, tz = -z * 2.0, x * 2.0
    return (tx * w + y * tz, 1.0 + (z * tx - x * tz), tz * w - y * tx)


def q_rotate_inv_z(q: Quat, vz: float) -> Vec3:
    """q_rotate_inv(q, (0, 0, vz)) with the zero products left out (firmware hf_q_rotate_inv_z)."""
    w, x, y, z = q
    ux, uy, uz = -x, -y, -z
    tx, ty = (uy * vz) * 2.0, -(ux * vz) * 2.0
    return (tx * w - uz * ty, ty * w + uz * tx, vz + (ux * ty - uy * tx))


def q_body_z_in_world(q: Quat) -> Vec3:
    """Column 3 of R: body z in the world frame; its z component is R33 = cos(tilt)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)
