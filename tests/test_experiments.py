"""The paper's flights as experiments: metrics on synthetic traces with known answers, each
experiment flies (short versions), the report renders (short), the design budget's numbers."""

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from hoverfly.analysis import metrics as M

HZ = 480.0


# ---------------------------------------------------------------------------------------------
# metrics on synthetic traces
# ---------------------------------------------------------------------------------------------
def test_pure_metric_functions_known_answers():
    t = np.arange(4800) / HZ
    # a 2 cm error rotating in the plane: every sample is 2 cm away
    e = 0.02 * np.column_stack([np.cos(t), np.sin(t)])
    assert M.rms_norm(e) == pytest.approx(0.02, rel=1e-12)
    # a sinusoid of amplitude a over whole periods: a / sqrt(2)
    z = 0.003 * np.sin(2 * np.pi * 1.0 * t)
    assert M.rms(z) == pytest.approx(0.003 / math.sqrt(2), rel=1e-3)
    meas = np.column_stack([e, 0.05 + z])
    des = np.column_stack([np.zeros((len(t), 2)), np.full(len(t), 0.05)])
    lat, alt = M.tracking_rms(meas, des)
    assert lat == pytest.approx(0.02, rel=1e-12) and alt == pytest.approx(0.003 / math.sqrt(2), rel=1e-3)
    # a ramp of 3 cm over 10 s: the last 0.5 s mean minus the first 0.5 s mean = slope (T - 0.5)
    ramp = np.column_stack([0.003 * t, np.zeros_like(t)])
    T = t[-1] - t[0]
    assert M.drift(t, ramp, 0.5) == pytest.approx(0.003 * (T - 0.5), rel=1e-3)
    # max speed: one sample at 0.5 m/s
    v = np.zeros((len(t), 3))
    v[1234] = [0.3, 0.4, 0.0]
    assert M.max_speed(v) == pytest.approx(0.5)
    # attitude: roll off by 2 deg, pitch exact, yaw (ignored) off by 170 deg: pooled RMS sqrt(2)
    ref = np.zeros((len(t), 3))
    est = np.column_stack([np.full(len(t), math.radians(2.0)), np.zeros(len(t)), np.full(len(t), 3.0)])
    assert math.degrees(M.attitude_error_rms(est, ref)) == pytest.approx(math.sqrt(2.0), rel=1e-12)
    # wrapping: +179 deg vs -179 deg is 2 deg apart
    a = M.wrap_angle(np.radians(179.0) - np.radians(-179.0))
    assert math.degrees(abs(a)) == pytest.approx(2.0, rel=1e-9)
    q = np.array([[math.cos(0.1), math.sin(0.1), 0.0, 0.0]])  # 0.2 rad about x
    assert M.quat_to_euler(q)[0] == pytest.approx([0.2, 0.0, 0.0], abs=1e-12)


def _synthetic_flight(n=4800, takeoff_s=0.5):
    """A Flight-like object with known errors: the robot sits 1 cm off in x (from take-off on, at
    (1, 2) mm on the floor before it), the estimate 0.5 cm further, z 0.5 mm off, a constant
    velocity error (3, 4, 0) cm/s, roll estimate 2 deg off, a (1, -1, 1) deg/s rate error."""
    t = (np.arange(n) + 1) / HZ
    origin = np.array([0.001, 0.002])
    sp = np.zeros((n, 3))
    sp[:, 2] = 0.05
    mocap = np.zeros((n, 3))
    mocap[:, :2] = origin + [0.01, 0.0]
    mocap[:, 2] = 0.0505
    mocap[t <= takeoff_s, :2] = origin
    nav = np.zeros((n, 3))
    nav[:, :2] = mocap[:, :2] - origin + [0.005, 0.0]
    nav[:, 2] = mocap[:, 2]
    vel = np.zeros((n, 3))
    vel[:, 0] = 0.1
    nav_v = vel + [0.03, 0.04, 0.0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    eul_est = np.zeros((n, 3))
    eul_est[:, 0] = math.radians(2.0)
    omega = np.zeros((n, 3))
    rate = omega + np.radians([1.0, -1.0, 1.0])
    z = mocap[:, 2] + 0.0005
    return SimpleNamespace(
        time_s=t, tick_hz=HZ, mocap_pos_m=mocap, pos_m=mocap.copy(), vel_ms=vel, quat=quat,
        mocap_euler_rad=np.zeros((n, 3)), euler_rad=np.zeros((n, 3)), omega_rads=omega,
        sp_pos_m=sp, sp_vel_ms=np.zeros((n, 3)), fault=np.zeros(n), drive_enabled=np.ones(n),
        plant_params={"gear_height_m": 0.017},
        estimates={"nav.pos_m": nav, "alt.z_m": z, "nav.vel_ms": nav_v, "euler_rad": eul_est,
                   "att.rate_rads": rate})


def test_experiment_metrics_on_a_synthetic_flight():
    f = _synthetic_flight()
    w = f.time_s >= 2.5
    m = M.experiment_metrics(f, w, 0.5)
    assert m["lateral_rms_cm"] == pytest.approx(1.0, rel=1e-9)      # 1 cm off, origin removed
    assert m["altitude_rms_cm"] == pytest.approx(0.05, rel=1e-9)
    assert m["est_lateral_rms_cm"] == pytest.approx(0.5, rel=1e-9)
    assert m["est_altitude_rms_cm"] == pytest.approx(0.05, rel=1e-9)
    assert m["est_position_rms_cm"] == pytest.approx(math.hypot(0.5, 0.05), rel=1e-9)
    assert m["est_velocity_rms_cms"] == pytest.approx(5.0, rel=1e-9)
    assert m["est_attitude_rms_deg"] == pytest.approx(math.sqrt(2.0), rel=1e-9)
    assert m["est_rate_rms_dps"] == pytest.approx(1.0, rel=1e-9)
    assert m["lateral_drift_cm"] == pytest.approx(0.0, abs=1e-9)
    assert m["max_speed_cms"] == pytest.approx(10.0, rel=1e-9)
    assert m["crashed"] is False
    assert set(M.EXPERIMENT_METRICS) <= set(m)
    # the same window and definitions as hover_metrics where both define a metric
    h = M.hover_metrics(f, [0.001, 0.002, 0.05], 0.5)
    assert h["lateral_rms_cm"] == pytest.approx(m["lateral_rms_cm"], rel=1e-9)
    assert h["altitude_rms_cm"] == pytest.approx(m["altitude_rms_cm"], rel=1e-9)
    # a fault in the window is a crash; so is the body on the floor
    f.fault[3000] = 1
    assert M.experiment_metrics(f, w, 0.5)["crashed"] is True
    f.fault[:] = 0
    f.pos_m[4000, 2] = 0.001
    assert M.experiment_metrics(f, w, 0.5)["crashed"] is True


def test_euler_derived_from_q_thrust_when_not_recorded():
    f = _synthetic_flight()
    n = len(f.time_s)
    r = math.radians(2.0)
    f.estimates.pop("euler_rad")
    f.estimates["q_thrust"] = np.tile([math.cos(r / 2), math.sin(r / 2), 0.0, 0.0], (n, 1))
    m = M.experiment_metrics(f, f.time_s >= 2.5, 0.5)
    assert m["est_attitude_rms_deg"] == pytest.approx(math.sqrt(2.0), rel=1e-9)


# ---------------------------------------------------------------------------------------------
# the experiments
# ---------------------------------------------------------------------------------------------
def test_specs_follow_the_paper():
    import hoverfly.experiments as ex

    assert list(ex.EXPERIMENTS) == ["hover_5cm", "hover_10cm", "setpoint_40cm", "figure8", "circle",
                                    "mocap_feedback", "mcu_hover", "mcu_setpoint"]
    S = ex.SPECS
    assert S["hover_5cm"].duration_s == 12.0 and S["hover_10cm"].height_m == 0.10
    assert S["mcu_hover"].computer == "onboard" and S["mcu_hover"].config == "with_mcu"
    assert S["mcu_hover"].height_m == 0.075 and S["mcu_hover"].duration_s == 10.0
    assert S["hover_5cm"].computer == "offboard" and S["hover_5cm"].config == "without_mcu"
    # the commanded minimum-jerk peaks (1.875 d / T) are the paper's speeds "for the right reason"
    for name, dist, paper in (("setpoint_40cm", 0.40, 68.4), ("mcu_setpoint", 0.30, 19.8)):
        tr = S[name].trajectory
        assert tr["traj_b_m"][0] == dist
        assert 187.5 * dist / tr["traj_transition_s"] == pytest.approx(paper, rel=0.01)
    circ = S["circle"].trajectory
    assert circ["traj_b_m"][:2] == [0.18, 0.18] and circ["traj_yaw_per_rev"] != 0 and S["circle"].height_m == 0.05
    f8 = S["figure8"].trajectory
    assert f8["traj_b_m"] == [0.22, 0.0, 0.10]
    assert S["figure8"].height_m - f8["traj_b_m"][2] / 2 >= 0.04  # the loop's bottom clears the floor
    # the request goes after the take-off has completed
    assert ex.REQUEST_S > ex.TAKEOFF_S + ex.CLIMB_S
    cmds = ex.commands_for(S["circle"])
    assert cmds[0][1]["request"] == "takeoff" and cmds[1][1]["request"] == "trajectory"


@pytest.mark.parametrize("name", ["hover_5cm", "hover_10cm", "setpoint_40cm", "figure8", "circle",
                                  "mocap_feedback", "mcu_hover", "mcu_setpoint"])
def test_each_experiment_flies_short(name):
    """Short versions, the paper stack on the experiment's computer: no crash, finite metrics,
    the trajectory accepted, the commanded peak speed reached by the setpoint."""
    import hoverfly.experiments as ex

    f, m = ex.run(name, seed=0, stack="paper", short=True)
    spec = ex.SPECS[name]
    assert f.duration_s == pytest.approx(spec.short_duration_s)
    assert m["computer"] == spec.computer and m["config"] == spec.config
    assert not m["crashed"], m
    for k in M.EXPERIMENT_METRICS:
        if k != "crashed":
            assert math.isfinite(m[k]), (k, m[k])
    assert m["lateral_rms_cm"] < 20.0 and m["altitude_rms_cm"] < 1.0, m
    if spec.trajectory is not None:
        assert m["traj_started"], m
        if spec.trajectory["traj_kind"] == "setpoints":
            d = spec.trajectory["traj_b_m"][0]
            peak = 187.5 * d / spec.trajectory["traj_transition_s"]
            assert m["max_desired_speed_cms"] == pytest.approx(peak, rel=0.02)
            assert m["max_speed_cms"] > 0.7 * peak


def test_hoverfly_stack_flies_the_short_experiments():
    import hoverfly.experiments as ex

    for name in ("hover_5cm", "mcu_setpoint"):
        _, m = ex.run(name, seed=1, stack="hoverfly", short=True)
        assert not m["crashed"] and m["lateral_rms_cm"] < 20.0, (name, m)


@pytest.mark.parametrize("name, metric, bound", [
    # the flow sensor clamps at 7.4 rad/s on most of the circle: the hoverfly stack keeps a clamped
    # axis as a lower bound (flow.sat_frac) where the paper stack believes the low reading. Short,
    # seed 0, the plant with lift noise and gust: 5.12 vs 12.38 cm (0.41); without the bound
    # (flow.sat_frac 0) 17.5 cm (1.42)
    ("circle", "lateral_rms_cm", 0.6),
    # the same on the setpoint's fast transition: 1.11 vs 6.80 cm (0.16); 3.97 cm (0.58) without it
    ("setpoint_40cm", "lateral_rms_cm", 0.3),
    # the tilt-bias states learn the apparent tilt and the gust the attitude filter cannot see:
    # 0.31 vs 0.90 cm (0.34) in the 4 s hover; without them (lateral.bias_noise_ms2 0) 0.64 cm (0.72)
    ("hover_5cm", "est_lateral_rms_cm", 0.6),
])
def test_hoverfly_stack_improves_on_the_paper_stack(name, metric, bound):
    import hoverfly.experiments as ex

    _, p = ex.run(name, seed=0, stack="paper", short=True)
    _, h = ex.run(name, seed=0, stack="hoverfly", short=True)
    assert not h["crashed"]
    assert h[metric] < bound * p[metric], (name, metric, h[metric], p[metric])


# ---------------------------------------------------------------------------------------------
# the report and the budget
# ---------------------------------------------------------------------------------------------
def test_report_renders_short(tmp_path):
    from hoverfly import report

    out = tmp_path / "rep"
    js = tmp_path / "rep.json"
    res = report.run_report(repeats=1, out=str(out), json_path=str(js), short=True,
                            names=["hover_5cm", "circle"], progress=False,
                            sensitivity_seeds=1, stream=open("/dev/null", "w"))
    doc = json.loads(js.read_text())
    for name in ("hover_5cm", "circle"):
        e = doc["experiments"][name]
        assert set(M.EXPERIMENT_METRICS) - {"crashed"} <= set(e["paper"]) and "lateral_rms_cm" in e["hoverfly"]
        assert e["reported"]["lateral_rms_cm"] > 0
    md = (out / "report.md").read_text()
    assert "| experiment | metric | paper | twin paper stack | twin hoverfly stack |" in md
    assert "## Sensitivity" in md and "vibration_gain" in md and "## Every parameter the run used" in md
    assert "## Calibration" in md and "beyond its datasheet limit" in md and "## What-ifs" in md
    assert "calibrated:" in md  # the robot description's calibrated field, listed with its source
    import re

    for img in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / img).exists(), img
    assert (out / "computation.png").exists() and (out / "hover_5cm_paper_axes.png").exists()
    g = res["goals"]["hover_5cm"]
    assert "lateral_rms_cm" in g["fidelity"] and "lateral_rms_cm" in g["improvement"]
    # every missed goal has a line in the "why" section (a cause or 'unexplained'), in both outputs
    assert "## Why each goal was missed" in md
    missed = {(n, q, k) for n, gg in res["goals"].items() for q in ("fidelity", "improvement")
              for k, v in gg[q].items() if not v["met"]}
    said = {(n, r["question"], r["metric"]) for n, rs in doc["why"].items() for r in rs}
    assert said == missed
    assert all(r["cause"] for rs in doc["why"].values() for r in rs)


def test_report_cli_single_experiment(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hoverfly", "report", "--repeats", "1", "--short", "--quiet",
                        "--experiments", "mcu_hover", "--no-sensitivity", "--out", str(tmp_path / "r"),
                        "--json", str(tmp_path / "r.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "mcu_hover" in r.stdout and "fidelity" in r.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    assert set(doc["experiments"]["mcu_hover"]) >= {"paper", "hoverfly"}


def test_budget_numbers_match_the_description():
    from hoverfly import budget
    from hoverfly.robot import G0, load_robot

    r = load_robot("hsiao2026", "with_mcu")
    b = budget.budget(r, "with_mcu")
    assert b["mass_kg"] == pytest.approx(sum(c.mass_kg for c in r.components), rel=1e-12)
    assert sum(b["groups_kg"].values()) == pytest.approx(b["mass_kg"], rel=1e-12)
    assert b["groups_kg"]["flight_package"] == pytest.approx(0.244e-3, rel=1e-9)
    assert b["mass_kg"] == pytest.approx(1.29e-3, abs=0.005e-3)
    ltw = 4 * r.data["modules"]["max_lift_n"] / (r.mass_kg * G0)
    assert b["lift_to_weight"] == pytest.approx(ltw, rel=1e-12) == pytest.approx(r.lift_to_weight, rel=1e-12)
    assert b["lift_to_weight"] == pytest.approx(1.9, abs=0.06)  # the paper's 1.9 (rounded)
    assert b["mcu_board_share"] == pytest.approx(0.04, abs=0.005) and b["sensor_boards_share"] == pytest.approx(0.15, abs=0.01)
    p = b["power_w"]
    assert p["actuators_hover"] == pytest.approx(2.04, rel=1e-9) and p["electronics"] == pytest.approx(0.120, rel=1e-9)
    assert sum(p["electronics_parts"].values()) == pytest.approx(0.120, rel=1e-9)
    assert b["electronics_share_of_actuators"] == pytest.approx(0.12 / 2.04, rel=1e-9)
    assert all(c["met"] for c in b["criteria"].values())
    lt = budget.whatif(b, "lateral_tof")
    assert lt["mass_kg"] - b["mass_kg"] == pytest.approx(13e-6, rel=1e-9)
    assert lt["electronics_share_of_total"] > b["electronics_share_of_total"]
    bat = budget.whatif(b, "battery")
    assert bat["lift_to_weight"] == pytest.approx(4 * r.data["modules"]["max_lift_n"] / (bat["mass_kg"] * G0))
    assert not bat["criteria"]["lift_to_weight"]["met"] and bat["module_lift_scale_needed"] > 1.0
    assert bat["endurance_s"] > 0
    # without the MCU board: lighter, less electronics, less actuator power
    b0 = budget.budget("hsiao2026", "without_mcu")
    assert b0["mass_kg"] < b["mass_kg"] and b0["power_w"]["electronics"] < p["electronics"]
    assert b0["power_w"]["actuators_hover"] < p["actuators_hover"]


def test_budget_cli(tmp_path):
    png = tmp_path / "budget.png"
    r = subprocess.run([sys.executable, "-m", "hoverfly", "budget", "--whatif", "all", "--no-estimation",
                        "--figure", str(png)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "lift-to-weight" in r.stdout and "battery" in r.stdout and png.exists()
    r = subprocess.run([sys.executable, "-m", "hoverfly", "budget", "--json", "--short", "--estimation-seeds", "1"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["budget"]["criteria"]["lift_to_weight"]["met"] and "paper" in d["estimation"]
