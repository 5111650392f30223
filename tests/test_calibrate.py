"""Host calibration tools on synthetic logs whose true values are known."""

import math
import subprocess
import sys

import numpy as np
import pytest

from hoverfly import calibrate, firmware

G = 9.80665


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def synthetic_log(bias=(0.012, -0.007, 0.004), bench_bias=(0.002, 0.001, -0.001), trim=(0.02, -0.03),
                  roll_drift=0.0, seed=0, rest_s=2.0, fly_s=10.0, tof_true=0.006, tof_offset=0.0015):
    """A robot at rest, then hovering: its thrust axis wobbles about the vertical (zero-mean
    roll/pitch oscillation at 1.3 and 0.7 Hz, plus an optional slow roll drift), the IMU is tilted
    by `trim` against the thrust axis, the gyro carries a bench bias at rest and a different
    (flapping) bias in flight, with white noise."""
    rng = np.random.default_rng(seed)
    dt = 1 / 480
    n_rest, n_fly = int(rest_s / dt), int(fly_s / dt)
    n = n_rest + n_fly
    t = np.arange(n) * dt
    mode = np.zeros(n)
    mode[n_rest:] = calibrate.MODE_FLYING
    tf = t - rest_s
    amp = np.where(mode == calibrate.MODE_FLYING, 1.0, 0.0)
    roll = amp * (0.03 * np.sin(2 * np.pi * 1.3 * tf) + roll_drift * tf)
    pitch = amp * 0.02 * np.sin(2 * np.pi * 0.7 * tf)
    droll = amp * (0.03 * 2 * np.pi * 1.3 * np.cos(2 * np.pi * 1.3 * tf) + roll_drift)
    dpitch = amp * 0.02 * 2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * tf)
    R_trim = _rot_y(trim[1]) @ _rot_x(trim[0])          # thrust frame -> IMU frame
    gyro = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    v = np.zeros(2)
    c_drag = 1.5                                          # flapping counter-force / mass, 1/s
    for k in range(n):
        R_thrust = _rot_y(pitch[k]) @ _rot_x(roll[k])    # thrust frame -> world (yaw 0)
        R_imu = R_thrust @ R_trim.T                       # IMU frame -> world
        # the accelerometer reads thrust + drag, not gravity: f = (T/m) z_b - c v with the
        # vertical held (T/m z_b,z = g), and the robot drifts as v' = f_xy
        z_b = R_thrust[:, 2]
        f = (G / z_b[2]) * z_b
        f[:2] -= c_drag * v
        if mode[k] == calibrate.MODE_FLYING:
            v = v + f[:2] * dt
        else:
            f = np.array([0.0, 0.0, G])                   # resting: the floor carries the weight
        acc[k] = R_imu.T @ f
        w_thrust = np.array([droll[k], dpitch[k], 0.0])   # small-angle body rate
        gyro[k] = R_trim @ w_thrust
    b = np.where(mode[:, None] == calibrate.MODE_FLYING, np.array(bias), np.array(bench_bias))
    gyro += b + rng.normal(0, 0.003, gyro.shape)
    acc += rng.normal(0, 0.05, acc.shape)
    tof_new = (np.arange(n) % 16 == 0).astype(float)
    tof = np.where(tof_new > 0, tof_true + tof_offset + rng.normal(0, 0.0005, n), 0.0)
    return {"t_us": np.round(t * 1e6), "imu_new": np.ones(n), "gyro_rads": gyro, "acc_ms2": acc,
            "mode": mode, "tof_new": tof_new, "tof_distance_m": tof}


def test_gyro_bias_from_flight_not_bench():
    log = synthetic_log()
    gb = calibrate.estimate_gyro_bias(log)
    # The accelerometer lags the tilt (it reads thrust + drag), which leaves a zero-mean residual
    # whose slope over 10 s is ~ dv/(g T) ~ 1e-4; gyro noise adds 4e-5. Bound 5e-4 rad/s
    # (0.03 deg/s): 10x below the flight-vs-bench difference the tool must resolve.
    assert np.allclose(gb.bias_rads, (0.012, -0.007, 0.004), atol=5e-4), gb
    assert gb.bench_bias_rads is not None
    assert np.allclose(gb.bench_bias_rads, (0.002, 0.001, -0.001), atol=5e-4)
    assert all(0 < s < 5e-4 for s in gb.sigma_rads)  # reported, and no looser than the bound


def test_gyro_bias_removes_net_tilt_change():
    # a slow 10 mrad/s roll drift over the flight is real rotation, not bias
    log = synthetic_log(roll_drift=0.01, trim=(0.0, 0.0))
    gb = calibrate.estimate_gyro_bias(log)
    assert abs(gb.bias_rads[0] - 0.012) < 5e-4, gb
    naive = np.asarray(log["gyro_rads"])[np.asarray(log["mode"]) == calibrate.MODE_FLYING].mean(axis=0)
    assert abs(naive[0] - 0.012) > 5e-3  # the plain mean would have been off by the drift


def test_attitude_trim():
    log = synthetic_log(trim=(0.02, -0.03))
    roll, pitch = calibrate.estimate_attitude_trim(log)
    # accelerometer noise 0.05 m/s^2 over 4800 samples averages to 7e-5 rad; the zero-mean wobble
    # over a non-integer number of periods leaves ~1e-4 rad. Bound 1e-3 rad (0.06 deg).
    assert abs(roll - 0.02) < 1e-3 and abs(pitch + 0.03) < 1e-3, (roll, pitch)


def test_trim_sign_matches_flight_software():
    """The trim estimated from a hover makes the flight software's thrust frame level."""
    log = synthetic_log(trim=(0.05, -0.04), bias=(0, 0, 0), bench_bias=(0, 0, 0))
    roll, pitch = calibrate.estimate_attitude_trim(log)
    p = firmware.make_params("paper", {"cal.trim_roll_rad": roll, "cal.trim_pitch_rad": pitch})
    f = firmware.Flight(p)
    n = 480 * 4
    acc = np.asarray(log["acc_ms2"])[-n:]
    out = f.run({"t_us": np.arange(n) * 2083, "imu_new": 1, "imu_t_us": np.arange(n) * 2083,
                 "acc_ms2": acc, "gyro_rads": np.zeros((n, 3))}, record=["euler_rad"])
    # the IMU is tilted 3.7 deg; after the trim, the thrust frame's mean roll/pitch is ~0
    # (the wobble is in the log; its mean is ~1e-3)
    assert np.all(np.abs(out["euler_rad"][-480:, :2].mean(axis=0)) < 3e-3)


def test_tof_offset():
    log = synthetic_log(tof_offset=0.0015)
    off = calibrate.estimate_tof_offset(log, expected_distance_m=0.006)
    assert abs(off - 0.0015) < 3e-4  # 60 readings of 0.5 mm noise: 6e-5 standard error


def test_missing_field_is_one_clear_error():
    log = synthetic_log()
    del log["gyro_rads"]
    with pytest.raises(calibrate.LogError, match="flight.npz: missing field 'gyro_rads'"):
        calibrate.estimate_gyro_bias(log, source="flight.npz")


def test_no_flight_segment():
    log = synthetic_log()
    log["mode"] = np.zeros_like(log["mode"])
    with pytest.raises(calibrate.LogError, match="no FLYING segment"):
        calibrate.estimate_gyro_bias(log)


def test_cli_writes_valid_blob(tmp_path):
    log = synthetic_log()
    path = tmp_path / "flight.npz"
    np.savez(path, **log)
    out = tmp_path / "cal.bin"
    r = subprocess.run([sys.executable, "-m", "hoverfly", "calibrate", str(path), "--out", str(out),
                        "--expected-tof-m", "0.006", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cal = firmware.calibration_unpack(out.read_bytes())
    assert abs(cal["gyro_bias_rads"][0] - 0.012) < 5e-4
    assert abs(cal["tof_offset_m"] - 0.0015) < 3e-4


def test_cli_bad_input_writes_nothing(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    out = tmp_path / "cal.bin"
    r = subprocess.run([sys.executable, "-m", "hoverfly", "calibrate", str(bad), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert str(bad) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_torque_trim_and_lift_scale_from_recorded_state():
    log = synthetic_log()
    n = len(log["mode"])
    rng = np.random.default_rng(1)
    log["att_ctl.torque_nm"] = np.array([1.5e-6, -0.8e-6, 0.2e-6]) + rng.normal(0, 3e-7, (n, 3))
    log["pos_ctl.integral"] = np.tile([0.0, 0.0, 0.5], (n, 1))
    tau = calibrate.estimate_torque_trim(log)
    # 3e-7 N m white over ~3800 steady samples: 5e-9 standard error; bound 3e-8 (2 % of the trim)
    assert np.allclose(tau, (1.5e-6, -0.8e-6, 0.2e-6), atol=3e-8)
    # I_z = 0.5 m/s^2 extra: the modules lift g/(g + 0.5) of their tables
    assert calibrate.estimate_lift_scale(log) == pytest.approx(9.80665 / 10.30665, rel=1e-9)


def test_calibration_flight_on_the_twin_trims_the_take_off():
    """The lab's routine on the twin: a calibration hover, then the experiment with the updated
    store. The module mismatch tips the uncalibrated robot at lift-off (the position loop has not
    engaged yet) and leaves ~1.5-2.5 cm of lateral offset; trimmed, it should be well under half.
    In still air (aero.gust_force_n 0; the robot's lift noise stays): the arena draft is not the
    robot's and no calibration trims it -- with it the lateral RMS is the draft's (4.4 -> 3.0 cm
    here, docs/experiments.md "What the hoverfly stack could change next")."""
    from hoverfly.analysis.metrics import hover_metrics
    from hoverfly.sim import Simulator

    sim = Simulator("hsiao2026", seed=0, config="without_mcu", plant_overrides={"gust_force_n": 0.0})
    cal = calibrate.calibrate_on_twin(sim, "paper", duration_s=8.0)
    cmds = [(0.5, {"request": "takeoff", "target_m": [0, 0, 0.05]})]
    before = hover_metrics(sim.run("onboard", cmds, 8.0, stack="paper"), [0, 0, 0.05], 0.5)
    after = hover_metrics(sim.run("onboard", cmds, 8.0, stack="paper", flight_params=cal), [0, 0, 0.05], 0.5)
    assert after["lateral_rms_cm"] < 0.5 * before["lateral_rms_cm"], (before, after)
    assert not after["crashed"]
