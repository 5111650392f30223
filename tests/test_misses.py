"""Why a goal was missed (hoverfly.analysis.misses): each diagnostic on a synthetic flight with a
known answer, and each rule of explain() on a synthetic summary -- a cause is named only where its
evidence is over its threshold, and a miss with no evidence stays 'unexplained'."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from hoverfly.analysis import misses as W

HZ = 480.0


def _flight(n=2400, vx=0.0, yaw_rate=0.0, omega_x_amp=0.0, rate_delay_ticks=0, rate_offset_z=0.0,
            yaw_scale=1.0, nav_offset=(0.0, 0.0), vel_err=(0.0, 0.0, 0.0), height=0.05, cam_z=-0.005):
    """Level flight at `height`, world velocity (vx, 0, 0) from the window's middle on, yawing
    at yaw_rate; a roll rate omega_x_amp sin(2 pi 2 t); the rate estimate `rate_delay_ticks`
    late plus a z offset; the yaw estimate yaw_scale x the truth; the lateral estimate offset."""
    t = (np.arange(n) + 1) / HZ
    yaw = yaw_rate * t
    quat = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])
    vel = np.zeros((n, 3))
    vel[n // 2:, 0] = vx
    omega = np.zeros((n, 3))
    omega[:, 0] = omega_x_amp * np.sin(2 * np.pi * 2.0 * t)
    omega[:, 2] = yaw_rate
    rate = np.roll(omega, rate_delay_ticks, axis=0)
    rate[:rate_delay_ticks] = omega[0]
    rate[:, 2] += rate_offset_z
    pos = np.zeros((n, 3))
    pos[:, 2] = height
    mocap = pos.copy()
    nav = np.zeros((n, 3))
    nav[:, :2] = np.asarray(nav_offset)
    nav_v = vel + np.asarray(vel_err)
    return SimpleNamespace(
        time_s=t, tick_hz=HZ, quat=quat, vel_ms=vel, omega_rads=omega, pos_m=pos, mocap_pos_m=mocap,
        plant_params={"flow_pos_m": [0.0, 0.0, cam_z], "flow_max_rate_rads": 7.4, "mocap_att_noise_rad": math.radians(0.7)},
        estimates={"euler_rad": np.column_stack([np.zeros(n), np.zeros(n), yaw * yaw_scale]),
                   "nav.yaw_rad": np.zeros(n),  # stale on purpose: the diagnostic must not read it
                   "att.rate_rads": rate, "nav.pos_m": nav,
                   "nav.vel_ms": nav_v[:, :2], "alt.zdot_ms": nav_v[:, 2]})


def test_true_flow_rate_follows_the_sensor_model():
    # level, no rotation: v / camera height; the camera 5 mm below the body's reference
    f = _flight(vx=0.4)
    r = W.true_flow_rate(f)
    assert r[-1, 0] == pytest.approx(0.4 / 0.045, rel=1e-12) and r[-1, 1] == pytest.approx(0.0, abs=1e-12)
    # yawed +90 deg: body x is world y, body y is world -x, so a world-x velocity is body -y
    f = _flight(vx=0.4)
    f.quat[:] = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    r = W.true_flow_rate(f)
    assert r[-1, 0] == pytest.approx(0.0, abs=1e-12) and r[-1, 1] == pytest.approx(-0.4 / 0.045, rel=1e-12)
    # rolled 10 deg about body x: the camera (5 mm below) sits at 0.05 - 0.005 cos 10deg and looks
    # along the tilted axis, D = h_cam / cos 10deg; world-x velocity stays body x
    a = math.radians(10.0)
    f = _flight(vx=0.4)
    f.quat[:] = [math.cos(a / 2), math.sin(a / 2), 0.0, 0.0]
    r = W.true_flow_rate(f)
    assert r[-1, 0] == pytest.approx(0.4 / ((0.05 - 0.005 * math.cos(a)) / math.cos(a)), rel=1e-12)
    # a pure pitch rate w_y at rest: rate_x = (w x r)_x / D - w_y = w_y r_z / D - w_y
    f = _flight()
    f.omega_rads[:] = [0.0, 2.0, 0.0]
    r = W.true_flow_rate(f)
    assert r[0, 0] == pytest.approx(2.0 * -0.005 / 0.045 - 2.0, rel=1e-12)


def test_diagnostics_known_answers():
    lim = 7.4
    vx = 1.2 * lim * 0.045  # 20 % over the clamp, over the second half of the window
    f = _flight(vx=vx, yaw_rate=0.0, omega_x_amp=0.3, rate_delay_ticks=1, rate_offset_z=0.0,
                nav_offset=(0.003, 0.004), vel_err=(0.03, 0.0, 0.04))
    w = np.ones(len(f.time_s), bool)
    d = W.flight_diagnostics(f, w, 0.0)
    assert d["diag_flow_over_clamp_frac"] == pytest.approx(0.5, abs=1e-3)
    assert d["diag_flow_rate_max_rads"] == pytest.approx(1.2 * lim, rel=1e-9)
    # one tick late exactly: taken one tick later it is the truth
    assert d["diag_rate_lag_dps"] == pytest.approx(0.0, abs=1e-12)
    # roll rate A sin(2 pi f t): |d omega/dt| RMS = A 2 pi f / sqrt 2, pooled over 3 axes / sqrt 3
    assert d["diag_ang_acc_rms_dps2"] == pytest.approx(math.degrees(0.3 * 4 * math.pi / math.sqrt(2) / math.sqrt(3)), rel=2e-3)
    assert d["diag_est_vel_horizontal_cms"] == pytest.approx(3.0, rel=1e-9)
    assert d["diag_est_vel_vertical_cms"] == pytest.approx(4.0, rel=1e-9)
    assert d["diag_est_lat_start_cm"] == pytest.approx(0.5, rel=1e-9)
    assert d["diag_est_lat_change_cm"] == pytest.approx(0.0, abs=1e-12)
    assert d["diag_mocap_att_noise_deg"] == pytest.approx(0.7, rel=1e-12)
    assert d["diag_yaw_turns"] == pytest.approx(0.0, abs=1e-12) and d["diag_heading_drift_deg"] == pytest.approx(0.0, abs=1e-9)


def test_heading_and_rate_offset():
    # 1 turn per second for 5 s, the yaw estimate 1 % fast: 18 deg of drift; a steady 2 deg/s on z
    f = _flight(yaw_rate=2 * math.pi, yaw_scale=1.01, rate_offset_z=math.radians(2.0))
    w = np.ones(len(f.time_s), bool)
    d = W.flight_diagnostics(f, w, 0.0)
    turns = (f.time_s[-1] - f.time_s[0])
    assert d["diag_yaw_turns"] == pytest.approx(turns, rel=1e-6)
    assert d["diag_heading_drift_deg"] == pytest.approx(0.01 * 360 * turns, rel=1e-6)  # 18 deg
    assert d["diag_rate_mean_dps"] == pytest.approx(2.0 / math.sqrt(3), rel=1e-9)


def _summary(**over):
    base = {"lateral_rms_cm": 4.0, "lateral_rms_cm_sd": 0.1, "est_lateral_rms_cm": 3.0, "est_lateral_rms_cm_sd": 0.1,
            "est_attitude_rms_deg": 0.8, "est_attitude_rms_deg_sd": 0.01, "est_rate_rms_dps": 1.0,
            "est_rate_rms_dps_sd": 0.01, "est_velocity_rms_cms": 2.0, "est_velocity_rms_cms_sd": 0.01,
            "altitude_rms_cm": 0.3, "altitude_rms_cm_sd": 0.01}
    base.update({k: 0.0 for k in W.DIAG_KEYS})
    base.update(over)
    return base


def _goal(ratio, limit):
    return {"ratio": ratio, "limit": limit, "met": ratio <= limit}


def test_explain_names_a_cause_only_with_its_evidence():
    paper = {"x": {"lateral_rms_cm": 2.0}}
    P = _summary(diag_flow_over_clamp_frac=0.5, diag_flow_rate_max_rads=12.0)
    H = _summary(lateral_rms_cm=2.4, est_lateral_rms_cm=2.0, diag_flow_over_clamp_frac=0.4,
                 diag_flow_rate_max_rads=11.0, est_rate_rms_dps=1.2, diag_rate_lag_dps=0.4,
                 est_attitude_rms_deg=0.75, diag_mocap_att_noise_deg=0.7,
                 est_velocity_rms_cms=1.8, diag_est_vel_vertical_cms=1.5, diag_est_vel_horizontal_cms=1.0)
    goals = {"x": {"fidelity": {"lateral_rms_cm": {"ratio": 2.0, "met": False}},
                   "improvement": {"lateral_rms_cm": _goal(0.6, 0.5), "est_lateral_rms_cm": _goal(0.667, 0.5),
                                   "est_rate_rms_dps": _goal(1.2, 0.5), "est_attitude_rms_deg": _goal(0.94, 0.5),
                                   "est_velocity_rms_cms": _goal(0.9, 0.5), "altitude_rms_cm": _goal(0.9, 1.0)},
                   "no_crash": {"paper": True, "hoverfly": True}}}
    summary = {"x": {"paper": P, "hoverfly": H}}
    fr = {"x": {"paper": _summary(lateral_rms_cm=2.1), "hoverfly": _summary(lateral_rms_cm=1.0)}}
    wo = {"x": _summary(lateral_rms_cm=2.6)}
    why = W.explain(goals, summary, paper, 5, without=wo, flow_range=fr)["x"]
    causes = {(r.question, r.metric): set() for r in why}
    for r in why:
        causes[(r.question, r.metric)].add(r.cause)
    assert causes[("fidelity", "lateral_rms_cm")] == {"flow_clamp", "gust_fit"}  # without: 1.3, in band
    assert causes[("improvement", "lateral_rms_cm")] == {"flow_clamp"}
    clamp = next(r for r in why if r.question == "improvement" and r.cause == "flow_clamp")
    assert "40 %" in clamp.text and "ratio is 0.48" in clamp.text  # x2 clamp: 1.0 / 2.1
    assert causes[("improvement", "est_rate_rms_dps")] == {"rate_lag"}
    assert causes[("improvement", "est_attitude_rms_deg")] == {"mocap_floor"}
    assert causes[("improvement", "est_velocity_rms_cms")] >= {"vertical_velocity"}
    assert ("improvement", "altitude_rms_cm") not in causes  # met: nothing to explain

    # the same misses without the evidence: unexplained, never a cause by default
    bare = {"x": {"paper": _summary(), "hoverfly": _summary(lateral_rms_cm=2.4, est_lateral_rms_cm=2.0,
                                                          est_rate_rms_dps=1.2, diag_rate_lag_dps=1.2,
                                                          est_attitude_rms_deg=0.75, est_velocity_rms_cms=1.8,
                                                          diag_est_vel_horizontal_cms=1.8)}}
    why = W.explain(goals, bare, paper, 5)["x"]
    assert {r.cause for r in why} == {"unexplained"}
    assert len(why) == 6  # the fidelity miss and the five improvement misses


def test_explain_within_spread():
    # ratio 0.52 for a limit of 0.5, with SDs of 20 % over 5 seeds: SE 0.52 x hypot(0.2, 0.2) / sqrt 5
    # = 0.066 > 0.02
    goals = {"x": {"fidelity": {}, "improvement": {"lateral_rms_cm": _goal(0.52, 0.5)},
                   "no_crash": {"paper": True, "hoverfly": True}}}
    summary = {"x": {"paper": _summary(lateral_rms_cm=4.0, lateral_rms_cm_sd=0.8),
                     "hoverfly": _summary(lateral_rms_cm=2.08, lateral_rms_cm_sd=0.42)}}
    why = W.explain(goals, summary, {"x": {}}, 5)["x"]
    assert [r.cause for r in why] == ["within_spread"]
    # the same ratio with tight SDs is not within the spread
    summary["x"]["paper"]["lateral_rms_cm_sd"] = 0.01
    summary["x"]["hoverfly"]["lateral_rms_cm_sd"] = 0.01
    assert [r.cause for r in W.explain(goals, summary, {"x": {}}, 5)["x"]] == ["unexplained"]
    lines = W.format_reasons(W.explain(goals, summary, {"x": {}}, 5))
    assert lines == ["x improvement lateral_rms_cm 0.52: [unexplained] not diagnosed by the report (docs/experiments.md)"]
