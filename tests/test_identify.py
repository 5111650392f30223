"""hoverfly identify / sim2real: recovery of hidden plant parameters on a perturbed twin from its
recorder dump and motion-capture file alone, the fitted description, and bad or short logs."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hoverfly.identify import identify, twin
from hoverfly.robot import load_robot

HOVERFLY = [sys.executable, "-m", "hoverfly"]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    d = tmp_path_factory.mktemp("ident")
    h = twin.perturbation(3)
    log, mo = d / "rec.bin", d / "mocap.csv"
    twin.fly(h, log, mo, duration_s=12.0, seed=3)
    return h, log, mo, d


@pytest.fixture(scope="module")
def result(flown):
    h, log, mo, _ = flown
    return identify(log, mo, n_boot=40)


@pytest.fixture(scope="module")
def flown_quiet(tmp_path_factory):
    # the same hidden robot without the modules' lift noise: the yaw inertia needs it (below)
    d = tmp_path_factory.mktemp("ident_quiet")
    h = dict(twin.perturbation(3), lift_noise_frac=0.0)
    log, mo = d / "rec.bin", d / "mocap.csv"
    twin.fly(h, log, mo, duration_s=12.0, seed=3)
    return h, log, mo, d


@pytest.fixture(scope="module")
def result_quiet(flown_quiet):
    # identified against a description that says so (lift_noise_frac 0): identify() takes the
    # description's lift noise as a systematic floor on the inertia (damping.rotational)
    h, log, mo, d = flown_quiet
    from hoverfly.robot import robots_dir

    text = (robots_dir() / "hsiao2026.toml").read_text()
    quiet = text.replace("\nlift_noise_frac = 0.028\n", "\nlift_noise_frac = 0.0\n", 1)
    assert quiet != text
    (d / "quiet.toml").write_text(quiet)
    return identify(log, mo, robot=load_robot(d / "quiet.toml", "with_mcu"), n_boot=40)


# The claim under test is the stated uncertainty: every recovered value of the groups the twin
# perturbs must lie within 3 of its own 1-sigma (bootstrap spread + stated systematic floors) of
# the hidden truth; 3 sigma leaves ~0.3 % per value to chance for a Gaussian error. Beside it an
# absolute bound that makes the fit useful: lift scales to 1.5 % (the hidden mismatch is up to 8 %),
# the DEA lag to 0.5 ms (hidden 1.5-6 ms), b to 10 % (hidden x0.5-1.5), flow scale to 1 % (hidden
# +-5 %), ToF offset to 0.5 mm (hidden +-5 mm), the yaw inertia to 8 % (hidden x0.8-1.2), the
# vibration gain to 0.1 (hidden 0.5-2). The hidden robot has the description's lift noise (2.8 %,
# 50 ms) and flies in still air (twin.perturbation: gust_force_n 0, docs/identify.md); with the
# lift noise the DEA lag comes from a prewhitened fit (delays.py): seeds 3-7 -0.02 / +0.18 /
# +0.02 / +0.71 / +0.28 ms at a stated 0.3-0.5 ms (without prewhitening +0.5 to +2.3 ms).
@pytest.mark.parametrize("name,abs_bound", [
    ("lift_scale", 0.015), ("actuator_delay_s", 0.5e-3), ("drag_n_s_per_m", None), ("flow_rad_per_count", None),
    ("flow_axes", 0.0), ("tof_offset_m", 0.5e-3), ("attitude_trim_rad", 0.005), ("gyro_bias_flight_rads", 2e-3),
    ("vibration_gain", 0.1), ("torque_trim_nm", None),
])
def test_recovers_hidden_parameters_within_stated_uncertainty(flown, result, name, abs_bound):
    tru = twin.truth(flown[0])
    assert name in result.estimates, f"{name} not identified: {[n.reason for n in result.not_identified if n.name == name]}"
    rows = [r for r in twin.compare(result, tru) if r[0] == name]
    assert rows
    for _n, i, tv, v, s, ok in rows:
        assert ok, f"{name}[{i}]: true {tv:.6g}, recovered {v:.6g} +- {s:.3g} (outside 3 sigma)"
        if abs_bound is not None:
            assert abs(v - tv) <= abs_bound, f"{name}[{i}]: error {v - tv:.3g} over {abs_bound}"
    if name == "drag_n_s_per_m":
        assert abs(rows[0][3] / rows[0][2] - 1) < 0.10
    if name == "flow_rad_per_count":
        assert abs(rows[0][3] / rows[0][2] - 1) < 0.01


def test_yaw_inertia_and_damping(flown, result, flown_quiet, result_quiet):
    # The robot's lift noise (modules.lift_noise_frac 2.8 %, 50 ms) is an unmodelled torque the
    # attitude loop answers: the fit reads J / (1 - r) with r = var(noise torque) / var(modelled
    # torque) ~ 0.5 here (16 s flights, seeds 1-8, without the floor: inertia 4 of 12 values within
    # 3 sigma, errors ~100 %). identify() takes r as a systematic floor and then reports the
    # inertia as not identified; it must say so (or, identified, hold its 3 sigma) -- never a
    # confident wrong value.
    tru = twin.truth(flown[0])
    if "inertia_kgm2" in result.estimates:
        J = result.estimates["inertia_kgm2"]
        assert np.all(np.abs(np.asarray(J.value) - tru["inertia_kgm2"]) <= 3 * np.asarray(J.sigma))
    else:
        assert "spread" in {n.name: n.reason for n in result.not_identified}["inertia_kgm2"]
    # The algorithm itself, on the same hidden robot without lift noise: the slow yaw loop excites
    # the rate term; bound 8 % (the hidden inertia moves +-20 %) and within 3 sigma.
    tru = twin.truth(flown_quiet[0])
    J = result_quiet.estimates["inertia_kgm2"]
    assert abs(J.value[2] / tru["inertia_kgm2"][2] - 1) < 0.08
    assert abs(J.value[2] - tru["inertia_kgm2"][2]) <= 3 * J.sigma[2]


def test_fitted_description_is_a_normal_one(flown_quiet, result_quiet, tmp_path):
    # the quiet twin's result: it identifies the inertia too (test_yaw_inertia_and_damping), so
    # every writer path is exercised
    from hoverfly.identify.writer import write_fitted

    result = result_quiet
    out = tmp_path / "fitted.toml"
    keys = write_fitted(result, out)
    rb = load_robot(out, "with_mcu")
    src = rb.sources()
    assert src["modules.lift_mismatch_frac"].startswith("measurement: identified from rec.bin")
    # the fitted truth is what was identified: the plant's tables carry the fitted scales
    p = rb.plant_params()
    k = np.asarray(p["lift_table_n"]).reshape(4, -1)[:, -1] / rb.nominal_lift_table()[1][-1]
    assert np.allclose(k, result.estimates["lift_scale"].value, atol=1e-12)
    assert abs(p["drag_n_s_per_m"] - result.estimates["drag_n_s_per_m"].value) < 1e-12
    assert "calibration.flow_sign_x" in keys
    # [identified]: the plant flies the fitted inertia (the components' diagonal replaced)
    assert np.allclose(p["inertia_kgm2"], result.estimates["inertia_kgm2"].value, rtol=1e-12)
    assert src["plant.inertia_kgm2"].startswith("measurement: identified from rec.bin")


def test_without_mocap_says_what_it_cannot_identify(flown):
    _h, log, _mo, _d = flown
    res = identify(log, None, n_boot=20)
    reasons = {n.name: n.reason for n in res.not_identified}
    assert "no motion capture" in reasons["tof_offset_m"]
    assert "motion capture" in reasons["flow_rad_per_count"]
    assert "lift_scale" in res.estimates
    # flow axes without mocap rest on the rotation alone: identified when the flight's rotation
    # excites the counts past the significance test, otherwise listed with that reason (the
    # hoverfly stack's calmer attitude since the lateral bias states leaves this 12 s hover at
    # ~4 sigma); never silently absent
    assert "flow_axes" in res.estimates or "sigma" in reasons["flow_axes"]
    # the lift balance needs no mocap: the same bound as with it (1.5 %, hidden up to 8 %)
    k = np.asarray(res.estimates["lift_scale"].value)
    assert np.all(np.abs(k - np.asarray(twin.truth(flown[0])["lift_scale"])) < 0.015)


def _run(*args):
    return subprocess.run(HOVERFLY + list(args), capture_output=True, text=True, timeout=300)


def test_cli_identify_writes_fitted_toml(flown, tmp_path):
    _h, log, mo, _d = flown
    out = tmp_path / "f.toml"
    r = _run("identify", str(log), str(mo), "--out", str(out), "--boot", "10")
    assert r.returncode == 0, r.stderr
    assert "not identified:" in r.stdout and out.exists()


@pytest.mark.parametrize("case", ["missing", "garbage", "short"])
def test_bad_or_short_logs_one_line_and_nonzero(case, tmp_path):
    out = tmp_path / "f.toml"
    if case == "missing":
        log = tmp_path / "nope.bin"
    elif case == "garbage":
        log = tmp_path / "g.bin"
        log.write_bytes(b"not a dump at all" * 10)
    else:  # a 2 s log: take-off only, under the 3 s of flight needed
        log = tmp_path / "short.bin"
        twin.fly(twin.perturbation(0), log, tmp_path / "m.csv", duration_s=2.0)
    r = _run("identify", str(log), "--out", str(out))
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and str(log.name) in lines[0], r.stderr
    assert not out.exists()


def test_bad_mocap_one_line_and_nonzero(flown, tmp_path):
    _h, log, _mo, _d = flown
    bad = tmp_path / "mocap.csv"
    bad.write_text("a,b\n1,2\n")
    out = tmp_path / "f.toml"
    r = _run("identify", str(log), str(bad), "--out", str(out))
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert r.returncode != 0 and len(lines) == 1 and "mocap.csv" in lines[0], r.stderr
    assert not out.exists()


def test_json_report_is_strict_json(flown):
    import json

    _h, log, mo, _d = flown
    r = _run("identify", str(log), str(mo), "--boot", "10", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    assert "lift_scale" in d["estimates"] and d["not_identified"]


def test_sim2real_fitted_beats_nominal(flown, result, tmp_path):
    # the hidden twin has mirrored flow axes in some seeds and mismatched lifts: the fitted twin's
    # closed-loop replay of the log's commands must follow the flight more closely than the
    # description it started from (bound: at least 2x lower position RMS)
    from hoverfly import sim2real
    from hoverfly.identify.writer import write_fitted

    _h, log, mo, _d = flown
    out = tmp_path / "fitted.toml"
    write_fitted(result, out)
    fit = sim2real.run(log, mo, out)
    nom = sim2real.run(log, mo, "hsiao2026")
    assert fit["closed_loop"]["position_error_cm_rms"] * 2 < nom["closed_loop"]["position_error_cm_rms"]
    assert set(fit["open_loop"]) == {"0.1s", "1s", "5s"}


def _tinysense_dir():
    import os

    for base in (os.environ.get("HOVERFLY_DATA"), str(Path(__file__).resolve().parents[1] / ".." / "shared" / "data")):
        if base and (Path(base) / "tinysense" / "exp2").is_dir():
            return Path(base) / "tinysense" / "exp2"
    return None


@pytest.mark.skipif(_tinysense_dir() is None, reason="TinySense data not present")
def test_tinysense_real_flight():
    # what a Crazyflie log with mocap excites: the VL53L1x reads the mocap distance with scale 1
    # to 1.5 % (a ranging sensor's scale; measured 1.003 +- 0.004) and a delay of 10-40 ms (its 25 ms
    # ranging window plus the log's age; measured 22 +- 4 ms); the flow's sign is +1 (docs/real-data.md)
    from hoverfly.identify import real

    r = real.tinysense(_tinysense_dir(), n_boot=40)
    e = r["estimates"]
    assert abs(e["tof_scale"].value - 1.0) < 0.015
    assert 0.010 < e["tof_delay_s"].value < 0.040
    assert e["flow_sign_x"].value == 1.0


def test_hover_log_without_mocap(tmp_path):
    # `hoverfly fly hover_5cm --record` (the description's own robot: lift mismatch +4, -3, +5, -5 %)
    # identifies the lift scales from the hover balance alone (bound 1 %: no manoeuvres, no mocap)
    # and does not report a counter-force: the hover's horizontal motion is the arena draft's
    # (aero.gust_force_n; ~3.5 cm/s rms, over the 3 cm/s excitation threshold, where the still-air
    # hover moved 0.8 cm/s), which pushes the robot along and fits as a negative b -- rejected
    log = tmp_path / "hover.bin"
    r = _run("fly", "hover_5cm", "--computer", "onboard", "--record", str(log))
    assert r.returncode == 0, r.stderr
    res = identify(log, None, n_boot=20, twin_vibration=False)
    k = np.asarray(res.estimates["lift_scale"].value)
    assert np.all(np.abs(k - (1 + np.array([0.04, -0.03, 0.05, -0.05]))) < 0.01), k
    reasons = {n.name: n.reason for n in res.not_identified}
    assert "drag_n_s_per_m" not in res.estimates
    assert "no excitation" in reasons["drag_n_s_per_m"] or "not positive" in reasons["drag_n_s_per_m"]


def test_cli_sim2real_plots_and_json(flown, tmp_path):
    import json

    _h, log, mo, _d = flown
    r = _run("sim2real", str(log), str(mo), "--robot", "hsiao2026", "--plots", str(tmp_path / "p"), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(d["open_loop"]) == {"0.1s", "1s", "5s"} and "position_error_cm_rms" in d["closed_loop"]
    for f in d["plots"]:
        assert Path(f).stat().st_size > 1000
