"""A planner of one's own: fly to random points of the area at the mission altitude."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from semial.planning import Leg, NoPathError, PlannerConfig, PlanningContext


@dataclass(frozen=True)
class RandomWaypointsConfig(PlannerConfig):
    """Random waypoints over the whole area, at one altitude."""

    name: ClassVar[str] = "random_waypoints"
    uses_map: ClassVar[bool] = False
    altitude_m: float = 30.0
    """Flight height above the datum, metres."""
    tries: int = 20
    """Random goals tried for one leg before the mission ends."""

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        return {"altitude_m": altitude_m}

    def build(self, ctx: PlanningContext) -> RandomWaypoints:
        return RandomWaypoints(self)


class RandomWaypoints:
    def __init__(self, config: RandomWaypointsConfig) -> None:
        self.config = config
        self.done = False

    def next_leg(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> Leg | None:
        if self.done:  # once None, always None (the planner rules)
            return None
        w, h = ctx.size_m
        for _ in range(self.config.tries):
            goal = np.array([rng.uniform(0, w), rng.uniform(0, h), self.config.altitude_m])
            if np.linalg.norm(goal - position) < 1.0:
                continue
            try:
                leg = ctx.legs.plan(position, goal, rng)
            except NoPathError:
                continue
            if leg.time_s <= budget_left_s:
                return leg
        self.done = True
        return None
