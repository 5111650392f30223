"""The simulator (hoverfly.sim over hoverfly._sim): physics checks, the fast/reference
equivalence, determinism, the slow path, a 12 s closed-loop hover. Each test states its bound
and why. Most use the self-contained fixture robot (tests/sim_robot.py) so that they do not move
when the paper robot's description changes; the last ones fly robots/hsiao2026.toml."""
from __future__ import annotations

import math

import numpy as np
import pytest

import sim_robot
from hoverfly import firmware as fw
from hoverfly.sim import Simulator, command_matrix, plant_param_fields

G = 9.80665
TAKEOFF = [(0.5, {"request": "takeoff", "target_m": [0.0, 0.0, 0.05]})]


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


# ---------------------------------------------------------------------------------------------
# setup and errors
# ---------------------------------------------------------------------------------------------
def test_param_table_and_errors():
    names = [n for n, _ in plant_param_fields()]
    assert set(names) == set(sim_robot.plant_params())
    assert dict(plant_param_fields())["lift_table_n"] == 32
    p = sim_robot.plant_params()
    del p["flap_hz"]
    with pytest.raises(KeyError, match="flap_hz"):
        Simulator(sim_robot.RobotSpec(p, sim_robot.mjcf()))
    p = sim_robot.plant_params()
    p["no_such"] = 1.0
    with pytest.raises(KeyError, match="no_such"):
        Simulator(sim_robot.RobotSpec(p, sim_robot.mjcf()))
    with pytest.raises(ValueError, match="MJCF"):
        Simulator(sim_robot.RobotSpec(sim_robot.plant_params(), "<mujoco><worldbody>"))
    with pytest.raises(ValueError, match="robot"):
        Simulator(sim_robot.RobotSpec(sim_robot.plant_params(), "<mujoco><worldbody/></mujoco>"))
    with pytest.raises(ValueError, match="physics_hz_fast"):
        Simulator(sim_robot.robot(physics_hz_fast=1000.0))
    with pytest.raises(ValueError, match="mode"):
        Simulator(sim_robot.robot(), mode="slow")


def test_command_events_land_on_ticks():
    m = command_matrix([(0.5, {"request": "takeoff", "target_m": [0, 0, 0.05]}), (1.0, {"request": "land"})],
                       960, 480.0)
    cols = fw.command_columns()
    req = m[:, cols.index("request")]
    # row i is the step at (i + 1) / 480: 0.5 s is row 239, 1.0 s row 479
    assert np.flatnonzero(req).tolist() == [239, 479]
    assert req[239] == 1 and req[479] == 2
    assert m[239, cols.index("target_m[2]")] == 0.05
    assert np.all(m[:, cols.index("fresh")] == 1)
    m2 = command_matrix(lambda t: {"request": "hold"} if abs(t - 0.25) < 1e-9 else None, 480, 480.0)
    assert np.flatnonzero(m2[:, cols.index("request")]).tolist() == [119]


# ---------------------------------------------------------------------------------------------
# physics
# ---------------------------------------------------------------------------------------------
def test_free_fall():
    """No drive, from 0.5 m: semi-implicit Euler gives z_k = z0 - g t^2/2 - g t h/2 exactly, so
    the error against the continuous solution is bounded by g t h / 2 (0.77 mm at 0.3 s, h =
    1/1920 s), to rounding; afterwards the gear stops it at its height."""
    sim = Simulator(sim_robot.robot(), seed=0)
    f = sim.run_open_loop({}, 1.0, initial_state={"pos_m": [0, 0, 0.5]})
    h = 1.0 / 1920.0
    air = f.time_s <= 0.30
    t = f.time_s[air]
    err = np.abs(f.pos_m[air, 2] - (0.5 - 0.5 * G * t * t))
    assert np.all(err <= 0.5 * G * t * h + 1e-12)
    assert np.allclose(f.vel_ms[air, 2], -G * t, atol=1e-12, rtol=0)
    assert np.all(f.pos_m[air, :2] == 0.0)
    assert abs(f.pos_m[-1, 2] - 0.012) < 1e-3  # resting on the gear (soft contact, sub-mm)
    assert np.all(f.lift_true_n == 0.0)


def test_hover_trim_open_loop():
    """The trim drive (TRUE table at m g / (4 a_z)) held open loop at 0.5 m (ground effect
    1 + 4e-5): once the 3 ms DEA lag has settled (from 0.1 s) the vertical acceleration is ~0.
    Bound 0.01 m/s^2 (0.1 % g): what is left is the float32 amplitude (1e-7 relative), the ground
    effect (4e-5 g) and the counter-force of the tilted stroke planes on the ~3 cm/s sink the lag
    left (~1e-3 m/s^2)."""
    sim = Simulator(sim_robot.robot(), seed=0)
    f = sim.run_open_loop(sim.trim_output(), 0.5, initial_state={"pos_m": [0, 0, 0.5]})
    late = f.time_s >= 0.1
    az = f.acc_ms2[late, 2]
    assert np.max(np.abs(az)) < 0.01, np.max(np.abs(az))
    # the lift the plant applies is the weight: sum L_i a_z,i = m g (to the ground effect)
    axis_z = np.asarray(sim.plant_params["module_axis"]).reshape(4, 3)[:, 2]
    lift_vertical = f.lift_true_n[late] @ axis_z / f.ge_gain[late].mean(axis=1)
    assert np.allclose(lift_vertical, 0.00129 * G, rtol=1e-6)


def test_momentum_conserved_without_forces():
    """No gravity, no floor, no drive, no damping, a tumble: linear momentum exact (nothing acts);
    world angular momentum drifts only by the first-order integrator's error, < 1 % over 2 s."""
    r = sim_robot.robot(gravity=False, floor=False, rot_damping_nms=[0.0] * 3, ge_radius_m=0.0,
                        inertia_kgm2=[1.2e-7, 1.9e-7, 2.6e-7])
    sim = Simulator(r, seed=0)
    v0, w0 = np.array([0.1, -0.2, 0.05]), np.array([3.0, -2.0, 4.5])
    f = sim.run_open_loop({}, 2.0, initial_state={"pos_m": [0, 0, 1], "vel_ms": v0, "omega_rads": w0})
    assert np.allclose(f.vel_ms, v0, atol=1e-15, rtol=0)
    J = np.array([1.2e-7, 1.9e-7, 2.6e-7])
    q = f.quat
    w, x, y, z = q.T
    R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                  np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    L = np.einsum("nij,nj->ni", R, J * f.omega_rads)
    L0 = J * w0  # identity attitude at t = 0
    drift = np.linalg.norm(L - L0, axis=1) / np.linalg.norm(L0)
    assert drift.max() < 0.01, drift.max()


def test_vibration_reaches_the_imu_alike_in_both_modes():
    """The flapping ripple at the IMU: the stroke drag at 330 Hz aliases to 150 Hz in the 480 Hz
    accelerometer output. Fast mode adds it analytically, reference mode integrates it; the line's
    amplitude must agree within 5 % (the analytic steady state neglects the ripple's own rotation,
    ~1e-4 relative, and reference mode samples a piecewise-constant acceleration), and
    vibration_gain = 0.5 must halve it in both modes (within 2 %)."""
    amps = {}
    for mode in ("fast", "reference"):
        for gain in (1.0, 0.5):
            sim = Simulator(sim_robot.robot(vibration_gain=gain, acc_noise_density=0.0,
                                            gyro_noise_density=0.0, imu_lsb_acc_ms2=0.0,
                                            imu_lsb_gyro_rads=0.0), seed=0, mode=mode)
            f = sim.run_open_loop(sim.trim_output(), 0.4, initial_state={"pos_m": [0, 0, 0.5]})
            sel = f.time_s >= 0.1
            a = f.sensors["acc_ms2"][sel, 0]
            t = f.time_s[sel]
            X = np.stack([np.cos(2 * np.pi * 150 * t), np.sin(2 * np.pi * 150 * t), np.ones_like(t)], 1)
            c, *_ = np.linalg.lstsq(X, a, rcond=None)
            amps[mode, gain] = math.hypot(c[0], c[1])
    assert amps["fast", 1.0] > 0.1  # 0.5 g stroke drag x |H(330 Hz)| of the 100 Hz filter
    assert abs(amps["reference", 1.0] / amps["fast", 1.0] - 1) < 0.05, amps
    for mode in ("fast", "reference"):
        assert abs(amps[mode, 0.5] / amps[mode, 1.0] - 0.5) < 0.01, amps


# ---------------------------------------------------------------------------------------------
# the closed loop
# ---------------------------------------------------------------------------------------------
def test_sensor_timing_on_the_flight_clock():
    f = Simulator(sim_robot.robot(), seed=3).run("onboard", TAKEOFF, 2.0)
    s = f.sensors
    t_us = np.round(f.time_s * 1e6)
    assert np.all(s["t_us"] == t_us)
    assert np.all(s["imu_new"] == 1) and np.all(s["imu_t_us"] == s["t_us"])  # sampled at the tick
    tof = s["tof_new"] == 1
    assert abs(tof.sum() - 60) <= 1  # 30 Hz
    lag = (s["t_us"][tof] - s["tof_t_us"][tof]) * 1e-6  # stamped at the window middle
    assert np.all(np.abs(lag - 0.015) <= 1.0 / 480 + 1e-6)
    flow = s["flow_new"] == 1
    assert abs(flow.sum() - 200) <= 1  # 100 fps
    assert np.all(s["flow_t_us"][flow] <= s["t_us"][flow])
    assert np.allclose(f.thrust_true_n, f.lift_true_n.sum(axis=1))


def test_determinism_and_seeds():
    """Same seed: every array bit-identical (run twice on one Simulator and on a new one);
    another seed: other sensor noise, another flight."""
    sim = Simulator(sim_robot.robot(), seed=11)
    a = sim.run("onboard", TAKEOFF, 3.0).arrays()
    b = sim.run("onboard", TAKEOFF, 3.0).arrays()
    c = Simulator(sim_robot.robot(), seed=11).run("onboard", TAKEOFF, 3.0).arrays()
    d = Simulator(sim_robot.robot(), seed=12).run("onboard", TAKEOFF, 3.0).arrays()
    assert a.keys() == b.keys() == c.keys()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
        assert np.array_equal(a[k], c[k], equal_nan=True), k
    assert not np.array_equal(a["sensor.gyro_rads"], d["sensor.gyro_rads"])
    assert not np.array_equal(a["pos_m"], d["pos_m"])


def test_disturbances_seeded_and_on_in_the_description():
    """The lift noise and the gust (docs/model.md, "Stochastic disturbances") through the binding:
    the same seed gives the same flight bit for bit, another seed another one; with the sensors'
    noise alike (same seed) the disturbances alone change the flight. The paper robot's description
    has them on, calibrated (sim/tests/test_plant.c checks their sigma and tau)."""
    noisy = sim_robot.robot(lift_noise_frac=0.05, lift_noise_tau_s=0.04, gust_force_n=1e-4, gust_tau_s=0.3)
    a = Simulator(noisy, seed=11).run("onboard", TAKEOFF, 3.0).arrays()
    b = Simulator(noisy, seed=11).run("onboard", TAKEOFF, 3.0).arrays()
    c = Simulator(noisy, seed=12).run("onboard", TAKEOFF, 3.0).arrays()
    quiet = Simulator(sim_robot.robot(), seed=11).run("onboard", TAKEOFF, 3.0).arrays()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert not np.array_equal(a["pos_m"], c["pos_m"])
    assert not np.array_equal(a["pos_m"], quiet["pos_m"])
    from hoverfly.robot import load_robot

    rb = load_robot("hsiao2026", "without_mcu")
    pp, src = rb.plant_params(), rb.sources()
    assert pp["lift_noise_frac"] > 0 and pp["lift_noise_tau_s"] > 0
    assert pp["gust_force_n"] > 0 and pp["gust_tau_s"] > 0
    assert src["modules.lift_noise_frac"].startswith("calibrated: hover_5cm")
    assert src["aero.gust_force_n"].startswith("calibrated: hover_5cm")


def test_slow_path_equals_the_compiled_loop():
    """The slow path (C tick, Python step, C record) with the C flight software behind its Python
    binding gives the compiled loop's trace bit for bit: the same loop, only the caller differs."""
    sim = Simulator(sim_robot.robot(), seed=5)
    fast = sim.run("onboard", TAKEOFF, 2.0)
    slow = sim.run(fw.Flight(sim.flight_params("hoverfly")), TAKEOFF, 2.0)
    a, b = fast.arrays(), slow.arrays()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_offboard_twin_flies_the_same_plant():
    """The float64 twin (the offboard computer) on the slow path: a 4 s take-off and hover within
    the onboard flight's error envelope (float32 vs float64 and math.sin vs hf_sinf make the
    traces differ, not the behaviour): a 6 s flight, both hold 5 cm to 3 mm RMS from 3.5 s on and
    their RMS errors agree within 1 mm."""
    pytest.importorskip("hoverfly.reference")
    sim = Simulator(sim_robot.robot(), seed=2)
    rms = {}
    for comp in ("onboard", "offboard"):
        f = sim.run(comp, TAKEOFF, 6.0)
        w = f.time_s > 3.5
        rms[comp] = _rms(f.mocap_pos_m[w, 2] - 0.05)
        assert rms[comp] < 0.003, (comp, rms)
        assert np.isfinite(f.estimates["alt.z_m"][w]).all(), comp
    assert abs(rms["onboard"] - rms["offboard"]) < 0.001, rms


def _hover(mode, seed, duration=8.0, robot=None):
    from hoverfly.analysis.metrics import hover_metrics

    f = Simulator(robot or sim_robot.robot(), seed=seed, mode=mode).run("onboard", TAKEOFF, duration)
    return f, hover_metrics(f, [0, 0, 0.05], 0.5)


@pytest.mark.parametrize("physics_hz_fast", [480.0, 1920.0])
def test_fast_and_reference_agree(physics_hz_fast):
    """Same seed, same flight (fixture robot, ripple 0.5/0.5 at 330 Hz, vibration gain 1): the
    modes differ in the physics step (1/480 or 1/1920 vs 1/26400 s, first-order integrator), in
    how the ripple reaches the IMU (analytic steady state vs integrated; equal to first order in
    the ripple, the rectified second-order term is 1e-5 g, test_plant.c) and in the IMU's white
    noise (fast mode: drawn at the output rate with the chain's exact statistics, another
    realisation; ToF, flow and mocap noise are the same realisation). The hover errors must agree
    closely: altitude/lateral RMS within 20 % or 0.03 cm, estimate errors within 20 % or 0.03 cm
    / 0.1 deg; measured deltas are a few %."""
    _, mf = _hover("fast", 4, robot=sim_robot.robot(physics_hz_fast=physics_hz_fast))
    _, mr = _hover("reference", 4)
    print("fast", mf)
    print("reference", mr)
    assert not mf["crashed"] and not mr["crashed"]
    for k, floor in (("altitude_rms_cm", 0.03), ("lateral_rms_cm", 0.03), ("est_altitude_rms_cm", 0.03),
                     ("est_lateral_rms_cm", 0.03), ("est_attitude_rms_deg", 0.1), ("lateral_drift_cm", 0.03)):
        assert abs(mf[k] - mr[k]) <= max(0.2 * abs(mr[k]), floor), (k, mf[k], mr[k])


def test_takeoff_and_landing_fast_480_and_reference():
    """Take-off at 0.5 s, land at 4 s, fixture robot: fast mode at one physics step per tick, at
    four, and reference mode all lift off, touch down, end LANDED with the drive off and rest on
    the gear within 0.5 mm of its height, with no bounce above 2 mm after touchdown (contacts are
    stable at 480 Hz; MuJoCo wants a time constant of at least 2 steps). Fast at 480 Hz and at
    1920 Hz lift off and touch down within 5 ms of each other; reference mode touches down within
    20 ms, but lifts off ~35 ms earlier: its integrated ripple (lift +-50 % at 660 Hz) lifts the
    robot off the unilateral contact at the force peaks before the mean lift equals the weight, a
    stroke-resolved effect the stroke-averaged fast mode does not have."""
    cmds = TAKEOFF + [(4.0, {"request": "land"})]
    out = {}
    for label, mode, hz in (("fast480", "fast", 480.0), ("fast1920", "fast", 1920.0), ("reference", "reference", 1920.0)):
        f = Simulator(sim_robot.robot(physics_hz_fast=hz), seed=1, mode=mode).run("onboard", cmds, 7.0)
        z, t = f.pos_m[:, 2], f.time_s
        lift = t[np.flatnonzero(z > 0.012 + 0.002)[0]]
        down = np.flatnonzero((t > 4.0) & (z < 0.012 + 0.0005))
        assert len(down), label
        touch = t[down[0]]
        last = t > t[-1] - 0.5
        assert f.estimates["cmd.mode"][-1] == 4 and f.drive_enabled[-1] == 0, label  # HF_MODE_LANDED
        assert np.max(z[t > touch]) < 0.012 + 0.002, label
        assert abs(np.mean(z[last]) - 0.012) < 5e-4, label
        assert np.std(z[last]) < 1e-5, label
        out[label] = (lift, touch)
    print("lift-off, touchdown (s):", out)
    assert abs(out["fast480"][0] - out["fast1920"][0]) < 0.005
    assert abs(out["fast480"][1] - out["fast1920"][1]) < 0.005
    assert abs(out["fast480"][1] - out["reference"][1]) < 0.02
    assert 0.0 < out["fast480"][0] - out["reference"][0] < 0.06


def _quat_rp(q):
    w, x, y, z = np.asarray(q).T
    return np.stack([np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                     np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))], axis=1)


def test_sensor_mountings_and_the_calibration_that_undoes_them():
    """The TRUE sensor mountings (imu_rot_rpy_rad, flow_sign_x/y, flow_swap_xy, tof_offset_m) and
    the flight software's calibration (cal.trim_roll/pitch_rad, cal.flow_*, cal.tof_offset_m),
    fixture robot, 6 s hovers:
    - flow mirrored and swapped, calibrated alike: the flight is the identity flight bit for bit
      (only the raw counts differ); left uncalibrated (both signs reversed) the lateral loop runs
      away (> 5 cm from the setpoint, or a crash, vs ~1 mm);
    - ToF offset 4 mm, calibrated: the hover altitude is the identity's within 0.3 mm; uncalibrated
      the robot hovers ~4 mm low (it believes it is higher);
    - IMU board rotated (0.6, -0.9, 0) deg: the estimated thrust-frame roll/pitch differ from the
      truth by the rotation (within 0.15 deg) when not trimmed; trimmed with (-0.6, 0.9) deg they
      agree to < 0.05 deg (second-order residue + noise)."""
    from hoverfly.analysis.metrics import hover_metrics

    def fly(plant=None, fw=None, record=()):
        sim = Simulator(sim_robot.robot(**(plant or {})), seed=3)
        return sim.run("onboard", TAKEOFF, 6.0, flight_params=fw or {},
                       record=["q_thrust", "lat.pos_m", "alt.z_m", "cmd.mode"] + list(record))

    base = fly()
    w = base.time_s > 3.0
    # flow
    mir = fly({"flow_sign_x": -1.0, "flow_swap_xy": 1.0}, {"cal.flow_sign_x": -1.0, "cal.flow_swap_xy": 1.0})
    for k in ("pos_m", "quat"):
        assert np.array_equal(getattr(base, k), getattr(mir, k)), k
    assert np.array_equal(base.estimates["lat.pos_m"], mir.estimates["lat.pos_m"])
    fl = base.sensors["flow_new"] == 1
    assert np.array_equal(mir.sensors["flow_dx"][fl], base.sensors["flow_dy"][fl])
    assert np.array_equal(mir.sensors["flow_dy"][fl], -base.sensors["flow_dx"][fl])
    bad = fly({"flow_sign_x": -1.0, "flow_sign_y": -1.0})
    m_base, m_bad = hover_metrics(base, [0, 0, 0.05], 0.5), hover_metrics(bad, [0, 0, 0.05], 0.5)
    print("flow: calibrated lateral RMS", m_base["lateral_rms_cm"], "uncalibrated", m_bad["lateral_rms_cm"], m_bad["crashed"])
    assert m_base["lateral_rms_cm"] < 0.5
    assert m_bad["crashed"] or m_bad["lateral_rms_cm"] > 5.0
    # ToF
    z0 = base.pos_m[w, 2].mean()
    cal = fly({"tof_offset_m": 0.004}, {"cal.tof_offset_m": 0.004})
    unc = fly({"tof_offset_m": 0.004})
    print("ToF offset: hover z", z0, "calibrated", cal.pos_m[w, 2].mean(), "uncalibrated", unc.pos_m[w, 2].mean())
    assert abs(cal.pos_m[w, 2].mean() - z0) < 3e-4
    assert 0.0025 < z0 - unc.pos_m[w, 2].mean() < 0.0055
    # IMU mounting
    rot = [math.radians(0.6), math.radians(-0.9), 0.0]
    for trim, bound in ((None, None), ((-rot[0], -rot[1]), 0.05)):
        f = fly({"imu_rot_rpy_rad": rot}, {"cal.trim_roll_rad": trim[0], "cal.trim_pitch_rad": trim[1]} if trim else {})
        err = np.degrees(np.mean(_quat_rp(f.estimates["q_thrust"][w]) - _quat_rp(f.quat[w]), axis=0))
        print("IMU rotated, trim", trim, ": estimated - true roll/pitch (deg)", err)
        if trim is None:
            assert np.all(np.abs(err - np.degrees(rot[:2])) < 0.15), err
        else:
            assert np.all(np.abs(err) < bound), err


def test_twelve_second_hover_holds_its_setpoint():
    """12 s closed loop, fixture robot, C flight software: from 2.5 s on the mocap-measured
    position stays within 1 cm of the 5 cm setpoint vertically and 2 cm horizontally at every
    tick (a broken loop misses by centimetres or crashes; the measured peak is ~4 mm / ~1 mm)."""
    f, m = _hover("fast", 0, 12.0)
    w = f.time_s >= 2.5
    assert not m["crashed"]
    assert np.max(np.abs(f.mocap_pos_m[w, 2] - 0.05)) < 0.01
    assert np.max(np.linalg.norm(f.mocap_pos_m[w, :2], axis=1)) < 0.02
    assert m["altitude_rms_cm"] < 0.3


# ---------------------------------------------------------------------------------------------
# the paper's robot (robots/hsiao2026.toml): integration checks
# ---------------------------------------------------------------------------------------------
def _paper_robot():
    robot = pytest.importorskip("hoverfly.robot")
    try:
        return robot.load_robot("hsiao2026")
    except Exception as e:  # pragma: no cover - description in flux
        pytest.skip(f"robots/hsiao2026.toml does not load: {e}")


def test_paper_robot_plant_params_match_the_table():
    r = _paper_robot()
    pp = r.plant_params()
    assert list(pp) == [n for n, _ in plant_param_fields()]
    sim = Simulator(r)
    assert sim.info["substeps"] * sim.info["tick_hz"] == sim.info["physics_hz"]
    assert abs(sim.info["mjcf_mass_kg"] - pp["mass_kg"]) < 1e-9


def test_paper_robot_hover_5cm_fast_and_reference():
    """The experiment entry point with the paper's robot (onboard: C flight software, with_mcu),
    both modes on one seed: takes off and holds 5 cm without crashing (altitude RMS < 5 mm; the
    paper's figure is a few mm), position from flow alone stays within 10 cm RMS (a sign error or
    a rejected flow stream drifts tens of cm in 12 s), and the two modes agree as in
    test_fast_and_reference_agree (20 % or 0.05 cm / 0.1 deg: this robot adds module mismatch,
    the tether and 0.8/0.3 ripple fractions, all in both modes alike)."""
    _paper_robot()
    import hoverfly.experiments as ex

    ff, mf = ex.run("hover_5cm", seed=0, computer="onboard", mode="fast")
    fr, mr = ex.run("hover_5cm", seed=0, computer="onboard", mode="reference")
    assert ff.duration_s == 12.0 and fr.info["physics_hz"] > ff.info["physics_hz"]
    for m in (mf, mr):
        assert not m["crashed"], m
        assert m["altitude_rms_cm"] < 0.5, m
        assert m["lateral_rms_cm"] < 10.0, m
    for k, floor in (("altitude_rms_cm", 0.05), ("lateral_rms_cm", 0.05), ("est_altitude_rms_cm", 0.05),
                     ("est_attitude_rms_deg", 0.1)):
        assert abs(mf[k] - mr[k]) <= max(0.2 * abs(mr[k]), floor), (k, mf[k], mr[k])


def test_nav_source_external_pose_holds_position_without_flow():
    """The controller on motion capture (flight_params nav_source 1; the simulator feeds its mocap
    model as hf_input_t ext_*): with the flow sensor made useless (surface quality 0, every frame
    gated out) a 4 s hover at 5 cm still holds within 2 cm RMS lateral, while on the onboard
    estimates (nav_source 0) the same flight drifts off (> 10 cm RMS)."""
    from hoverfly import experiments as ex

    res = {}
    for ns in (1.0, 0.0):
        _, m = ex.run("hover_5cm", seed=0, short=True, plant_overrides={"flow_squal_nominal": 0},
                      flight_params={"nav_source": ns})
        res[ns] = m
    assert not res[1.0]["crashed"] and res[1.0]["lateral_rms_cm"] < 2.0, res[1.0]
    assert res[1.0]["altitude_rms_cm"] < 0.5, res[1.0]
    assert res[0.0]["lateral_rms_cm"] > 10.0, res[0.0]


def test_simulator_feeds_the_mocap_model_as_external_pose():
    """ext_* in the input: new at mocap_hz, stamped with the capture time (now - mocap_latency_s),
    the mocap trace's pose."""
    sim = Simulator("hsiao2026", seed=0)
    f = sim.run("onboard", None, 0.5, flight_params={"nav_source": 1.0}, record=("ext_pos_m", "ext_t_us", "has_ext"))
    est = f.estimates
    assert est["has_ext"][-1]
    hz = float(np.ravel(sim.plant_params["mocap_hz"])[0])
    assert hz > 0
    t_ext = np.asarray(est["ext_t_us"], dtype=np.int64)
    n_samples = len(np.unique(t_ext[t_ext > 0]))
    assert abs(n_samples - hz * 0.5) <= 2, (n_samples, hz)
    # the kept sample is the mocap trace's (float32)
    np.testing.assert_allclose(est["ext_pos_m"][-1], f.mocap_pos_m[-1], atol=1e-6)


@pytest.mark.parametrize("computer", ["onboard", "offboard"])
def test_lateral_estimate_follows_the_lift_off(computer):
    """lateral.release_thrust_frac (flight.c, mirrored by the twin): on the gear in a take-off the
    lateral estimate is held at rest until the thrust nears the weight, not until the ToF sees the
    rise (airborne). The paper robot's gust moves it from lift-off on, ~0.2 cm before airborne
    (docs/experiments.md). Checked on mocap_feedback (whose score is the onboard estimate): with
    the hoverfly stack's 0.9 the first flow frame of seed 0 is taken before airborne and the
    estimate moves on the gear; with 0 (the paper's hold) no frame is taken and the velocity stays
    exactly 0 until airborne; and over seeds 0-4 the estimate's lateral RMS falls below 0.75x of the
    hold's (measured 0.23 vs 0.39 cm onboard, 0.24 vs 0.38 offboard: seeds 1 and 2, where the robot
    moved most at lift-off, carry the difference; the bound asks for a 25 % reduction where ~40 % is
    measured). On this robot the take-off's climb starts at ~0.96 of the weight, so 0.9 releases
    the hold from the take-off's first ticks (0.8-0.99 fly the same); before the take-off request
    (DISARMED) the hold stays, checked too."""
    from hoverfly import experiments as ex

    def first(a):
        i = np.flatnonzero(a)
        return int(i[0]) if i.size else None

    out, mean = {}, {}
    for frac in (0.9, 0.0):
        runs = [ex.run("mocap_feedback", seed=s, computer=computer,
                       flight_params={"lateral.release_thrust_frac": frac}) for s in range(5)]
        est = runs[0][0].estimates
        i_air = first(est["cmd.airborne"] > 0)
        i_flow = first(est["lat.accepted"] > 0)
        moving_before = bool(np.any(np.abs(est["lat.v_ms"][:i_air]) > 0))
        i_req = int(np.searchsorted(runs[0][0].time_s, ex.TAKEOFF_S))
        assert not np.any(np.abs(est["lat.v_ms"][:i_req]) > 0)  # at rest before the request: held
        out[frac] = (i_air, i_flow, moving_before)
        mean[frac] = float(np.mean([m["est_lateral_rms_cm"] for _, m in runs]))
    (a9, f9, mv9), (a0, f0, mv0) = out[0.9], out[0.0]
    assert f9 is not None and f9 < a9 and mv9, out
    assert f0 is not None and f0 >= a0 and not mv0, out
    assert mean[0.9] < 0.75 * mean[0.0], mean
