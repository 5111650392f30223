"""AutoPlanner: the onboard planner (C, firmware/src/plan/planner.c) behind the Planner contract.

Every update hands the C planner hf_planner_input_t built from the Observation alone -- the flight
software's estimates by C name (OBSERVED_STATE) and the downward ToF samples since the last
update -- and returns the one hf_command_t it asks for (a heartbeat when it asks for nothing, so
the commander's link watchdog never fires). The flower prior is given once, at reset. Nothing
else reaches the C planner: the binding's update() takes exactly those fields.

    from hoverfly.mission import fly_mission
    from hoverfly.planners.auto import AutoPlanner
    r = fly_mission("course1", AutoPlanner(), seed=3, duration_s=AutoPlanner.DURATION_S)
"""
from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from .. import _planner
from .base import FlowerPrior, Observation

__all__ = ["AutoPlanner", "default_params"]

# the flight software's requests by number (commander.h hf_request_t), for readable logs
REQUEST_NAMES = {0: "none", 1: "takeoff", 2: "land", 3: "disarm", 4: "hold", 5: "goto", 6: "trajectory",
                 7: "operator"}


def default_params() -> Dict[str, float]:
    """hf_planner_params_default as a dict."""
    return dict(_planner.default_params())


def _vec(state: Mapping[str, Any], name: str, n: int) -> List[float]:
    v = np.asarray(state[name], dtype=float).reshape(-1)
    if v.size != n:
        raise ValueError(f"Observation.state[{name!r}]: expected {n} values, got {v.size}")
    return [float(x) for x in v]


def _scalar(state: Mapping[str, Any], name: str) -> float:
    return float(np.asarray(state[name], dtype=float).reshape(-1)[0])


class AutoPlanner:
    """The onboard planner at rate_hz (2 Hz: its update_period_s)."""

    # The search needs more time than the operator's flight (the paper's 30 s / 15 s knew where the
    # flower was): a mission with this planner is flown for this long (the planner itself gives up
    # and lands at mission_timeout_s).
    DURATION_S = 90.0

    def __init__(self, params: Optional[Mapping[str, float]] = None):
        self.params = default_params()
        if params:
            for k, v in params.items():
                if k not in self.params:
                    raise KeyError(f"AutoPlanner: unknown planner parameter {k!r}")
                self.params[k] = float(v)
        self.rate_hz = 1.0 / self.params["update_period_s"]
        self.done = False
        self._c = None
        self.log: List[Dict[str, Any]] = []  # per update: t_s, phase, request, target, rate
        self.inputs: List[tuple] = []        # per update: the hf_planner_input_t fields given to C

    def reset(self, prior: FlowerPrior) -> None:
        self._c = _planner.Planner(self.params, list(prior.pos_m), float(prior.sigma_m), float(prior.head_radius_m))
        self.done = False
        self.log = []
        self.inputs = []
        self.prior = prior

    @property
    def state(self) -> Dict[str, Any]:
        return dict(self._c.state) if self._c is not None else {}

    def update(self, obs: Observation) -> List[dict]:
        if self._c is None:
            raise RuntimeError("AutoPlanner.update before reset(prior)")
        st = obs.state
        tof = np.asarray(obs.tof, dtype=float).reshape(-1, 3)
        args = (float(obs.t_s), _vec(st, "nav.pos_m", 3), _vec(st, "nav.vel_ms", 3), _scalar(st, "nav.yaw_rad"),
                _scalar(st, "alt.z_m"), _scalar(st, "alt.zdot_ms"), bool(_scalar(st, "alt.valid")),
                bool(_scalar(st, "lat.valid")), int(_scalar(st, "cmd.mode")), bool(_scalar(st, "cmd.airborne")),
                _vec(st, "cmd.sp.pos_m", 3), np.ascontiguousarray(tof))
        self.inputs.append(args)
        c = self._c.update(*args)
        self.done = bool(c["done"])
        self.log.append({"t_s": float(obs.t_s), "phase": _planner.phase_name(c["phase"]),
                         "request": REQUEST_NAMES.get(c["request"], str(c["request"])),
                         "target_m": c["target_m"], "rate": c["rate"]})
        if not c["send"]:
            return []
        return [{"request": int(c["request"]), "target_m": c["target_m"], "target_yaw_rad": c["target_yaw_rad"],
                 "rate": c["rate"]}]
