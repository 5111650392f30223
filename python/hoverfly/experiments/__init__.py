"""The paper's flights as named experiments (docs/experiments.md).

    flight, metrics = hoverfly.experiments.run("hover_5cm", seed=0, stack="paper")
    flight, metrics = hoverfly.experiments.run("circle", seed=3, stack="hoverfly", short=True)

Computers and mass configurations follow the paper: "onboard" is the C flight software on the
robot's MCU, so the robot carries the MCU board ("with_mcu", 1.29 g); "offboard" is the float64
twin on the offboard computer with the robot sensing onboard ("without_mcu", 1.24 g). The paper
flew everything but the mcu_* flights offboard; each experiment defaults to what the paper flew.

Commands go as the paper's ground station sent them: a take-off request at 0.5 s (1 s minimum-jerk
climb to the experiment's height), then, for the trajectory experiments, one TRAJECTORY request
at 2.0 s (the commander is FLYING from ~1.5 s; a request before that would be ignored, and the
metrics say whether it was accepted: ``traj_started``), and a heartbeat every tick.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

from ..analysis.metrics import EXPERIMENT_METRICS, experiment_metrics, hover_window
from ..analysis.misses import flight_diagnostics

__all__ = ["run", "EXPERIMENTS", "SPECS", "ExperimentSpec", "PAPER", "PAPER_DERIVED", "commands_for",
           "EXPERIMENT_METRICS", "TAKEOFF_S", "REQUEST_S"]

_CONFIG = {"onboard": "with_mcu", "offboard": "without_mcu"}
TAKEOFF_S = 0.5    # take-off request (s)
REQUEST_S = 2.0    # trajectory request (s): after the take-off has completed (FLYING from ~1.5 s)
CLIMB_S = 1.0      # the commander's take-off climb (commander.takeoff_s)
SETTLE_S = 2.0     # hover windows start this long after the take-off request
MODE_FLYING = 2
# the short (CI) trajectory flights: long enough for a setpoint transition to finish
SHORT_TRAJ_S = REQUEST_S + 3.5
# recorded besides hoverfly.sim.DEFAULT_RECORD: the commander's activity (was the trajectory
# accepted?) and the flow measurement's status (how much of a flight coasted)
EXTRA_RECORD = ("cmd.activity", "flow_meas.status", "lat.accepted", "lat.rejected")


@dataclass(frozen=True)
class ExperimentSpec:
    """One of the paper's flights.

    height_m: take-off height of the CoM above the floor. duration_s: the whole simulated
    flight (take-off included); short_duration_s: the CI version. trajectory: the TRAJECTORY
    request's command fields (None: a hover). window: "hover" = [take-off + settle_s, end],
    "trajectory" = [trajectory request, end]. paper: the paper's figures by metric key
    (shared/design/paper-results.md); paper_repeats: how many flights the paper averaged.
    assumptions: what the paper does not say and this definition assumes."""

    name: str
    title: str
    height_m: float
    duration_s: float
    short_duration_s: float
    computer: str
    paper: Mapping[str, float]
    paper_repeats: int
    trajectory: Optional[Mapping[str, Any]] = None
    window: str = "hover"
    settle_s: float = SETTLE_S
    mocap_feedback: bool = False
    assumptions: Tuple[str, ...] = ()
    figure: str = ""

    @property
    def config(self) -> str:
        return _CONFIG[self.computer]


def _setpoints(distance_m: float, period_s: float, transition_s: float) -> Dict[str, Any]:
    return {"traj_kind": "setpoints", "traj_a_m": [0.0, 0.0, 0.0], "traj_b_m": [distance_m, 0.0, 0.0],
            "traj_period_s": period_s, "traj_transition_s": transition_s}


# Min-jerk transition: peak speed 1.875 d / T. 40 cm at the paper's 68.4 cm/s -> T = 1.10 s;
# 30 cm at the paper's 19.8 cm/s -> T = 2.84 s.
_SP40_T = 1.10
_SP30_T = 2.84
# The circle: 18 cm across at the paper's 59.3 cm/s is a 0.95 s loop (v = pi D / T); the paper's
# 6.09 cm RMS error also only fits a fast loop (a phase lag of ~0.1 s on a 9 cm radius at 1 Hz is
# ~5.6 cm; on a slow loop the error would be hover-sized). We command 1.0 s loops (56.5 cm/s).
_CIRCLE_T = 1.0
# The figure eight: the paper gives no period; one loop in the 7 s (6.5 s period: with the
# commander's 1 s phase-rate ramp the phase reaches 2 pi at 7 s).
_FIG8_T = 6.5

SPECS: Dict[str, ExperimentSpec] = {s.name: s for s in (
    ExperimentSpec(
        "hover_5cm", "12 s hover at 5 cm (onboard sensing, offboard computation)", 0.05, 12.0, 4.0,
        "offboard",
        {"lateral_rms_cm": 3.24, "altitude_rms_cm": 0.25, "est_lateral_rms_cm": 1.8,
         "est_altitude_rms_cm": 0.1, "lateral_drift_cm": 2.0}, 5, figure="Fig. 4A-C"),
    ExperimentSpec(
        "hover_10cm", "12 s hover at 10 cm", 0.10, 12.0, 4.0, "offboard",
        {"lateral_rms_cm": 3.65, "altitude_rms_cm": 0.26}, 5, figure="Fig. 4D-F"),
    ExperimentSpec(
        "setpoint_40cm", "two setpoints 40 cm apart, 7 s", 0.10, REQUEST_S + 7.0, SHORT_TRAJ_S,
        "offboard",
        {"max_speed_cms": 68.4, "altitude_rms_cm": 0.78, "lateral_rms_cm": 4.52, "est_position_max_cm": 1.96},
        3, trajectory=_setpoints(0.40, 6.0, _SP40_T), window="trajectory", figure="Fig. 5A-B",
        assumptions=("height 10 cm (not given; at 5 cm the 68 cm/s peak would be ~15 rad/s of flow, twice "
                     "the PAA3905's 7.4 rad/s)",
                     "one A->B->A cycle in 6 s (the caption's '6-s flight'), flown for the text's 7 s; "
                     f"{_SP40_T} s minimum-jerk transitions: commanded peak {187.5 * 0.40 / _SP40_T:.1f} cm/s",
                     "along x")),
    ExperimentSpec(
        "figure8", "22 cm x 10 cm figure eight in the vertical x-z plane, 7 s", 0.10, REQUEST_S + 7.0,
        SHORT_TRAJ_S, "offboard", {"altitude_rms_cm": 0.29, "lateral_rms_cm": 2.19}, 3,
        trajectory={"traj_kind": "figure8", "traj_a_m": [0.0, 0.0, 0.0], "traj_b_m": [0.22, 0.0, 0.10],
                    "traj_period_s": _FIG8_T},
        window="trajectory", figure="Fig. 5C-D",
        assumptions=("centre 10 cm above the floor (the loop spans 5-15 cm)",
                     f"period {_FIG8_T} s: one loop in the 7 s (not given)",
                     "the paper's 'position' RMS read as the lateral (x, y) RMS, like the hovers'")),
    ExperimentSpec(
        "circle", "18 cm x 18 cm horizontal circle at 5 cm with yaw, 7 s", 0.05, REQUEST_S + 7.0,
        SHORT_TRAJ_S, "offboard", {"max_speed_cms": 59.3, "altitude_rms_cm": 0.34, "lateral_rms_cm": 6.09},
        3, trajectory={"traj_kind": "circle", "traj_a_m": [0.0, 0.0, 0.0], "traj_b_m": [0.18, 0.18, 0.0],
                       "traj_period_s": _CIRCLE_T, "traj_yaw_per_rev": 1.0},
        window="trajectory", figure="Fig. 5E-F",
        assumptions=(f"{_CIRCLE_T} s loops ({100 * math.pi * 0.18 / _CIRCLE_T:.1f} cm/s commanded): the "
                     "paper's 59.3 cm/s peak and 6.09 cm RMS only fit a ~1 s loop",
                     "one yaw turn per loop (the paper says 'with yaw rotation', not how much)",
                     "at 5 cm the flow is ~12 rad/s, above the PAA3905's 7.4 rad/s: the twin's sensor "
                     "clamps (sensors.flow.saturation = 0)")),
    ExperimentSpec(
        "mocap_feedback", "4 s hover at 5 cm, estimator vs motion capture", 0.05, 4.0, 3.0, "offboard",
        {"est_attitude_rms_deg": 1.8, "est_rate_rms_dps": 0.8, "est_position_rms_cm": 0.2,
         "est_velocity_rms_cms": 2.6}, 1, settle_s=CLIMB_S, mocap_feedback=True, figure="Fig. 3C",
        assumptions=("the controller flies on the motion-capture pose (flight_params nav_source = 1: "
                     "position from mocap relative to the take-off point, velocity a low-passed finite "
                     "difference of the samples, attitude the latest sample propagated with the gyro); "
                     "the onboard estimators run alongside and are scored against motion capture",
                     "height 5 cm; window from the end of the 1 s climb")),
    ExperimentSpec(
        "mcu_hover", "10 s hover at 7.5 cm with the MCU board (onboard computation)", 0.075, 10.0, 4.0,
        "onboard", {"altitude_rms_cm": 0.32, "lateral_rms_cm": 2.17}, 1, figure="Fig. 7B-C"),
    ExperimentSpec(
        "mcu_setpoint", "two setpoints 30 cm apart with the MCU board, 7 s", 0.075, REQUEST_S + 7.0,
        SHORT_TRAJ_S, "onboard", {"max_speed_cms": 19.8, "altitude_rms_cm": 0.57, "lateral_rms_cm": 2.21},
        1, trajectory=_setpoints(0.30, 7.0, _SP30_T), window="trajectory", figure="Fig. 7D-E",
        assumptions=("height 7.5 cm (as mcu_hover)",
                     f"one A->B->A cycle in 7 s with {_SP30_T} s transitions: commanded peak "
                     f"{187.5 * 0.30 / _SP30_T:.1f} cm/s (the paper's 19.8 cm/s)")),
)}

# The paper's numbers by experiment and metric key (shared/design/paper-results.md).
PAPER: Dict[str, Dict[str, float]] = {k: dict(s.paper) for k, s in SPECS.items()}
# Derived from the paper's text, not printed as such: "onboard sensing raised hover position error
# by 65 %" -> the motion-capture-feedback hover's lateral error 3.24 / 1.65 cm.
PAPER_DERIVED = {"mocap_feedback_hover_lateral_rms_cm": 3.24 / 1.65}


def commands_for(spec: ExperimentSpec, request_s: float = REQUEST_S) -> List[Tuple[float, Dict[str, Any]]]:
    """The ground station's packets: take-off, then the trajectory request once FLYING
    (heartbeats on every tick are the simulator's default)."""
    cmds: List[Tuple[float, Dict[str, Any]]] = [
        (TAKEOFF_S, {"request": "takeoff", "target_m": [0.0, 0.0, spec.height_m]})]
    if spec.trajectory is not None:
        cmds.append((request_s, dict(spec.trajectory, request="trajectory")))
    return cmds


def _window(spec: ExperimentSpec, flight: Any, request_s: float) -> np.ndarray:
    t = flight.time_s
    if spec.window == "trajectory":
        return t >= request_s
    return hover_window(flight, TAKEOFF_S, spec.settle_s)


def _run_spec(spec: ExperimentSpec, seed: int = 0, stack: str = "hoverfly", computer: Optional[str] = None,
              mode: str = "fast", robot: Any = "hsiao2026", duration_s: Optional[float] = None,
              short: bool = False, plant_overrides: Optional[Mapping[str, Any]] = None,
              **kwargs: Any):
    from ..sim import DEFAULT_RECORD, Simulator

    computer = computer or spec.computer
    if duration_s is None:
        duration_s = spec.short_duration_s if short else spec.duration_s
    config = _CONFIG.get(computer) if isinstance(robot, str) else None
    sim = Simulator(robot, seed=seed, mode=mode, config=config, plant_overrides=plant_overrides)
    if "record" not in kwargs:
        kwargs["record"] = tuple(DEFAULT_RECORD) + EXTRA_RECORD
    if spec.mocap_feedback:
        # the controller on motion capture (flight.c, nav_source); caller's flight_params win
        kwargs["flight_params"] = {"nav_source": 1.0, **(kwargs.get("flight_params") or {})}
    flight = sim.run(computer, commands_for(spec), duration_s, stack=stack, **kwargs)
    w = _window(spec, flight, REQUEST_S)
    on_ext = float((kwargs.get("flight_params") or {}).get("nav_source", 0.0)) >= 0.5
    scored = _EstimatorView(flight) if on_ext else flight
    metrics = experiment_metrics(scored, w, TAKEOFF_S)
    # the paper's "position estimation error within 1.96 cm" (setpoint flight): the largest 3-D
    # estimate error in the window
    metrics["est_position_max_cm"] = _est_position_max_cm(scored, w)
    # what the usual causes of a missed goal leave in the flight (analysis.misses, the report's "why")
    metrics.update(flight_diagnostics(scored, w, TAKEOFF_S))
    if spec.trajectory is not None:
        i = int(np.searchsorted(flight.time_s, REQUEST_S + 0.05))
        act = flight.estimates.get("cmd.activity")
        metrics["traj_started"] = bool(i < len(flight.time_s) and act is not None and act[i] == 6
                                       and flight.estimates["cmd.mode"][i] == MODE_FLYING)
    metrics.update(experiment=spec.name, seed=seed, stack=stack, computer=flight.computer, mode=mode,
                   config=config, duration_s=float(duration_s),
                   controller_feedback=("motion capture" if on_ext else "onboard estimates") if spec.mocap_feedback else None)
    return flight, metrics


class _EstimatorView:
    """A flight flown with nav_source 1, seen through its onboard estimators: nav.pos_m /
    nav.vel_ms / q_thrust (what the controller flew: motion capture) replaced by the estimators'
    own lat.pos_m + alt.z_m, lat.v_ms + alt.zdot_ms and att.q * q_trim, so the metrics score the
    estimator that ran alongside, as the paper did."""

    def __init__(self, flight: Any):
        self._flight = flight
        est = dict(getattr(flight, "estimates", {}) or {})
        lat_p, lat_v = est.get("lat.pos_m"), est.get("lat.v_ms")
        z, zd = est.get("alt.z_m"), est.get("alt.zdot_ms")
        if lat_p is not None and z is not None:
            est["nav.pos_m"] = np.column_stack([np.asarray(lat_p)[:, :2], z])
        if lat_v is not None and zd is not None:
            est["nav.vel_ms"] = np.column_stack([np.asarray(lat_v)[:, :2], zd])
        q = est.get("att.q")
        if q is not None:
            fp = getattr(flight, "flight_params", None) or {}
            r = float(np.ravel(fp.get("cal.trim_roll_rad", 0.0))[0]) * 0.5
            pt = float(np.ravel(fp.get("cal.trim_pitch_rad", 0.0))[0]) * 0.5
            # q_trim = q_from_euler(roll, pitch, 0) = qy(pitch) * qx(roll)
            t = np.array([np.cos(pt) * np.cos(r), np.cos(pt) * np.sin(r), np.sin(pt) * np.cos(r),
                          -np.sin(pt) * np.sin(r)])
            q = np.asarray(q, dtype=float)
            w1, x1, y1, z1 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
            w2, x2, y2, z2 = t
            est["q_thrust"] = np.column_stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                                               w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                                               w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                                               w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
            est.pop("euler_rad", None)
        self.estimates = est

    def __getattr__(self, name: str) -> Any:
        return getattr(self._flight, name)


def _est_position_max_cm(flight: Any, w: np.ndarray) -> float:
    from ..analysis.metrics import takeoff_origin

    nav = flight.estimates.get("nav.pos_m")
    z = flight.estimates.get("alt.z_m")
    if nav is None or z is None:
        return float("nan")
    rel = flight.mocap_pos_m[:, :2] - takeoff_origin(flight, TAKEOFF_S)
    e = np.column_stack([nav[w, :2] - rel[w], z[w] - flight.mocap_pos_m[w, 2]])
    return 100.0 * float(np.max(np.linalg.norm(e, axis=1)))


def _make(spec: ExperimentSpec) -> Callable[..., Tuple[Any, Dict[str, Any]]]:
    def fly(seed: int = 0, stack: str = "hoverfly", computer: Optional[str] = None, mode: str = "fast",
            robot: Any = "hsiao2026", duration_s: Optional[float] = None, short: bool = False, **kwargs: Any):
        return _run_spec(spec, seed=seed, stack=stack, computer=computer, mode=mode, robot=robot,
                         duration_s=duration_s, short=short, **kwargs)

    fly.__name__ = spec.name
    fly.__doc__ = f"{spec.title} ({spec.figure}); defaults: {spec.computer} computer, {spec.config}."
    return fly


def hover_5cm(seed: int = 0, stack: str = "hoverfly", computer: str = "offboard", mode: str = "fast",
              robot: Any = "hsiao2026", duration_s: Optional[float] = None, **kwargs: Any):
    """Take off at 0.5 s to 5 cm above the floor and hold for the rest of the flight (12 s).
    The metrics are hover_metrics' and experiment_metrics' (they agree where both define one)."""
    flight, metrics = _run_spec(SPECS["hover_5cm"], seed=seed, stack=stack, computer=computer, mode=mode,
                                robot=robot, duration_s=duration_s, **kwargs)
    return flight, metrics


EXPERIMENTS: Dict[str, Callable[..., Tuple[Any, Dict[str, Any]]]] = {
    name: (hover_5cm if name == "hover_5cm" else _make(spec)) for name, spec in SPECS.items()}


def run(name: str, seed: int = 0, **kwargs: Any):
    """Fly a named experiment: returns (Flight, metrics dict). kwargs: stack, computer, mode,
    robot, duration_s, short, plant_overrides, flight_params, record."""
    try:
        fn = EXPERIMENTS[name]
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}: one of {', '.join(EXPERIMENTS)}") from None
    return fn(seed=seed, **kwargs)
