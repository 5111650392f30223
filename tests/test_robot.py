"""The robot description (robots/hsiao2026.toml), its loader and the scene it goes into."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from hoverfly import robot as robot_mod
from hoverfly.robot import RobotError, available_robots, load_robot

ROOT = Path(__file__).resolve().parents[1]
TOML = ROOT / "robots" / "hsiao2026.toml"
G = 9.80665
CONFIGS = ("with_mcu", "without_mcu")


@pytest.fixture(scope="module", params=CONFIGS)
def robot(request):
    return load_robot("hsiao2026", config=request.param)


# ---------------------------------------------------------------------------------------------
# mass properties
# ---------------------------------------------------------------------------------------------
def test_available_and_default():
    assert "hsiao2026" in available_robots()
    r = load_robot()
    assert r.name == "hsiao2026" and r.config == "without_mcu"
    assert set(r.configs) == set(CONFIGS)


def test_masses_match_the_paper():
    w = load_robot(config="with_mcu")
    wo = load_robot(config="without_mcu")
    # paper: 1.05 g + 244 mg = 1.294 g ("1.29 g"); without the 53.6 mg MCU board, "about 1.24 g"
    assert abs(w.mass_kg - 1.29e-3) <= 0.005e-3
    assert w.mass_kg == pytest.approx(1.294e-3, abs=1e-9)
    assert abs(wo.mass_kg - 1.24e-3) <= 0.01e-3
    assert w.mass_kg - wo.mass_kg == pytest.approx(53.6e-6, abs=1e-9)
    # each group closes to the paper's total (the remainder parts)
    for g, total in (("airframe", 1.05e-3), ("flight_package", 0.244e-3)):
        assert sum(c.mass_kg for c in w.components if c.group == g) == pytest.approx(total, abs=1e-12)


def test_inertia_is_derived_positive_definite_and_plausible(robot):
    J = robot.inertia_kgm2
    assert J.shape == (3, 3)
    assert np.allclose(J, J.T, rtol=0, atol=1e-20)
    w = np.linalg.eigvalsh(J)
    assert np.all(w > 0)
    # the triangle inequality of a physical body
    assert w[0] + w[1] >= w[2] and w[0] + w[2] >= w[1] and w[1] + w[2] >= w[0]
    # ARCHITECTURE: ~1e-8..2e-7 kg m^2 for a ~4 cm, 1.3 g robot
    assert np.all(w >= 1e-8) and np.all(w <= 2e-7), w
    d = robot.inertia_diag_kgm2
    assert np.all((d >= 1e-8) & (d <= 2e-7))
    assert d[2] > d[0] and d[2] > d[1]  # flat robot: yaw inertia the largest
    # body axes near-principal: off-diagonal terms small and reported
    assert robot.inertia_offdiag_ratio < 0.02
    assert robot.principal_axis_tilt_deg < 2.0
    # recomputed from the components (about the body origin, no parallel-axis shift left)
    Jc = np.zeros((3, 3))
    for c in robot.components:
        p = c.pos_m
        Jc += c.inertia_own() + c.mass_kg * (p @ p * np.eye(3) - np.outer(p, p))
    assert np.allclose(Jc, J, rtol=1e-12, atol=0)


def test_com_is_the_body_origin(robot):
    m = sum(c.mass_kg for c in robot.components)
    assert m == pytest.approx(robot.mass_kg, rel=1e-12)
    com = sum(c.mass_kg * c.pos_m for c in robot.components) / m
    assert np.allclose(com, 0.0, atol=1e-12)
    # the IMU sits above the CoM near the geometric centre (paper), ToF and flow below it
    imu, tof, flow = (robot.sensor_pos_m(s) for s in ("imu", "tof", "flow"))
    assert imu[2] > 0 and np.hypot(imu[0], imu[1]) < 2e-3
    assert tof[2] < 0 and flow[2] < 0
    # the ToF sees at least its minimum range with the robot on the ground
    assert robot.gear_height_m + tof[2] >= robot.data["sensors"]["tof"]["min_m"]


def test_mcu_board_only_in_with_mcu():
    names_w = {c.name for c in load_robot(config="with_mcu").components}
    names_wo = {c.name for c in load_robot(config="without_mcu").components}
    assert names_w - names_wo == {"mcu_board"}


# ---------------------------------------------------------------------------------------------
# plant parameters: exactly hfsim_params_t
# ---------------------------------------------------------------------------------------------
def _header_fields():
    """(name, number of doubles) of hfsim_params_t, parsed from sim/include/hfsim/sim.h."""
    text = (ROOT / "sim" / "include" / "hfsim" / "sim.h").read_text()
    body = re.search(r"typedef struct \{(.*?)\}\s*hfsim_params_t;", text, re.S).group(1)
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    consts = {k: int(v) for k, v in re.findall(r"#define\s+(HFSIM_\w+)\s+(\d+)", text)}
    out = []
    for decl in body.split(";"):
        decl = decl.strip()
        if not decl:
            continue
        m = re.fullmatch(r"double\s+(.+)", decl, re.S)
        assert m, f"unexpected declaration in hfsim_params_t: {decl!r}"
        for var in m.group(1).split(","):
            var = var.strip()
            name = re.match(r"(\w+)", var).group(1)
            count = 1
            for dim in re.findall(r"\[(\w+)\]", var):
                count *= consts[dim] if dim in consts else int(dim)
            out.append((name, count))
    return out


def _binding_fields():
    try:
        import hoverfly._sim as sim  # noqa: F401
    except ImportError:
        return None
    for attr in ("param_fields", "params_fields", "fields", "PARAM_FIELDS"):
        f = getattr(sim, attr, None)
        if f is None:
            continue
        try:
            table = f() if callable(f) else f
        except TypeError:
            continue
        names = [t[0] if isinstance(t, (tuple, list)) else t for t in table]
        if names and all(isinstance(n, str) for n in names):
            return names
    return None


def test_plant_params_are_exactly_the_c_struct(robot):
    fields = _header_fields()
    assert len(fields) > 50
    assert tuple(fields) == robot_mod.PLANT_PARAM_FIELDS
    pp = robot.plant_params()
    assert list(pp) == [n for n, _ in fields]
    for name, count in fields:
        v = pp[name]
        if count == 1:
            assert isinstance(v, float) and math.isfinite(v), name
        else:
            assert isinstance(v, list) and len(v) == count and all(math.isfinite(x) for x in v), name
    bound = _binding_fields()
    if bound is not None:
        assert set(pp) == set(bound)


def test_plant_params_values(robot):
    pp = robot.plant_params()
    assert pp["mass_kg"] == robot.mass_kg
    assert pp["inertia_kgm2"] == pytest.approx(list(robot.inertia_diag_kgm2))
    pos = np.array(pp["module_pos_m"]).reshape(4, 3)
    ax = np.array(pp["module_axis"]).reshape(4, 3)
    assert np.allclose(np.linalg.norm(ax, axis=1), 1.0)
    assert np.all(ax[:, 2] > 0.9)
    assert np.all(pos[:, 2] > 0)  # lift centres above the CoM
    # module order front-left, rear-left, rear-right, front-right (the flight software's)
    assert np.all(np.sign(pos[:, 0]) == [1, -1, -1, 1]) and np.all(np.sign(pos[:, 1]) == [1, 1, -1, -1])
    # true tables = nominal x (1 + mismatch)
    tv, tn = robot.nominal_lift_table()
    mm = robot.data["modules"]["lift_mismatch_frac"]
    true_n = np.array(pp["lift_table_n"]).reshape(4, 8)
    assert np.allclose(true_n, np.outer(1 + mm, tn))
    assert np.allclose(np.array(pp["lift_table_v"]).reshape(4, 8), tv)
    assert np.any(np.abs(mm) > 0)
    # counter-force b/m from RoboFly's 2e-4 N s/m per 111 mg, scaled
    assert 0.3 < pp["drag_n_s_per_m"] / pp["mass_kg"] < 3.0
    assert pp["gear_height_m"] == pytest.approx(robot.gear_height_m)
    assert pp["imu_out_hz"] == 480.0 and pp["tick_hz"] == 480.0 and pp["flap_hz"] == 330.0
    assert pp["tof_rays"] <= 64 and pp["tof_min_m"] < pp["tof_max_m"]


def test_tether_differs_by_configuration():
    w = load_robot(config="with_mcu").plant_params()
    wo = load_robot(config="without_mcu").plant_params()
    assert wo["tether_weight_n"] > w["tether_weight_n"] > 0  # four more sensor wires offboard
    assert w["tether_weight_n"] < 0.01 * 1.294e-3 * G


# ---------------------------------------------------------------------------------------------
# the flight software's view
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stack", ["hoverfly", "paper"])
def test_firmware_overrides_accepted_by_make_params(robot, stack):
    firmware = pytest.importorskip("hoverfly.firmware")
    ov = robot.firmware_overrides(stack)
    params = firmware.make_params(stack, ov)  # raises on an unknown key or a wrong length
    for k, v in ov.items():
        got = params[k]
        assert np.allclose(got, v, rtol=1e-6, atol=1e-12), k  # float32 round trip
    assert params["position.mass_kg"] == pytest.approx(robot.mass_kg, rel=1e-6)
    assert params["attitude_control.inertia_kgm2"] == pytest.approx(list(robot.inertia_diag_kgm2), rel=1e-6)
    assert params["flow.lever_m"] == pytest.approx(list(robot.sensor_pos_m("flow")), rel=1e-6)
    # nominal tables: no mismatch in the calibration
    tn = np.array(params["cal.lift_table_n"]).reshape(4, 8)
    assert np.allclose(tn, tn[0], rtol=1e-6)
    defaults = firmware.default_params(stack)
    if stack == "paper":  # the paper stack's switched-off models stay off
        assert params["lateral.drag_per_s"] == defaults["lateral.drag_per_s"] == 0.0
        assert params["flow.latency_s"] == defaults["flow.latency_s"]
        assert params["flow.max_rate_rads"] == defaults["flow.max_rate_rads"]
    else:
        assert params["lateral.drag_per_s"] == pytest.approx(robot.plant_params()["drag_n_s_per_m"] / robot.mass_kg, rel=1e-6)
    # the calibration blob accepts it (range and monotonicity checks in C)
    cal = {k[4:]: params[k] for k in params if k.startswith("cal.")}
    blob = firmware.calibration_pack(cal)
    assert firmware.calibration_unpack(blob)["lift_table_n"] == pytest.approx(params["cal.lift_table_n"])


def test_hoverfly_stack_settings_reach_only_the_hoverfly_stack(robot):
    """The description's hoverfly_* gains and [estimator] keys are the hoverfly stack's alone:
    its overrides carry exactly the description's values, the paper stack's parameters stay the C
    defaults (the Improvement ratio compares against the paper's own configuration)."""
    firmware = pytest.importorskip("hoverfly.firmware")
    d = robot.data
    keys = {"position.kp_xy": d["controller"]["hoverfly_kp_xy"], "position.kd_xy": d["controller"]["hoverfly_kd_xy"],
            "position.ki_xy": d["controller"]["hoverfly_ki_xy"], "position.kp_z": d["controller"]["hoverfly_kp_z"],
            "position.kd_z": d["controller"]["hoverfly_kd_z"],
            "commander.land_detect_speed_ms": d["controller"]["hoverfly_land_detect_speed_ms"],
            "lateral.accel_noise_ms2": d["estimator"]["lateral_accel_noise_ms2"],
            "lateral.bias_noise_ms2": d["estimator"]["lateral_bias_noise_ms2"],
            "lateral.gate_sigma": d["estimator"]["lateral_gate_sigma"]}
    hov, pap = robot.firmware_overrides("hoverfly"), robot.firmware_overrides("paper")
    paper_params = firmware.make_params("paper", pap)
    paper_defaults = firmware.default_params("paper")
    for k, v in keys.items():
        assert hov[k] == v, k
        assert k not in pap and paper_params[k] == paper_defaults[k], k
        assert f"firmware.{k}" in robot.sources() and robot.sources()[f"firmware.{k}"].startswith("assumption:"), k


def test_allocation_from_the_layout(robot):
    ov = robot.firmware_overrides("hoverfly")
    x, y, k = (np.array(ov[f"allocate.{n}"]) for n in ("module_x_m", "module_y_m", "yaw_arm_m"))
    M = np.vstack([np.ones(4), y, -x, k])
    assert abs(np.linalg.det(M)) > 0
    assert np.all(np.sign(k) == [1, -1, 1, -1])  # alternate tilts: differential lift gives yaw
    assert np.all(np.abs(k) > 1e-3)
    # the hover solution of the flight software's allocation equals the description's
    fz = np.linalg.solve(M, [robot.mass_kg * G, 0, 0, 0])
    assert np.allclose(fz, robot.derived["hover_fz_n"])
    # the plant's wrench from those lifts (along the tilted axes, about the CoM) is pure thrust
    pp = robot.plant_params()
    pos = np.array(pp["module_pos_m"]).reshape(4, 3)
    ax = np.array(pp["module_axis"]).reshape(4, 3)
    L = fz / ax[:, 2]
    F = (L[:, None] * ax).sum(0)
    tau = np.cross(pos, L[:, None] * ax).sum(0)
    assert F[2] == pytest.approx(robot.mass_kg * G, rel=1e-12)
    assert np.allclose(tau, 0, atol=1e-12)


def test_hover_trim_inside_the_table():
    for cfg in CONFIGS:
        r = load_robot(config=cfg)
        tv, tn = r.nominal_lift_table()
        w4 = r.mass_kg * G / 4
        a = np.interp(w4, tn, tv)
        assert tv[0] < a < tv[-1]
        amps = r.hover_amplitude_v
        assert np.all((amps > tv[0]) & (amps < tv[-1]))
        assert np.all(r.hover_lift_n < tn[-1])
    w = load_robot(config="with_mcu")
    assert w.lift_to_weight == pytest.approx(1.9, abs=0.1)  # paper: 1.9 with the package
    assert 4 * w.data["modules"]["max_lift_n"] / G == pytest.approx(2.4e-3, rel=1e-3)  # 600 mg each


# ---------------------------------------------------------------------------------------------
# the scene
# ---------------------------------------------------------------------------------------------
def test_arena_alone_compiles():
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(ROOT / "scenes" / "arena.xml"))
    assert m.nuser_geom == 1
    floor = m.geom("floor")
    assert m.geom_user[floor.id][0] == 1.0
    assert m.geom_contype[floor.id] and m.geom_conaffinity[floor.id]
    lo = m.geom_size[floor.id][:2]
    assert np.allclose(lo, [1.5, 1.5])  # 3 m x 3 m
    assert m.site("mocap_volume").id >= 0  # a site: rays do not hit it


@pytest.mark.parametrize("dt", [0.0005, 1 / 1920, 0.002, 1 / 480])
def test_mjcf_compiles_and_rests_at_gear_height(robot, dt):
    mujoco = pytest.importorskip("mujoco")
    from hoverfly.scene import ROBOT_GEOM_GROUP

    m = mujoco.MjModel.from_xml_string(robot.mjcf())
    m.opt.timestep = dt  # the plant sets its own: the scene's must not matter
    b = m.body("robot")
    assert m.body_mass[b.id] == pytest.approx(robot.mass_kg)
    assert np.allclose(m.body_inertia[b.id], robot.inertia_diag_kgm2)
    assert np.allclose(m.body_ipos[b.id], 0.0)
    assert m.body_jntnum[b.id] == 1 and m.jnt_type[m.body_jntadr[b.id]] == mujoco.mjtJoint.mjJNT_FREE
    robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b.id]
    other = [g for g in range(m.ngeom) if m.geom_bodyid[g] != b.id]
    assert all(m.geom_group[g] == ROBOT_GEOM_GROUP for g in robot_geoms)
    assert all(m.geom_group[g] != ROBOT_GEOM_GROUP for g in other)
    collide = [g for g in robot_geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert len(collide) == 4 and all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE for g in collide)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.qpos[2] == pytest.approx(robot.gear_height_m, abs=1e-9)
    for _ in range(int(0.5 / dt)):
        mujoco.mj_step(m, d)
    assert abs(d.qpos[2] - robot.gear_height_m) < 1e-3
    assert abs(d.qpos[2] - robot.gear_height_m) < 1e-4  # stiff feet: well inside the 1 mm
    assert np.linalg.norm(d.qvel) < 1e-3
    assert d.ncon == 4
    # a downward ray from the ToF, robot group masked out, sees the floor at the ToF's height
    site = m.site("tof").id
    groups = np.array([1 if g != ROBOT_GEOM_GROUP else 0 for g in range(6)], dtype=np.uint8)
    gid = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(m, d, d.site_xpos[site], np.array([0, 0, -1.0]), groups, 1, -1, gid)
    assert gid[0] == m.geom("floor").id
    assert dist == pytest.approx(robot.gear_height_m + robot.sensor_pos_m("tof")[2], abs=2e-4)


# ---------------------------------------------------------------------------------------------
# sources and description
# ---------------------------------------------------------------------------------------------
def test_every_number_has_a_source(robot):
    src = robot.sources()
    prefixes = robot_mod.SOURCE_PREFIXES
    assert all(s.startswith(prefixes) for s in src.values())
    for name, _ in robot_mod.PLANT_PARAM_FIELDS:
        assert f"plant.{name}" in src
    for k in robot.firmware_overrides("hoverfly"):
        assert f"firmware.{k}" in src
    assert src["sensors.imu.gyro_noise_density"].startswith("datasheet:")
    assert src["modules.flap_hz"].startswith("paper:")
    table = robot.describe()
    assert "plant.inertia_kgm2" in table and "sensors.tof.fov_rad" in table
    assert robot.describe(fmt="text").count("\n") > 100


def test_package_does_not_read_shared():
    for f in ("robot.py", "scene.py"):
        text = (ROOT / "python" / "hoverfly" / f).read_text()
        assert "shared/" not in text and "../shared" not in text


# ---------------------------------------------------------------------------------------------
# errors: one clear message naming the file and the dotted field
# ---------------------------------------------------------------------------------------------
def _variant(tmp_path, edit):
    text = TOML.read_text()
    new = edit(text)
    assert new != text, "the edit did not change the file"
    p = tmp_path / "variant.toml"
    p.write_text(new)
    return p


def _expect(path, field, *words):
    with pytest.raises(RobotError) as ei:
        load_robot(path, config="with_mcu")
    msg = str(ei.value)
    assert isinstance(ei.value, ValueError)
    assert msg.startswith(f"{path}: {field}: "), msg
    assert ei.value.field == field
    assert msg.count(str(path)) == 1 and "\n" not in msg
    for w in words:
        assert w in msg, msg
    return msg


def _drop_line(key_prefix):
    def edit(text):
        lines = text.splitlines(keepends=True)
        hits = [i for i, ln in enumerate(lines) if ln.startswith(key_prefix)]
        assert len(hits) == 1, (key_prefix, hits)
        del lines[hits[0]]
        return "".join(lines)

    return edit


def test_error_missing_source(tmp_path):
    p = _variant(tmp_path, _drop_line("gyro_noise_density_source ="))
    msg = _expect(p, "sensors.imu.gyro_noise_density", "missing _source")
    assert msg == f"{p}: sensors.imu.gyro_noise_density: missing _source" + msg.split("missing _source", 1)[1]


def test_error_missing_field(tmp_path):
    p = _variant(tmp_path, _drop_line("gyro_noise_density ="))
    _expect(p, "sensors.imu.gyro_noise_density", "missing")


def test_error_wrong_type(tmp_path):
    p = _variant(tmp_path, lambda t: t.replace("hz = 30.0\n", 'hz = "fast"\n', 1))
    _expect(p, "sensors.tof.hz", "expected a number", "'fast'")


def test_error_wrong_shape(tmp_path):
    p = _variant(tmp_path, lambda t: re.sub(r"(?m)^acc_bias_ms2 = \[[^\]]*\]", "acc_bias_ms2 = [0.08, -0.05]", t, count=1))
    _expect(p, "sensors.imu.acc_bias_ms2", "3 numbers", "got 2")


def test_error_out_of_range(tmp_path):
    p = _variant(tmp_path, lambda t: t.replace("dropout_prob = 0.02", "dropout_prob = 1.5"))
    _expect(p, "sensors.tof.dropout_prob", "out of range")


def test_error_unknown_key(tmp_path):
    p = _variant(tmp_path, lambda t: t.replace(
        "vibration_gain = 1.0\n", "vibration_gain = 1.0\nvibration_gian = 2.0\n", 1))
    _expect(p, "sensors.imu.vibration_gian", "unknown key", "did you mean", "'vibration_gain'")


def test_error_unknown_section(tmp_path):
    p = _variant(tmp_path, lambda t: t + '\n[sensorz]\nx = "y"\n')
    _expect(p, "sensorz", "unknown key", "'sensors'")


def test_error_bad_source_prefix(tmp_path):
    p = _variant(tmp_path, lambda t: t.replace('flap_hz_source = "paper:', 'flap_hz_source = "guess:', 1))
    _expect(p, "modules.flap_hz_source", "must start with one of", "paper:")


def test_error_in_an_array_of_tables_names_the_item(tmp_path):
    p = _variant(tmp_path, lambda t: t.replace('mass_kg = 13e-6\n', 'mass_kg = -13e-6\n', 1))
    _expect(p, "components.tof_chip.mass_kg", "out of range")


def test_error_mass_budget(tmp_path):
    # the airframe remainder cannot go negative: the paper's 1.05 g is the budget
    p = _variant(tmp_path, lambda t: t.replace("mass_kg = 150e-6\n", "mass_kg = 300e-6\n", 1))
    _expect(p, "components.wiring.mass_kg", "remainder", "exceed")


def test_error_unknown_config_and_robot():
    with pytest.raises(RobotError) as ei:
        load_robot("hsiao2026", config="with_mc")
    assert str(ei.value).startswith("robots/hsiao2026.toml: configs: ") and "'with_mcu'" in str(ei.value)
    with pytest.raises(RobotError) as ei:
        load_robot("hsiao2025")
    assert "did you mean 'hsiao2026'" in str(ei.value)


def test_error_bad_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = \n")
    with pytest.raises(RobotError) as ei:
        load_robot(p)
    assert str(ei.value).startswith(f"{p}: not valid TOML")
