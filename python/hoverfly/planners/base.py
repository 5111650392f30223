"""The planner contract: what a high-level planner sees and what it returns.

A planner flies the robot above the flight software, as the paper's joystick operator did: every
1/rate_hz seconds the mission runner (hoverfly.mission.fly_mission) gives it an Observation built
ONLY from what the robot itself has -- the flight software's own state (its estimates, by C field
name) and the raw sensor samples (hf_input_t) the flight software was given since the last update
-- and sends the hf_command_t dicts it returns to the flight software on the next tick. It never
sees the simulator's truth: the runner builds the Observation from the computer's inputs and its
get(name) only (tests/test_mission.py checks that an Observation holds nothing else).

A planner knows one thing about the world up front: a prior on where the flower is (FlowerPrior).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Protocol, Tuple, runtime_checkable

import numpy as np

__all__ = ["FlowerPrior", "Observation", "Planner", "OBSERVED_STATE"]

# The flight-software state fields (hoverfly.firmware.fields("state") names) an Observation
# carries. Estimates and commander state only: what the MCU has in its own RAM.
OBSERVED_STATE = (
    "nav.pos_m", "nav.vel_ms", "nav.yaw_rad", "alt.z_m", "alt.zdot_ms", "alt.valid", "lat.valid",
    "cmd.mode", "cmd.sp.pos_m", "cmd.airborne", "att.q",
)


@dataclass(frozen=True)
class FlowerPrior:
    """What the planner is told about the flower before the flight."""

    pos_m: Tuple[float, float, float]  # prior head centre (world frame, take-off pad at the origin)
    sigma_m: float                     # 1-sigma horizontal uncertainty of pos_m
    head_radius_m: float               # the head's radius (known)


@dataclass(frozen=True)
class Observation:
    """ONLY what the robot itself has; never simulator truth."""

    t_s: float                         # flight-software time (hf_input_t t_us of the last tick, in s)
    state: Mapping[str, np.ndarray]    # flight-software state by C name (OBSERVED_STATE)
    tof: np.ndarray                    # (k, 3) downward ToF samples since the last update: t_s, range_m, status
                                       #   (status = the sensor's reliability 0..63, hf_input_t tof_reliability; 0: no object)
    flow: np.ndarray                   # (k, 4) flow frames since the last update: t_s, dx, dy, squal (raw, as in hf_input_t)
    lateral_tof: Mapping[str, np.ndarray] = field(default_factory=dict)  # name -> (k, 3); empty when none are mounted


@runtime_checkable
class Planner(Protocol):
    """rate_hz: how often update() is called (1-2 Hz for "auto"; up to 50 for operator scripts).
    done: True once the planner has finished (landed / gave up); the runner then stops calling
    update() and ends the mission once the robot is still or the time is up."""

    rate_hz: float
    done: bool

    def reset(self, prior: FlowerPrior) -> None: ...

    def update(self, obs: Observation) -> List[dict]: ...  # hf_command_t dicts to send now (request names allowed)
