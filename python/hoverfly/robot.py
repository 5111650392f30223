"""Robot descriptions: load, validate and derive (robots/*.toml).

A description lists what the robot is made of (components: boxes and point masses with mass,
position and size in a *layout frame*), how its flapping-wing modules are mounted, its sensors and
its tether, and the calibration the flight software starts with. Every number in it carries a
sibling ``<key>_source`` string that says where it comes from (``paper:``, ``datasheet:``,
``measurement:``, ``derived:``, ``peer:`` or ``assumption:`` with the reasoning).

The loader derives the rest (nothing derived is typed into the file):

- mass, centre of mass and the inertia tensor about the CoM (box inertia + parallel axis);
- the **body frame**: the layout axes moved to the CoM (FLU, the flight software's frame; the
  body origin = CoM is the altitude reference point). The off-diagonal inertia terms are dropped
  (the plant integrates principal inertia in body axes); their size and the tilt of the true
  principal axes are reported (``inertia_offdiag_ratio``, ``principal_axis_tilt_deg``) and a
  layout whose off-diagonal terms exceed 5 % of the smallest moment is refused;
- every position relative to the CoM: module lift centres, sensors, motion-capture markers, gear;
- the landing-gear height (CoM above the lowest gear point), the counter-force damping, the true
  lift tables (nominal x (1 + mismatch)), and the flight software's view of all of it.

    from hoverfly.robot import load_robot
    robot = load_robot("hsiao2026", config="with_mcu")
    robot.mass_kg, robot.inertia_kgm2, robot.plant_params(), robot.firmware_overrides("hoverfly")

Errors in a description raise one :class:`RobotError` naming the file and the dotted field,
e.g. ``robots/hsiao2026.toml: sensors.imu.gyro_noise_density: missing _source``.
"""

from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python < 3.11
    import tomli as _toml  # type: ignore[no-redef]

__all__ = [
    "RobotError",
    "Robot",
    "Component",
    "load_robot",
    "available_robots",
    "robots_dir",
    "repo_root",
    "SOURCE_PREFIXES",
    "PLANT_PARAM_FIELDS",
]

G0 = 9.80665  # standard gravity, m/s^2 (what "mg of lift" means)

SOURCE_PREFIXES = ("paper:", "datasheet:", "measurement:", "derived:", "peer:", "assumption:",
                   "calibrated:")
# "calibrated:" marks an assumption fitted to one of the paper's figures (which experiment, which
# figure, the prior value and the values tried; docs/experiments.md, "Calibration").

# The fields of hfsim_params_t (sim/include/hfsim/sim.h), in declaration order, with their number
# of doubles. tests/test_robot.py checks this against the header (and hoverfly._sim when built).
PLANT_PARAM_FIELDS: Tuple[Tuple[str, int], ...] = (
    ("mass_kg", 1), ("inertia_kgm2", 3), ("module_pos_m", 12), ("module_axis", 12),
    ("lift_table_v", 32), ("lift_table_n", 32), ("dea_tau_s", 1), ("flap_hz", 1),
    ("drag_n_s_per_m", 1), ("rot_damping_nms", 3), ("ripple_lift_frac", 1),
    ("ripple_drag_frac", 1), ("ge_radius_m", 1), ("ge_max_gain", 1), ("tether_anchor_m", 3),
    ("tether_k_n_per_m", 1), ("tether_c_n_s_per_m", 1), ("tether_weight_n", 1),
    ("gear_height_m", 1),
    ("imu_pos_m", 3), ("imu_internal_hz", 1), ("imu_lpf_hz", 1), ("imu_out_hz", 1),
    ("gyro_noise_density", 1), ("acc_noise_density", 1), ("gyro_bias_rads", 3),
    ("gyro_bias_flap_rads", 3), ("gyro_bias_walk", 1), ("acc_bias_ms2", 3),
    ("gyro_scale_err", 3), ("acc_scale_err", 3), ("gyro_range_rads", 1), ("acc_range_ms2", 1),
    ("vibration_gain", 1), ("imu_lsb_gyro_rads", 1), ("imu_lsb_acc_ms2", 1),
    ("tof_pos_m", 3), ("tof_fov_rad", 1), ("tof_rays", 1), ("tof_hz", 1),
    ("tof_integration_s", 1), ("tof_noise_m", 1), ("tof_noise_per_m", 1),
    ("tof_dropout_prob", 1), ("tof_min_m", 1), ("tof_max_m", 1), ("tof_bin_m", 1),
    ("flow_pos_m", 3), ("flow_fps", 1), ("flow_latency_s", 1), ("flow_rad_per_count", 1),
    ("flow_max_rate_rads", 1), ("flow_saturation", 1), ("flow_min_height_m", 1),
    ("flow_noise_rads", 1), ("flow_squal_nominal", 1),
    ("mocap_hz", 1), ("mocap_pos_noise_m", 1), ("mocap_att_noise_rad", 1),
    ("mocap_latency_s", 1),
    ("mode", 1), ("physics_hz_fast", 1), ("physics_hz_reference", 1), ("tick_hz", 1),
    ("imu_noise_at_output", 1), ("imu_rot_rpy_rad", 3), ("flow_sign_x", 1), ("flow_sign_y", 1),
    ("flow_swap_xy", 1), ("tof_offset_m", 1),
    ("lift_noise_frac", 1), ("lift_noise_tau_s", 1), ("gust_force_n", 1), ("gust_tau_s", 1),
)

N_MODULES = 4
N_TABLE = 8


class RobotError(ValueError):
    """A robot description that is missing a field, has one of the wrong type, shape or range,
    an unsourced number, or an unknown key. ``file`` and ``field`` name where."""

    def __init__(self, file: str, fld: str, message: str):
        self.file = file
        self.field = fld
        self.message = message
        super().__init__(f"{file}: {fld}: {message}" if fld else f"{file}: {message}")


# ---------------------------------------------------------------------------------------------
# Locations
# ---------------------------------------------------------------------------------------------
def repo_root() -> Path:
    """The repository root: python/hoverfly/robot.py -> ../../ (robots/ and scenes/ live there).
    ``HOVERFLY_ROOT`` overrides it (for an installed package used outside the checkout)."""
    env = os.environ.get("HOVERFLY_ROOT")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2]


def robots_dir() -> Path:
    return repo_root() / "robots"


def available_robots() -> List[str]:
    """Names of the robot descriptions in robots/ (file stems)."""
    d = robots_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(repo_root().resolve()))
    except ValueError:
        return str(path)


# ---------------------------------------------------------------------------------------------
# Schema: what a description may contain
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Num:
    """A number or a fixed-shape array of numbers; needs a sibling _source string."""

    unit: str = ""
    shape: Tuple[int, ...] = ()
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False  # lo is exclusive
    integer: bool = False
    required: bool = True
    words: Tuple[str, ...] = ()  # strings allowed in place of the number (e.g. "remainder")
    doc: str = ""


@dataclass(frozen=True)
class Str:
    required: bool = True
    choices: Tuple[str, ...] = ()
    is_list: bool = False
    doc: str = ""


@dataclass(frozen=True)
class Table:
    fields: Mapping[str, Any]
    required: bool = True


@dataclass(frozen=True)
class TableList:
    """An array of tables ([[name]]); items are identified by their 'name' key in messages."""

    item: Mapping[str, Any]
    required: bool = True


@dataclass(frozen=True)
class TableMap:
    """A table whose keys are free names (configs.<name>), each a table of `item`."""

    item: Mapping[str, Any]
    required: bool = True


def _optional(fields: Mapping[str, Any]) -> Dict[str, Any]:
    out = {}
    for k, v in fields.items():
        if isinstance(v, Num):
            out[k] = Num(v.unit, v.shape, v.lo, v.hi, v.lo_open, v.integer, False, v.words, v.doc)
        elif isinstance(v, Str):
            out[k] = Str(False, v.choices, v.is_list, v.doc)
        else:
            out[k] = v
    return out


_POS = dict(lo=0.0, lo_open=True)

_PART = {
    "name": Str(doc="part name; the module's name is appended (dea -> dea_fl)"),
    "shape": Str(choices=("box", "point")),
    "mass_kg": Num("kg", **_POS),
    "pos_m": Num("m", (3,), doc="[radial (outward), tangential, z] from the module axis; z in the layout frame"),
    "size_m": Num("m", (3,), lo=0.0, required=False, doc="box full extents in the module frame (x radial)"),
}

_COMPONENT = {
    "name": Str(),
    "group": Str(doc="a key of [groups]"),
    "shape": Str(choices=("box", "point")),
    "mass_kg": Num("kg", words=("remainder",), **_POS),
    "pos_m": Num("m", (3,), doc="centre, layout frame"),
    "size_m": Num("m", (3,), lo=0.0, required=False, doc="box full extents, layout axes"),
    "yaw_deg": Num("deg", lo=-180.0, hi=180.0, required=False),
}

_TETHER = {
    "anchor_m": Num("m", (3,), doc="world frame, above the take-off point"),
    "wires": Num("", lo=0.0, integer=True),
    "wire_linear_density_kg_per_m": Num("kg/m", lo=0.0),
    "supported_length_m": Num("m", **_POS),
    "damping_n_s_per_m": Num("N s/m", lo=0.0),
}

SCHEMA: Dict[str, Any] = {
    "schema": Str(choices=("hoverfly-robot/1",)),
    "name": Str(),
    "title": Str(),
    "reference": Str(required=False),
    "layout_frame": Str(doc="what the layout frame's origin and axes are"),
    "configs": TableMap(
        {
            "description": Str(),
            "exclude": Str(is_list=True, required=False, doc="component names left out"),
            "paper_mass_kg": Num("kg", **_POS),
            "paper_mass_tol_kg": Num("kg", **_POS),
            "tether": Table(_optional(_TETHER), required=False),
        }
    ),
    "groups": TableMap({"mass_kg": Num("kg", **_POS), "description": Str(required=False)}),
    "modules": Table(
        {
            "names": Str(is_list=True),
            "xy_m": Num("m", (N_MODULES, 2), doc="module axis (= lift centre) x, y, layout frame"),
            "lift_centre_z_m": Num("m", doc="height of the stroke-averaged lift centre, layout frame"),
            "stroke_tilt_deg": Num("deg", (N_MODULES,), lo=-30.0, hi=30.0),
            "flap_hz": Num("Hz", **_POS),
            "max_lift_n": Num("N", **_POS),
            "lift_table_v": Num("V", (N_TABLE,), lo=0.0),
            "lift_table_n": Num("N", (N_TABLE,), lo=0.0),
            "lift_mismatch_frac": Num("1", (N_MODULES,), lo=-0.3, hi=0.3),
            "dea_tau_s": Num("s", lo=0.0, hi=0.1),
            "lift_noise_frac": Num("1", lo=0.0, hi=0.3,
                                   doc="TRUE stationary SD of each module's fractional lift fluctuation "
                                       "(first-order Gauss-Markov, independent per module)"),
            "lift_noise_tau_s": Num("s", lo=0.0, hi=10.0, doc="its correlation time"),
            "ripple_lift_frac": Num("1", lo=0.0, hi=2.0),
            "ripple_drag_frac": Num("1", lo=0.0, hi=3.0),
            "wing_length_m": Num("m", **_POS),
            "wing_root_offset_m": Num("m", lo=0.0),
            "wing_r2_frac": Num("1", lo=0.0, hi=1.0, lo_open=True),
            "parts": TableList(_PART),
        }
    ),
    "components": TableList(_COMPONENT),
    "aero": Table(
        {
            "counter_force_ref_b_n_s_per_m": Num("N s/m", **_POS),
            "counter_force_ref_mass_kg": Num("kg", **_POS),
            "counter_force_ref_flap_hz": Num("Hz", **_POS),
            "counter_force_ref_wing_length_m": Num("m", **_POS),
            "ge_max_gain": Num("1", lo=1.0),
            "gust_force_n": Num("N", lo=0.0, doc="TRUE stationary SD of a horizontal force disturbance on "
                                                 "the CoM per world axis while flying (Gauss-Markov)"),
            "gust_tau_s": Num("s", lo=0.0, hi=10.0, doc="its correlation time"),
        }
    ),
    "tether": Table(_TETHER),
    "gear": Table(
        {
            "leg_part": Str(doc="the module part whose lower end carries a contact sphere"),
            "foot_radius_m": Num("m", **_POS),
            "friction": Num("1", lo=0.0),
        }
    ),
    "sensors": Table(
        {
            "imu": Table(
                {
                    "part_number": Str(),
                    "component": Str(),
                    "offset_m": Num("m", (3,), doc="sensing point from the component centre"),
                    "internal_hz": Num("Hz", **_POS),
                    "lpf_hz": Num("Hz", **_POS),
                    "out_hz": Num("Hz", **_POS),
                    "gyro_noise_density": Num("rad/s/sqrt(Hz)", lo=0.0),
                    "acc_noise_density": Num("m/s^2/sqrt(Hz)", lo=0.0),
                    "gyro_bias_rads": Num("rad/s", (3,)),
                    "gyro_bias_flap_rads": Num("rad/s", (3,)),
                    "gyro_bias_walk": Num("rad/s/sqrt(s)", lo=0.0),
                    "acc_bias_ms2": Num("m/s^2", (3,)),
                    "gyro_scale_err": Num("1", (3,), lo=-0.2, hi=0.2),
                    "acc_scale_err": Num("1", (3,), lo=-0.2, hi=0.2),
                    "gyro_range_rads": Num("rad/s", **_POS),
                    "acc_range_ms2": Num("m/s^2", **_POS),
                    "vibration_gain": Num("1", lo=0.0),
                    "lsb_gyro_rads": Num("rad/s", lo=0.0),
                    "lsb_acc_ms2": Num("m/s^2", lo=0.0),
                    "rot_rpy_rad": Num("rad", (3,), lo=-0.2, hi=0.2,
                                       doc="TRUE mounting rotation of the IMU board relative to the body "
                                           "(thrust-axis) frame, roll, pitch, yaw (R = Rz Ry Rx)"),
                }
            ),
            "tof": Table(
                {
                    "part_number": Str(),
                    "component": Str(),
                    "offset_m": Num("m", (3,)),
                    "fov_rad": Num("rad", lo=0.0, hi=math.pi, lo_open=True),
                    "rays": Num("", lo=1.0, hi=64.0, integer=True),
                    "hz": Num("Hz", **_POS),
                    "integration_s": Num("s", **_POS),
                    "noise_m": Num("m", lo=0.0),
                    "noise_per_m": Num("m/m", lo=0.0),
                    "dropout_prob": Num("1", lo=0.0, hi=1.0),
                    "min_m": Num("m", lo=0.0),
                    "max_m": Num("m", **_POS),
                    "bin_m": Num("m", **_POS),
                    "range_offset_m": Num("m", lo=-0.05, hi=0.05,
                                          doc="TRUE offset added to every reading (the calibration's "
                                              "tof_offset_m subtracts what it believes)"),
                }
            ),
            "flow": Table(
                {
                    "part_number": Str(),
                    "component": Str(),
                    "offset_m": Num("m", (3,)),
                    "pixels": Num("px", lo=1.0, integer=True),
                    "fps": Num("Hz", **_POS),
                    "latency_s": Num("s", lo=0.0),
                    "rad_per_count": Num("rad", **_POS),
                    "max_rate_rads": Num("rad/s", **_POS),
                    "saturation": Num("", lo=0.0, hi=1.0, integer=True),
                    "min_height_m": Num("m", lo=0.0),
                    "noise_rads": Num("rad/s", lo=0.0),
                    "squal_nominal": Num("", lo=0.0, hi=255.0),
                    "sign_x": Num("", lo=-1.0, hi=1.0, doc="TRUE raw-axis mapping, the calibration's "
                                                           "convention: +1 or -1"),
                    "sign_y": Num("", lo=-1.0, hi=1.0),
                    "swap_xy": Num("", lo=0.0, hi=1.0, integer=True),
                }
            ),
            "mocap": Table(
                {
                    "system": Str(),
                    "marker_centroid_m": Num("m", (3,), doc="layout frame"),
                    "hz": Num("Hz", **_POS),
                    "pos_noise_m": Num("m", lo=0.0),
                    "att_noise_rad": Num("rad", lo=0.0),
                    "latency_s": Num("s", lo=0.0),
                }
            ),
        }
    ),
    "calibration": Table(
        {
            "gyro_bias_residual_rads": Num("rad/s", (3,)),
            "trim_roll_rad": Num("rad", lo=-0.3, hi=0.3),
            "trim_pitch_rad": Num("rad", lo=-0.3, hi=0.3),
            "torque_trim_nm": Num("N m", (3,)),
            "flow_rad_per_count": Num("rad", **_POS),
            "flow_sign_x": Num("", lo=-1.0, hi=1.0),
            "flow_sign_y": Num("", lo=-1.0, hi=1.0),
            "flow_swap_xy": Num("", lo=0.0, hi=1.0, integer=True),
            "tof_offset_m": Num("m", lo=-0.05, hi=0.05),
        }
    ),
    "controller": Table(
        {
            "yaw_torque_margin_frac": Num("1", lo=0.0, hi=1.0, lo_open=True),
            # the hoverfly stack's lateral position gains on this robot (the paper stack keeps
            # the C defaults; docs/experiments.md, "Improvement")
            "hoverfly_kp_xy": Num("1/s^2", required=False, **_POS, doc="hoverfly stack: position.kp_xy"),
            "hoverfly_kd_xy": Num("1/s", required=False, **_POS, doc="hoverfly stack: position.kd_xy"),
            "hoverfly_ki_xy": Num("1/s^3", required=False, lo=0.0, doc="hoverfly stack: position.ki_xy"),
        }
    ),
    # the hoverfly stack's estimator settings this robot needs (docs/experiments.md)
    "estimator": Table(
        {
            "lateral_accel_noise_ms2": Num("m/s^2", **_POS, doc="hoverfly stack: lateral.accel_noise_ms2"),
        },
        required=False,
    ),
    "sim": Table(
        {
            "mode": Num("", lo=0.0, hi=1.0, integer=True),
            "physics_hz_fast": Num("Hz", **_POS),
            "physics_hz_reference": Num("Hz", **_POS),
            "tick_hz": Num("Hz", **_POS),
            "imu_noise_at_output": Num("", lo=0.0, hi=1.0, integer=True,
                                       doc="fast mode: IMU white noise drawn at the output rate (exact "
                                           "statistics of the filtered chain); 0: per internal sample"),
        }
    ),
    # --- values identified from flight logs that the description otherwise derives (hoverfly identify,
    # docs/identify.md): they replace the derived ones ---
    "identified": Table(
        {
            "inertia_kgm2": Num("kg m^2", (3,), lo=0.0, lo_open=True, required=False,
                                doc="principal inertia (roll, pitch, yaw), replaces the components' diagonal"),
            "rot_damping_extra_nms": Num("N m s", (3,), lo=0.0, required=False,
                                         doc="rotational damping beyond the counter-force at the lift centres "
                                             "(the plant's rot_damping_nms), replaces the wing-pair yaw term"),
        },
        required=False,
    ),
    # --- end identified ---
    # --- power budget and design what-ifs (hoverfly budget; docs/experiments.md, "Design budget") ---
    "power": Table(
        {
            "actuator_hover_w": Num("W", **_POS, doc="electrical power of the four DEAs at hover"),
            "electronics_w": Num("W", **_POS, doc="sensing + computation at the highest rates"),
            "imu_w": Num("W", lo=0.0),
            "tof_w": Num("W", lo=0.0),
            "flow_w": Num("W", lo=0.0),
            "mcu_w": Num("W", lo=0.0),
            "actuator_power_exponent": Num("1", lo=0.0, doc="hover actuator power ~ weight^this"),
        },
        required=False,
    ),
    "whatif": TableMap(
        {
            "description": Str(),
            "mass_kg": Num("kg", lo=0.0, doc="mass added to the robot"),
            "power_w": Num("W", lo=0.0, doc="electrical power added to the electronics"),
            "energy_j": Num("J", lo=0.0, required=False, doc="energy stored (a battery)"),
            "conversion_efficiency": Num("1", lo=0.0, hi=1.0, lo_open=True, required=False,
                                         doc="battery to DEA drive (high-voltage conversion)"),
        },
        required=False,
    ),
    # --- end power / whatif ---
}


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------
class _Checker:
    def __init__(self, file: str):
        self.file = file
        self.sources: Dict[str, str] = {}

    def fail(self, fld: str, msg: str) -> None:
        raise RobotError(self.file, fld, msg)

    def table(self, data: Any, schema: Mapping[str, Any], path: str) -> Dict[str, Any]:
        if not isinstance(data, dict):
            self.fail(path, f"expected a table, got {type(data).__name__}")
        allowed = set(schema) | {f"{k}_source" for k, v in schema.items() if isinstance(v, Num)}
        for key in data:
            if key not in allowed:
                dotted = f"{path}.{key}" if path else key
                if key.endswith("_source") and key[: -len("_source")] in schema:
                    self.fail(dotted, "a _source for a field that is not a number (not needed)")
                pool = sorted(a for a in allowed if a.endswith("_source") == key.endswith("_source"))
                close = difflib.get_close_matches(key, pool, n=3, cutoff=0.6)
                hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
                self.fail(dotted, f"unknown key{hint}")
        out: Dict[str, Any] = {}
        for key, spec in schema.items():
            dotted = f"{path}.{key}" if path else key
            if key not in data:
                if getattr(spec, "required", True):
                    self.fail(dotted, f"missing ({_describe_spec(spec)})")
                continue
            value = data[key]
            if isinstance(spec, Num):
                out[key] = self.num(value, spec, dotted)
                src = data.get(f"{key}_source")
                self.source(src, dotted, present=f"{key}_source" in data)
            elif isinstance(spec, Str):
                out[key] = self.string(value, spec, dotted)
            elif isinstance(spec, Table):
                out[key] = self.table(value, spec.fields, dotted)
            elif isinstance(spec, TableList):
                out[key] = self.table_list(value, spec.item, dotted)
            elif isinstance(spec, TableMap):
                if not isinstance(value, dict):
                    self.fail(dotted, f"expected a table of named tables, got {type(value).__name__}")
                if not value:
                    self.fail(dotted, "expected at least one entry")
                out[key] = {k: self.table(v, spec.item, f"{dotted}.{k}") for k, v in value.items()}
        return out

    def table_list(self, data: Any, item: Mapping[str, Any], path: str) -> List[Dict[str, Any]]:
        if not isinstance(data, list) or not all(isinstance(d, dict) for d in data):
            self.fail(path, "expected an array of tables ([[...]])")
        if not data:
            self.fail(path, "expected at least one entry")
        out, seen = [], set()
        for i, d in enumerate(data):
            name = d.get("name")
            label = f"{path}.{name}" if isinstance(name, str) and name else f"{path}[{i}]"
            if isinstance(name, str) and name in seen:
                self.fail(label, "duplicate name")
            seen.add(name)
            out.append(self.table(d, item, label))
        return out

    def num(self, value: Any, spec: Num, path: str):
        if isinstance(value, str) and value in spec.words:
            return value
        arr = self._numbers(value, spec, path)
        if spec.shape == ():
            v = float(arr)
            return int(v) if spec.integer else v
        return arr

    def _numbers(self, value: Any, spec: Num, path: str):
        want = _describe_spec(spec)

        def scalar(x: Any, where: str) -> float:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                got = f"{type(x).__name__} {x!r}" if not isinstance(x, (list, dict)) else type(x).__name__
                self.fail(where, f"expected {want}, got {got}")
            x = float(x)
            if not math.isfinite(x):
                self.fail(where, f"expected a finite number, got {x!r}")
            if spec.integer and x != round(x):
                self.fail(where, f"expected an integer, got {x!r}")
            if spec.lo is not None and (x < spec.lo or (spec.lo_open and x == spec.lo)):
                self.fail(where, f"{x!r} out of range (must be {'>' if spec.lo_open else '>='} {spec.lo:g})")
            if spec.hi is not None and x > spec.hi:
                self.fail(where, f"{x!r} out of range (must be <= {spec.hi:g})")
            return x

        if spec.shape == ():
            return scalar(value, path)
        # nested lists of the exact shape
        def walk(x: Any, shape: Tuple[int, ...], where: str):
            sub = want if len(shape) == len(spec.shape) else (
                f"a list of {shape[0]} numbers" if len(shape) == 1 else f"a list of {shape[0]} lists")
            if not isinstance(x, list):
                self.fail(where, f"expected {sub}, got {type(x).__name__} {x!r}")
            if len(x) != shape[0]:
                self.fail(where, f"expected {sub}, got {len(x)} entries")
            if len(shape) == 1:
                return [scalar(e, f"{where}[{i}]") for i, e in enumerate(x)]
            return [walk(e, shape[1:], f"{where}[{i}]") for i, e in enumerate(x)]

        return np.array(walk(value, spec.shape, path), dtype=float)

    def string(self, value: Any, spec: Str, path: str):
        if spec.is_list:
            if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
                self.fail(path, f"expected a list of strings, got {value!r}")
            return list(value)
        if not isinstance(value, str):
            self.fail(path, f"expected a string, got {type(value).__name__} {value!r}")
        if spec.choices and value not in spec.choices:
            close = difflib.get_close_matches(value, spec.choices, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.fail(path, f"{value!r} is not one of {', '.join(spec.choices)}{hint}")
        return value

    def source(self, src: Any, path: str, present: bool) -> None:
        if not present:
            self.fail(path, f"missing _source (add {path.rsplit('.', 1)[-1]}_source = "
                            f"\"<{'|'.join(p[:-1] for p in SOURCE_PREFIXES)}>: ...\")")
        spath = f"{path}_source"
        if not isinstance(src, str):
            self.fail(spath, f"expected a string, got {type(src).__name__}")
        if not src.startswith(SOURCE_PREFIXES):
            self.fail(spath, f"must start with one of {', '.join(SOURCE_PREFIXES)} (got {src[:30]!r})")
        if len(src.split(":", 1)[1].strip()) < 3:
            self.fail(spath, "says where the number comes from: give the reasoning after the prefix")
        self.sources[path] = src


def _describe_spec(spec: Any) -> str:
    if isinstance(spec, Num):
        if spec.shape == ():
            s = "an integer" if spec.integer else "a number"
        elif len(spec.shape) == 1:
            s = f"a list of {spec.shape[0]} numbers"
        else:
            s = f"a {'x'.join(map(str, spec.shape))} nested list of numbers"
        if spec.words:
            s += f" or {' / '.join(repr(w) for w in spec.words)}"
        return s + (f" in {spec.unit}" if spec.unit and spec.unit not in ("1",) else "")
    if isinstance(spec, Str):
        return "a list of strings" if spec.is_list else "a string"
    if isinstance(spec, (Table, TableMap)):
        return "a table"
    if isinstance(spec, TableList):
        return "an array of tables"
    return "?"


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------
@dataclass
class Component:
    """One mass element. Positions are in the body frame (origin at the CoM) once loaded."""

    name: str
    group: str
    shape: str  # "box" | "point"
    mass_kg: float
    pos_m: np.ndarray
    size_m: np.ndarray  # full extents in the component's own axes (0 for a point)
    yaw_rad: float  # rotation of the box about z
    module: Optional[int] = None
    source: str = ""

    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def inertia_own(self) -> np.ndarray:
        """Inertia about the component's own centre, in layout/body axes."""
        if self.shape == "point":
            return np.zeros((3, 3))
        a, b, c = self.size_m
        local = self.mass_kg / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        R = self.rotation()
        return R @ local @ R.T


def _rz(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _table_lift(v: np.ndarray, n: np.ndarray, a: float) -> float:
    """Forward map of an 8-point table (the plant's and the flight software's rule)."""
    if not a >= v[0]:
        return 0.0
    for k in range(1, len(v)):
        if a <= v[k]:
            return float(n[k - 1] + (n[k] - n[k - 1]) * (a - v[k - 1]) / (v[k] - v[k - 1])) if v[k] > v[k - 1] else float(n[k])
    return float(n[-1])


def _table_amplitude(v: np.ndarray, n: np.ndarray, lift: float) -> float:
    """Inverse map: the amplitude that gives `lift` (threshold below the first lift point)."""
    if not lift > n[0]:
        return float(v[0])
    for k in range(1, len(v)):
        if lift <= n[k] and n[k] > n[k - 1]:
            return float(v[k - 1] + (v[k] - v[k - 1]) * (lift - n[k - 1]) / (n[k] - n[k - 1]))
    return float(v[-1])


_UNITS = [
    ("_n_s_per_m", "N s/m"), ("_n_per_m", "N/m"), ("_kg_per_m", "kg/m"), ("_per_s", "1/s"),
    ("noise_per_m", "m/m"), ("_per_count", "rad"), ("_kgm2", "kg m^2"),
    ("_nms", "N m s"), ("_nm", "N m"), ("_kg", "kg"), ("_ms2", "m/s^2"), ("_rads", "rad/s"),
    ("_rad", "rad"), ("_deg", "deg"), ("_hz", "Hz"), ("_m", "m"), ("_s", "s"), ("_n", "N"),
    ("_v", "V"), ("_frac", "1"), ("_err", "1"), ("_gain", "1"), ("_w", "W"), ("_j", "J"),
    ("_efficiency", "1"), ("_exponent", "1"),
]


def _unit_of(key: str) -> str:
    leaf = key.rsplit(".", 1)[-1]
    if leaf.endswith("noise_density"):
        return "m/s^2/sqrt(Hz)" if leaf.startswith("acc") else "rad/s/sqrt(Hz)"
    if leaf.endswith("bias_walk"):
        return "rad/s/sqrt(s)"
    if leaf.endswith("fps") or leaf == "hz" or "_hz" in leaf:
        return "Hz"
    for suffix, unit in _UNITS:
        if leaf.endswith(suffix):
            return unit
    return ""


# ---------------------------------------------------------------------------------------------
# The robot
# ---------------------------------------------------------------------------------------------
@dataclass
class Robot:
    """A validated robot description in one mass configuration, with everything derived.

    Frames: the *layout frame* is the description's drawing frame (``layout_frame`` in the file);
    the *body frame* has the same axes (FLU) and its origin at the CoM. Every position attribute
    below is in the body frame unless its name says layout.
    """

    name: str
    config: str
    path: Path
    configs: List[str]
    data: Dict[str, Any]  # the validated description (numbers as float / numpy arrays)
    _sources: Dict[str, str]
    components: List[Component]
    mass_kg: float
    com_layout_m: np.ndarray
    inertia_kgm2: np.ndarray  # 3x3 about the CoM, body axes
    gear_contacts_m: np.ndarray  # (4, 3) contact sphere centres, body frame
    gear_radius_m: float
    derived: Dict[str, Any] = field(default_factory=dict)
    derived_sources: Dict[str, str] = field(default_factory=dict)

    # -- inertia views ---------------------------------------------------------------------------
    @property
    def inertia_diag_kgm2(self) -> np.ndarray:
        """The diagonal of the inertia tensor in body axes: what the plant integrates."""
        return np.diag(self.inertia_kgm2).copy()

    @property
    def inertia_principal_kgm2(self) -> np.ndarray:
        """Principal moments (ascending)."""
        return np.linalg.eigvalsh(self.inertia_kgm2)

    @property
    def principal_axes(self) -> np.ndarray:
        """Columns: principal axes in body coordinates, each matched to the nearest body axis."""
        w, V = np.linalg.eigh(self.inertia_kgm2)
        order = [int(np.argmax(np.abs(V[i, :]))) for i in range(3)]
        if len(set(order)) != 3:
            order = [0, 1, 2]
        V = V[:, order]
        V = V * np.sign(np.diag(V))
        return V

    @property
    def principal_axis_tilt_deg(self) -> float:
        """Largest angle between a principal axis and its body axis (what dropping the
        off-diagonal terms ignores)."""
        V = self.principal_axes
        return float(np.degrees(np.arccos(np.clip(np.min(np.abs(np.diag(V))), -1.0, 1.0))))

    @property
    def inertia_offdiag_ratio(self) -> float:
        """max |I_ij| (i != j) / min I_ii."""
        J = self.inertia_kgm2
        off = np.abs(J - np.diag(np.diag(J))).max()
        return float(off / np.diag(J).min())

    # -- convenience -----------------------------------------------------------------------------
    @property
    def weight_n(self) -> float:
        return self.mass_kg * G0

    @property
    def gear_height_m(self) -> float:
        return float(self.derived["gear_height_m"])

    @property
    def lift_to_weight(self) -> float:
        """Sum of the modules' nominal maximum lifts over the weight (the paper: 1.9)."""
        return float(N_MODULES * self.data["modules"]["max_lift_n"] / self.weight_n)

    @property
    def module_pos_m(self) -> np.ndarray:
        return self.derived["module_pos_m"]

    @property
    def module_axis(self) -> np.ndarray:
        return self.derived["module_axis"]

    @property
    def hover_lift_n(self) -> np.ndarray:
        """Per-module lift along each module axis (nominal tables) that holds the weight with zero
        torque about the CoM (the flight software's allocation solved for hover)."""
        return self.derived["hover_lift_axis_n"]

    @property
    def hover_amplitude_v(self) -> np.ndarray:
        """Nominal drive amplitude per module at hover (nominal table inverted)."""
        m = self.data["modules"]
        return np.array([_table_amplitude(m["lift_table_v"], m["lift_table_n"], L) for L in self.hover_lift_n])

    def nominal_lift_table(self) -> Tuple[np.ndarray, np.ndarray]:
        m = self.data["modules"]
        return m["lift_table_v"].copy(), m["lift_table_n"].copy()

    def sensor_pos_m(self, sensor: str) -> np.ndarray:
        return self.derived[f"{sensor}_pos_m"].copy()

    @property
    def mocap_marker_pos_m(self) -> np.ndarray:
        """Motion-capture marker centroid, body frame (hfsim_params_t has no field for it yet)."""
        return self.derived["mocap_marker_pos_m"].copy()

    # -- outputs ---------------------------------------------------------------------------------
    def plant_params(self) -> Dict[str, Union[float, List[float]]]:
        """hfsim_params_t by field name (scalars as float, arrays flat row-major lists)."""
        d, s = self.derived, self.data["sensors"]
        m, sim = self.data["modules"], self.data["sim"]
        imu, tof, flow, mocap = s["imu"], s["tof"], s["flow"], s["mocap"]
        out: Dict[str, Any] = {
            "mass_kg": self.mass_kg,
            "inertia_kgm2": self.inertia_diag_kgm2,
            "module_pos_m": d["module_pos_m"],
            "module_axis": d["module_axis"],
            "lift_table_v": d["true_lift_table_v"],
            "lift_table_n": d["true_lift_table_n"],
            "dea_tau_s": m["dea_tau_s"],
            "flap_hz": m["flap_hz"],
            "drag_n_s_per_m": d["drag_n_s_per_m"],
            "rot_damping_nms": d["rot_damping_nms"],
            "ripple_lift_frac": m["ripple_lift_frac"],
            "ripple_drag_frac": m["ripple_drag_frac"],
            "ge_radius_m": d["ge_radius_m"],
            "ge_max_gain": self.data["aero"]["ge_max_gain"],
            "tether_anchor_m": d["tether"]["anchor_m"],
            "tether_k_n_per_m": d["tether_k_n_per_m"],
            "tether_c_n_s_per_m": d["tether"]["damping_n_s_per_m"],
            "tether_weight_n": d["tether_weight_n"],
            "gear_height_m": d["gear_height_m"],
            "imu_pos_m": d["imu_pos_m"],
            "imu_internal_hz": imu["internal_hz"],
            "imu_lpf_hz": imu["lpf_hz"],
            "imu_out_hz": imu["out_hz"],
            "gyro_noise_density": imu["gyro_noise_density"],
            "acc_noise_density": imu["acc_noise_density"],
            "gyro_bias_rads": imu["gyro_bias_rads"],
            "gyro_bias_flap_rads": imu["gyro_bias_flap_rads"],
            "gyro_bias_walk": imu["gyro_bias_walk"],
            "acc_bias_ms2": imu["acc_bias_ms2"],
            "gyro_scale_err": imu["gyro_scale_err"],
            "acc_scale_err": imu["acc_scale_err"],
            "gyro_range_rads": imu["gyro_range_rads"],
            "acc_range_ms2": imu["acc_range_ms2"],
            "vibration_gain": imu["vibration_gain"],
            "imu_lsb_gyro_rads": imu["lsb_gyro_rads"],
            "imu_lsb_acc_ms2": imu["lsb_acc_ms2"],
            "tof_pos_m": d["tof_pos_m"],
            "tof_fov_rad": tof["fov_rad"],
            "tof_rays": tof["rays"],
            "tof_hz": tof["hz"],
            "tof_integration_s": tof["integration_s"],
            "tof_noise_m": tof["noise_m"],
            "tof_noise_per_m": tof["noise_per_m"],
            "tof_dropout_prob": tof["dropout_prob"],
            "tof_min_m": tof["min_m"],
            "tof_max_m": tof["max_m"],
            "tof_bin_m": tof["bin_m"],
            "flow_pos_m": d["flow_pos_m"],
            "flow_fps": flow["fps"],
            "flow_latency_s": flow["latency_s"],
            "flow_rad_per_count": flow["rad_per_count"],
            "flow_max_rate_rads": flow["max_rate_rads"],
            "flow_saturation": flow["saturation"],
            "flow_min_height_m": flow["min_height_m"],
            "flow_noise_rads": flow["noise_rads"],
            "flow_squal_nominal": flow["squal_nominal"],
            "mocap_hz": mocap["hz"],
            "mocap_pos_noise_m": mocap["pos_noise_m"],
            "mocap_att_noise_rad": mocap["att_noise_rad"],
            "mocap_latency_s": mocap["latency_s"],
            "mode": sim["mode"],
            "physics_hz_fast": sim["physics_hz_fast"],
            "physics_hz_reference": sim["physics_hz_reference"],
            "tick_hz": sim["tick_hz"],
            "imu_noise_at_output": sim["imu_noise_at_output"],
            "imu_rot_rpy_rad": imu["rot_rpy_rad"],
            "flow_sign_x": flow["sign_x"],
            "flow_sign_y": flow["sign_y"],
            "flow_swap_xy": flow["swap_xy"],
            "tof_offset_m": tof["range_offset_m"],
            "lift_noise_frac": m["lift_noise_frac"],
            "lift_noise_tau_s": m["lift_noise_tau_s"],
            "gust_force_n": self.data["aero"]["gust_force_n"],
            "gust_tau_s": self.data["aero"]["gust_tau_s"],
        }
        result: Dict[str, Union[float, List[float]]] = {}
        for name, count in PLANT_PARAM_FIELDS:
            v = np.asarray(out[name], dtype=float).reshape(-1)
            if v.size != count:  # a bug here, not in the description
                raise AssertionError(f"plant_params: {name} has {v.size} values, expected {count}")
            result[name] = float(v[0]) if count == 1 else [float(x) for x in v]
        return result

    def firmware_overrides(self, stack: str = "hoverfly") -> Dict[str, Union[float, List[float]]]:
        """Parameters of the flight software this robot changes, for hoverfly.firmware.make_params.

        Both stacks get the robot's physics (mass, inertia, module layout and yaw arms, lift
        limits, sensor lever arms and specs) and the calibration; the hoverfly stack also gets the
        values of the models the paper's stack switches off (the lateral filter's drag, the flow
        latency and rate gate), which stay as the paper stack sets them (0 / off)."""
        stack = stack.lower()
        if stack not in ("paper", "hoverfly"):
            raise ValueError(f"unknown stack {stack!r}: expected 'paper' or 'hoverfly'")
        fw = dict(self.derived["firmware_common"])
        if stack == "hoverfly":
            fw.update(self.derived["firmware_hoverfly"])
        return {k: ([float(x) for x in np.asarray(v).reshape(-1)] if isinstance(v, (np.ndarray, list))
                    else float(v)) for k, v in fw.items()}

    def mjcf(self, scene_path: Union[str, Path] = "scenes/arena.xml", **kwargs: Any) -> str:
        """The scene with this robot inserted (see hoverfly.scene.robot_mjcf)."""
        from .scene import robot_mjcf

        return robot_mjcf(self, scene_path, **kwargs)

    def sources(self) -> Dict[str, str]:
        """Where every number comes from: the description's fields by dotted path, then every
        plant parameter (``plant.<field>``) and firmware override (``firmware.<key>``)."""
        out = dict(self._sources)
        out.update(self.derived_sources)
        return out

    def describe(self, fmt: str = "markdown") -> str:
        """A table of every number (description fields, then derived ones): field, value, unit,
        source. ``fmt`` is "markdown" or "text"."""
        rows: List[Tuple[str, str, str, str]] = []
        for key, src in self._sources.items():
            rows.append((key, _fmt(self._lookup(key)), _unit_of(key), src))
        for key, src in self.derived_sources.items():
            rows.append((key, _fmt(self._derived_value(key)), _unit_of(key), src))
        head = [f"Robot {self.name} ({self.config}): mass {self.mass_kg * 1e3:.4f} g, "
                f"inertia diag [{', '.join(f'{x:.3e}' for x in self.inertia_diag_kgm2)}] kg m^2, "
                f"gear height {self.gear_height_m * 1e3:.2f} mm, lift/weight {self.lift_to_weight:.2f}"]
        if fmt == "text":
            w = [min(max(len(r[i]) for r in rows), cap) for i, cap in enumerate((48, 40, 14))]
            lines = [f"{r[0]:<{w[0]}}  {r[1]:<{w[1]}}  {r[2]:<{w[2]}}  {r[3]}" for r in rows]
            return "\n".join(head + [""] + lines)
        lines = ["| field | value | unit | source |", "|---|---|---|---|"]
        lines += [f"| {a} | {b} | {c} | {d.replace('|', '/')} |" for a, b, c, d in rows]
        return "\n".join(head + [""] + lines)

    def _lookup(self, dotted: str) -> Any:
        node: Any = self.data
        for part in dotted.split("."):
            if isinstance(node, list):
                node = next(x for x in node if x.get("name") == part)
            else:
                node = node[part]
        return node

    def _derived_value(self, key: str) -> Any:
        kind, name = key.split(".", 1)
        if kind == "plant":
            return self.plant_params()[name]
        if kind == "firmware":
            fw = dict(self.derived["firmware_common"])
            fw.update(self.derived["firmware_hoverfly"])
            return fw[name]
        return self.derived.get(name)

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, config={self.config!r}, mass_kg={self.mass_kg:.6g}, "
                f"inertia_diag_kgm2={np.array2string(self.inertia_diag_kgm2, precision=3)})")


def _fmt(v: Any) -> str:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------
def _resolve(path_or_name: Union[str, Path]) -> Path:
    p = Path(path_or_name)
    if p.suffix == ".toml" or p.parent != Path(".") or p.exists():
        if not p.is_absolute() and not p.exists() and (repo_root() / p).exists():
            p = repo_root() / p
        if not p.exists():
            raise RobotError(str(path_or_name), "", "no such file")
        return p
    cand = robots_dir() / f"{path_or_name}.toml"
    if not cand.exists():
        names = available_robots()
        close = difflib.get_close_matches(str(path_or_name), names, n=3)
        hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
        raise RobotError(f"robots/{path_or_name}.toml", "",
                         f"no robot named {str(path_or_name)!r}{hint}; available: {', '.join(names) or 'none'}")
    return cand


def load_robot(path_or_name: Union[str, Path] = "hsiao2026", config: str = "without_mcu") -> Robot:
    """Load and validate a robot description (a name in robots/ or a path to a .toml file) in
    one of its mass configurations. Raises RobotError on any problem in the file."""
    path = _resolve(path_or_name)
    file = _display(path)
    try:
        with open(path, "rb") as fh:
            raw = _toml.load(fh)
    except _toml.TOMLDecodeError as e:
        raise RobotError(file, "", f"not valid TOML: {e}") from None
    chk = _Checker(file)
    data = chk.table(raw, SCHEMA, "")
    if config not in data["configs"]:
        names = list(data["configs"])
        close = difflib.get_close_matches(config, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise RobotError(file, "configs", f"no configuration {config!r}{hint}; available: {', '.join(names)}")
    return _build(data, chk, path, file, config)


def _build(data: Dict[str, Any], chk: _Checker, path: Path, file: str, config: str) -> Robot:
    src = chk.sources
    fail = chk.fail
    mods = data["modules"]
    names = mods["names"]
    if len(names) != N_MODULES or len(set(names)) != N_MODULES:
        fail("modules.names", f"expected {N_MODULES} distinct names, got {names!r}")

    # ---- lift tables --------------------------------------------------------------------------
    tv, tn = mods["lift_table_v"], mods["lift_table_n"]
    if np.any(np.diff(tv) <= 0):
        fail("modules.lift_table_v", "amplitudes must be strictly increasing")
    if tn[0] != 0.0:
        fail("modules.lift_table_n", "the first point is the threshold: its lift must be 0")
    if np.any(np.diff(tn) <= 0):
        fail("modules.lift_table_n", "lifts must be strictly increasing after the threshold point")
    if abs(tn[-1] - mods["max_lift_n"]) > 1e-3 * mods["max_lift_n"]:
        fail("modules.lift_table_n", f"the last point ({tn[-1]:.6g} N) must equal modules.max_lift_n "
                                     f"({mods['max_lift_n']:.6g} N)")

    # ---- components ---------------------------------------------------------------------------
    groups = data["groups"]
    comps: List[Component] = []
    for c in data["components"]:
        label = f"components.{c['name']}"
        if c["group"] not in groups:
            close = difflib.get_close_matches(c["group"], list(groups), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail(f"{label}.group", f"{c['group']!r} is not a key of [groups]{hint}")
        if c["shape"] == "box" and "size_m" not in c:
            fail(f"{label}.size_m", "missing (a box needs its full extents)")
        if c["shape"] == "point" and "size_m" in c:
            fail(f"{label}.size_m", "a point mass has no size")
        comps.append(Component(
            c["name"], c["group"], c["shape"], c["mass_kg"] if c["mass_kg"] != "remainder" else math.nan,
            np.array(c["pos_m"]), np.array(c.get("size_m", np.zeros(3))),
            math.radians(c.get("yaw_deg", 0.0)), None, src.get(f"{label}.mass_kg", "")))
    xy = mods["xy_m"]
    theta = [math.atan2(xy[i, 1], xy[i, 0]) for i in range(N_MODULES)]
    part_names = set()
    for prt in mods["parts"]:
        label = f"modules.parts.{prt['name']}"
        if prt["shape"] == "box" and "size_m" not in prt:
            fail(f"{label}.size_m", "missing (a box needs its full extents)")
        part_names.add(prt["name"])
        for i, mname in enumerate(names):
            R = _rz(theta[i])
            local = np.array(prt["pos_m"])
            pos = np.array([xy[i, 0], xy[i, 1], 0.0]) + R @ np.array([local[0], local[1], 0.0])
            pos[2] = local[2]
            comps.append(Component(
                f"{prt['name']}_{mname}", "airframe", prt["shape"], prt["mass_kg"], pos,
                np.array(prt.get("size_m", np.zeros(3))), theta[i], i, src.get(f"{label}.mass_kg", "")))
    if "airframe" not in groups:
        fail("groups", "needs an 'airframe' group (the module parts belong to it)")
    all_names = [c.name for c in comps]
    dup = {n for n in all_names if all_names.count(n) > 1}
    if dup:
        fail("components", f"duplicate component names {sorted(dup)} (module parts are named <part>_<module>)")

    # remainders close each group's paper mass
    for g, gd in groups.items():
        members = [c for c in comps if c.group == g]
        rem = [c for c in members if math.isnan(c.mass_kg)]
        if len(rem) > 1:
            fail(f"components.{rem[1].name}.mass_kg", f"only one 'remainder' per group ({g!r} has {len(rem)})")
        known = sum(c.mass_kg for c in members if not math.isnan(c.mass_kg))
        if rem:
            left = gd["mass_kg"] - known
            if left <= 0:
                fail(f"components.{rem[0].name}.mass_kg",
                     f"'remainder' of group {g!r} is {left * 1e6:.3f} mg: the other parts already exceed "
                     f"groups.{g}.mass_kg")
            rem[0].mass_kg = left
            src[f"components.{rem[0].name}.mass_kg"] = (
                f"derived: groups.{g}.mass_kg minus the group's other parts = {left * 1e6:.2f} mg; "
                + src[f"components.{rem[0].name}.mass_kg"])
        elif abs(known - gd["mass_kg"]) > 1e-9:
            fail(f"groups.{g}.mass_kg", f"the group's parts sum to {known * 1e6:.3f} mg, not "
                                        f"{gd['mass_kg'] * 1e6:.3f} mg (add a 'remainder' part or fix a mass)")

    cfg = data["configs"][config]
    exclude = cfg.get("exclude", [])
    for i, n in enumerate(exclude):
        if n not in all_names:
            close = difflib.get_close_matches(n, all_names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail(f"configs.{config}.exclude[{i}]", f"no component named {n!r}{hint}")
    used = [c for c in comps if c.name not in exclude]

    # ---- mass properties ----------------------------------------------------------------------
    mass = sum(c.mass_kg for c in used)
    com = sum(c.mass_kg * c.pos_m for c in used) / mass
    com[np.abs(com) < 1e-15] = 0.0  # exact symmetry stays exact (no 1e-20 residues in the outputs)
    J = np.zeros((3, 3))
    for c in used:
        d = c.pos_m - com
        J += c.inertia_own() + c.mass_kg * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    if abs(mass - cfg["paper_mass_kg"]) > cfg["paper_mass_tol_kg"]:
        fail(f"configs.{config}.paper_mass_kg",
             f"the components of this configuration sum to {mass * 1e3:.4f} g, not "
             f"{cfg['paper_mass_kg'] * 1e3:.4f} +- {cfg['paper_mass_tol_kg'] * 1e3:.4f} g")
    ident = data.get("identified", {})
    if "inertia_kgm2" in ident:  # identified from a flight: replaces the components' diagonal
        for i in range(3):
            J[i, i] = float(ident["inertia_kgm2"][i])
    if np.any(np.linalg.eigvalsh(J) <= 0):
        fail("components", "the inertia tensor is not positive definite")
    off = np.abs(J - np.diag(np.diag(J))).max() / np.diag(J).min()
    if off > 0.05:
        fail("components", f"off-diagonal inertia terms are {off:.1%} of the smallest moment: the body "
                           "axes are not near-principal (the plant assumes principal body axes); rotate the layout")

    body_comps = [Component(c.name, c.group, c.shape, c.mass_kg, c.pos_m - com, c.size_m, c.yaw_rad,
                            c.module, c.source) for c in used]
    by_name = {c.name: c for c in comps}

    derived: Dict[str, Any] = {}
    dsrc: Dict[str, str] = {}

    # ---- gear ---------------------------------------------------------------------------------
    gear = data["gear"]
    if gear["leg_part"] not in part_names:
        close = difflib.get_close_matches(gear["leg_part"], sorted(part_names), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        fail("gear.leg_part", f"{gear['leg_part']!r} is not a module part{hint}")
    legs = [by_name[f"{gear['leg_part']}_{n}"] for n in names]
    r_foot = gear["foot_radius_m"]
    feet = np.array([[lg.pos_m[0], lg.pos_m[1], lg.pos_m[2] - lg.size_m[2] / 2.0] for lg in legs])
    lowest = float(np.min(feet[:, 2] - r_foot))
    gear_height = float(com[2] - lowest)
    if gear_height <= 0:
        fail("gear", "the centre of mass is below the lowest gear point")
    derived["gear_height_m"] = gear_height

    # ---- modules ------------------------------------------------------------------------------
    zlc = mods["lift_centre_z_m"]
    beta = np.radians(mods["stroke_tilt_deg"])
    pos_layout = np.array([[xy[i, 0], xy[i, 1], zlc] for i in range(N_MODULES)])
    mpos = pos_layout - com
    axes = np.zeros((N_MODULES, 3))
    for i in range(N_MODULES):
        t = np.array([-math.sin(theta[i]), math.cos(theta[i])])  # tangential, counter-clockwise
        axes[i, :2] = math.sin(beta[i]) * t
        axes[i, 2] = math.cos(beta[i])
    derived["module_pos_m"] = mpos
    derived["module_axis"] = axes
    mm = mods["lift_mismatch_frac"]
    derived["true_lift_table_v"] = np.tile(tv, (N_MODULES, 1))
    derived["true_lift_table_n"] = np.outer(1.0 + mm, tn)
    cz = axes[:, 2]
    # the flight software's allocation works in body-z force per module F_z = L cos(beta) (what a
    # load cell under the upright robot measures); arms per unit F_z, exact for the tilted axes:
    cross = np.cross(mpos, axes)  # torque per unit lift along the axis
    x_eff = -cross[:, 1] / cz
    y_eff = cross[:, 0] / cz
    yaw_arm = cross[:, 2] / cz
    derived["allocate_x_m"], derived["allocate_y_m"], derived["yaw_arm_m"] = x_eff, y_eff, yaw_arm
    fz_max = float(mods["max_lift_n"] * cz.min())
    # hover: M Fz = [W, 0, 0, 0]
    M = np.vstack([np.ones(N_MODULES), y_eff, -x_eff, yaw_arm])
    fz_hover = np.linalg.solve(M, np.array([mass * G0, 0.0, 0.0, 0.0]))
    derived["hover_fz_n"] = fz_hover
    derived["hover_lift_axis_n"] = fz_hover / cz
    if np.any(derived["hover_lift_axis_n"] >= tn[-1]) or np.any(derived["hover_lift_axis_n"] <= 0):
        fail("modules.lift_table_n", "the robot cannot hover: a module's hover lift is outside the table")

    # ---- aero ---------------------------------------------------------------------------------
    aero = data["aero"]
    b = (aero["counter_force_ref_b_n_s_per_m"] * (mass / aero["counter_force_ref_mass_kg"])
         * (aero["counter_force_ref_flap_hz"] / mods["flap_hz"])
         * (aero["counter_force_ref_wing_length_m"] / mods["wing_length_m"]))
    derived["drag_n_s_per_m"] = b
    s_wing = mods["wing_root_offset_m"] + mods["wing_r2_frac"] * mods["wing_length_m"]
    derived["wing_cp_offset_m"] = s_wing
    derived["rot_damping_nms"] = np.array([0.0, 0.0, b * s_wing ** 2])
    h2 = float(np.mean(mpos[:, 2] ** 2))
    r2 = float(np.mean(mpos[:, 0] ** 2 + mpos[:, 1] ** 2))
    derived["damping_total_nms"] = np.array([b * h2, b * h2, b * (r2 + s_wing ** 2)])
    if "rot_damping_extra_nms" in ident:  # identified from a flight: replaces the wing-pair yaw term
        derived["rot_damping_nms"] = np.asarray(ident["rot_damping_extra_nms"], dtype=float)
        derived["damping_total_nms"] = np.array([b * h2, b * h2, b * r2]) + derived["rot_damping_nms"]
    derived["ge_radius_m"] = mods["wing_length_m"]

    # ---- tether -------------------------------------------------------------------------------
    teth = dict(data["tether"])
    teth_src = {k: f"tether.{k}" for k in teth}
    for k, v in cfg.get("tether", {}).items():
        teth[k] = v
        teth_src[k] = f"configs.{config}.tether.{k}"
    w_t = teth["wires"] * teth["wire_linear_density_kg_per_m"] * teth["supported_length_m"] * G0
    derived["tether"] = teth
    derived["tether_weight_n"] = w_t
    derived["tether_k_n_per_m"] = w_t / teth["supported_length_m"]

    # ---- sensors ------------------------------------------------------------------------------
    for sname in ("imu", "tof", "flow"):
        sd = data["sensors"][sname]
        cname = sd["component"]
        if cname not in by_name:
            close = difflib.get_close_matches(cname, all_names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail(f"sensors.{sname}.component", f"no component named {cname!r}{hint}")
        if cname in exclude:
            fail(f"sensors.{sname}.component", f"{cname!r} is excluded in configuration {config!r}")
        derived[f"{sname}_pos_m"] = by_name[cname].pos_m + sd["offset_m"] - com
    derived["mocap_marker_pos_m"] = data["sensors"]["mocap"]["marker_centroid_m"] - com
    tof, flow, imu = data["sensors"]["tof"], data["sensors"]["flow"], data["sensors"]["imu"]
    for k in ("sign_x", "sign_y"):
        if flow[k] not in (-1.0, 1.0):
            fail(f"sensors.flow.{k}", f"must be +1 or -1 (got {flow[k]!r})")
    if tof["min_m"] >= tof["max_m"]:
        fail("sensors.tof.min_m", "must be below sensors.tof.max_m")
    if tof["integration_s"] > 1.0 / tof["hz"] + 1e-12:
        fail("sensors.tof.integration_s", f"longer than the reading period 1/hz = {1.0 / tof['hz']:.4g} s")
    if imu["out_hz"] > imu["internal_hz"]:
        fail("sensors.imu.out_hz", "above the internal rate")
    if imu["lpf_hz"] >= imu["internal_hz"] / 2:
        fail("sensors.imu.lpf_hz", "at or above the internal Nyquist frequency")

    # ---- calibration and firmware view --------------------------------------------------------
    cal = data["calibration"]
    lift_max_true = float(derived["true_lift_table_n"][:, -1].sum())
    drive_frac_hover = float(np.clip((mass * G0 + w_t) / lift_max_true, 0.0, 1.0))
    derived["drive_frac_hover"] = drive_frac_hover
    cal_bias = imu["gyro_bias_rads"] + drive_frac_hover * imu["gyro_bias_flap_rads"] + cal["gyro_bias_residual_rads"]
    derived["cal_gyro_bias_rads"] = cal_bias
    cal_tn = np.outer(cz, tn)  # F_z tables, nominal (no mismatch)
    margin = float(np.min(np.minimum(fz_hover, fz_max - fz_hover)))
    max_tau_rp = fz_max * float(min(np.min(np.abs(x_eff)), np.min(np.abs(y_eff))))
    max_tau_yaw = data["controller"]["yaw_torque_margin_frac"] * margin * float(np.sum(np.abs(yaw_arm)))
    q_rate = cal["flow_rad_per_count"] * flow["fps"]  # one count per frame, as a rate
    flow_sigma = math.sqrt(flow["noise_rads"] ** 2 + q_rate ** 2 / 12.0)
    common: Dict[str, Any] = {
        "position.mass_kg": mass,
        "position.max_thrust_n": N_MODULES * fz_max,
        "position.drag_per_s": b / mass,
        "attitude_control.inertia_kgm2": np.diag(J).copy(),
        "attitude_control.damping_nms": derived["damping_total_nms"],
        "attitude_control.max_torque_rp_nm": max_tau_rp,
        "attitude_control.max_yaw_torque_nm": max_tau_yaw,
        "allocate.module_x_m": x_eff,
        "allocate.module_y_m": y_eff,
        "allocate.yaw_arm_m": yaw_arm,
        "allocate.max_lift_n": fz_max,
        "drive.flap_hz": mods["flap_hz"],
        "drive.max_peak_v": 2.0 * float(tv[-1]),
        "tof.lever_m": derived["tof_pos_m"],
        "tof.fov_rad": tof["fov_rad"],
        "tof.min_range_m": tof["min_m"],
        "tof.max_range_m": tof["max_m"],
        "tof.noise_m": tof["noise_m"],
        "tof.noise_per_m": tof["noise_per_m"],
        "flow.lever_m": derived["flow_pos_m"],
        "flow.noise_rads": flow_sigma,
        "cal.gyro_bias_rads": cal_bias,
        "cal.trim_roll_rad": cal["trim_roll_rad"],
        "cal.trim_pitch_rad": cal["trim_pitch_rad"],
        "cal.lift_table_v": np.tile(tv, N_MODULES),
        "cal.lift_table_n": cal_tn.reshape(-1),
        "cal.torque_trim_nm": cal["torque_trim_nm"],
        "cal.flow_rad_per_count": cal["flow_rad_per_count"],
        "cal.flow_sign_x": cal["flow_sign_x"],
        "cal.flow_sign_y": cal["flow_sign_y"],
        "cal.flow_swap_xy": cal["flow_swap_xy"],
        "cal.tof_offset_m": cal["tof_offset_m"],
    }
    hover_only: Dict[str, Any] = {
        "lateral.drag_per_s": b / mass,
        "flow.latency_s": flow["latency_s"],
        "flow.max_rate_rads": flow["max_rate_rads"],
    }
    if "estimator" in data:
        hover_only["lateral.accel_noise_ms2"] = data["estimator"]["lateral_accel_noise_ms2"]
    for k in ("kp_xy", "kd_xy", "ki_xy"):
        if f"hoverfly_{k}" in data["controller"]:
            hover_only[f"position.{k}"] = data["controller"][f"hoverfly_{k}"]
    derived["firmware_common"] = common
    derived["firmware_hoverfly"] = hover_only

    # ---- sources of derived values ------------------------------------------------------------
    S = src
    plant_src = {
        "mass_kg": f"derived: sum of the {config} components (paper: {cfg['paper_mass_kg'] * 1e3:g} g)",
        "inertia_kgm2": "derived: diagonal of the inertia tensor about the CoM (box inertia + parallel axis "
                        f"over the components; off-diagonal terms {off:.2%} of the smallest, dropped)",
        "module_pos_m": "derived: modules.xy_m and modules.lift_centre_z_m minus the CoM",
        "module_axis": "derived: body z tilted by modules.stroke_tilt_deg towards each module's tangential "
                       "direction (counter-clockwise seen from above)",
        "lift_table_v": "derived: modules.lift_table_v for every module",
        "lift_table_n": "derived: modules.lift_table_n x (1 + modules.lift_mismatch_frac) per module (TRUE)",
        "drag_n_s_per_m": "derived: peer b_w x (m / m_ref) x (f_ref / f) x (R_ref / R) (aero.counter_force_ref_*): "
                          "counter-force ~ lift / wing speed",
        "rot_damping_nms": "derived: yaw b s^2, s = wing_root_offset + wing_r2_frac x wing_length (the wing-pair "
                           "offset about each module's axis, which the lumped drag at the lift centre misses); "
                           "roll/pitch 0 (the lift-centre drag gives them)",
        "ge_radius_m": "derived: = modules.wing_length_m (Cheeseman-Bennett rotor radius)",
        "tether_anchor_m": f"{S[teth_src['anchor_m']]} [{teth_src['anchor_m']}]",
        "tether_k_n_per_m": "derived: tether weight / supported length (a hanging wire bundle as a pendulum)",
        "tether_weight_n": f"derived: wires ({teth['wires']:g}, {teth_src['wires']}) x wire_linear_density x "
                           "supported_length x g",
        "tether_c_n_s_per_m": f"{S[teth_src['damping_n_s_per_m']]} [{teth_src['damping_n_s_per_m']}]",
        "gear_height_m": "derived: CoM height above the lowest point of the gear feet (layout)",
        "imu_pos_m": "derived: sensors.imu.component centre + offset_m minus the CoM",
        "tof_pos_m": "derived: sensors.tof.component centre + offset_m minus the CoM",
        "flow_pos_m": "derived: sensors.flow.component centre + offset_m minus the CoM",
    }
    direct = {
        "dea_tau_s": "modules.dea_tau_s", "flap_hz": "modules.flap_hz",
        "ripple_lift_frac": "modules.ripple_lift_frac", "ripple_drag_frac": "modules.ripple_drag_frac",
        "ge_max_gain": "aero.ge_max_gain",
        "imu_internal_hz": "sensors.imu.internal_hz", "imu_lpf_hz": "sensors.imu.lpf_hz",
        "imu_out_hz": "sensors.imu.out_hz", "imu_lsb_gyro_rads": "sensors.imu.lsb_gyro_rads",
        "imu_lsb_acc_ms2": "sensors.imu.lsb_acc_ms2",
    }
    for k in ("gyro_noise_density", "acc_noise_density", "gyro_bias_rads", "gyro_bias_flap_rads",
              "gyro_bias_walk", "acc_bias_ms2", "gyro_scale_err", "acc_scale_err", "gyro_range_rads",
              "acc_range_ms2", "vibration_gain"):
        direct[k] = f"sensors.imu.{k}"
    for k in ("fov_rad", "rays", "hz", "integration_s", "noise_m", "noise_per_m", "dropout_prob",
              "min_m", "max_m", "bin_m"):
        direct[f"tof_{k}"] = f"sensors.tof.{k}"
    for k in ("fps", "latency_s", "rad_per_count", "max_rate_rads", "saturation", "min_height_m",
              "noise_rads", "squal_nominal"):
        direct[f"flow_{k}"] = f"sensors.flow.{k}"
    for k in ("hz", "pos_noise_m", "att_noise_rad", "latency_s"):
        direct[f"mocap_{k}"] = f"sensors.mocap.{k}"
    for k in ("mode", "physics_hz_fast", "physics_hz_reference", "tick_hz", "imu_noise_at_output"):
        direct[k] = f"sim.{k}"
    direct["imu_rot_rpy_rad"] = "sensors.imu.rot_rpy_rad"
    direct["tof_offset_m"] = "sensors.tof.range_offset_m"
    direct["lift_noise_frac"] = "modules.lift_noise_frac"
    direct["lift_noise_tau_s"] = "modules.lift_noise_tau_s"
    direct["gust_force_n"] = "aero.gust_force_n"
    direct["gust_tau_s"] = "aero.gust_tau_s"
    for k in ("sign_x", "sign_y", "swap_xy"):
        direct[f"flow_{k}"] = f"sensors.flow.{k}"
    if "inertia_kgm2" in ident:
        plant_src["inertia_kgm2"] = f"{S['identified.inertia_kgm2']} [identified.inertia_kgm2]"
    if "rot_damping_extra_nms" in ident:
        plant_src["rot_damping_nms"] = f"{S['identified.rot_damping_extra_nms']} [identified.rot_damping_extra_nms]"
    for name, _n in PLANT_PARAM_FIELDS:
        if name in plant_src:
            dsrc[f"plant.{name}"] = plant_src[name]
        else:
            dsrc[f"plant.{name}"] = f"{S[direct[name]]} [{direct[name]}]"
    fw_src = {
        "position.mass_kg": plant_src["mass_kg"],
        "position.max_thrust_n": "derived: 4 x modules.max_lift_n x cos(stroke tilt) (body-z force)",
        "position.drag_per_s": "derived: plant drag_n_s_per_m / mass (b/m)",
        "lateral.drag_per_s": "derived: plant drag_n_s_per_m / mass (b/m)",
        "attitude_control.inertia_kgm2": plant_src["inertia_kgm2"],
        "attitude_control.damping_nms": "derived: counter-force torque per rad/s about the CoM: b h^2 "
                                        "(roll, pitch; h = lift-centre height above the CoM), b (r^2 + s^2) (yaw)",
        "attitude_control.max_torque_rp_nm": "derived: one module's full body-z lift at the smallest roll/pitch arm "
                                             "(the firmware default's rule)",
        "attitude_control.max_yaw_torque_nm": "derived: controller.yaw_torque_margin_frac x min hover margin x "
                                              "sum |yaw arm|",
        "allocate.module_x_m": "derived: pitch arm per unit body-z lift, (r x a)_y / a_z with the tilted axes "
                               "and the lift centre above the CoM",
        "allocate.module_y_m": "derived: roll arm per unit body-z lift, (r x a)_x / a_z",
        "allocate.yaw_arm_m": "derived: yaw arm per unit body-z lift, (r x a)_z / a_z (tilted stroke planes)",
        "allocate.max_lift_n": "derived: modules.max_lift_n x cos(stroke tilt) (body-z force)",
        "drive.flap_hz": S["modules.flap_hz"],
        "drive.max_peak_v": "derived: 2 x the table's largest amplitude (unipolar sine: offset = amplitude)",
        "tof.lever_m": plant_src["tof_pos_m"],
        "tof.fov_rad": S["sensors.tof.fov_rad"],
        "tof.min_range_m": S["sensors.tof.min_m"],
        "tof.max_range_m": S["sensors.tof.max_m"],
        "tof.noise_m": S["sensors.tof.noise_m"],
        "tof.noise_per_m": S["sensors.tof.noise_per_m"],
        "flow.lever_m": plant_src["flow_pos_m"],
        "flow.noise_rads": "derived: sqrt(sensors.flow.noise_rads^2 + (calibration.flow_rad_per_count x fps)^2 / 12) (count quantisation)",
        "flow.latency_s": S["sensors.flow.latency_s"],
        "flow.max_rate_rads": S["sensors.flow.max_rate_rads"],
        "lateral.accel_noise_ms2": S.get("estimator.lateral_accel_noise_ms2", ""),
        "position.kp_xy": S.get("controller.hoverfly_kp_xy", ""),
        "position.kd_xy": S.get("controller.hoverfly_kd_xy", ""),
        "position.ki_xy": S.get("controller.hoverfly_ki_xy", ""),
        "cal.gyro_bias_rads": "derived: sensors.imu gyro_bias + drive_frac(hover) x gyro_bias_flap + "
                              "calibration.gyro_bias_residual_rads (a bias estimated from a prior flight)",
        "cal.trim_roll_rad": S["calibration.trim_roll_rad"],
        "cal.trim_pitch_rad": S["calibration.trim_pitch_rad"],
        "cal.lift_table_v": "derived: modules.lift_table_v (nominal)",
        "cal.lift_table_n": "derived: modules.lift_table_n x cos(stroke tilt): the nominal table as body-z force, "
                            "WITHOUT the true mismatch",
        "cal.torque_trim_nm": S["calibration.torque_trim_nm"],
        "cal.flow_rad_per_count": S["calibration.flow_rad_per_count"],
        "cal.flow_sign_x": S["calibration.flow_sign_x"],
        "cal.flow_sign_y": S["calibration.flow_sign_y"],
        "cal.flow_swap_xy": S["calibration.flow_swap_xy"],
        "cal.tof_offset_m": S["calibration.tof_offset_m"],
    }
    for k in list(common) + list(hover_only):
        dsrc[f"firmware.{k}"] = fw_src[k]

    return Robot(
        name=data["name"], config=config, path=path, configs=list(data["configs"]), data=data,
        _sources=dict(src), components=body_comps, mass_kg=float(mass), com_layout_m=com,
        inertia_kgm2=J, gear_contacts_m=feet - com, gear_radius_m=float(r_foot), derived=derived,
        derived_sources=dsrc)
