"""The real-data pipeline (hoverfly.analysis: logs, mocap, sync, align, estimators, broad,
tinysense, the CLI commands) and the attitude filter's new paths against the twin.

Data-free tests use synthetic signals with known answers. The regression tests on recorded data
(a BROAD slice, a TinySense flight) need ../shared/data (or HOVERFLY_DATA) and skip without it;
their bounds are the values measured when they were written plus the margin noted at each.
The full runs are bench/bench_real_data.py (not a test).
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

fw = pytest.importorskip("hoverfly.firmware")  # the compiled binding
from hoverfly import cli, streams  # noqa: E402
from hoverfly.analysis import align, broad, estimators, logs, metrics, mocap, quat as Q, sync  # noqa: E402
from hoverfly.analysis._io import DataError  # noqa: E402
from hoverfly.reference.attitude import Attitude, AttitudeParams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _data_dir() -> Path | None:
    env = os.environ.get("HOVERFLY_DATA")
    for d in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "data"]:
        if d.is_dir():
            return d
    return None


DATA = _data_dir()
needs_broad = pytest.mark.skipif(DATA is None or not (DATA / "broad").is_dir(),
                                 reason="BROAD data not found (../shared/data/broad or HOVERFLY_DATA)")
needs_tinysense = pytest.mark.skipif(DATA is None or not (DATA / "tinysense" / "exp2").is_dir(),
                                     reason="TinySense data not found (../shared/data/tinysense or HOVERFLY_DATA)")


# ---- sync -------------------------------------------------------------------------------------


def _rates(seed: int, t: np.ndarray) -> np.ndarray:
    """A smooth, aperiodic rate magnitude: a sum of a few sines with random phases."""
    rng = np.random.default_rng(seed)
    x = np.zeros_like(t)
    for f in rng.uniform(0.2, 3.0, 6):
        x += rng.uniform(0.2, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return np.abs(x)


@pytest.mark.parametrize("offset", [0.137, -0.4321, 0.0])
def test_cross_correlation_recovers_a_known_offset(offset):
    t_log = np.arange(0.0, 30.0, 1 / 480)
    t_mo = np.arange(-1.0, 31.0, 1 / 120)
    x_log = _rates(1, t_log)
    x_mo = _rates(1, t_mo + offset)          # the same motion: mocap time t is log time t + offset
    x_mo += np.random.default_rng(2).normal(0, 0.02, len(t_mo))
    r = sync.cross_correlation(t_log, x_log, t_mo, x_mo, max_lag_s=1.0)
    # sub-sample parabola on a 5 ms grid: within 1 ms
    assert abs(r.offset_s - offset) < 1e-3, r.detail
    assert r.score > 0.95


def test_cross_correlation_across_clocks_that_do_not_overlap():
    t_log = np.arange(0.0, 20.0, 1 / 480)           # seconds since boot
    t_mo = 1.7e9 + np.arange(-2.0, 22.0, 1 / 120)     # unix time
    off = -1.7e9 + 0.25
    x_log = _rates(3, t_log)
    x_mo = _rates(3, t_mo + off)
    r = sync.cross_correlation(t_log, x_log, t_mo, x_mo, max_lag_s=1.0)
    assert abs(r.offset_s - off) < 2e-3, r.detail


def test_event_sync():
    t = np.linspace(0, 10, 1001)
    z = np.clip(t - 4.0, 0, None) * 0.1
    r = sync.event(t, z, t - 0.3, z, 0.05)    # the mocap clock reads 0.3 s less
    assert abs(r.offset_s - 0.3) < 1e-9
    with pytest.raises(ValueError):
        sync.event(t, z, t, z, 5.0)


# ---- alignment ---------------------------------------------------------------------------------


def test_estimate_rotation_recovers_the_marker_frame():
    rng = np.random.default_rng(4)
    w_body = rng.normal(0, 1.0, (2000, 3))
    q_mb = Q.from_euler(0.1, -0.2, 1.2)
    w_marker = Q.rotate(np.broadcast_to(q_mb, (2000, 4)), w_body) + rng.normal(0, 0.01, (2000, 3))
    q = align.estimate_rotation(w_body, w_marker)
    assert metrics.angle_error_deg(q[None], q_mb[None])[0] < 0.1
    with pytest.raises(ValueError):  # rotation about one axis only: not determined
        align.estimate_rotation(np.column_stack([w_body[:, 0], 0 * w_body[:, 0], 0 * w_body[:, 0]]), w_marker)


def test_estimate_axis_finds_one_gyro_axis_and_its_units():
    rng = np.random.default_rng(5)
    w_marker = rng.normal(0, 1.0, (1000, 3))
    u = np.array([0.0, 1.0, 0.0])
    rate_dps = np.degrees(w_marker @ u)      # a pitch gyro logged in deg/s
    uu, gain, res = align.estimate_axis(rate_dps, w_marker)
    assert np.allclose(uu, u, atol=1e-9) and abs(gain - 180 / np.pi) < 1e-6 and res < 1e-9


def test_marker_to_body_origin_and_yaw():
    t = np.linspace(0, 5, 501)
    q_body = Q.from_euler(0.1 * np.sin(t), 0.2 * np.cos(t), 0.3 * t)
    p_body = np.column_stack([np.sin(t), np.cos(t), 0.5 + 0.1 * t])
    q_mb = Q.from_euler(0.0, 0.0, -np.pi / 2)  # marker x = body y (the TinySense case)
    r_m = np.array([0.01, -0.02, 0.03])        # body origin in the marker frame
    q_marker = Q.mul(q_body, Q.conj(np.broadcast_to(q_mb, q_body.shape)))
    p_marker = p_body - Q.rotate(q_marker, np.broadcast_to(r_m, p_body.shape))
    m = mocap.from_arrays(t, p_marker, q_marker)
    b = align.marker_to_body(m, q_mb, r_m)
    assert np.max(metrics.angle_error_deg(b.quat, q_body)) < 1e-5  # arccos near 1: ~1e-6 deg of rounding
    assert np.max(np.abs(b.pos_m - p_body)) < 1e-12
    o, p0 = align.origin_at(b, 2.0)
    assert np.allclose(o.at(np.array([2.0])).pos_m[0], 0.0, atol=1e-9)
    psi = 0.7
    r = align.rotate_world(b, psi)
    assert abs(align.yaw_offset(r.quat, b.quat) - psi) < 1e-9
    # the inclination metric does not see a heading offset
    assert np.max(metrics.inclination_error_deg(r.quat, b.quat)) < 1e-5


# ---- readers -----------------------------------------------------------------------------------


def _write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def test_mocap_quaternion_parsed_by_name_not_position(tmp_path):
    q = Q.from_euler(0.3, -0.2, 0.9)
    t = np.arange(20) / 100.0
    xyzw = tmp_path / "a.csv"
    wxyz = tmp_path / "b.csv"
    _write_csv(xyzw, ["Time", "pose.position.x", "pose.position.y", "pose.position.z", "pose.orientation.x",
                      "pose.orientation.y", "pose.orientation.z", "pose.orientation.w"],
               [[ti, 1, 2, 3, q[1], q[2], q[3], q[0]] for ti in t])
    _write_csv(wxyz, ["t", "x(mm)", "y(mm)", "z(mm)", "qw", "qx", "qy", "qz"],
               [[ti, 1000, 2000, 3000, *q] for ti in t])
    a, b = mocap.read_mocap(xyzw), mocap.read_mocap(wxyz)
    assert a.quat_order.startswith("x, y, z, w") and b.quat_order.startswith("w, x, y, z")
    assert np.allclose(a.quat, q) and np.allclose(b.quat, q)
    assert np.allclose(b.pos_m, [1, 2, 3])               # mm converted
    amb = tmp_path / "c.csv"
    _write_csv(amb, ["t", "x", "y", "z", "q0", "q1", "q2", "q3"], [[ti, 0, 0, 0, *q] for ti in t])
    with pytest.raises(DataError, match="c.csv.*quat_order"):
        mocap.read_mocap(amb)
    assert np.allclose(mocap.read_mocap(amb, quat_order="wxyz").quat, q)


def test_mocap_retimed_from_the_frame_counter(tmp_path):
    n = 240
    seq = np.arange(n)
    true_t = 100.0 + seq / 120.0
    arrival = true_t + np.where(seq % 2 == 0, 0.004, 0.0)  # bursty: pairs 4 ms apart
    arrival[1::2] = arrival[0::2]
    f = tmp_path / "m.csv"
    _write_csv(f, ["Time", "header.seq", "pose.position.x", "pose.position.y", "pose.position.z",
                   "pose.orientation.x", "pose.orientation.y", "pose.orientation.z", "pose.orientation.w"],
               [[arrival[k], k, 0, 0, 0, 0, 0, 0, 1] for k in range(n)])
    m = mocap.read_mocap(f)
    assert "header.seq" in m.retimed and abs(m.rate_hz - 120.0) < 0.05
    d = np.diff(m.time_s)
    assert np.allclose(d, d[0]) and abs(d[0] - 1 / 120.0) < 1e-6


def test_mocap_errors_name_the_file_and_field(tmp_path):
    f = tmp_path / "bad.csv"
    _write_csv(f, ["Time", "x", "y"], [[0, 1, 2]])
    with pytest.raises(DataError, match=r"bad\.csv.*position"):
        mocap.read_mocap(f)


def test_log_readers(tmp_path):
    n = 50
    t_us = (np.arange(n) * 2083 + 2 ** 32 - 20000) % 2 ** 32  # wraps
    g = np.random.default_rng(0).normal(size=(n, 3))
    np.savez(tmp_path / "l.npz", t_us=t_us, **{f"gyro_rads[{i}]": g[:, i] for i in range(3)})
    lg = logs.read_log(tmp_path / "l.npz")
    assert np.allclose(lg.gyro_rads, g) and np.allclose(np.diff(lg.time_s), 2083e-6)
    _write_csv(tmp_path / "c.csv", ["timestamp", "lz(m)", "vx(m/s)"], [[1.0 + 0.03 * k, 0.5, 0.1] for k in range(10)])
    c = logs.read_log(tmp_path / "c.csv")
    assert c.units["lz"] == "m" and np.allclose(c["lz"], 0.5) and np.allclose(c["lz(m)"], 0.5)
    with pytest.raises(DataError, match=r"c\.csv.*no column 'of_x'"):
        c["of_x"]


def test_metric_helpers_skip_nan_rows():
    a = np.array([1.0, 2.0, np.nan, 4.0])
    b = np.array([1.0, 1.0, 1.0, 2.0])
    assert metrics.rmse(a, b) == pytest.approx(math.sqrt((0 + 1 + 4) / 3))
    assert metrics.rmse(a, b, metrics.window_mask(np.arange(4), 1, 2)) == pytest.approx(1.0)
    assert math.isnan(metrics.rmse(a, b, np.zeros(4, bool)))


# ---- the attitude filter's new paths: C against the twin ---------------------------------------


def _imu_stream(seed=0, n=480 * 16):
    """Rest (bias only), then motion: rotation about a changing axis and a shaken accelerometer."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 480.0
    moving = t > 8.0
    w = np.zeros((n, 3))
    w[moving] = np.column_stack([0.8 * np.sin(1.3 * t), 0.6 * np.cos(0.7 * t), 0.3 * np.sin(0.4 * t)])[moving]
    q = np.zeros((n, 4))
    q[0] = [1, 0, 0, 0]
    for k in range(1, n):
        dq = Q.from_axis_angle(w[k] + 1e-12, np.array(np.linalg.norm(w[k]) / 480.0))
        q[k] = Q.mul(q[k - 1], dq)
    g_body = Q.rotate_inv(q, np.array([0.0, 0.0, 9.80665]))
    # handheld-like linear acceleration, 2 m/s^2 at 1.1 and 1.7 Hz
    lin = np.where(moving[:, None], 2.0 * np.column_stack([np.sin(6.9 * t), np.cos(10.7 * t), 0 * t]), 0.0)
    acc = g_body + Q.rotate_inv(q, lin) + rng.normal(0, 0.03, (n, 3))
    gyr = w + np.array([0.01, -0.006, 0.004]) + rng.normal(0, 0.002, (n, 3))
    return gyr, acc, q


def test_attitude_twin_agrees_on_rest_learning_and_the_world_filter():
    gyr, acc, q_true = _imu_stream()
    p = fw.default_params("hoverfly")
    # 60 ppm off 480 Hz, as hoverfly.streams: the float32 and float64 start-up timers then never
    # tie at 1 s (a tie resolved one tick apart is no error of either, test_twin.py)
    t = estimators.imu_times_us(len(gyr), 480.0 * (1 + 60e-6))
    c = fw.Flight(p).run({"t_us": t, "imu_new": 1, "imu_t_us": t, "gyro_rads": gyr, "acc_ms2": acc},
                         record=["att.q", "att.at_rest", "att.bias_rest_rads", "att.bias_int_rads", "att.acc_world_ms2"])
    a = Attitude.init(AttitudeParams.from_flat(p), (0.0, 0.0, 0.0))
    qs, rest, br = np.zeros((len(t), 4)), np.zeros(len(t)), np.zeros((len(t), 3))
    for k in range(len(t)):
        a.update(int(t[k]), tuple(gyr[k]), tuple(acc[k]), 0.0)
        qs[k], rest[k], br[k] = a.q, a.at_rest, a.bias_rest_rads
    # the rest path ran, then motion ended it; the decisions are identical tick by tick
    assert c["att.at_rest"].sum() > 480 and not c["att.at_rest"][-1]
    assert np.array_equal(rest, c["att.at_rest"])
    # float32 against float64 through contracting filters: measured 8.3e-6 on q, 6e-9 on the bias
    assert np.max(np.abs(qs - c["att.q"])) < 3e-5
    assert np.max(np.abs(br - c["att.bias_rest_rads"])) < 1e-6
    # and it learned the bias at rest (all three axes: the prior is zero here)
    # (1.5 s to detect rest, 6.5 s of a 0.1 Hz learner: 98 % learned)
    assert np.allclose(c["att.bias_rest_rads"][480 * 8 - 1], [0.01, -0.006, 0.004], atol=3e-4)
    # the estimate tracks the truth through 2 m/s^2 of linear acceleration
    inc = metrics.inclination_error_deg(c["att.q"], q_true)
    assert metrics.rms(inc[480 * 9:]) < 1.0


def test_paper_stack_attitude_unchanged_by_the_new_parameters():
    """The new options default off in the paper stack; on, they change the estimate."""
    gyr, acc, _ = _imu_stream(1, 480 * 10)
    base = estimators.estimate_attitude(gyr, acc, 480.0, stack="paper")["quat"]
    same = estimators.estimate_attitude(gyr, acc, 480.0, stack="paper",
                                        overrides={"attitude.rest_lpf_hz": 5.0, "attitude.rest_min_s": 0.3})["quat"]
    assert np.array_equal(base, same)  # rest_* are inert while rest_bias_hz = 0
    other = estimators.estimate_attitude(gyr, acc, 480.0, stack="paper",
                                         overrides={"attitude.acc_world_lpf_hz": 0.05})["quat"]
    assert not np.array_equal(base, other)


# ---- CLI ---------------------------------------------------------------------------------------


def test_estimate_attitude_cli(tmp_path, capsys):
    gyr, acc, q_true = _imu_stream(2, 480 * 12)
    src = tmp_path / "imu.npz"
    np.savez(src, gyr=gyr, acc=acc, rate_hz=480.0)
    out = tmp_path / "q.npz"
    assert cli.main(["estimate-attitude", str(src), str(out)]) == 0
    with np.load(out) as z:
        q = z["quat"]
    assert q.shape == (len(gyr), 4) and np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    assert metrics.rms(metrics.inclination_error_deg(q, q_true)[480 * 9:]) < 1.0
    capsys.readouterr()
    # errors: one line naming file and field, exit 1, nothing written
    bad = tmp_path / "bad.npz"
    np.savez(bad, gyr=gyr, rate_hz=480.0)
    out2 = tmp_path / "never.npz"
    assert cli.main(["estimate-attitude", str(bad), str(out2)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.npz" in err[0] and "'acc'" in err[0]
    assert not out2.exists() and not list(tmp_path.glob(".tmp-*"))
    np.savez(bad, gyr=gyr, acc=acc[:10], rate_hz=480.0)
    assert cli.main(["estimate-attitude", str(bad), str(out2)]) == 1
    assert "'acc'" in capsys.readouterr().err and not out2.exists()


def _synthetic_flight(tmp: Path, offset_s: float, yaw: float, q_mb: np.ndarray):
    """Our log of an open-loop take-off/hover/landing (hoverfly.streams) and its 'mocap': the
    truth at 120 Hz on another clock (t_mocap = t_log - offset_s + 1000), in a world rotated by
    yaw and shifted, for a marker rotated by q_mb from the body."""
    p = fw.default_params("hoverfly")
    s = streams.takeoff_hover_land(0, params=p, duration_s=10.0)
    rec = ["att.q", "alt.z_m", "nav.pos_m", "nav.vel_ms", "cmd.sp.pos_m"]
    o = fw.Flight(p).run(s.inputs, s.commands, rec)
    np.savez(tmp / "log.npz", mode=o["mode"], **s.inputs, **{k: o[k] for k in rec})
    t_log = logs.unwrap_us(s.inputs["t_us"])
    tm = np.arange(0.2, t_log[-1] - 0.2, 1 / 120.0)
    pos = np.stack([np.interp(tm, t_log, s.truth["p_m"][:, i]) for i in range(3)], axis=1)
    qb = Q.slerp_rows(t_log, s.truth["q"], tm)
    qm = Q.mul(Q.mul(np.broadcast_to(Q.yaw_quat(np.array(yaw)), qb.shape), qb), Q.conj(np.broadcast_to(q_mb, qb.shape)))
    c, si = math.cos(yaw), math.sin(yaw)
    pw = pos @ np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]]).T + np.array([1.0, -2.0, 0.0])
    _write_csv(tmp / "mocap.csv", ["Time", "pose.position.x", "pose.position.y", "pose.position.z", "pose.orientation.x",
                                   "pose.orientation.y", "pose.orientation.z", "pose.orientation.w"],
               [[tm[k] - offset_s + 1000.0, *pw[k], *qm[k, [1, 2, 3, 0]]] for k in range(len(tm))])


def test_analyze_recovers_clock_marker_and_yaw(tmp_path, capsys):
    q_mb = Q.from_euler(0.05, -0.03, 0.35)
    _synthetic_flight(tmp_path, 0.137, 0.6, q_mb)
    out = tmp_path / "figs"
    assert cli.main(["analyze", str(tmp_path / "log.npz"), str(tmp_path / "mocap.csv"), "--json", "--out", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert abs(r["steps"]["sync"]["offset_s"] - (0.137 - 1000.0)) < 2e-3
    q = np.array(r["steps"]["marker_to_body"]["q_mb"])
    assert metrics.angle_error_deg(q[None], q_mb[None])[0] < 0.5
    assert abs(r["steps"]["yaw_offset_deg"] + math.degrees(0.6)) < 0.5
    s = r["scores"]
    # the hoverfly stack on its own synthetic streams: measured 0.17 deg, 0.6 mm, 1.6 mm, 5 mm/s
    assert s["attitude_rms_deg"] < 0.5 and s["altitude_rmse_m"] < 0.003
    assert s["lateral_rmse_m"] < 0.006 and s["velocity_rmse_mps"] < 0.02
    assert (out / "analysis.json").exists() and not list(tmp_path.glob(".tmp-*"))


def test_analyze_error_is_one_line(tmp_path, capsys):
    np.savez(tmp_path / "log.npz", t_us=np.arange(10))
    _write_csv(tmp_path / "m.csv", ["Time", "x", "y", "z"], [[0, 0, 0, 0]])
    assert cli.main(["analyze", str(tmp_path / "log.npz"), str(tmp_path / "m.csv")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "m.csv" in err[0] and "quaternion" in err[0]


# ---- recorded data: regression slices -----------------------------------------------------------


@needs_broad
def test_broad_slice_rest_then_fast_translation():
    """Trial 15 (fast translation), 30-90 s: rest, the start of the motion and 50 s of it. The
    hoverfly stack learns the bias at rest and holds the inclination through handheld linear
    accelerations of up to 5 g. Measured: hoverfly 0.411, paper 8.12, VQF (tauAcc 3) 0.405 deg
    on this slice (VQF is ahead on this trial, ours on the mean: bench/bench_real_data.py)."""
    d = broad.read_trial(DATA / "broad" / "15_undisturbed_fast_translation_A.npz")
    r = d["rate_hz"]
    sl = slice(int(30 * r), int(90 * r))
    tr = {k: (v[sl] if isinstance(v, np.ndarray) else v) for k, v in d.items()}
    ours = broad.trial_score(broad.ours(tr, "hoverfly"), tr)
    paper = broad.trial_score(broad.ours(tr, "paper"), tr)
    assert ours < 0.50          # measured 0.411 (+ 20 %)
    assert paper > 4.0          # the per-sample correction is pulled by the acceleration: 8.12
    res = estimators.estimate_attitude(tr["gyr"], tr["acc"], r, record=["att.at_rest"])
    at_rest = res["att.at_rest"].astype(bool)
    assert at_rest[: int(9 * r)].mean() > 0.8 and not at_rest[int(15 * r):].any()
    # the bias estimate equals the mean gyro at rest to 0.3 mrad/s (measured 0.15: the 0.1 Hz
    # learner's noise and what the integral term took before rest was detected)
    rest_gyro = tr["gyr"][int(2 * r): int(9 * r)].mean(axis=0)
    assert np.allclose(res["bias_rads"][int(10 * r)], rest_gyro, atol=3e-4)


@needs_broad
def test_broad_twin_agrees_with_c_on_a_real_slice():
    d = broad.read_trial(DATA / "broad" / "24_disturbed_tapping_A.npz")
    r = d["rate_hz"]
    sl = slice(int(40 * r), int(50 * r))
    g, a = d["gyr"][sl], d["acc"][sl]
    p = fw.default_params("hoverfly")
    t = estimators.imu_times_us(len(g), r)
    c = fw.Flight(p).run({"t_us": t, "imu_new": 1, "imu_t_us": t, "gyro_rads": g, "acc_ms2": a}, record=["att.q", "att.at_rest"])
    at = Attitude.init(AttitudeParams.from_flat(p), (0.0, 0.0, 0.0))
    qs, rest = np.zeros((len(t), 4)), np.zeros(len(t))
    for k in range(len(t)):
        at.update(int(t[k]), tuple(g[k]), tuple(a[k]), 0.0)
        qs[k], rest[k] = at.q, at.at_rest
    assert np.array_equal(rest, c["att.at_rest"])
    assert np.max(np.abs(qs - c["att.q"])) < 1e-5   # measured 5.5e-7


@needs_tinysense
def test_tinysense_flight():
    """exp2: the C altitude and lateral filters on the Crazyflie's ToF, flow and pitch, scored with
    the onboard estimate the same way, the vehicle's tilt gain and lateral process noise identified
    on the OTHER flight (exp1, held out). Measured: altitude 0.0151 (onboard 0.0167) m, forward
    velocity 0.0711 (onboard 0.0657; uncalibrated 0.110) m/s, clock offset -23.9 ms, marker-to-body
    yaw -91.6 deg; exp1's constants: tilt gain 0.819 +- 0.013, noise 1.59 m/s^2."""
    from hoverfly.analysis import tinysense

    r = tinysense.validate(DATA / "tinysense" / "exp2", calibration=DATA / "tinysense" / "exp1")
    assert set(["altitude_rmse_m", "velocity_rmse_mps", "onboard_altitude_rmse_m", "onboard_velocity_rmse_mps",
                "time_offset_s"]) <= set(r)
    d = r["detail"]
    assert r["altitude_rmse_m"] < 0.018                        # measured 0.0151
    assert r["altitude_rmse_m"] < r["onboard_altitude_rmse_m"]
    # the goal: at or below the published 0.075 m/s of the Crazyflie's onboard filter
    assert r["velocity_rmse_mps"] <= 0.075                     # measured 0.0711
    # the calibration is what buys it: physics gain 1 and the stack's noise give 0.110
    assert d["velocity_rmse_mps_uncalibrated"] > r["velocity_rmse_mps"] + 0.02
    # the gain the other flight gives is the physical picture (thrust short of weight / cos tilt)
    assert 0.75 < d["calibration"]["tilt_gain"] < 0.9          # measured 0.819
    assert d["calibration"]["flight"].endswith("exp1")
    assert r["onboard_altitude_rmse_m"] == pytest.approx(0.0167, abs=0.001)
    assert r["onboard_velocity_rmse_mps"] == pytest.approx(0.0657, abs=0.003)
    assert -0.040 < r["time_offset_s"] < -0.010                # measured -0.0239
    assert abs(d["marker_to_body_yaw_deg"] + 91.5) < 2.0
    assert d["surface_steps"] == 0


@needs_tinysense
def test_tinysense_calibration_on_the_scored_flight_is_refused():
    from hoverfly.analysis import tinysense
    from hoverfly.analysis._io import DataError

    with pytest.raises(DataError, match="calibration flight is the scored flight"):
        tinysense.validate(DATA / "tinysense" / "exp1", calibration=DATA / "tinysense" / "exp1")


@needs_tinysense
def test_validate_tinysense_cli_json(capsys):
    assert cli.main(["validate", "tinysense", str(DATA / "tinysense" / "exp1"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    # uncalibrated (physics tilt gain 1): measured 0.0157 m, 0.0988 m/s
    assert r["altitude_rmse_m"] < 0.019 and r["velocity_rmse_mps"] < 0.11
    assert r["detail"]["calibration"] is None and r["detail"]["tilt_gain"] == 1.0


def test_validate_missing_dir_is_one_line(tmp_path, capsys):
    assert cli.main(["validate", "broad", str(tmp_path / "nope")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
