"""The synthetic sensor streams (hoverfly.streams) against closed-form expectations: they are the
ground truth the twin comparison (test_twin.py) and the estimator tests stand on. No binding
needed."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hoverfly import streams
from hoverfly.reference import mm_flow
from hoverfly.streams import G, SensorConfig, Trajectory

RATE = 480.0
_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2


def _times(duration_s: float) -> np.ndarray:
    return np.arange(int(duration_s * RATE) + 1) / RATE


def _const_quat(q):
    return lambda t: np.tile(np.asarray(q, dtype=float), (len(t), 1))


def _frames(s: streams.Streams):
    k = np.nonzero(s.inputs["flow_new"])[0]
    return k, s.inputs["flow_dx"][k].astype(float), s.inputs["flow_dy"][k].astype(float)


def test_rates_and_timestamps():
    s = streams.generate(Trajectory(pos=lambda t: np.tile([0.0, 0.0, 0.05], (len(t), 1)),
                                    quat=_const_quat([1, 0, 0, 0])), _times(2.0))
    n = len(s.inputs["t_us"])
    assert s.inputs["imu_new"].all() and np.array_equal(s.inputs["imu_t_us"], s.inputs["t_us"])
    assert np.all(np.diff(s.inputs["t_us"].astype(np.int64)) >= 2083)
    assert abs(int(s.inputs["tof_new"].sum()) - 60) <= 1  # ~30 Hz over 2 s
    assert abs(int(s.inputs["flow_new"].sum()) - 200) <= 1  # 100 Hz
    # ToF sample time = the middle of its 33 ms window, before the read
    k = np.nonzero(s.inputs["tof_new"])[0]
    lag = (s.inputs["t_us"][k].astype(np.int64) - s.inputs["tof_t_us"][k].astype(np.int64)) % (1 << 32)
    assert np.all(lag == 16500)  # the first one, 10 ms after t = 0, lies before t = 0 (wrapped)
    assert np.array_equal(s.inputs["flow_t_us"][s.inputs["flow_new"]], s.inputs["t_us"][s.inputs["flow_new"]])
    assert s.inputs["t_us"].dtype == np.uint32 and s.inputs["gyro_rads"].shape == (n, 3)


def test_timestamps_wrap_at_2_32():
    cfg = SensorConfig(t0_us=(1 << 32) - 500_000)
    s = streams.generate(Trajectory(pos=lambda t: np.tile([0.0, 0.0, 0.05], (len(t), 1)),
                                    quat=_const_quat([1, 0, 0, 0])), _times(1.0), cfg)
    d = (np.diff(s.inputs["t_us"].astype(np.int64)) % (1 << 32))
    assert s.inputs["t_us"][-1] < 600_000 and np.all((d == 2083) | (d == 2084))


def test_pure_translation_gives_flow_v_over_d():
    """Level at 5 cm, constant velocity: gyro = 0 (+ bias), acc = +g along body z, and the flow
    counts are v T / (D scale) with D = the camera height, the remainder carried: the running
    sum of counts stays within half a count of the exact running sum."""
    v = np.array([0.12, -0.05, 0.0])
    z = 0.05
    traj = Trajectory(pos=lambda t: np.stack([v[0] * t, v[1] * t, np.full_like(t, z)], axis=-1),
                      quat=_const_quat([1, 0, 0, 0]))
    cfg = SensorConfig(gyro_bias_rads=(0.01, -0.02, 0.003), flow_latency_s=0.004)
    s = streams.generate(traj, _times(2.0), cfg)
    np.testing.assert_allclose(s.inputs["gyro_rads"], np.tile(cfg.gyro_bias_rads, (len(s.inputs["t_us"]), 1)),
                               atol=1e-9)
    np.testing.assert_allclose(s.inputs["acc_ms2"], np.tile([0.0, 0.0, G], (len(s.inputs["t_us"]), 1)), atol=1e-5)
    D = z + cfg.flow_lever_m[2]
    k, dx, dy = _frames(s)
    window = s.truth["flow_window_s"][k]
    exact = np.stack([v[0] * window / D, v[1] * window / D], axis=-1) / cfg.flow_rad_per_count
    np.testing.assert_allclose(s.truth["flow_phi_rad"][k] / cfg.flow_rad_per_count, exact, rtol=1e-9)
    assert np.max(np.abs(np.cumsum(dx) - np.cumsum(exact[:, 0]))) <= 0.5 + 1e-9
    assert np.max(np.abs(np.cumsum(dy) - np.cumsum(exact[:, 1]))) <= 0.5 + 1e-9
    # windows are consecutive read times shifted by the latency: they tile the time axis
    t = s.truth["t_s"]
    np.testing.assert_allclose(window[1:], np.diff(t[k]), atol=1e-9)
    # ToF over the floor: the sensor height (gear is not involved: z itself)
    kt = np.nonzero(s.inputs["tof_new"])[0]
    np.testing.assert_allclose(s.inputs["tof_distance_m"][kt], z + cfg.tof_lever_m[2], atol=1e-8)


@pytest.mark.parametrize("axis", [0, 1])
def test_pure_rotation_gives_gyro_rate_and_rotational_flow(axis):
    """Fixed position, constant body rate w about body x or y (given only as q(t): the generator
    differentiates it). gyro = w exactly; acc = R^T g e_z; with the camera at the body origin the
    flow is rotation only, (-w_y, w_x) integrated over each window; with a lever arm r below the
    origin it gains (w x r) / D, with D = (z + (R r)_z) / R33."""
    w0 = 0.3
    z = 0.05

    def quat(t):
        h = 0.5 * w0 * t
        q = np.zeros((len(t), 4))
        q[:, 0] = np.cos(h)
        q[:, 1 + axis] = np.sin(h)
        return q

    traj = Trajectory(pos=lambda t: np.tile([0.0, 0.0, z], (len(t), 1)), quat=quat)
    w = np.zeros(3)
    w[axis] = w0
    for lever in ((0.0, 0.0, 0.0), (0.0, 0.0, -0.006)):
        cfg = SensorConfig(flow_lever_m=lever, flow_latency_s=0.0)
        s = streams.generate(traj, _times(0.5), cfg)
        n = len(s.inputs["t_us"])
        np.testing.assert_allclose(s.inputs["gyro_rads"], np.tile(w, (n, 1)), atol=1e-7)
        angle = w0 * s.truth["t_s"]
        up = np.zeros((n, 3))  # world up in the body frame after rotating by angle about the axis
        up[:, 2] = np.cos(angle)
        up[:, 1 if axis == 0 else 0] = np.sin(angle) if axis == 0 else -np.sin(angle)
        np.testing.assert_allclose(s.inputs["acc_ms2"], G * up, atol=1e-5)
        k, dx, dy = _frames(s)
        t0 = s.truth["t_s"][k] - s.truth["flow_window_s"][k]
        t1 = s.truth["t_s"][k]
        # closed form: the rotational term integrates to -w_y T and w_x T
        rot = np.stack([-w[1] * (t1 - t0), w[0] * (t1 - t0)], axis=-1)
        if lever[2] == 0.0:
            np.testing.assert_allclose(s.truth["flow_phi_rad"][k], rot, atol=1e-12)
        else:
            # camera below the origin: w x r = (w_y r_z, -w_x r_z, 0) (r = (0, 0, r_z)); D from the tilt
            tt = np.linspace(t0, t1, 2001)
            c = np.cos(w0 * tt)
            D = (z + lever[2] * c) / c
            wxr = np.array([w[1] * lever[2], -w[0] * lever[2]])
            lev = np.stack([_trapezoid(wxr[i] / D, tt, axis=0) for i in range(2)], axis=-1)
            np.testing.assert_allclose(s.truth["flow_phi_rad"][k], rot + lev, rtol=1e-6, atol=1e-10)
            assert np.all(np.abs(lev[:, 1 - axis]) > 0.1 * np.abs(rot[:, 1 - axis]))  # 6 mm / 4.4 cm
        total = np.stack([np.sum(dx), np.sum(dy)]) * cfg.flow_rad_per_count
        np.testing.assert_allclose(total, np.sum(s.truth["flow_phi_rad"][k], axis=0),
                                   atol=0.5 * cfg.flow_rad_per_count + 1e-12)


@pytest.mark.parametrize("model", ["axis", "cone"])
def test_tof_over_a_flat_floor_when_tilted(model):
    """10 deg of pitch at z: the axis model reports h_s / cos(10 deg); the cone model (24 deg
    field of view) still sees the vertical, so it reports h_s itself; h_s = z + (R r)_z."""
    th, z, r = np.radians(10.0), 0.05, -0.006
    q = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    s = streams.generate(Trajectory(pos=lambda t: np.tile([0.0, 0.0, z], (len(t), 1)), quat=_const_quat(q)),
                         _times(0.5), SensorConfig(tof_model=model))
    k = np.nonzero(s.inputs["tof_new"])[0]
    h_s = z + r * np.cos(th)
    expected = h_s / np.cos(th) if model == "axis" else h_s
    np.testing.assert_allclose(s.inputs["tof_distance_m"][k], expected, rtol=1e-6)


@pytest.mark.parametrize("sign_x,sign_y,swap", [(1.0, 1.0, False), (-1.0, 1.0, True), (1.0, -1.0, True)])
def test_flow_counts_invert_through_the_flight_softwares_model(sign_x, sign_y, swap):
    """Counts made through a calibration's axis mapping, read back by the flight software's flow
    model (the twin's mm_flow.measure, the same equations as mm_flow.c), give the true body
    velocity to within the quantisation of one count."""
    v, z = np.array([0.08, 0.03, 0.0]), 0.05
    traj = Trajectory(pos=lambda t: np.stack([v[0] * t, v[1] * t, np.full_like(t, z)], axis=-1),
                      quat=_const_quat([1, 0, 0, 0]))
    cfg = SensorConfig(flow_sign_x=sign_x, flow_sign_y=sign_y, flow_swap_xy=swap)
    s = streams.generate(traj, _times(1.0), cfg)
    cal = dataclasses.make_dataclass("Cal", ["flow_rad_per_count", "flow_sign_x", "flow_sign_y", "flow_swap_xy"])(
        cfg.flow_rad_per_count, sign_x, sign_y, 1.0 if swap else 0.0)
    p = mm_flow.FlowParams(lever_m=cfg.flow_lever_m, latency_s=0.0, min_squal=0.0, max_rate_rads=100.0,
                           min_height_m=0.0, max_height_m=10.0, max_tilt_rad=1.0, max_window_s=0.1,
                           noise_rads=0.0, use_lever_arm=1.0, use_window=1.0, sat_frac=0.0)
    k, dx, dy = _frames(s)
    window = s.truth["flow_window_s"][k]
    for j in range(1, len(k)):
        m = mm_flow.measure(p, cal, int(dx[j]), int(dy[j]), 100, window[j], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), z,
                            (1.0, 0.0, 0.0, 0.0))
        assert m.status == mm_flow.FLOW_OK
        one_count = (z + cfg.flow_lever_m[2]) * cfg.flow_rad_per_count / window[j]
        assert np.all(np.abs(np.array(m.v_body_ms) - v[:2]) <= one_count)


def test_finite_differences_match_analytic_derivatives():
    """The scenario's analytic velocity, acceleration and body rate agree with differentiating
    its position and attitude (so the IMU it makes is kinematically consistent)."""
    s = streams.takeoff_hover_land(3, noise=False)
    t = s.truth["t_s"][::7]
    idx = np.arange(0, len(s.truth["t_s"]), 7)
    # the same trajectory without its derivatives: the generator differentiates it
    fd = Trajectory(pos=s.trajectory.pos, quat=s.trajectory.quat).sample(t)
    np.testing.assert_allclose(fd["v_ms"], s.truth["v_ms"][idx], atol=1e-8)
    np.testing.assert_allclose(fd["a_ms2"], s.truth["a_ms2"][idx], atol=1e-4)
    np.testing.assert_allclose(fd["w_rads"], s.truth["w_rads"][idx], atol=1e-8)


def test_takeoff_hover_land_scenario():
    s = streams.takeoff_hover_land(0)
    tr, ins, cmd = s.truth, s.inputs, s.commands
    t, z = tr["t_s"], tr["z_m"]
    assert t[-1] == pytest.approx(8.0, abs=1 / RATE)
    # rest on the gear, level, for 0.5 s; hover at 5 cm; back on the gear at the end
    rest = t < 0.5
    assert np.all(z[rest] == 0.012) and np.all(tr["q"][rest] == [1, 0, 0, 0])
    np.testing.assert_allclose(tr["specific_force_ms2"][rest], np.tile([0, 0, G], (rest.sum(), 1)), atol=1e-12)
    hover = (t > 2.0) & (t < 5.0)
    assert np.all(np.abs(z[hover] - 0.05) < 0.002) and np.all(z[t > 6.6] == 0.012)
    # small motion: a few mm, a few degrees
    assert 0.001 < np.max(np.abs(tr["p_m"][:, :2])) < 0.005
    tilt = np.degrees(np.max(np.abs(tr["euler_rad"][:, :2])))
    assert 1.0 < tilt < 4.0 and np.degrees(np.max(np.abs(tr["euler_rad"][:, 2]))) < 5.0
    # the command stream: a heartbeat every tick, one TAKEOFF to 5 cm at 0.5 s, one LAND
    assert np.all(cmd["fresh"])
    k_to, k_land = np.nonzero(cmd["request"] == 1)[0], np.nonzero(cmd["request"] == 2)[0]
    assert len(k_to) == 1 and len(k_land) == 1 and np.count_nonzero(cmd["request"]) == 2
    assert t[k_to[0]] >= 0.5 > t[k_to[0] - 1] and cmd["target_m"][k_to[0], 2] == np.float32(0.05)
    assert t[k_land[0]] == pytest.approx(5.5, abs=1 / RATE)
    # noise: seeded, reproducible, different across seeds
    again = streams.takeoff_hover_land(0)
    other = streams.takeoff_hover_land(1)
    for key in ins:
        np.testing.assert_array_equal(again.inputs[key], ins[key])
    assert not np.array_equal(other.inputs["gyro_rads"], ins["gyro_rads"])
    # ToF on the gear: the sensor 6 mm under the origin reads ~6 mm; reliability and quality set
    k = np.nonzero(ins["tof_new"] & (t < 0.5))[0]
    assert np.all(np.abs(ins["tof_distance_m"][k] - 0.006) < 0.003)
    assert np.all(ins["tof_reliability"][ins["tof_new"]] == 40) and np.all(ins["flow_squal"][ins["flow_new"]] == 100)
