"""High-level planners above the flight software (the contract: planners/base.py).

- ``OperatorPlanner`` (planners/operator.py): a timestamped operator script (missions/*.csv) or live
  keys, sent as the flight software's operator increments;
- ``AutoPlanner`` (planners/auto.py, when built): the onboard planner, no operator.
"""
from .base import OBSERVED_STATE, FlowerPrior, Observation, Planner

__all__ = ["FlowerPrior", "Observation", "Planner", "OBSERVED_STATE"]
