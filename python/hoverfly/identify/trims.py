"""Attitude trim, torque trim and the gyro bias (at rest and while flapping).

- attitude trim: the mean specific force over the flight is along the thrust axis (the mean of the
  acceleration and of the counter-force vanish over a flight that ends where it started), so its
  direction in the IMU frame gives (trim_roll, trim_pitch) with R_trim e_z = that direction
  (calibrate.estimate_attitude_trim's formula; what the flight software's q_trim needs). It lumps
  the IMU board's rotation and the accelerometer's bias: neither can be told apart from a log.
- torque trim: the mean torque the attitude loop holds in flight (att_ctl.torque_nm from the replay)
  plus the calibration's torque trim the flight flew with (calibrate.estimate_torque_trim).
- gyro bias at rest: the mean gyro before the first take-off (drive off).
- gyro bias in flight: with motion capture, the gyro is integrated (minus the bias estimate) from
  the mocap attitude at the start of the flight and the body-frame attitude error against motion
  capture is regressed on time (slope = bias; three iterations so the error stays small); all three
  axes. Without motion capture: calibrate.estimate_gyro_bias (roll, pitch from the accelerometer
  tilt; valid for near-hover flight), yaw not identified (no heading reference).
Uncertainties: 1 s block bootstrap (trims), 2 s block bootstrap of the error slope (bias)."""
from __future__ import annotations

import math

import numpy as np

from .. import calibrate
from .stats import Estimate, NotIdentified, block_bootstrap, blocks

MODE_DISARMED = 0


def _trim_of(u: np.ndarray) -> np.ndarray:
    u = u / np.linalg.norm(u)
    return np.array([-math.asin(max(-1.0, min(1.0, u[1]))), math.atan2(u[0], u[2])])


def attitude_trim(fd, n_boot: int = 200):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(1.0)
    rows = rows[fd.inputs["imu_new"][rows] > 0.5]
    if rows.size < 2 * fs:
        return NotIdentified("attitude_trim_rad", "trims", "less than 2 s of flight")
    acc = fd.inputs["acc_ms2"]
    blks = blocks(rows, fs, 1.0)
    v, sd = block_bootstrap(lambda rr: _trim_of(acc[rr].mean(axis=0)), blks, n_boot)
    return Estimate("attitude_trim_rad", v, sd, "rad", "direction of the mean specific force in the IMU frame",
                    "trims", "roll, pitch (q_thrust = q_imu q_trim); lumps the IMU board rotation and the "
                             "accelerometer bias")


def torque_trim(fd, n_boot: int = 200):
    fs = 1.0 / fd.dt
    rows = fd.flying_rows(2.0)
    if rows.size < 2 * fs:
        return NotIdentified("torque_trim_nm", "trims", "less than 2 s of steady flight")
    tau = fd.out["att_ctl.torque_nm"]
    base = np.asarray(fd.params.get("cal.torque_trim_nm", [0.0, 0.0, 0.0]), float)
    v, sd = block_bootstrap(lambda rr: tau[rr].mean(axis=0) + base, blocks(rows, fs, 1.0), n_boot)
    return Estimate("torque_trim_nm", v, sd, "N m", "mean torque the attitude loop holds in flight + the "
                    "calibration flown", "trims")


def geo_lsb(fd) -> float:
    """The gyro LSB: the smallest step between distinct gyro codes in the log."""
    g = np.unique(np.round(fd.inputs["gyro_rads"][:, 0], 9))
    d = np.diff(g)
    d = d[d > 1e-9]
    return float(d.min()) if d.size else 0.0


def rest_gyro_bias(fd):
    gyro = fd.inputs["gyro_rads"]
    first = np.flatnonzero(fd.mode != MODE_DISARMED)
    stop = int(first[0]) if first.size else fd.n
    rows = np.flatnonzero(fd.inputs["imu_new"][:stop] > 0.5)
    if rows.size < 0.2 / fd.dt:
        return NotIdentified("gyro_bias_rest_rads", "trims", "less than 0.2 s on the ground before take-off")
    g = gyro[rows]
    # quantised, correlated noise: the standard error from 0.1 s block means
    blks = blocks(rows, 1.0 / fd.dt, 0.1)
    means = np.array([gyro[b].mean(axis=0) for b in blks])
    sd = means.std(axis=0, ddof=1) / math.sqrt(len(blks)) if len(blks) > 2 else np.full(3, np.nan)
    # systematic terms: the quantiser is not dithered by the small noise at rest (the mean of the
    # codes is biased by up to LSB/pi exp(-2 pi^2 sigma^2/LSB^2)), and the bias walks
    # (gyro_bias_walk sqrt(T)) between power-on and the estimate
    lsb = geo_lsb(fd)
    sig_n = np.maximum(g.std(axis=0), 1e-12)
    q_bias = lsb / math.pi * np.exp(-2 * math.pi ** 2 * (sig_n / lsb) ** 2) if lsb > 0 else 0.0
    walk = float(fd.walk_rads) * math.sqrt(max(rows.size * fd.dt, fd.dt)) if hasattr(fd, "walk_rads") else 0.0
    # the first-harmonic bound assumes the noise the codes show; quantised codes overstate it, and on
    # 16 perturbed twins the rest mean was off by up to 0.16 LSB: a floor of 0.1 LSB
    sd = np.sqrt(sd ** 2 + q_bias ** 2 + walk ** 2 + (0.1 * lsb) ** 2)
    return Estimate("gyro_bias_rest_rads", g.mean(axis=0), sd, "rad/s", "mean gyro on the ground, drive off",
                    "trims", f"{rows.size * fd.dt:.2f} s before take-off; sigma includes the quantiser's bias "
                             f"({lsb:.2e} rad/s LSB) and the bias walk")


def _propagate(q0: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Quaternions (N, 4) integrated from q0 with body rates w (N, 3), exact per step."""
    from ..analysis import quat as Q

    ang = np.linalg.norm(w, axis=1) * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        ax = np.where(ang[:, None] > 1e-15, w * dt / np.maximum(ang[:, None], 1e-300), 0.0)
    dq = np.column_stack([np.cos(ang / 2), ax * np.sin(ang / 2)[:, None]])
    out = np.empty((len(w) + 1, 4))
    out[0] = q0
    q = np.asarray(q0, float)
    for i in range(len(w)):
        q = Q.mul(q[None, :], dq[i:i + 1])[0]
        out[i + 1] = q
    return out


def flight_gyro_bias(fd, n_boot: int = 100):
    from ..analysis import quat as Q

    fs = 1.0 / fd.dt
    gyro = fd.inputs["gyro_rads"]
    if fd.mocap is None:
        log = {"t_us": fd.inputs["t_us"].astype(float), "mode": fd.mode.astype(float),
               "imu_new": fd.inputs["imu_new"], "gyro_rads": gyro, "acc_ms2": fd.inputs["acc_ms2"]}
        try:
            gb = calibrate.estimate_gyro_bias(log, source=fd.source)
        except calibrate.LogError as e:
            return NotIdentified("gyro_bias_flight_rads", "trims", str(e))
        v = np.array([gb.bias_rads[0], gb.bias_rads[1], np.nan])
        # the white-residual sigma of that fit is far too small (the tilt residual is correlated):
        # the spread of the estimates over the four quarters of the flight instead, plus the 1 %
        # gyro-scale floor over the rotation excursion
        fly = np.flatnonzero(fd.flying)
        cuts = np.flatnonzero(np.diff(fly) != 1)
        run = max(np.split(fly, cuts + 1), key=len)
        subs = []
        for q in np.array_split(run, 4):
            sub = {k: (a[q] if hasattr(a, "__len__") and len(a) == fd.n else a) for k, a in log.items()}
            try:
                subs.append(calibrate.estimate_gyro_bias(sub, source=fd.source, min_flight_s=0.5).bias_rads[:2])
            except calibrate.LogError:
                pass
        spread = np.std(np.asarray(subs), axis=0, ddof=1) / math.sqrt(len(subs)) if len(subs) >= 3 else np.full(2, np.inf)
        T = len(run) * fd.dt
        exc = np.ptp(np.cumsum(gyro[run] * fd.dt, axis=0), axis=0)[:2]
        s = np.array(list(np.sqrt(np.asarray(gb.sigma_rads[:2]) ** 2 + spread ** 2 + (0.01 * exc / T) ** 2)) + [np.nan])
        return Estimate("gyro_bias_flight_rads", v, s, "rad/s", "integrated gyro drift from the accelerometer "
                        "tilt (calibrate.estimate_gyro_bias; near-hover flight)", "trims",
                        "yaw not identified: no heading reference without motion capture")
    rows = fd.flying_rows(0.5)
    rows = rows[fd.mocap.valid[rows]]
    if rows.size < 3 * fs:
        return NotIdentified("gyro_bias_flight_rads", "trims", "less than 3 s of flight with motion capture")
    # the longest contiguous run
    cuts = np.flatnonzero(np.diff(rows) != 1)
    runs = np.split(rows, cuts + 1)
    run = max(runs, key=len)
    q_ref = fd.mocap.quat[run]
    t = fd.t_s[run] - fd.t_s[run[0]]
    # the gyro sample of row j describes the tick ending at row j: integrate rows run[1:]
    b = np.zeros(3)
    err = None
    for _ in range(4):
        qg = _propagate(q_ref[0], gyro[run[1:]] - b, fd.dt)
        d = Q.mul(Q.conj(q_ref), qg)                         # q_ref^-1 q_gyro: body-frame error
        d = np.where(d[:, :1] < 0, -d, d)
        err = 2.0 * d[:, 1:]
        X = np.column_stack([t, np.ones_like(t)])
        coef, *_ = np.linalg.lstsq(X, err, rcond=None)
        b = b + coef[0]
    blks = blocks(np.arange(len(run)), fs, 2.0)

    def slope(rr):
        X = np.column_stack([t[rr], np.ones(len(rr))])
        # one intercept per resampled block would be exact; a common one is what the fit used
        c, *_ = np.linalg.lstsq(X, err[rr], rcond=None)
        return c[0]

    _, sd = block_bootstrap(slope, blks, n_boot)
    # systematic floor: a gyro scale error (~1 %, sensors.imu.gyro_scale_err) turns the flight's
    # rotation into an attitude error of 1 % of its excursion, which the slope may take over T
    excursion = np.ptp(np.cumsum(gyro[run] * fd.dt, axis=0), axis=0)
    sd = np.hypot(sd, 0.01 * excursion / max(t[-1], fd.dt))
    return Estimate("gyro_bias_flight_rads", b, sd, "rad/s", "drift of the integrated gyro from the "
                    "motion-capture attitude", "trims", f"{t[-1]:.1f} s of flight; sigma includes a 1 % gyro "
                    "scale tolerance over the flight's rotation")
