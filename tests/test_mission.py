"""Missions: course scenes, the runner, operator flights, terrain following, teleop (docs/missions.md)."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hoverfly import firmware
from hoverfly import mission as M
from hoverfly.planners.base import OBSERVED_STATE, Observation
from hoverfly.planners.operator import OperatorPlanner, ScriptError, parse_script
from hoverfly.robot import load_robot, repo_root

ROOT = repo_root()
SCRIPTS = {c: ROOT / "missions" / f"{c}_operator.csv" for c in M.COURSES}


@pytest.fixture(scope="module")
def flights():
    """Each course's scripted operator flight, seed 0 (about 1 s wall each)."""
    return {c: M.fly_mission(c, OperatorPlanner.from_file(SCRIPTS[c]), seed=0) for c in M.COURSES}


def test_saved_scenes_are_what_the_generator_makes():
    # The viewer-ready files must be the default layouts exactly (a stale file would fly a
    # different course than the docs describe).
    for name in M.COURSES:
        assert (ROOT / "scenes" / f"{name}.xml").read_text() == M.scene_xml(M.course_spec(name))


def test_scene_conventions_and_randomization():
    import mujoco

    for name in M.COURSES:
        for rng in (None, np.random.default_rng(3)):
            spec = M.course_spec(name, rng)
            m = mujoco.MjModel.from_xml_string(M.scene_xml(spec))
            for g in range(m.ngeom):
                # arena.xml's conventions: collidable scene geoms in group 0 with a texture
                # quality in [0, 1]; nothing in the robot's group 2
                assert m.geom_group[g] == 0
                assert 0.0 <= m.geom_user[g, 0] <= 1.0
            head = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "flower_head")
            assert m.geom_margin[head] == 0.0 and m.geom_gap[head] == 0.0  # not sticky
    nominal = M.course_spec("course1")
    rand = [M.course_spec("course1", np.random.default_rng([0, i])) for i in range(20)]
    dx = [r.flower.x_m - nominal.flower.x_m for r in rand]
    dy = [r.flower.y_m - nominal.flower.y_m for r in rand]
    # the flower moves within +-10 cm of the prior, and the prior planners get stays nominal
    assert max(map(abs, dx + dy)) <= 0.10 + 1e-12 and np.std(dx) > 0.03
    assert all(r.flower_prior().pos_m == nominal.flower_prior().pos_m for r in rand)


@pytest.mark.parametrize("course", list(M.COURSES))
def test_scripted_operator_flight_lands_on_the_head(flights, course):
    r = flights[course]
    assert r.success, r.as_dict()
    # Bound 2.5 cm: the feet are 1.33 cm from the CoM, the head radius 4 cm; a CoM within 2.5 cm
    # of the centre keeps all four feet on the head with 1.7 mm to spare (measured: 1.3 / 0.9 cm)
    assert r.landing_error_cm < 2.5
    # at rest ON the head: the CoM at gear height above the head plane (REST_TOL_M 4 mm)
    assert abs(r.rest_height_above_head_mm) < 4.0
    # the paper's flights took 30 s and 15 s; the scripts fly the same courses in 24.5 / 13 s.
    # Bound: within 40 % of the paper's time -- the layout (and so the time) is an assumption
    assert abs(r.time_s - r.course.paper_time_s) < 0.4 * r.course.paper_time_s
    # path: ~1.2 m in the paper (course 1), "comparable" for course 2: within 0.9-1.5 m
    assert 0.9 < r.path_length_m < 1.5
    assert r.collided_with is None and r.min_clearance_mm > 0


@pytest.mark.parametrize("course", list(M.COURSES))
def test_terrain_following_holds_height_above_the_hump(flights, course):
    r = flights[course]
    tf = M.terrain_following(r, "hump")
    assert tf["seconds_over"] > 0.5  # the path does cross the hump
    # |height above the hump surface - setpoint|: a robot holding a WORLD height would be off by the
    # hump's height, 3 / 2 cm at its top. Bounds: the largest deviation under half the hump's
    # height (1.5 / 1 cm; measured 1.00 / 0.68 cm on seed 0, 0.84-1.04 / 0.63-0.68 on seeds 0-2: the
    # transient where the surface rises under the robot faster than the 11 rad/s height loop
    # follows), and its RMS under 0.5 cm (measured 0.33 / 0.39, seed 0; a world-height robot's would be
    # the hump's mean height over the crossing, over 1 cm).
    hump = r.course.humps[0]
    assert tf["height_minus_setpoint_max_cm"] < 0.5 * 100 * hump.height_m
    assert tf["height_minus_setpoint_rms_cm"] < 0.5
    # the estimate is height above the hump, not above the floor: within 1 cm of the truth
    assert tf["estimate_minus_truth_max_cm"] < 1.0
    # and the robot did ride up: its world height rose by most of the hump's height
    assert tf["truth_z_max_cm"] > 100 * (r.course.cruise_height_m + 0.7 * hump.height_m)


def test_the_flower_step_is_followed_from_the_tof(flights):
    # course 2: no operator climb; the ToF sees the 3.5 cm head step, the altitude filter
    # re-anchors (surface_steps), and the robot climbs to hold its height above the head. Bound:
    # within 1 cm of the setpoint from 0.7 s after the step was accepted (the climb settles in
    # ~0.6 s, measured) until the operator's descent; holding a WORLD height instead would leave
    # it 3.5 cm low (the head's height)
    r = flights["course2"]
    f = r.flight
    steps = f.estimates["alt.surface_steps"]
    assert steps[-1] >= 1
    t_step = f.time_s[int(np.argmax(steps > 0))]
    h, names = M.surface_below(r.course, f.pos_m, 10)
    t = f.time_s[::10]
    sp_z = f.sp_pos_m[::10, 2]
    held = np.abs(sp_z - r.course.cruise_height_m) < 1e-3
    over = np.array([n == "flower_head" for n in names]) & held & (t > t_step + 0.7)
    assert over.sum() > 5
    assert np.max(np.abs(h[over] - sp_z[over])) < 0.01


@pytest.mark.parametrize("text, where, what", [
    ("t_s,command,x,y,z,yaw\n0.5,takeoff,,,6,\n1.0,jump\n", ":3:", "command"),
    ("t_s,command,x,y,z,yaw\n0.5,takeoff,,,6,\n0.2,land\n", ":3:", "t_s"),
    ("t_s,command,x,y,z,yaw\n0.5,stick,5,abc,0,0\n", ":2:", "y"),
    ("t_s,command,x,y,z,yaw\n0.5,stick,50,0,0,0\n", ":2:", "x"),
    ("t_s,command,x,y,z,yaw\n0.5,takeoff,,,0,\n", ":2:", "z"),
    ("t_s,cmd,x\n", ":1:", "header"),
    ("# nothing\n", ":1:", "empty"),
    ("t_s,command,x,y,z,yaw\n1,land,1\n", ":2:", "land"),
])
def test_bad_script_lines_give_one_clear_error(text, where, what):
    with pytest.raises(ScriptError) as e:
        parse_script(text, "missions/x.csv")
    msg = str(e.value)
    assert msg.startswith("missions/x.csv" + where) and what in msg and "\n" not in msg


def test_bad_script_on_the_command_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,command,x,y,z,yaw\n0.5,takeoff,,,6,\n2,stick,1,2\n3,fly\n")
    p = subprocess.run([sys.executable, "-m", "hoverfly", "mission", "course1", "--script", str(bad)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{bad}:4:" in lines[0] and "fly" in lines[0]


@pytest.mark.parametrize("rate_hz", [2.0, 50.0])
def test_increments_are_delivered_rate_limited(rate_hz):
    # A 12 cm forward / 3 cm up / 30 deg increment, at 2 Hz and at 50 Hz packets: the commander's
    # setpoint ends exactly that far from where it was (bound 1 mm / 0.5 deg: float32 integration
    # of the rates over the ticks), and no packet's rate exceeds the commander's limits (0.3 m/s,
    # 3 rad/s), so what was sent is what the flight software did.
    text = "t_s,command,x,y,z,yaw\n0.5,takeoff,,,6,\n3.0,move,12,0,3,30\n"
    planner = OperatorPlanner(parse_script(text), rate_hz=rate_hz)
    r = M.fly_mission("course1", planner, seed=0, duration_s=5.5, record=["cmd.operator_rate"])
    f = r.flight
    i0 = int(np.searchsorted(f.time_s, 2.9))
    sp, yaw = f.sp_pos_m, f.sp_yaw_rad
    assert abs((sp[-1, 0] - sp[i0, 0]) - 0.12) < 1e-3 and abs((sp[-1, 2] - sp[i0, 2]) - 0.03) < 1e-3
    assert abs(math.degrees(yaw[-1] - yaw[i0]) - 30.0) < 0.5
    op = f.estimates["cmd.operator_rate"]
    assert np.all(np.abs(op[:, :3]) <= 0.3 + 1e-6) and np.all(np.abs(op[:, 3]) <= 3.0 + 1e-6)
    # at 50 Hz the 12 cm needs the full 0.3 m/s for 0.4 s; at 2 Hz one 0.24 m/s packet does it
    assert abs(np.max(op[:, 0]) - (0.3 if rate_hz == 50.0 else 0.24)) < 1e-6


def test_the_planner_sees_only_the_flight_software_and_its_inputs():
    # A spy planner: every Observation holds exactly the documented fields, its state only the
    # flight software's own fields (OBSERVED_STATE, all real hf_flight_t names), and its ToF
    # samples are the raw hf_input_t samples (the sensor's 1 mm resolution, ~30 Hz).
    state_names = {n for n, _t, _c in firmware.fields("state")}
    assert set(OBSERVED_STATE) <= state_names

    class Spy(OperatorPlanner):
        def update(self, obs):
            seen.append(obs)
            return super().update(obs)

    seen = []
    spy = Spy(parse_script(SCRIPTS["course2"].read_text()), rate_hz=10.0)
    r = M.fly_mission("course2", spy, seed=0, duration_s=4.0)
    assert len(seen) == r.planner_updates and 35 <= len(seen) <= 41
    for obs in seen:
        assert isinstance(obs, Observation) and set(obs.state) == set(OBSERVED_STATE)
        assert obs.lateral_tof == {}
    tof = np.concatenate([o.tof for o in seen])
    assert tof.shape[1] == 3 and 0.8 * 30 * 4 < len(tof) < 1.2 * 30 * 4
    assert np.allclose(tof[:, 1] * 1000, np.round(tof[:, 1] * 1000), atol=1e-3)


def test_batch_reports_rates_and_causes():
    s = M.fly_batch("course2", lambda: OperatorPlanner.from_file(SCRIPTS["course2"]), runs=2, seed=5)
    assert s["runs"] == 2 and 0.0 <= s["success_rate"] <= 1.0
    assert sum(s["failures"].values()) == sum(1 for r in s["results"] if not r["success"])
    # randomized: the two runs fly different flowers
    assert s["results"][0]["flower_pos_m"] != s["results"][1]["flower_pos_m"]


def test_mission_cli_runs_json():
    p = subprocess.run([sys.executable, "-m", "hoverfly", "mission", "course2", "--planner", "operator",
                        "--script", str(SCRIPTS["course2"]), "--runs", "2", "--seed", "1", "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for k in ("success_rate", "landing_error_rms_cm", "runs", "failures"):
        assert k in d
    assert d["runs"] == 2 and len(d["results"]) == 2


def test_teleop_key_feed_without_a_tty(tmp_path):
    keys = tmp_path / "keys.txt"
    keys.write_text("# take off, five presses forward (2 cm each), land, quit\n"
                    "0.5 t\n3.0 w\n3.2 w\n3.4 up\n3.6 w\n3.8 w\n7.0 l\n9.0 esc\n")
    p = subprocess.run([sys.executable, "-m", "hoverfly", "teleop", "course1", "--keys", str(keys),
                        "--seconds", "12", "--json"], capture_output=True, text=True, cwd=ROOT,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["keys"] == 7  # the Esc comes after the landing finished the flight
    # five 2 cm increments: the robot came down ~10 cm forward of the pad (the landing error is
    # measured to the flower 1 m ahead): 100 - 10 cm, +-5 cm -- the take-off itself carries the
    # robot ~3 cm forward before lateral feedback engages (2.7 cm in the operator flights'
    # Fig. 9D plots) plus the estimate's drift; without the keys it would be ~97 cm
    assert abs(d["landing_error_cm"] - 90.0) < 5.0
    assert d["touched_down"] and d["failure"] == "missed_head"


def test_teleop_needs_a_terminal_or_keys():
    p = subprocess.run([sys.executable, "-m", "hoverfly", "teleop", "course1"], capture_output=True,
                       text=True, cwd=ROOT, stdin=subprocess.DEVNULL)
    assert p.returncode != 0 and "--keys" in p.stderr
