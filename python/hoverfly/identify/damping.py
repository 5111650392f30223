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
# systematic floors added (in quadrature) to the bootstrap spread: the accelerometer's and gyro's
# scale tolerance (~1 %, sensors.imu.*_scale_err) for b; for the inertia the bias measured on the
# perturbed twin with the true lifts and lag (1-3 %: the gyro scale and the 8 Hz smoothing of the
# motion-capture velocity in the counter-force torque)
SCALE_SYS = 0.01
INERTIA_SYS = 0.03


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
        A[: len(rr), 0] = X[rr, 0]      # X is the force per unit b (already opposing the motion)
        A[len(rr):, 0] = X[rr, 1]
        A[: len(rr), 1] = 1.0
        A[len(rr):, 2] = 1.0
        c, *_ = np.linalg.lstsq(A, np.concatenate([y[rr, 0], y[rr, 1]]), rcond=None)
        return c

    blks = blocks(rows, fs, 1.0)
    est, sd = block_bootstrap(fit, blks, n_boot)
    # without motion capture the velocity is the flow's, scaled by the flow calibration: its
    # tolerance (5 %, what the description sweeps) enters b directly
    vel_sys = 0.0 if fd.mocap is not None else 0.05
    if not est[0] > 0.0:
        # a counter-force cannot push: what moved the robot was something the model lacks (a
        # draft pushing the robot along makes velocity and force agree in sign)
        return NotIdentified("drag_n_s_per_m", "damping", f"the fitted counter-force is not positive "
                             f"({est[0]:.3g} +- {sd[0]:.2g} N s/m at {speed * 100:.1f} cm/s rms): an unmodelled "
                             "horizontal force (a draft) drives the horizontal motion, not the drag"), None
    sig = float(np.sqrt(sd[0] ** 2 + (SCALE_SYS * est[0]) ** 2 + (vel_sys * est[0]) ** 2))
    return Estimate("drag_n_s_per_m", float(est[0]), sig, "N s/m",
                    "body x/y accelerometer against the counter-force model", "damping",
                    f"velocity from {vsrc}; {speed * 100:.1f} cm/s rms horizontal; intercepts "
                    f"{est[1] / geo.mass_kg:+.3f}, {est[2] / geo.mass_kg:+.3f} m/s^2"), float(est[0])


def rotational(fd, geo: Geometry, L: np.ndarray, k: np.ndarray, b: float, n_boot: int = 200):
    """Inertia with the counter-force torque modelled (b from translational()); an extra rate
    damping per axis as a free regressor, kept only where the bootstrap pins it to 30 %: the
    attitude loop's own rate feedback makes the torque nearly collinear with the rate, which on
    the roll and pitch axes leaves the extra damping unidentifiable."""
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    if rows.size < 3 * fs:
        r = "less than 3 s of flight"
        return [NotIdentified("inertia_kgm2", "inertia", r), NotIdentified("rot_damping_nms", "damping", r)]
    vb, _ = _velocity_body(fd)
    d_imu = butterworth2_delay_s(geo.imu_lpf_hz)
    w = lowpass(fd.inputs["gyro_rads"], ROT_LP_HZ, fs)
    wdot = np.gradient(w, fd.dt, axis=0)
    w_true = delay(w, -d_imu, fd.dt)
    Lk = L * k[None, :]
    _, T_d = drag_wrench(geo, Lk, vb, w_true)
    tau_model = lowpass(delay(Lk @ geo.arm + b * T_d, d_imu - 0.5 * fd.dt, fd.dt), ROT_LP_HZ, fs)
    # the counter-force's own rate damping (per unit rate, from the geometry and b)
    D_cf = np.zeros(3)
    for j in range(3):
        e = np.zeros((1, 3))
        e[0, j] = 1.0
        _, t1 = drag_wrench(geo, np.full((1, 4), geo.hover_lift_n), np.zeros((1, 3)), e)
        D_cf[j] = -b * t1[0, j]
    blks = blocks(rows, fs, 1.0)
    J, sJ, Dx, sDx = (np.full(3, np.nan) for _ in range(4))
    for j in range(3):
        def fit_free(rr, j=j):
            A = np.column_stack([tau_model[rr, j], -w[rr, j], np.ones(len(rr))])
            c, *_ = np.linalg.lstsq(A, wdot[rr, j], rcond=None)
            return np.array([1.0 / c[0], c[1] / c[0]])

        def fit_fixed(rr, j=j):
            A = np.column_stack([tau_model[rr, j], np.ones(len(rr))])
            c, *_ = np.linalg.lstsq(A, wdot[rr, j], rcond=None)
            return np.array([1.0 / c[0]])

        est, sd = block_bootstrap(fit_free, blks, n_boot)
        # roll/pitch: never (on 8 perturbed twins the fitted total came out 30-40 % low, 2-2.4 sigma:
        # the rate feedback of the attitude loop biases the rate term); yaw where the spread allows
        if j == 2 and np.isfinite(sd[1]) and abs(sd[1]) < MAX_REL_SIGMA_DAMPING * abs(est[1] + D_cf[j]) and est[0] > 0:
            J[j], sJ[j], Dx[j], sDx[j] = est[0], sd[0], est[1], sd[1]
        else:
            e2, s2 = block_bootstrap(fit_fixed, blks, n_boot)
            J[j], sJ[j] = e2[0], s2[0]
    # the lift noise (geo.lift_noise_frac): an unmodelled torque d the attitude loop answers, so
    # the modelled torque carries -d within the loop's bandwidth and the fit reads J / (1 - r),
    # r = var(d) / var(tau_model) (d's power below the fit's low-pass, a Gauss-Markov spectrum).
    # Its size enters sigma as a systematic floor r J (not corrected: r is only as good as the
    # description's calibrated noise level)
    r_noise = np.zeros(3)
    if geo.lift_noise_frac > 0.0 and geo.lift_noise_tau_s > 0.0:
        f_c = 1.0 / (2.0 * np.pi * geo.lift_noise_tau_s)
        below = 2.0 / np.pi * np.arctan(ROT_LP_HZ / f_c)
        var_d = below * ((geo.lift_noise_frac * geo.hover_lift_n * geo.arm) ** 2).sum(axis=0)
        var_m = np.var(tau_model[rows], axis=0)
        r_noise = np.where(var_m > 0, var_d / var_m, np.inf)
    sJ = np.hypot(sJ, np.hypot(INERTIA_SYS, r_noise) * np.abs(J))
    res = []
    okJ = np.isfinite(J) & (J > 0) & (sJ < 0.3 * np.abs(J))
    if okJ.all():
        res.append(Estimate("inertia_kgm2", J, sJ, "kg m^2", "angular acceleration against the modelled lift "
                            "and counter-force torque", "inertia", "roll, pitch, yaw (principal, body axes)"))
    else:
        res.append(NotIdentified("inertia_kgm2", "inertia", f"bootstrap spread and floors over 30 %: {J} +- {sJ}"
                                 + (f" (the lift noise's unmodelled torque, r = {np.round(r_noise, 2)})"
                                    if np.any(r_noise > 0) else "")))
    ok = np.isfinite(Dx)
    D = D_cf + np.where(ok, Dx, 0.0)
    sD = np.hypot(np.where(ok, sDx, np.nan), SCALE_SYS * np.abs(D))
    axes = ("roll", "pitch", "yaw")
    if ok.any():
        res.append(Estimate("rot_damping_nms", np.where(ok, D, np.nan), np.where(ok, sD, np.nan), "N m s",
                            "the modelled counter-force's rate damping plus a fitted extra term", "damping",
                            "total per axis; extra " + ", ".join(f"{a} {x:+.2e}" for a, x, o in zip(axes, Dx, ok) if o)))
    if not ok.all():
        res.append(NotIdentified("rot_damping_nms[" + "/".join(a for a, o in zip(axes, ok) if not o) + "]", "damping",
                                 "the attitude loop's rate feedback makes its torque collinear with the rate: an "
                                 "extra damping beyond the counter-force's b h^2 is not separable (spread over 30 %); "
                                 "the counter-force's share follows from b: " +
                                 ", ".join(f"{a} {d:.2e}" for a, d, o in zip(axes, D_cf, ok) if not o) + " N m s"))
    return res
