"""The reference protocol of a comparison: where each mission starts and how each planner is
set up for mission m (the paper's and its code's, see DESIGN.md "The reference protocol").

* Start: one position per seed from ``mission.starts`` (three corners by default), the same
  for every planner and strategy at that seed and for every mission of the run.
* Altitude: every planner flies at ``mission.altitude_m`` unless ``mission.altitude_choice``.
* ``coverage`` is the reference's pre-planned lawnmower: restarted from the corner nearest
  the start in every mission, lanes and waypoints ``(30, 50, 70)[m % 3]`` metres apart,
  the lane direction flipping every other mission. On a large area one mission covers only
  the part nearest the start.
* ``coverage_rotating`` is the stronger lawnmower semial used before: it changes its start
  corner every mission and its lane direction every two, with a spacing from the image
  overlap, so that over four missions it sweeps the whole area.

Options a run's ``planner_options`` sets explicitly always win over these.
"""

from __future__ import annotations

import numpy as np

from semial.planning import PLANNERS, PlannerConfig, planner_config

__all__ = [
    "CAMPAIGN_PLANNERS",
    "REFERENCE_SPACINGS_M",
    "mission_planner",
    "nearest_corner",
    "start_position",
]

CAMPAIGN_PLANNERS: dict[str, str] = {name: name for name in PLANNERS} | {
    "coverage_rotating": "coverage"
}
"""Planner names a campaign accepts -> the planner (``semial.planning.PLANNERS``) it runs."""

REFERENCE_SPACINGS_M = (30.0, 50.0, 70.0)
"""The reference lawnmower's lane and waypoint spacing, cycled by mission."""


def start_position(
    starts: tuple[tuple[float, float], ...], seed: int, size_m: tuple[float, float], z: float
) -> np.ndarray:
    """The start (3,) metres of a run: ``starts[seed % len(starts)]`` (fractions of the
    area's extent ``size_m``) at height ``z``."""
    fx, fy = starts[seed % len(starts)]
    return np.array([fx * size_m[0], fy * size_m[1], z], np.float64)


def nearest_corner(xy: np.ndarray, size_m: tuple[float, float]) -> str:
    """The area corner ("sw", "se", "nw", "ne") nearest to the position ``xy`` (2,) metres."""
    north = xy[1] > 0.5 * size_m[1]
    east = xy[0] > 0.5 * size_m[0]
    return ("n" if north else "s") + ("e" if east else "w")


def mission_planner(
    planner: str,
    options: dict,
    mission: int,
    start: np.ndarray,
    size_m: tuple[float, float],
    altitude_m: float,
    altitude_choice: bool,
) -> PlannerConfig:
    """The planner config of mission ``mission`` (see the module docstring)."""
    name = CAMPAIGN_PLANNERS[planner]
    protocol: dict = {}
    if not altitude_choice:
        protocol.update(PLANNERS[name].with_altitude(altitude_m))
    if planner == "coverage":
        protocol.update(
            altitude_m=altitude_m,
            start_corner=nearest_corner(start[:2], size_m),
            spacing_m=REFERENCE_SPACINGS_M[mission % len(REFERENCE_SPACINGS_M)],
            orientation=("x", "y")[mission % 2],
        )
    elif planner == "coverage_rotating":
        protocol.update(
            altitude_m=altitude_m,
            start_corner=("sw", "ne", "se", "nw")[mission % 4],
            orientation=("x", "y")[(mission // 2) % 2],
        )
    return planner_config(name, **(protocol | dict(options)))
