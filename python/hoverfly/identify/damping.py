"""Translational damping (the flapping counter-force b), rotational damping and inertia.

Translational: the accelerometer's body x, y specific force is what acts on the body besides
gravity and the thrust along body z: the tangential parts of the tilted modules' lifts and the
counter-force, plus the IMU's lever-arm terms:
    m (f_xy - alpha x r_imu - w x (w x r_imu))_xy - sum_i k_i L_i a_i,xy = -b X_xy(t) + c
X: the counter-force per unit b (identify.model.drag_wrench; each module's lift-centre velocity
v + w x r_i perpendicular to its axis, weighted by sqrt(L_i / L_hover), as the plant applies it),
with v the body velocity from motion capture (else the flight software's flow-based velocity: its
scale error carries over). c takes the accelerometer bias and the IMU's tilt. Everything is
low-passed at 8 Hz (zero phase); the model side is delayed by the IMU filter's group delay.

Rotational: per body axis j, the angular acceleration (the low-passed gyro, differentiated)
    dw_j/dt = (1/J_j) (tau_j(t) - D_j w_j) + c_j
tau: the modules' lift torque (lift scales and lag identified before) plus the counter-force
torque of the translation (b identified before); 1/J_j and D_j/J_j by least squares. Inertia and
total rotational damping (the counter-force's share b h^2, b r^2 and any extra) follow. The
uncertainty of each is a 1 s block bootstrap; a damping whose bootstrap spread exceeds 30 % of its
value is reported as not identified (at the attitude loop's frequencies the damping torque is a few
per cent of the inertial one)."""
from __future__ import annotations

import numpy as np

from .model import Geometry, drag_wrench, rotmat
from .stats import Estimate, NotIdentified, block_bootstrap, blocks, butterworth2_delay_s, delay, lowpass

LP_HZ = 8.0
ROT_LP_HZ = 12.0
MAX_REL_SIGMA_DAMPING = 0.30


def _velocity_body(fd):
    if fd.mocap is not None:
        R = rotmat(fd.mocap.quat)
        return np.einsum("nji,nj->ni", R, fd.mocap.vel_ms), "motion capture"
    # the flight software's velocity: lateral (world, yaw-aligned) and vertical estimates
    v = np.zeros((fd.n, 3))
    v[:, :2] = fd.out["lat.v_ms"]
    R = rotmat(fd.out["q_thrust"])
    return np.einsum("nji,nj->ni", R, v), "the flight software's flow-based velocity"


def translational(fd, geo: Geometry, L: np.ndarray, k: np.ndarray, n_boot: int = 200):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    if fd.mocap is not None:
        rows = rows[fd.mocap.valid[rows]]
    if rows.size < 3 * fs:
        return NotIdentified("drag_n_s_per_m", "damping", "less than 3 s of flight"), None
    vb, vsrc = _velocity_body(fd)
    w = lowpass(fd.inputs["gyro_rads"], 30.0, fs)
    d_imu = butterworth2_delay_s(geo.imu_lpf_hz)
    w_true = delay(w, -d_imu, fd.dt)          # the gyro lags the body by the filter's delay
    alpha = np.gradient(w, fd.dt, axis=0)
    r = geo.imu_pos_m
    lever = np.cross(alpha, r) + np.cross(w, np.cross(w, r))
    Lk = L * k[None, :]
    F_lift = Lk @ geo.a                        # (N, 3) body force of the lifts
    F_drag, _ = drag_wrench(geo, Lk, vb, w_true)
    y_raw = geo.mass_kg * (fd.inputs["acc_ms2"] - lever)
    model_known = delay(F_lift, d_imu - 0.5 * fd.dt, fd.dt)
    X = lowpass(delay(F_drag, d_imu, fd.dt), LP_HZ, fs)[:, :2]
    y = lowpass(y_raw - model_known, LP_HZ, fs)[:, :2]
    speed = float(np.sqrt(np.mean(np.sum(vb[rows, :2] ** 2, axis=1))))
    if speed < 0.03:
        return NotIdentified("drag_n_s_per_m", "damping", f"horizontal speed {speed * 100:.1f} cm/s rms: "
                             "no excitation of the counter-force (fly setpoint moves)"), None

    def fit(rr):
        # common b, one intercept per axis
        A = np.zeros((2 * len(rr), 3))
        A[: len(rr), 0] = -X[rr, 0]
        A[len(rr):, 0] = -X[rr, 1]
        A[: len(rr), 1] = 1.0
        A[len(rr):, 2] = 1.0
        c, *_ = np.linalg.lstsq(A, np.concatenate([y[rr, 0], y[rr, 1]]), rcond=None)
        return c

    blks = blocks(rows, fs, 1.0)
    est, sd = block_bootstrap(fit, blks, n_boot)
    return Estimate("drag_n_s_per_m", float(est[0]), float(sd[0]), "N s/m",
                    "body x/y accelerometer against the counter-force model", "damping",
                    f"velocity from {vsrc}; {speed * 100:.1f} cm/s rms horizontal; intercepts "
                    f"{est[1] / geo.mass_kg:+.3f}, {est[2] / geo.mass_kg:+.3f} m/s^2"), float(est[0])


def rotational(fd, geo: Geometry, L: np.ndarray, k: np.ndarray, b: float, n_boot: int = 200):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    if rows.size < 3 * fs:
        r = "less than 3 s of flight"
        return [NotIdentified("inertia_kgm2", "inertia", r), NotIdentified("rot_damping_nms", "damping", r)]
    vb, _ = _velocity_body(fd)
    d_imu = butterworth2_delay_s(geo.imu_lpf_hz)
    w = lowpass(fd.inputs["gyro_rads"], ROT_LP_HZ, fs)
    wdot = np.gradient(w, fd.dt, axis=0)
    Lk = L * k[None, :]
    tau = Lk @ geo.arm                          # (N, 3) lift torque
    w_true = delay(w, -d_imu, fd.dt)
    _, T_v = drag_wrench(geo, Lk, vb, np.zeros_like(vb))   # translation part of the counter-force torque
    tau_model = lowpass(delay(tau + b * T_v, d_imu - 0.5 * fd.dt, fd.dt), ROT_LP_HZ, fs)
    out_J, out_D, sJ, sD = np.full(3, np.nan), np.full(3, np.nan), np.full(3, np.nan), np.full(3, np.nan)
    blks = blocks(rows, fs, 1.0)
    for j in range(3):
        def fit(rr, j=j):
            A = np.column_stack([tau_model[rr, j], -w[rr, j], np.ones(len(rr))])
            c, *_ = np.linalg.lstsq(A, wdot[rr, j], rcond=None)
            return np.array([1.0 / c[0], c[1] / c[0]])
        est, sd = block_bootstrap(fit, blks, n_boot)
        out_J[j], out_D[j], sJ[j], sD[j] = est[0], est[1], sd[0], sd[1]
    res = [Estimate("inertia_kgm2", out_J, sJ, "kg m^2", "angular acceleration against the modelled "
                    "lift torque", "inertia", "roll, pitch, yaw (principal, body axes)")]
    ok = np.isfinite(sD) & (np.abs(sD) < MAX_REL_SIGMA_DAMPING * np.abs(out_D))
    if ok.all():
        res.append(Estimate("rot_damping_nms", out_D, sD, "N m s", "angular acceleration against the modelled "
                            "lift torque: the rate term", "damping", "total (counter-force + extra), per axis"))
    else:
        names = "/".join(a for a, o in zip(("roll", "pitch", "yaw"), ok) if not o)
        rel = ", ".join(f"{a} {d:.2e}+-{s:.1e}" for a, d, s in zip(("roll", "pitch", "yaw"), out_D, sD))
        if ok.any():
            res.append(Estimate("rot_damping_nms", np.where(ok, out_D, np.nan), np.where(ok, sD, np.nan), "N m s",
                                "angular acceleration against the modelled lift torque: the rate term",
                                "damping", f"only the axes with a spread under 30 %: {rel}"))
        res.append(NotIdentified("rot_damping_nms" + ("" if not ok.any() else f"[{names}]"), "damping",
                                 f"the damping torque is too small against the inertial torque at the "
                                 f"excited frequencies ({rel} N m s): spread over 30 %"))
    return res
