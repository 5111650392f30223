"""Missions: the paper's obstacle courses to a sunflower, flown by a planner above the flight software.

    from hoverfly.mission import course_spec, fly_mission
    from hoverfly.planners.operator import OperatorPlanner
    result = fly_mission("course1", OperatorPlanner.from_file("missions/course1_operator.csv"))
    result.landed_on_head, result.landing_error_cm, result.time_s, result.path_length_m

Courses (CourseSpec -> MJCF, scenes/course1.xml and scenes/course2.xml are the default layouts):
a textured floor, a take-off pad at the origin, a curved obstacle the path crosses (a lying
half-buried cylinder: a hump the robot rides over by ToF terrain following), plants (stems and
leaves), and a sunflower (stem, head disc at its height and tilt, a weak texture for the flow
sensor). ``course_spec(name, rng)`` randomizes the layout; every dimension below says where it
comes from (the paper gives the courses only as photographs and "1.2 m in 30 s" / "comparable
length in 15 s", so the layout is an assumption built around those numbers).

The runner (fly_mission) flies the C flight software (hoverfly.firmware.Flight) on the simulator's
slow path. Every 1/planner.rate_hz s it gives the planner an Observation built only from the
hf_input_t samples the flight software was given and the flight software's own state
(planners/base.py); the commands the planner returns go to the flight software on the next ticks
(one per tick, fresh = 1; a heartbeat goes with every other tick). The outcome is judged on the
simulator's truth afterwards (docs/missions.md, "Outcome"):

- landed_on_head: at the end the CoM is inside the head radius (measured in the head's plane from
  its centre) and at rest height above the head surface (feet on the disc: the CoM within
  REST_TOL_M of gear height above the head plane);
- still: truth speed below STILL_SPEED_MS and body rate below STILL_RATE_RADS over the last
  STILL_WINDOW_S of the mission;
- landing_error_cm: horizontal distance of the CoM from the head centre at the end (truth);
- time_s: take-off request to touchdown (the first tick from which the robot stays at rest on
  whatever it landed on); path_length_m: the CoM's path (truth, at 48 Hz) from take-off to
  touchdown;
- failure: the first cause of "no_takeoff" (never rose 1 cm off the pad), "crash" (the flight software's fault or a tilt past 60 deg),
  "collision" (the robot's envelope, a cylinder around its wing tips and feet, intersects a plant,
  a stem or the curved obstacle while airborne -- the plant only has contacts at the feet, so a
  brush with a leaf does not stop it: the envelope check scores it), "timeout" (still airborne
  at the end), "missed_head" (came to rest, not on the head), "not_still" (on the head, moving).
"""
from __future__ import annotations

import math
import os
import tempfile
import time as _time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .planners.base import OBSERVED_STATE, FlowerPrior, Observation, Planner

__all__ = ["CourseSpec", "Hump", "Plant", "Sunflower", "Pad", "MissionResult", "COURSES",
           "course_spec", "fly_mission", "fly_batch", "scene_xml", "surface_below", "terrain_following", "STILL_SPEED_MS",
           "STILL_RATE_RADS", "STILL_WINDOW_S", "REST_TOL_M"]

# "Still": the robot is at rest, not sliding or rocking on the head. 1 cm/s is ~10x the truth
# speed of a robot resting on its feet (contact settling, solref 5 ms) and 5x below the commander's
# own touchdown threshold (land_detect_speed_ms 3 cm/s); 0.3 rad/s rules out a slow topple.
STILL_SPEED_MS = 0.01
STILL_RATE_RADS = 0.3
STILL_WINDOW_S = 0.5
# Resting on the head: CoM within 4 mm of gear height above the head plane. The feet sink
# ~0.02 mm (scene.py); a tilt of the head of 10 deg across the 13 mm foot radius moves the CoM
# height by ~0.2 mm; a robot with one or two feet off the rim tips by > 10 deg and drops > 4 mm.
REST_TOL_M = 0.004
MODE_LANDED = 4
MODE_DISARMED = 0
COLLISION_CHECK_HZ = 48.0
PATH_HZ = 48.0


# ---------------------------------------------------------------------------------------------
# course elements (world frame: x forward, y left, z up; the take-off pad at the origin)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pad:
    """The take-off pad: a square plate at the origin."""

    half_size_m: float = 0.04   # assumption: an 8 cm card square, about 2x the robot's 6 cm wing-tip span
    thickness_m: float = 0.002  # assumption: 2 mm card/foam board; also a small step in range at its edge
    texture: float = 1.0        # assumption: printed speckle like the arena mat (take-off needs good flow)


@dataclass(frozen=True)
class Hump:
    """The curved obstacle: a cylinder lying on the floor, axis horizontal across the path,
    sunk so that only its top arc stands out (a hump of `height_m` over a chord of
    2 sqrt(r^2 - (r - h)^2)). The robot crosses it; the ToF sees the range shrink and grow."""

    x_m: float
    y_m: float
    height_m: float             # top above the floor
    radius_m: float             # curvature radius of the arc
    length_m: float             # along its axis (across the path)
    yaw_rad: float = 0.0        # 0: axis along y (the path along x crosses it)
    texture: float = 0.6        # assumption: a bent leaf/branch, less texture than the mat

    def chord_half_m(self) -> float:
        r, h = self.radius_m, self.height_m
        return math.sqrt(max(r * r - (r - h) ** 2, 0.0))


@dataclass(frozen=True)
class Plant:
    """A plant: a vertical stem and leaves (thin tilted ellipsoids) around it."""

    x_m: float
    y_m: float
    height_m: float             # stem height
    stem_radius_m: float = 0.003  # assumption: a 6 mm seedling stem
    leaf_length_m: float = 0.05   # assumption: 5 cm leaves (small potted plants beside the path)
    leaf_width_m: float = 0.02
    leaf_yaws_rad: Tuple[float, ...] = (0.0, 2.1, 4.2)   # directions the leaves point
    leaf_heights_frac: Tuple[float, ...] = (0.45, 0.65, 0.85)  # along the stem
    texture: float = 0.5        # assumption: green leaves, moderate texture


@dataclass(frozen=True)
class Sunflower:
    """The sunflower: a stem and a head disc. pos_m is the centre of the head's TOP surface (the
    landing target). The head tilts by tilt_rad about a horizontal axis, its normal leaning toward
    azimuth tilt_dir_rad."""

    x_m: float
    y_m: float
    head_top_m: float           # height of the head's top-surface centre
    head_radius_m: float = 0.04   # assumption: a dwarf sunflower head ~8 cm across (5-15 cm for dwarf
    #                               cultivars); the paper's Fig. 1A shows the head wider than the robot
    head_thickness_m: float = 0.015  # assumption: 1.5 cm disc (the florets' cushion)
    tilt_rad: float = math.radians(4.0)  # assumption: a head facing up, nodding 4 deg (a landing target; field
    #                                      heads nod more). At 8 deg the robot -- CoM 1.7 cm above a 1.9 cm
    #                                      footprint -- tips when its drive is cut while it slides (docs/missions.md)
    tilt_dir_rad: float = math.pi  # nods back toward the approaching robot
    stem_radius_m: float = 0.004   # assumption: an 8 mm stem
    texture: float = 0.35       # assumption: the dense, repetitive disc florets give the flow sensor little
    #                             contrast: squal 80 x 0.35 x defocus is 21 at 6 cm above the head, 7 at 3 cm
    #                             and below the flight software's gate (5) in the last ~1.5 cm: it coasts there
    friction: float = 0.6       # assumption: florets/petals, less than the mat's 0.8; no adhesion
    # contact softness: MuJoCo's default solref (0.02 s time constant, damping ratio 1) on the head
    # side; with the feet's stiff 5 ms the pair mixes to ~12 ms, a ~0.1 mm sink under 1.24 g.
    # NOT sticky: no margin/gap, no adhesion actuator, condim 3 (sliding friction only): the robot
    # stays on the head by friction and its own weight, as on a real flower.

    @property
    def pos_m(self) -> Tuple[float, float, float]:
        return (self.x_m, self.y_m, self.head_top_m)

    def normal(self) -> np.ndarray:
        """Unit normal of the head's top surface."""
        st = math.sin(self.tilt_rad)
        return np.array([st * math.cos(self.tilt_dir_rad), st * math.sin(self.tilt_dir_rad),
                         math.cos(self.tilt_rad)])


@dataclass(frozen=True)
class CourseSpec:
    """One course: what is where, how long the paper's flight took, what the planner is told."""

    name: str
    pad: Pad
    humps: Tuple[Hump, ...]
    plants: Tuple[Plant, ...]
    flower: Sunflower
    paper_time_s: float             # the paper's flight time (30 s / 15 s)
    time_limit_s: float             # the mission's simulated duration
    cruise_height_m: float          # the operator's take-off height (above the pad)
    prior_pos_m: Tuple[float, float, float]  # the flower prior given to planners (the nominal head centre)
    prior_sigma_m: float
    randomized: bool = False
    description: str = ""

    def flower_prior(self) -> FlowerPrior:
        return FlowerPrior(pos_m=tuple(float(v) for v in self.prior_pos_m), sigma_m=float(self.prior_sigma_m),
                           head_radius_m=float(self.flower.head_radius_m))

    def scene_xml(self) -> str:
        return scene_xml(self)

    @property
    def mjcf_scene_path(self) -> Optional[Path]:
        """The saved default layout (scenes/<name>.xml) for an unrandomized course, else None."""
        if self.randomized:
            return None
        from .robot import repo_root

        p = repo_root() / "scenes" / f"{self.name}.xml"
        return p if p.exists() else None

    def start_pos_m(self, gear_height_m: float) -> List[float]:
        return [0.0, 0.0, self.pad.thickness_m + gear_height_m]

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# the two courses (defaults). The paper: course 1 is a 1.2 m path in 30 s: take-off, a curved
# obstacle crossed by terrain following, a straight segment past plants, a climb before the
# sunflower, landing on it. Course 2: obstacles closer together, a comparable path in 15 s with
# turns; the ToF saw the flower's height change and the altitude followed it.
# ---------------------------------------------------------------------------------------------
def _course1() -> CourseSpec:
    return CourseSpec(
        name="course1",
        pad=Pad(),
        # assumption: 25 cm past the pad, 3 cm high over a 12 cm chord (r 8 cm): a hump the
        # robot at 6 cm clears with 1.3 cm under its feet if it did NOT follow the terrain, and
        # at which the ToF range falls by half -- the paper's robot "cleared the curved obstacle
        # without additional commands"
        humps=(Hump(x_m=0.25, y_m=0.0, height_m=0.03, radius_m=0.08, length_m=0.25),),
        # assumption: two pairs of potted plants flanking the straight segment 14-16 cm apart,
        # i.e. 4-5 cm between the robot's wing tips and a leaf tip on either side
        plants=(Plant(0.50, 0.13, 0.22), Plant(0.52, -0.14, 0.20, leaf_yaws_rad=(1.0, 3.1, 5.2)),
                Plant(0.72, 0.14, 0.25, leaf_yaws_rad=(0.5, 2.6, 4.7)), Plant(0.70, -0.13, 0.18)),
        # assumption: the head 1.0 m from the pad, top at 9 cm: above the 6 cm cruise height,
        # so the operator climbs before it (the paper's "ascent"); with the climb the path is
        # ~1.2 m, the paper's length
        flower=Sunflower(x_m=1.0, y_m=0.0, head_top_m=0.09),
        paper_time_s=30.0, time_limit_s=40.0, cruise_height_m=0.06,
        prior_pos_m=(1.0, 0.0, 0.09), prior_sigma_m=0.05,
        description="take-off, the hump, a straight segment past plants, a climb, landing on the sunflower")


def _course2() -> CourseSpec:
    return CourseSpec(
        name="course2",
        pad=Pad(),
        # assumption: a lower hump closer to the pad (the obstacles "closer together")
        humps=(Hump(x_m=0.17, y_m=0.0, height_m=0.02, radius_m=0.06, length_m=0.22),),
        # assumption: a slalom: plants on the straight line, the operator turns around them
        plants=(Plant(0.38, -0.02, 0.20), Plant(0.60, 0.06, 0.22, leaf_yaws_rad=(1.0, 3.1, 5.2)),
                Plant(0.42, 0.20, 0.18), Plant(0.64, -0.18, 0.20, leaf_yaws_rad=(0.5, 2.6, 4.7))),
        # assumption: a shorter flower (head top 3.5 cm) that the robot at 6.5 cm passes over;
        # the ToF sees the step and the altitude filter re-anchors on the head, so the altitude
        # rises without an operator command (the paper's second flight)
        flower=Sunflower(x_m=0.85, y_m=0.0, head_top_m=0.035),
        paper_time_s=15.0, time_limit_s=25.0, cruise_height_m=0.065,
        prior_pos_m=(0.85, 0.0, 0.035), prior_sigma_m=0.05,
        description="closer obstacles, a slalom with turns, a short flower the altitude follows")


COURSES = {"course1": _course1, "course2": _course2}


def course_spec(name: str, rng: Optional[np.random.Generator] = None) -> CourseSpec:
    """A course by name ("course1", "course2"). With rng: a randomized layout -- hump position
    +-3 cm and height +-1 cm, plants +-2 cm, the flower +-10 cm (uniform in x and y) from its prior
    and its head height +-1 cm, tilt 0-6 deg toward any azimuth. The prior (what planners are
    told) stays the nominal position."""
    if name not in COURSES:
        raise ValueError(f"unknown course {name!r}: one of {', '.join(COURSES)}")
    c = COURSES[name]()
    if rng is None:
        return c
    u = rng.uniform
    humps = tuple(replace(h, x_m=h.x_m + u(-0.03, 0.03), y_m=h.y_m + u(-0.02, 0.02),
                          height_m=max(0.01, h.height_m + u(-0.01, 0.01)),
                          yaw_rad=u(-0.3, 0.3)) for h in c.humps)
    plants = tuple(replace(p, x_m=p.x_m + u(-0.02, 0.02), y_m=p.y_m + u(-0.02, 0.02),
                           height_m=p.height_m + u(-0.03, 0.03),
                           leaf_yaws_rad=tuple(a + u(-0.5, 0.5) for a in p.leaf_yaws_rad)) for p in c.plants)
    f = c.flower
    flower = replace(f, x_m=f.x_m + u(-0.10, 0.10), y_m=f.y_m + u(-0.10, 0.10),
                     head_top_m=f.head_top_m + u(-0.01, 0.01), tilt_rad=math.radians(u(0.0, 6.0)),
                     tilt_dir_rad=u(-math.pi, math.pi))
    # keep the plants' leaves off the flower head (a leaf over the head would make the course
    # a different task): a plant within head radius + leaf length + 2 cm moves away from it
    moved = []
    for p in plants:
        d = np.array([p.x_m - flower.x_m, p.y_m - flower.y_m])
        need = flower.head_radius_m + p.leaf_length_m + 0.02
        n = float(np.linalg.norm(d))
        if n < need:
            d = d / n if n > 1e-6 else np.array([0.0, 1.0])
            p = replace(p, x_m=flower.x_m + d[0] * need, y_m=flower.y_m + d[1] * need)
        moved.append(p)
    return replace(c, humps=humps, plants=tuple(moved), flower=flower, randomized=True)


# ---------------------------------------------------------------------------------------------
# CourseSpec -> MJCF
# ---------------------------------------------------------------------------------------------
def _n(x: float) -> str:
    return f"{float(x):.6g}"


def _v(v: Sequence[float]) -> str:
    return " ".join(_n(x) for x in v)


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> List[float]:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]


def _qz(a: float) -> List[float]:
    return [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]


def _qx(a: float) -> List[float]:
    return [math.cos(a / 2), math.sin(a / 2), 0.0, 0.0]


def _qy(a: float) -> List[float]:
    return [math.cos(a / 2), 0.0, math.sin(a / 2), 0.0]


def _tilt_quat(tilt: float, azimuth: float) -> List[float]:
    """Rotation taking +z to the unit vector leaning by `tilt` toward `azimuth`."""
    return _quat_mul(_qz(azimuth), _quat_mul(_qy(tilt), _qz(-azimuth)))


_HEADER = """<!-- {name}.xml: {description}.
     GENERATED by hoverfly.mission (CourseSpec to MJCF; `python -m hoverfly.mission write-scenes`
     rewrites it, tests/test_mission.py checks it is what the generator makes). Open it in MuJoCo's
     viewer (python -m mujoco.viewer, then drag this file in) or fly it with `hoverfly mission {name}`
     (docs/missions.md).
     Conventions as scenes/arena.xml: user[0] = texture quality of every collidable geom (the flow
     sensor's squal factor), scene geoms in group 0 (what the ToF, flow and ground-effect rays see),
     none in group 2 (the robot's). Dimensions and their sources: python/hoverfly/mission.py and
     docs/missions.md. Flower head contact: friction {friction}, MuJoCo's default solref, condim 3,
     no margin or adhesion (not sticky). -->
"""


def scene_xml(course: CourseSpec) -> str:
    """The course as a complete MJCF scene (no robot; hoverfly.scene.robot_mjcf inserts it)."""
    f = course.flower
    L: List[str] = [_HEADER.format(name=course.name, description=course.description, friction=_n(f.friction))]
    a = L.append
    a(f'<mujoco model="hoverfly_{course.name}">')
    a('  <compiler angle="radian" autolimits="true"/>')
    a('  <!-- the timestep is for interactive viewing only: the simulator sets its own -->')
    a('  <option timestep="0.0005" gravity="0 0 -9.80665" integrator="implicitfast"/>')
    a('  <size nuser_geom="1"/>')
    a('  <statistic center="0.5 0 0.05" extent="0.8" meansize="0.005"/>')
    a('  <visual>')
    a('    <map znear="0.0025" zfar="200"/>')
    a('    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>')
    a('    <quality shadowsize="4096"/>')
    a('    <global offwidth="1280" offheight="960"/>')
    a('  </visual>')
    a('  <asset>')
    a('    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.75" rgb2="0.1 0.1 0.15" width="256" height="256"/>')
    a('    <!-- the floor: the arena\'s speckled checker mat (texture quality 1) -->')
    a('    <texture name="mat" type="2d" builtin="checker" rgb1="0.62 0.60 0.55" rgb2="0.32 0.30 0.28" mark="random" random="0.15" markrgb="0.9 0.9 0.85" width="512" height="512"/>')
    a('    <material name="floor" texture="mat" texrepeat="10 10" texuniform="true" reflectance="0.05"/>')
    a('    <texture name="pad" type="2d" builtin="checker" rgb1="0.9 0.9 0.9" rgb2="0.2 0.2 0.2" mark="random" random="0.2" markrgb="0.5 0.5 0.5" width="128" height="128"/>')
    a('    <material name="pad" texture="pad" texrepeat="4 4" texuniform="true"/>')
    a('    <material name="hump" rgba="0.45 0.35 0.2 1"/>')
    a('    <material name="stem" rgba="0.25 0.5 0.15 1"/>')
    a('    <material name="leaf" rgba="0.2 0.6 0.2 1"/>')
    a('    <!-- the sunflower head: dark, fine florets (weak texture for the flow sensor) -->')
    a('    <texture name="florets" type="2d" builtin="flat" rgb1="0.3 0.18 0.05" mark="random" random="0.02" markrgb="0.35 0.22 0.07" width="64" height="64"/>')
    a('    <material name="head" texture="florets" rgba="1 1 1 1"/>')
    a('  </asset>')
    a('  <worldbody>')
    a('    <light name="key" pos="0.5 -0.5 2.5" dir="-0.2 0.2 -1" directional="true" castshadow="true" diffuse="0.7 0.7 0.7"/>')
    a('    <light name="fill" pos="-1 1 2" dir="0.4 -0.4 -1" directional="true" castshadow="false" diffuse="0.3 0.3 0.3"/>')
    a('    <!-- floor: 3 m x 3 m, as the arena -->')
    a('    <geom name="floor" type="plane" size="1.5 1.5 0.05" material="floor" group="0" friction="0.8 0.005 0.0001" user="1.0"/>')
    a('    <camera name="overview" pos="0.5 -0.9 0.45" xyaxes="1 0 0 0 0.45 0.89"/>')
    a('    <camera name="side" pos="0.5 -0.6 0.08" xyaxes="1 0 0 0 0.1 1"/>')
    p = course.pad
    a(f'    <!-- take-off pad: {_n(2 * p.half_size_m * 100)} cm square, {_n(p.thickness_m * 1000)} mm thick (Pad) -->')
    a(f'    <geom name="pad" type="box" pos="0 0 {_n(p.thickness_m / 2)}" size="{_n(p.half_size_m)} {_n(p.half_size_m)} {_n(p.thickness_m / 2)}" '
      f'material="pad" group="0" friction="0.8 0.005 0.0001" user="{_n(p.texture)}"/>')
    a('    <body name="course">')
    for i, h in enumerate(course.humps):
        q = _quat_mul(_qz(h.yaw_rad), _qx(math.pi / 2))  # cylinder axis (local z) along the yawed y
        a(f'      <!-- curved obstacle {i}: {_n(h.height_m * 100)} cm high, arc radius {_n(h.radius_m * 100)} cm, '
          f'chord {_n(2 * h.chord_half_m() * 100)} cm (Hump) -->')
        a(f'      <geom name="hump{i}" type="cylinder" pos="{_v([h.x_m, h.y_m, h.height_m - h.radius_m])}" '
          f'quat="{_v(q)}" size="{_n(h.radius_m)} {_n(h.length_m / 2)}" material="hump" group="0" '
          f'friction="0.8 0.005 0.0001" user="{_n(h.texture)}"/>')
    for i, pl in enumerate(course.plants):
        a(f'      <!-- plant {i}: stem {_n(pl.height_m * 100)} cm, {len(pl.leaf_yaws_rad)} leaves of {_n(pl.leaf_length_m * 100)} cm (Plant) -->')
        a(f'      <geom name="plant{i}_stem" type="capsule" fromto="{_v([pl.x_m, pl.y_m, 0.0, pl.x_m, pl.y_m, pl.height_m])}" '
          f'size="{_n(pl.stem_radius_m)}" material="stem" group="0" user="{_n(pl.texture)}"/>')
        for k, (yaw, hf) in enumerate(zip(pl.leaf_yaws_rad, pl.leaf_heights_frac)):
            half = pl.leaf_length_m / 2
            cx = pl.x_m + math.cos(yaw) * (half + pl.stem_radius_m)
            cy = pl.y_m + math.sin(yaw) * (half + pl.stem_radius_m)
            # the leaf's long axis along its yaw, drooping 20 deg (assumption)
            q = _quat_mul(_qz(yaw), _qy(math.radians(20.0)))
            a(f'      <geom name="plant{i}_leaf{k}" type="ellipsoid" pos="{_v([cx, cy, hf * pl.height_m])}" quat="{_v(q)}" '
              f'size="{_n(half)} {_n(pl.leaf_width_m / 2)} 0.001" material="leaf" group="0" user="{_n(pl.texture)}"/>')
    n = f.normal()
    centre = np.array(f.pos_m) - n * (f.head_thickness_m / 2)  # the disc's geometric centre
    q = _tilt_quat(f.tilt_rad, f.tilt_dir_rad)
    stem_top = centre - n * (f.head_thickness_m / 2)
    a(f'      <!-- sunflower: head {_n(2 * f.head_radius_m * 100)} cm across, top centre at {_n(f.head_top_m * 100)} cm, '
      f'tilt {_n(math.degrees(f.tilt_rad))} deg (Sunflower) -->')
    a(f'      <geom name="flower_stem" type="capsule" fromto="{_v([f.x_m, f.y_m, 0.0, stem_top[0], stem_top[1], max(stem_top[2], 0.005)])}" '
      f'size="{_n(f.stem_radius_m)}" material="stem" group="0" user="0.5"/>')
    a(f'      <geom name="flower_head" type="cylinder" pos="{_v(centre)}" quat="{_v(q)}" '
      f'size="{_n(f.head_radius_m)} {_n(f.head_thickness_m / 2)}" material="head" group="0" '
      f'friction="{_n(f.friction)} 0.005 0.0001" condim="3" user="{_n(f.texture)}"/>')
    # petals: a ring just under the rim, a SITE (drawn only; mj_ray ignores sites, so the ToF
    # and flow see the head disc alone)
    a(f'      <site name="flower_petals" type="cylinder" pos="{_v(centre - n * 0.002)}" quat="{_v(q)}" '
      f'size="{_n(f.head_radius_m * 1.45)} 0.001" rgba="0.95 0.8 0.1 1" group="1"/>')
    a('    </body>')
    a('  </worldbody>')
    a('</mujoco>')
    return "\n".join(L) + "\n"


def write_scenes(directory: Union[str, Path, None] = None) -> List[Path]:
    """Write the default layouts (scenes/course1.xml, scenes/course2.xml)."""
    from .robot import repo_root

    d = Path(directory) if directory else repo_root() / "scenes"
    out = []
    for name in COURSES:
        path = d / f"{name}.xml"
        _atomic_write(path, scene_xml(course_spec(name)))
        out.append(path)
    return out


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------------------------------
# the runner
# ---------------------------------------------------------------------------------------------
class MissionComputer:
    """The flight computer of a mission: the C flight software (hoverfly.firmware.Flight) with a
    planner above it. step() is called by the simulator's slow path with the tick's hf_input_t and
    the heartbeat command; it passes both through to the flight software, with the planner's next
    queued command in place of the heartbeat when there is one, and calls the planner every
    1/rate_hz s with an Observation of the flight software's own state and the samples since the
    last update. Nothing here can reach the simulator."""

    def __init__(self, flight_sw: Any, planner: Planner, rate_hz: float):
        from .sim import REQUESTS, TRAJ_KINDS

        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"planner rate_hz must be positive, got {rate_hz!r}")
        self.fw = flight_sw
        self.planner = planner
        self.period_s = 1.0 / float(rate_hz)
        self._requests = REQUESTS
        self._traj_kinds = TRAJ_KINDS
        self._queue: List[dict] = []
        self._tof: List[Tuple[float, float, float]] = []
        self._flow: List[Tuple[float, float, float, float]] = []
        self._next_update_s = 0.0
        self.updates = 0
        self.commands_sent = 0
        self.log: List[Tuple[float, dict]] = []   # (t_s, command) as sent

    def _normalize(self, c: Mapping[str, Any]) -> dict:
        out = {}
        for k, v in c.items():
            if k == "request" and isinstance(v, str):
                if v.lower() not in self._requests:
                    raise ValueError(f"planner command: unknown request {v!r}: one of {', '.join(self._requests)}")
                v = self._requests[v.lower()]
            elif k == "traj_kind" and isinstance(v, str):
                v = self._traj_kinds[v.lower()]
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = list(v)
            out[k] = v
        out["fresh"] = 1
        return out

    def step(self, inp: Mapping[str, Any], cmd: Mapping[str, Any]) -> dict:
        t_s = float(inp["t_us"]) * 1e-6
        if inp["tof_new"]:
            self._tof.append((float(inp["tof_t_us"]) * 1e-6, float(inp["tof_distance_m"]), float(inp["tof_reliability"])))
        if inp["flow_new"]:
            self._flow.append((float(inp["flow_t_us"]) * 1e-6, float(inp["flow_dx"]), float(inp["flow_dy"]),
                               float(inp["flow_squal"])))
        if self._queue:
            c = dict(cmd)
            c.update(self._queue.pop(0))
            self.log.append((t_s, c))
            self.commands_sent += 1
            cmd = c
        out = self.fw.step(inp, cmd)
        if t_s + 1e-9 >= self._next_update_s and not self.planner.done:
            obs = Observation(
                t_s=t_s,
                state={k: np.asarray(self.fw.get(k), dtype=float) for k in OBSERVED_STATE},
                tof=np.array(self._tof, dtype=float).reshape(-1, 3),
                flow=np.array(self._flow, dtype=float).reshape(-1, 4),
                lateral_tof={},  # hf_input_t carries no lateral ToF: none are mounted
            )
            self._tof.clear()
            self._flow.clear()
            self.updates += 1
            for c in self.planner.update(obs) or []:
                self._queue.append(self._normalize(c))
            self._next_update_s += self.period_s
            if self._next_update_s <= t_s:  # never fall behind by more than one period
                self._next_update_s = t_s + self.period_s
        return out

    def get(self, name: str):
        return self.fw.get(name)


@dataclass
class MissionResult:
    """The outcome of one mission (truth-judged; see the module docstring)."""

    course: CourseSpec
    landed_on_head: bool
    still: bool
    landing_error_cm: float
    time_s: float
    path_length_m: float
    failure: Optional[str]
    flight: Any = field(repr=False, default=None)
    seed: int = 0
    planner: str = ""
    touched_down: bool = False
    rest_height_above_head_mm: float = float("nan")
    min_clearance_mm: float = float("nan")      # closest approach of the envelope to an obstacle
    collided_with: Optional[str] = None
    wall_s: float = float("nan")
    planner_updates: int = 0
    commands_sent: int = 0
    flower_pos_m: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def success(self) -> bool:
        return self.landed_on_head and self.still and self.failure is None

    def as_dict(self) -> Dict[str, Any]:
        d = {k: getattr(self, k) for k in (
            "landed_on_head", "still", "landing_error_cm", "time_s", "path_length_m", "failure",
            "seed", "planner", "touched_down", "rest_height_above_head_mm", "min_clearance_mm",
            "collided_with", "wall_s", "planner_updates", "commands_sent")}
        d["success"] = self.success
        d["course"] = self.course.name
        d["flower_pos_m"] = [float(v) for v in self.flower_pos_m]
        d["paper_time_s"] = self.course.paper_time_s
        for k, v in list(d.items()):
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
            elif isinstance(v, (np.floating, np.integer, np.bool_)):
                d[k] = v.item()
        return d


def _envelope(robot: Any) -> Tuple[float, float, float]:
    """The robot's envelope as a vertical cylinder about the CoM: radius (wing tips), bottom
    (feet) and top, from its component boxes (body frame)."""
    r, zlo, zhi = 0.0, -robot.gear_height_m, 0.0
    for c in robot.components:
        pos = np.asarray(c.pos_m, dtype=float)
        half = np.asarray(c.size_m, dtype=float) / 2.0 if c.size_m is not None else np.zeros(3)
        cy, sy = math.cos(c.yaw_rad), math.sin(c.yaw_rad)
        for sx_ in (-1, 1):
            for sy_ in (-1, 1):
                lx, ly = sx_ * half[0], sy_ * half[1]
                x, y = pos[0] + cy * lx - sy * ly, pos[1] + sy * lx + cy * ly
                r = max(r, math.hypot(x, y))
        zlo, zhi = min(zlo, pos[2] - half[2]), max(zhi, pos[2] + half[2])
    return r, zlo, zhi


_OBSTACLE_PREFIXES = ("hump", "plant", "flower_stem")


def _collision_check(course: CourseSpec, robot: Any, flight: Any, until_i: int) -> Tuple[float, Optional[str], Optional[float]]:
    """Closest approach (m) of the robot's envelope to any obstacle geom (humps, plants, the
    flower's stem; not the floor, the pad or the head, which it may stand on) while airborne,
    sampled at COLLISION_CHECK_HZ; the first geom it intersected and when (s), if any."""
    import mujoco

    radius, zlo, zhi = _envelope(robot)
    half_h = (zhi - zlo) / 2
    zc = (zhi + zlo) / 2
    text = scene_xml(course).replace(
        "  </worldbody>",
        f'    <body name="probe" mocap="true"><geom name="probe" type="cylinder" size="{_n(radius)} {_n(half_h)}" '
        f'pos="0 0 {_n(zc)}" contype="0" conaffinity="0" group="3"/></body>\n  </worldbody>')
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    obstacles = [g for g in range(m.ngeom)
                 if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith(_OBSTACLE_PREFIXES)]
    airborne = flight.mode >= 1
    stride = max(1, int(round(flight.tick_hz / COLLISION_CHECK_HZ)))
    best, hit, hit_t = float("inf"), None, None
    fromto = np.zeros(6)
    for i in range(0, max(until_i, 1), stride):
        if not airborne[i]:
            continue
        d.mocap_pos[0] = flight.pos_m[i]
        d.mocap_quat[0] = flight.quat[i]
        mujoco.mj_kinematics(m, d)
        for g in obstacles:
            dist = mujoco.mj_geomDistance(m, d, probe, g, 0.05, fromto)
            if dist < best:
                best = dist
            if dist < 0.0 and hit is None:
                hit, hit_t = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g), float(flight.time_s[i])
    return best, hit, hit_t


def _judge(course: CourseSpec, robot: Any, flight: Any) -> Dict[str, Any]:
    f = course.flower
    t, pos, vel, omega = flight.time_s, flight.pos_m, flight.vel_ms, flight.omega_rads
    hz = flight.tick_hz
    n = len(t)
    gear = robot.gear_height_m
    speed = np.linalg.norm(vel, axis=1)
    rate = np.linalg.norm(omega, axis=1)
    at_rest = (speed < STILL_SPEED_MS) & (rate < STILL_RATE_RADS)
    # tilt of the body z axis (truth), for the crash test
    q = flight.quat
    bz_z = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    tilt_deg = np.degrees(np.arccos(np.clip(bz_z, -1.0, 1.0)))
    started = np.nonzero(flight.mode >= 1)[0]
    i_start = int(started[0]) if len(started) else 0
    # touchdown: the first tick after lift-off from which the robot stays at rest to the end
    lifted = np.nonzero(pos[:, 2] > course.start_pos_m(gear)[2] + 0.01)[0]
    i_touch = None
    if len(lifted):
        moving = np.nonzero(~at_rest)[0]
        last_moving = int(moving[-1]) if len(moving) else -1
        cand = max(last_moving + 1, int(lifted[0]))
        if cand < n:
            i_touch = cand
    w = max(1, int(round(STILL_WINDOW_S * hz)))
    still = bool(at_rest[-w:].all())
    # the final pose relative to the head
    nrm = f.normal()
    rel = pos[-1] - np.array(f.pos_m)
    h = float(rel @ nrm)
    radial = rel - h * nrm
    radial_m = float(np.linalg.norm(radial))
    horiz_err_m = float(np.hypot(pos[-1, 0] - f.x_m, pos[-1, 1] - f.y_m))
    on_head = radial_m < f.head_radius_m and abs(h - gear) < REST_TOL_M
    # path: the CoM at PATH_HZ from take-off to touchdown (or the end)
    i_end = i_touch if i_touch is not None else n - 1
    stride = max(1, int(round(hz / PATH_HZ)))
    idx = np.arange(i_start, i_end + 1, stride)
    if len(idx) and idx[-1] != i_end:
        idx = np.append(idx, i_end)
    path = float(np.sum(np.linalg.norm(np.diff(pos[idx], axis=0), axis=1))) if len(idx) > 1 else 0.0
    clearance, hit, hit_t = _collision_check(course, robot, flight, i_end + 1)
    crashed = bool(np.any(flight.fault[i_start:] != 0)) or bool(np.any(tilt_deg[i_start:] > 60.0))
    touched_down = i_touch is not None
    if not len(lifted):
        failure = "no_takeoff"
    elif crashed:
        failure = "crash"
    elif hit is not None:
        failure = "collision"
    elif not touched_down and not still:
        failure = "timeout"
    elif not on_head:
        failure = "missed_head"
    elif not still:
        failure = "not_still"
    else:
        failure = None
    return dict(
        landed_on_head=bool(on_head), still=still, landing_error_cm=100.0 * horiz_err_m,
        time_s=float(t[i_touch] - t[i_start]) if touched_down else float(t[-1] - t[i_start]),
        path_length_m=path, failure=failure, touched_down=touched_down,
        rest_height_above_head_mm=1000.0 * (h - gear), min_clearance_mm=1000.0 * clearance,
        collided_with=hit)


def _course_scene_file(course: CourseSpec) -> Tuple[str, Optional[str]]:
    """A scene file for the simulator: the saved one for a default course, else a temp file."""
    saved = course.mjcf_scene_path
    if saved is not None and saved.read_text() == scene_xml(course):
        return str(saved), None
    fd, tmp = tempfile.mkstemp(prefix=f"hoverfly_{course.name}_", suffix=".xml")
    with os.fdopen(fd, "w") as fh:
        fh.write(scene_xml(course))
    return tmp, tmp


# The missions' air: still (no arena draft), see fly_mission
STILL_AIR: Mapping[str, Any] = {"gust_force_n": 0.0}
# --air: still (the default) or the arena draft the description calibrates (aero.gust_force_n)
AIRS: Mapping[str, Mapping[str, Any]] = {"still": STILL_AIR, "draft": {}}


def fly_mission(course: Union[CourseSpec, str], planner: Planner, *, seed: int = 0,
                duration_s: Optional[float] = None, stack: str = "hoverfly", robot: str = "hsiao2026",
                config: str = "without_mcu", flight_params: Optional[Mapping[str, Any]] = None,
                record: Optional[Sequence[str]] = None,
                plant_overrides: Optional[Mapping[str, Any]] = None) -> MissionResult:
    """Fly one mission: the course, the planner above the C flight software, truth-judged.

    config: the robot's mass configuration; "without_mcu" (1.24 g), as the paper flew its
    operator flights (computation offboard). duration_s: default the planner's own time budget
    (a DURATION_S attribute: the autonomous search needs longer than an operator who sees the
    flower) or else the course's time_limit_s. seed: the simulator's (sensor noise, module
    mismatch) seed. plant_overrides: on top of the description; default STILL_AIR (the courses
    are this project's scenes, not the paper's arena, whose draft aero.gust_force_n was calibrated
    on hover_5cm; the robot's own lift noise stays); {} flies them in that draft."""
    from . import firmware
    from .robot import load_robot
    from .sim import DEFAULT_RECORD, Simulator

    wall0 = _time.perf_counter()
    if isinstance(course, str):
        course = course_spec(course)
    rob = load_robot(robot, config)
    scene, tmp = _course_scene_file(course)
    try:
        po = dict(STILL_AIR if plant_overrides is None else plant_overrides)
        sim = Simulator(rob, scene=scene, seed=seed, plant_overrides=po or None)
    finally:
        if tmp:
            os.unlink(tmp)
    params = sim.flight_params(stack, flight_params)
    computer = MissionComputer(firmware.Flight(params), planner, float(planner.rate_hz))
    planner.reset(course.flower_prior())
    rec = list(DEFAULT_RECORD) + ["alt.surface_steps", "alt.rejected", "flow_meas.status", "cmd.activity"]
    if record:
        rec += [r for r in record if r not in rec]
    if duration_s is None:
        duration_s = getattr(planner, "DURATION_S", None) or course.time_limit_s
    duration = float(duration_s)
    flight = sim.run(computer, None, duration, record=rec,
                     initial_state={"pos_m": course.start_pos_m(rob.gear_height_m)})
    j = _judge(course, rob, flight)
    return MissionResult(course=course, flight=flight, seed=seed, planner=type(planner).__name__,
                         wall_s=_time.perf_counter() - wall0, planner_updates=computer.updates,
                         commands_sent=computer.commands_sent, flower_pos_m=course.flower.pos_m, **j)


def surface_below(course: CourseSpec, pos_m: np.ndarray, stride: int = 1) -> Tuple[np.ndarray, List[str]]:
    """Truth: the height of each position above the first scene surface straight below it (m)
    and that surface's geom name -- what "height above what is below" means for the altitude
    filter (its ToF looks along the body axis; at the course's tilts of a few degrees the two
    differ by well under a millimetre on flat parts)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(scene_xml(course))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    pos = np.asarray(pos_m, dtype=float)[::stride]
    h = np.full(len(pos), np.nan)
    names: List[str] = []
    gid = np.zeros(1, dtype=np.int32)
    down = np.array([0.0, 0.0, -1.0])
    for i, p in enumerate(pos):
        dist = mujoco.mj_ray(m, d, p, down, None, 1, -1, gid)
        h[i] = dist if dist >= 0 else np.nan
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(gid[0])) if dist >= 0 else "")
    return h, names


def terrain_following(result: "MissionResult", geom_prefix: str = "hump") -> Dict[str, Any]:
    """How the robot held its height over a course element while the operator held the altitude
    setpoint: the truth height of the CoM above the surface below (surface_below) against the
    commander's height setpoint, and the altitude filter's estimate against that truth, over the
    ticks whose surface below is `geom_prefix`* (and the robot FLYING). Sampled at 48 Hz."""
    f = result.flight
    stride = max(1, int(round(f.tick_hz / PATH_HZ)))
    h, names = surface_below(result.course, f.pos_m, stride)
    sp = f.sp_pos_m[::stride, 2]
    est = f.estimates["alt.z_m"][::stride]
    flying = f.estimates["cmd.mode"][::stride] == 2
    over = np.array([n.startswith(geom_prefix) for n in names]) & flying
    if not over.any():
        return dict(ticks_over=0)
    dev = h[over] - sp[over]
    err = est[over] - h[over]
    return dict(ticks_over=int(over.sum()), seconds_over=float(over.sum() / PATH_HZ),
                height_minus_setpoint_max_cm=float(100 * np.max(np.abs(dev))),
                height_minus_setpoint_rms_cm=float(100 * np.sqrt(np.mean(dev ** 2))),
                estimate_minus_truth_max_cm=float(100 * np.max(np.abs(err))),
                estimate_minus_truth_rms_cm=float(100 * np.sqrt(np.mean(err ** 2))),
                surface_steps=int(f.estimates["alt.surface_steps"][-1]),
                truth_z_max_cm=float(100 * np.max(f.pos_m[::stride][over, 2])))


# ---------------------------------------------------------------------------------------------
# batches, the command line
# ---------------------------------------------------------------------------------------------
def fly_batch(course: str, make_planner: Any, runs: int, seed: int = 0, **kwargs: Any) -> Dict[str, Any]:
    """Fly `runs` randomized courses (run i: layout from np.random.default_rng([seed, i]), the
    simulator's seed seed * 1000 + i) with a fresh planner from make_planner() each. Returns
    success_rate, landing_error_rms_cm (over the runs that landed on the head), the RMS over every
    run that touched down, runs, failures by cause, and the mean wall time per mission."""
    if runs < 1:
        raise ValueError(f"--runs must be at least 1, got {runs}")
    results = []
    for i in range(runs):
        spec = course_spec(course, np.random.default_rng([seed, i]))
        results.append(fly_mission(spec, make_planner(), seed=seed * 1000 + i, **kwargs))
    ok = [r for r in results if r.success]
    down = [r for r in results if r.touched_down]
    failures: Dict[str, int] = {}
    for r in results:
        if r.failure:
            failures[r.failure] = failures.get(r.failure, 0) + 1
    rms = lambda rs: float(math.sqrt(np.mean([r.landing_error_cm ** 2 for r in rs]))) if rs else None  # noqa: E731
    return dict(course=course, planner=results[0].planner, runs=runs, seed=seed,
                success_rate=len(ok) / runs, landing_error_rms_cm=rms(ok),
                landing_error_rms_touched_down_cm=rms(down), failures=failures,
                wall_s_per_mission=float(np.mean([r.wall_s for r in results])),
                results=[r.as_dict() for r in results])


def _planner_factory(args: Any):
    if args.planner == "operator":
        if not args.script:
            raise ValueError("--planner operator needs --script FILE (e.g. missions/course1_operator.csv)")
        from .planners.operator import OperatorPlanner

        OperatorPlanner.from_file(args.script, args.rate_hz)  # parse once: a bad line fails before any flight
        return lambda: OperatorPlanner.from_file(args.script, args.rate_hz)
    if args.script:
        raise ValueError("--script is for --planner operator")
    try:
        from .planners.auto import AutoPlanner  # type: ignore
    except ImportError as e:
        raise ValueError(f"--planner auto: the onboard planner is not built in this tree (hoverfly.planners.auto: {e})") from None
    return AutoPlanner


def add_parser(sub: Any) -> None:
    """Register `hoverfly mission` (and `hoverfly teleop`) on the CLI's subparsers."""
    p = sub.add_parser("mission", help="fly an obstacle course to the sunflower (operator script or onboard planner)")
    p.add_argument("course", choices=list(COURSES))
    p.add_argument("--planner", choices=["operator", "auto"], default="operator")
    p.add_argument("--script", help="operator script (missions/*.csv; docs/missions.md)")
    p.add_argument("--rate-hz", type=float, default=20.0, help="operator packet rate, 1-50 Hz (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", type=int, default=None, help="fly N randomized courses, report the success rate")
    p.add_argument("--stack", choices=["paper", "hoverfly"], default="hoverfly")
    p.add_argument("--air", choices=list(AIRS), default="still",
                   help="still (default) or the arena draft calibrated on hover_5cm (docs/missions.md \"Air\")")
    p.add_argument("--plots", metavar="DIR", help="desired / estimated / measured figures (Fig. 9D/F)")
    p.add_argument("--json", action="store_true", help="print the result dict")
    p.set_defaults(func=from_args)
    from . import teleop

    teleop.add_parser(sub)


def from_args(args: Any) -> int:
    import json
    import sys

    make = _planner_factory(args)
    if args.runs is not None:
        summary = fly_batch(args.course, make, args.runs, args.seed, stack=args.stack,
                            plant_overrides=AIRS[args.air])
        if args.json:
            json.dump(summary, sys.stdout, indent=2)
            sys.stdout.write("\n")
            return 0
        e = summary["landing_error_rms_cm"]
        print(f"{args.course}, {summary['planner']}, {args.runs} randomized runs from seed {args.seed}: "
              f"success_rate {summary['success_rate']:.2f}, landing_error_rms_cm "
              f"{'n/a' if e is None else f'{e:.2f}'}, failures {summary['failures'] or 'none'}, "
              f"{summary['wall_s_per_mission']:.1f} s wall per mission")
        return 0
    r = fly_mission(args.course, make(), seed=args.seed, stack=args.stack, plant_overrides=AIRS[args.air])
    if args.plots:
        from .plots import plot_flight

        t0 = float(r.flight.time_s[int(np.argmax(r.flight.mode >= 1))])
        for f in plot_flight(r.flight, args.plots, f"{args.course}_{args.planner}_seed{args.seed}", takeoff_s=t0,
                             title=f"{args.course}, {args.planner}, seed {args.seed}: "
                                   f"{'landed on the head' if r.success else r.failure}"):
            print(f"wrote {f}", file=sys.stderr)
    if args.json:
        json.dump(r.as_dict(), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"{args.course} ({args.planner}, seed {args.seed}): "
          f"{'LANDED on the head and still' if r.success else 'FAILED: ' + str(r.failure)}; "
          f"landing error {r.landing_error_cm:.1f} cm, time {r.time_s:.1f} s (paper {r.course.paper_time_s:.0f} s), "
          f"path {r.path_length_m:.2f} m, closest obstacle {r.min_clearance_mm:.0f} mm, "
          f"{r.wall_s:.1f} s wall")
    return 0  # a flight that ran is a result, whatever its outcome; bad input exits 1 (cli.py)


if __name__ == "__main__":  # python -m hoverfly.mission write-scenes
    import sys

    if sys.argv[1:] == ["write-scenes"]:
        for p in write_scenes():
            print(f"wrote {p}")
        raise SystemExit(0)
    raise SystemExit("usage: python -m hoverfly.mission write-scenes")
