"""The reference protocol of a comparison: where each mission starts and how each planner is
set up for mission m (the paper's and its code's, see DESIGN.md "The reference protocol").

* Start: one position per seed from ``mission.starts`` (three corners by default), the same
  for every planner and strategy at that seed and for every mission of the run.
* Per mission, each planner's own hook
  (:meth:`semial.planning.PlannerConfig.for_mission`) sets its options: by default the
  mission altitude (``mission.altitude_m``, unless ``mission.altitude_choice``);
  ``coverage`` restarts the reference's lawnmower from the corner nearest the start with
  the reference's spacings, ``coverage_rotating`` rotates its start corner
  (:mod:`semial.planning.coverage`).

Options a run's ``planner_options`` sets explicitly always win over these.
"""

from __future__ import annotations

import numpy as np

from semial.planning import PLANNERS, MissionSetup, PlannerConfig, planner_config

__all__ = ["mission_planner", "start_position"]


def start_position(
    starts: tuple[tuple[float, float], ...], seed: int, size_m: tuple[float, float], z: float
) -> np.ndarray:
    """The start (3,) metres of a run: ``starts[seed % len(starts)]`` (fractions of the
    area's extent ``size_m``) at height ``z``."""
    fx, fy = starts[seed % len(starts)]
    return np.array([fx * size_m[0], fy * size_m[1], z], np.float64)


def mission_planner(planner: str, options: dict, setup: MissionSetup) -> PlannerConfig:
    """The config of planner ``planner`` for the mission ``setup`` describes: the planner's
    own per-mission options, then the run's ``options`` over them."""
    protocol = PLANNERS.get(planner).for_mission(setup)
    return planner_config(planner, **(protocol | dict(options)))
