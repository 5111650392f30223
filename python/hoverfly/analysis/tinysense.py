"""TinySense Crazyflie flights: the flight software's altitude and lateral filters on another
vehicle's sensors, scored against motion capture next to the Crazyflie's own estimate.

One flight directory holds cf_*.csv (the Crazyflie log, ~33 Hz), mocap_*.csv (120 Hz) and
ts_*.csv (the TinySense board; not used here). What each column is, checked against the data
(docs/real-data.md has the numbers):
    timestamp            unix s, stamped on the PC at reception (radio latency: see the sync)
    lz(m)                VL53L1x range along the body -z axis, m (0 = no reading); a 25 ms
                         ranging window every 25 ms (Crazyflie zranger2 driver)
    pz(m), vx(m/s)       the Crazyflie's onboard estimate: height, and forward (world x,
                         the take-off heading) velocity; px/py jump when its estimator resets
    theta_pitch(rad)     onboard pitch, rad, POSITIVE NOSE UP (= -pitch in FLU; fit -0.99 against
                         the mocap body pitch)
    gyro_pitch_raw       all zero in both flights: unusable
    gyro_pitch_filtered  labelled rad/s, is DEG/S (fit gain 0.74-0.86 in rad/s against the mocap
                         rate once converted; 57x off otherwise), positive about +y (FLU): = w_y
    omega_pitch(rad/s)   rad/s, = -w_y (-gyro_pitch_filtered in rad/s, correlation 0.99999)
    of_x(pixels/frame)   PMW3901 counts over its 10 ms read (flow deck task at 100 Hz), 0.1 px
                         steps, positive for forward motion: of_x k / 0.01 s = v_x / h - w_y with
                         k = 42 deg / 35 px (fit: 0.49 v/h - 0.51 w_y, i.e. T = 10.2-10.7 ms)
The mocap track is retimed from header.seq (120 Hz; arrival stamps scatter 3 ms); its marker x
axis is the Crazyflie's +y (the pitch gyro axis, found by least squares at -1.5 deg in both
flights), so marker-to-body is a yaw of psi_mb = -91.5 deg (estimated per flight, reported).

Pipeline (causal: each estimate uses only samples up to its own time):
1. sync: cross-correlation of |pitch rate| (gyro_pitch_filtered) with |w| of the mocap track over
   the airborne rows (both heights above 0.15 m); the ToF height crossing 0.2 m is reported too.
2. a 480 Hz tick grid on the synced log clock; each log sample is delivered at the first tick at
   or after its time: attitude q = (roll 0, pitch -theta_pitch, yaw 0) held, the pitch rate pushed
   into the gyro history, the ToF reading (sample time 25 ms earlier: mid-window 12.5 ms + 12.5 ms
   mean age of a 40 Hz reading logged at 33 Hz), the flow counts (of_x in 0.1 px steps) over the
   10 ms window ending 5 ms before the log time (the mean age of a 100 Hz reading): a zero-
   quality flow sample 10 ms before each reading opens that window (rejected by the quality gate,
   as the C code rejects any such sample), so flight.c's window logic is used as it is.
3. the C altitude and lateral filters (binding run_estimators): process inputs, the lateral
   thrust tilt g tan(pitch) (level flight, thrust = weight / cos tilt), vertical 0 (the log has
   no accelerometer: the altitude filter is a constant-velocity filter on the ToF).
4. scoring at the log's sample times over the airborne window (mocap height > 0.15 m):
   altitude against the mocap height, forward velocity against the mocap velocity along the
   body x axis (central difference over +-50 ms: a reference, not an estimator), ours and the
   onboard pz / vx alike; heights as they are (the mocap marker's origin is not the ToF's: the
   offsets on the floor before take-off are reported, not removed).
"""
from __future__ import annotations

import glob
import math
from pathlib import Path
from typing import Dict, Mapping, Optional

import numpy as np

from .. import firmware
from . import align, estimators, metrics, quat as Q, sync
from ._io import DataError, PathLike
from .logs import Log, read_log
from .mocap import Mocap, read_mocap

__all__ = ["CRAZYFLIE_OVERRIDES", "find_flight", "load_flight", "validate", "identify_vehicle",
           "PMW3901_RAD_PER_PX"]

G = 9.80665
PMW3901_RAD_PER_PX = math.radians(42.0) / 35.0   # 35 px over the ~42 deg field of view
COUNTS_PER_PX = 10.0                             # of_x is logged in 0.1 px steps
FLOW_READ_S = 0.010                              # the flow deck reads the PMW3901 at 100 Hz
FLOW_AGE_S = 0.005                               # mean age of that reading in a 33 Hz log
TOF_AGE_S = 0.025                                # 12.5 ms mid-window + 12.5 ms mean age (40 Hz)
TICK_HZ = 480.0
AIRBORNE_M = 0.15
LIFTOFF_M = 0.05
# The lateral filter's process input for a Crazyflie: TILT_GAIN * g tan(pitch). Physics says 1
# (level flight, thrust = weight / cos tilt); the real vehicle gives 0.82 (exp1) and 0.83 (exp2)
# when the mocap forward acceleration is regressed on g tan(pitch) (thrust below weight / cos tilt
# in the manoeuvres, drag). Without a calibration flight the pipeline uses the physics value;
# `validate(..., calibration=OTHER_FLIGHT)` identifies the gain and the lateral process noise on
# another flight's motion capture (identify_vehicle) and scores the held-out flight with them.
TILT_GAIN = 1.0
# the process-noise grid identify_vehicle searches (m/s^2, log-spaced over the plausible range:
# from a well-modelled vehicle to "the model explains little")
ACCEL_NOISE_GRID_MS2 = tuple(float(x) for x in np.round(np.geomspace(0.25, 8.0, 16), 4))

# The Crazyflie's sensors and frame for the flight software's models (on the hoverfly stack).
CRAZYFLIE_OVERRIDES = {
    "tof.lever_m": [0.0, 0.0, 0.0],          # scored at the sensor: heights of the reference point
    "tof.fov_rad": math.radians(27.0),       # VL53L1x: 27 deg
    "tof.max_range_m": 4.0,                  # VL53L1x medium distance mode
    "tof.min_reliability": 0.0,              # the log has no signal quality: readings as given
    "tof.noise_m": 0.003,                    # VL53L1x ranging noise ~ a few mm at short range
    "tof.noise_per_m": 0.005,
    "flow.lever_m": [0.0, 0.0, 0.0],
    "flow.latency_s": FLOW_AGE_S,
    "flow.min_squal": 1.0,                   # the window markers have 0, readings 255
    "flow.min_height_m": 0.08,               # PMW3901: 80 mm minimum focus distance
    "flow.max_height_m": 4.0,
    "flow.max_rate_rads": 1000.0,            # no saturation gate: PMW3901 limits unknown here
    "flow.noise_rads": 0.45,                 # one 10 ms reading: 0.23 px rms (of_x + derotation,
                                             # consecutive differences in flight, both logs)
    "flow.use_lever_arm": 0.0,
    "cal.flow_rad_per_count": PMW3901_RAD_PER_PX / COUNTS_PER_PX,
    "cal.flow_sign_x": 1.0,
    "cal.flow_sign_y": 1.0,
    "cal.flow_swap_xy": 0.0,
    "cal.tof_offset_m": 0.0,
    "lateral.drag_per_s": 0.0,               # the tilt model carries the Crazyflie (TILT_GAIN)
    "lateral.bias_noise_ms2": 0.0,           # no tilt-bias states: the process input is the
                                             # Crazyflie EKF's pitch (its accelerometer offset is
                                             # its own business) times the identified tilt gain,
                                             # an error that scales with the manoeuvre; learned as
                                             # an additive bias it lags: exp2 0.0762 vs 0.0711 m/s
    "altitude.accel_noise_ms2": 5.0,         # no process input (the log has no accelerometer or
                                             # thrust): all vertical acceleration is "noise"
    "safety.max_dt_s": 0.01,
}

_CF_COLUMNS = ["lz", "pz", "vx", "theta_pitch", "gyro_pitch_filtered", "of_x"]


def find_flight(directory: PathLike) -> Dict[str, Path]:
    d = Path(directory)
    if not d.is_dir():
        raise DataError(f"{d}: not a directory")
    out = {}
    for kind in ("cf", "mocap", "ts"):
        hits = sorted(glob.glob(str(d / f"{kind}_*.csv")))
        if kind != "ts" and len(hits) != 1:
            raise DataError(f"{d}: expected one {kind}_*.csv, found {len(hits)}")
        if hits:
            out[kind] = Path(hits[0])
    return out


def load_flight(directory: PathLike):
    files = find_flight(directory)
    cf = read_log(files["cf"], time_key="timestamp")
    for c in _CF_COLUMNS:
        if c not in cf:
            raise DataError(f"{files['cf']}: no column {c!r} (a TinySense Crazyflie log has "
                            f"{', '.join(_CF_COLUMNS)})")
    mo = read_mocap(files["mocap"])
    return cf, mo, files


def _deliver(t_samples: np.ndarray, t_ticks: np.ndarray) -> np.ndarray:
    """Index of the first tick at or after each sample time (len(t_ticks) when beyond)."""
    return np.searchsorted(t_ticks, t_samples - 1e-9, side="left")


def _hold(idx: np.ndarray, values: np.ndarray, n: int, initial) -> np.ndarray:
    """Per tick, the latest delivered value (zero-order hold, causal)."""
    v = np.asarray(values, dtype=float)
    out = np.empty((n,) + v.shape[1:])
    out[...] = initial
    k = np.zeros(n, dtype=np.int64) - 1
    valid = idx < n
    k[idx[valid]] = np.nonzero(valid)[0]
    k = np.maximum.accumulate(k)
    has = k >= 0
    out[has] = v[k[has]]
    return out


def _prepare(directory: PathLike) -> dict:
    """Steps 1-2 of the pipeline (module docstring), and the mocap references at the log samples:
    everything a filter run and its scoring need."""
    cf, mo, files = load_flight(directory)
    t = cf.time_s
    w_y = np.radians(cf["gyro_pitch_filtered"])     # deg/s in the file -> rad/s, +y FLU
    pitch = -np.asarray(cf["theta_pitch"], dtype=float)   # nose-up positive -> FLU pitch
    lz = np.asarray(cf["lz"], dtype=float)
    of_x = np.asarray(cf["of_x"], dtype=float)

    # 1. clock sync on the airborne rows
    w_m = mo.body_rate_rads()
    wn = np.linalg.norm(w_m, axis=1)
    air_m = mo.pos_m[:, 2] > AIRBORNE_M
    air_l = lz > AIRBORNE_M
    if air_l.sum() < 20 or air_m.sum() < 50:
        raise DataError(f"{directory}: no airborne part (heights above {AIRBORNE_M} m) to synchronise on")
    s = sync.cross_correlation(t, np.where(air_l, np.abs(w_y), 0.0), mo.time_s, np.where(air_m, wn, 0.0),
                               max_lag_s=1.0, rate_hz=200.0, what="|pitch rate| vs |mocap rate|, airborne")
    ev = sync.event(t, lz, mo.time_s, mo.pos_m[:, 2], 0.2, what="height (ToF lz / mocap z)")
    mt = mo.shifted(s.offset_s)           # mocap on the log clock

    # marker-to-body: the pitch gyro's axis in the marker frame (x-y plane)
    wmi = np.stack([np.interp(t, mt.time_s, w_m[:, i], left=np.nan, right=np.nan) for i in range(3)], axis=1)
    ok = air_l & np.all(np.isfinite(wmi), axis=1)
    c, *_ = np.linalg.lstsq(wmi[ok][:, :2], w_y[ok], rcond=None)
    gain = float(np.linalg.norm(c))
    psi_y = math.atan2(c[1], c[0])         # the body +y axis in the marker frame
    psi_mb = psi_y - math.pi / 2           # the body +x axis
    body = align.marker_to_body(mt, Q.yaw_quat(np.array(psi_mb)))

    # 2. the tick grid and the inputs
    t0 = t[0]
    n = int(math.floor((t[-1] - t0) * TICK_HZ)) + 2
    tt = t0 + np.arange(n) / TICK_HZ
    t_us = np.round((tt - t0) * 1e6).astype(np.int64)
    us = lambda x: np.round((np.asarray(x) - t0) * 1e6).astype(np.int64)  # noqa: E731
    di = _deliver(t, tt)
    inputs: Dict[str, np.ndarray] = {k: np.zeros(n) for k in
                                     ("imu_new", "imu_t_us", "tof_new", "tof_t_us", "tof_distance_m",
                                      "tof_reliability", "flow_new", "flow_t_us", "flow_dx", "flow_squal")}
    inputs["t_us"] = t_us
    gyro = np.zeros((n, 3))
    keep = di < n
    inputs["imu_new"][di[keep]] = 1
    inputs["imu_t_us"] = _hold(di, us(t), n, 0)
    gyro[:, 1] = _hold(di, w_y, n, 0.0)
    inputs["gyro_rads"] = gyro
    tof_ok = keep & np.isfinite(lz)
    inputs["tof_new"][di[tof_ok]] = 1
    inputs["tof_t_us"][di[tof_ok]] = us(t[tof_ok] - TOF_AGE_S)
    inputs["tof_distance_m"][di[tof_ok]] = lz[tof_ok]
    inputs["tof_reliability"][di[tof_ok]] = 63
    # flow: a marker (quality 0) opening each 10 ms window, then the reading (quality 255)
    # (the window is stamped at the log time; flow.latency_s moves the derotation window back by
    # the reading's mean age). Readings logged closer than a window after the previous one
    # (packets bunched on reception) are left out: their window would overlap it.
    f_end = t
    f_mark = f_end - FLOW_READ_S
    dm = _deliver(f_mark, tt)
    gap = np.r_[np.inf, np.diff(t)]
    fl_ok = keep & np.isfinite(of_x) & (dm < di) & (gap > FLOW_READ_S + 2.0 / TICK_HZ)
    inputs["flow_new"][dm[fl_ok]] = 1
    inputs["flow_t_us"][dm[fl_ok]] = us(f_mark[fl_ok])
    inputs["flow_squal"][dm[fl_ok]] = 0
    inputs["flow_new"][di[fl_ok]] = 1
    inputs["flow_t_us"][di[fl_ok]] = us(f_end[fl_ok])
    inputs["flow_dx"][di[fl_ok]] = np.clip(np.round(of_x[fl_ok] * COUNTS_PER_PX), -32768, 32767)
    inputs["flow_squal"][di[fl_ok]] = 255
    pitch_t = _hold(di, pitch, n, float(pitch[0]))
    q = Q.from_euler(np.zeros(n), pitch_t, np.zeros(n))
    # on the ground until the ToF shows the rise (flight.c's lift-off evidence, here 5 cm over the
    # reading at rest: the Crazyflie log has no thrust or arming state)
    lz_ok = np.isfinite(lz) & (lz > 0.0)
    ground = float(np.median(lz[lz_ok][: max(5, int(lz_ok.sum() // 20))]))
    up = np.nonzero(lz_ok & (lz > ground + LIFTOFF_M))[0]
    if up.size == 0:
        raise DataError(f"{directory}: the ToF never rises {LIFTOFF_M} m above its reading at rest ({ground:.3f} m)")
    on_ground = np.arange(n) < di[up[0]]

    # the mocap references at the log samples (forward = the body x axis, level)
    at = np.minimum(di, n - 1)
    truth = body.at(t)
    ex = Q.rotate(truth.quat, np.array([1.0, 0.0, 0.0]))
    ex[:, 2] = 0.0
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    vel = body.velocity_ms(0.05)
    v_true_w = np.stack([np.interp(t, body.time_s, vel[:, i], left=np.nan, right=np.nan) for i in range(3)], axis=1)
    v_true = np.sum(v_true_w * ex, axis=1)
    z_true = truth.pos_m[:, 2]
    win = (z_true > AIRBORNE_M) & keep
    if win.sum() < 20:
        raise DataError(f"{directory}: fewer than 20 airborne log samples to score")
    return dict(directory=directory, files=files, cf=cf, mo=mo, t=t, t0=t0, n=n, di=di, at=at, inputs=inputs,
                pitch=pitch, pitch_t=pitch_t, q=q, on_ground=on_ground, sync=s, event=ev, psi_mb=psi_mb,
                gyro_gain=gain, ex=ex, v_true=v_true, z_true=z_true, win=win)


_REC = ["alt.z_m", "alt.zdot_ms", "alt.accepted", "alt.rejected", "alt.surface_steps", "lat.v_ms",
        "lat.accepted", "lat.rejected", "tof_meas.status", "flow_meas.status", "flow_meas.v_body_ms"]


def _run(ctx: dict, params: dict, tilt_gain: float) -> dict:
    """Step 3: the C altitude and lateral filters on the prepared inputs."""
    n = ctx["n"]
    acc_xy = np.column_stack([tilt_gain * G * np.tan(ctx["pitch_t"]), np.zeros(n)])
    return estimators.run_estimators(params, ctx["inputs"], ctx["q"], np.zeros(n), acc_xy, ctx["on_ground"], _REC)


def _velocity_rmse(ctx: dict, out: dict) -> float:
    return metrics.rmse(out["lat.v_ms"][ctx["at"], 0], ctx["v_true"], ctx["win"])


def identify_vehicle(directory: PathLike, overrides: Optional[Mapping] = None, stack: str = "hoverfly",
                     _ctx: Optional[dict] = None) -> dict:
    """The two vehicle constants of the lateral filter's process model, from one flight's log and
    motion capture: the tilt gain (least squares of the mocap forward acceleration, a central
    difference of the +-50 ms mocap velocity, on g tan(pitch) at zero lag over the airborne
    window) and the lateral process noise (lateral.accel_noise_ms2: the value of
    ACCEL_NOISE_GRID_MS2 with the least forward-velocity RMSE on this flight, at that gain).
    Use them on ANOTHER flight (validate(..., calibration=...)): scored on the flight they were
    fitted on, they flatter it."""
    ctx = _ctx if _ctx is not None else _prepare(directory)
    t, win = ctx["t"], ctx["win"]
    v = ctx["v_true"]
    acc = np.gradient(v, t)
    x = G * np.tan(ctx["pitch"])
    ok = win & np.isfinite(acc) & np.isfinite(x)
    if ok.sum() < 20:
        raise DataError(f"{directory}: fewer than 20 airborne samples to identify the tilt gain")
    gain = float(np.dot(x[ok], acc[ok]) / np.dot(x[ok], x[ok]))
    resid = acc[ok] - gain * x[ok]
    gain_sigma = float(np.sqrt(np.mean(resid ** 2) / np.dot(x[ok], x[ok])))
    base = {**CRAZYFLIE_OVERRIDES, **dict(overrides or {})}
    scores = []
    for a in ACCEL_NOISE_GRID_MS2:
        params = firmware.make_params(stack, {**base, "lateral.accel_noise_ms2": a})
        scores.append(_velocity_rmse(ctx, _run(ctx, params, gain)))
    best = int(np.argmin(scores))
    return {"flight": str(directory), "tilt_gain": gain, "tilt_gain_sigma": gain_sigma,
            "lateral_accel_noise_ms2": ACCEL_NOISE_GRID_MS2[best],
            "velocity_rmse_mps_on_this_flight": float(scores[best]),
            "accel_noise_grid": {f"{a:g}": float(r) for a, r in zip(ACCEL_NOISE_GRID_MS2, scores)}}


def validate(directory: PathLike, overrides: Optional[Mapping] = None, stack: str = "hoverfly",
             calibration: Optional[object] = None) -> dict:
    """Run and score one flight (module docstring). Returns the JSON dict (the five keys of the
    issue, then "detail"; "_series" holds the scored time series for plots).

    calibration: None (the physics tilt gain 1 and the stack's lateral process noise), the
    directory of ANOTHER flight of the same vehicle (identify_vehicle runs on it), or
    identify_vehicle's dict."""
    ctx = _prepare(directory)
    if calibration is not None and not isinstance(calibration, Mapping):
        if Path(calibration).resolve() == Path(directory).resolve():
            raise DataError(f"{calibration}: the calibration flight is the scored flight (use another flight)")
        calibration = identify_vehicle(calibration, overrides, stack)
    base = {**CRAZYFLIE_OVERRIDES, **dict(overrides or {})}
    params_nominal = firmware.make_params(stack, base)
    if calibration is not None:
        tilt_gain = float(calibration["tilt_gain"])
        params = firmware.make_params(stack, {**base, "lateral.accel_noise_ms2": calibration["lateral_accel_noise_ms2"]})
    else:
        tilt_gain, params = TILT_GAIN, params_nominal
    out = _run(ctx, params, tilt_gain)
    out_nominal = out if calibration is None else _run(ctx, params_nominal, TILT_GAIN)

    cf, t, t0, di, at, win = ctx["cf"], ctx["t"], ctx["t0"], ctx["di"], ctx["at"], ctx["win"]
    s, ev, mo, files = ctx["sync"], ctx["event"], ctx["mo"], ctx["files"]
    z_true, v_true = ctx["z_true"], ctx["v_true"]
    z_ours = out["alt.z_m"][at]
    v_ours = out["lat.v_ms"][at, 0]
    alt = metrics.rmse(z_ours, z_true, win)
    ob_alt = metrics.rmse(np.asarray(cf["pz"], dtype=float), z_true, win)
    # the heights' offset to the mocap on the floor before take-off (not removed: the VL53L1x reads
    # 2-3 cm high at that range, the Crazyflie's pz with it)
    first_air = int(np.argmax(win))
    rest = (np.arange(len(t)) < first_air) & (t > t[first_air] - 3.0) & (t < t[first_air] - 0.5) & np.isfinite(z_true)
    off = lambda z: float(np.nanmean(z[rest] - z_true[rest])) if rest.any() else float("nan")  # noqa: E731
    v_rmse = metrics.rmse(v_ours, v_true, win)
    v_nominal = _velocity_rmse(ctx, out_nominal)
    ob_v = metrics.rmse(np.asarray(cf["vx"], dtype=float), v_true, win)
    return {
        "altitude_rmse_m": alt,
        "velocity_rmse_mps": v_rmse,
        "onboard_altitude_rmse_m": ob_alt,
        "onboard_velocity_rmse_mps": ob_v,
        "time_offset_s": s.offset_s,
        "detail": {
            "flight": str(directory),
            "files": {k: str(v) for k, v in files.items()},
            "sync": s.detail,
            "sync_event_offset_s": ev.offset_s,
            "sync_event": ev.detail + " (the ToF's own latency, ~25 ms, is in this one)",
            "clock": "t_log = t_mocap + time_offset_s",
            "mocap": {"quat_order": mo.quat_order, "retimed": mo.retimed, "rate_hz": mo.rate_hz},
            "marker_to_body_yaw_deg": math.degrees(ctx["psi_mb"]),
            "pitch_gyro_gain_vs_mocap": ctx["gyro_gain"],
            "tilt_gain": tilt_gain,
            "lateral_accel_noise_ms2": params["lateral.accel_noise_ms2"],
            "calibration": None if calibration is None else dict(calibration),
            "velocity_rmse_mps_uncalibrated": v_nominal,
            "window": f"mocap height > {AIRBORNE_M} m: {int(win.sum())} log samples, "
                      f"{t[win][0] - t0:.2f} to {t[win][-1] - t0:.2f} s",
            "height_offset_on_the_floor_m": {"ours": off(z_ours), "onboard": off(np.asarray(cf["pz"], float))},
            "tof_accepted": int(out["alt.accepted"][-1]), "tof_rejected": int(out["alt.rejected"][-1]),
            "surface_steps": int(out["alt.surface_steps"][-1]),
            "flow_accepted": int(out["lat.accepted"][-1]),
            "flow_rejected_incl_window_markers": int(out["lat.rejected"][-1]),
            "params": {k: params[k] for k in list(CRAZYFLIE_OVERRIDES) + ["lateral.accel_noise_ms2"]},
        },
        "_series": {"out": out, "di": di, "inputs": ctx["inputs"], "t": t - t0, "win": win, "z_ours": z_ours, "z_onboard": np.asarray(cf["pz"], float),
                    "z_true": z_true, "v_ours": v_ours, "v_onboard": np.asarray(cf["vx"], float), "v_true": v_true},
    }
