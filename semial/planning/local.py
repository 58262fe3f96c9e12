"""Local planner: image-based, towards the image border of highest information (as Blum et
al. 2019, "Active learning for UAV-based semantic mapping").

At every step the current view is cut into its four border strips (the outer ``border``
share of the image along its top, left, bottom and right edges, i.e. the northern,
western, southern and eastern parts of the footprint of a nadir camera with yaw 0). Each
strip is scored by the information criterion over its own rays (one ``map.visible`` call:
the strip is the top strip of the reduced camera yawed by 0, 90, 180 and 270 degrees, exact
for a square image). The vehicle then moves ``step`` footprints towards the best border, at
the fixed ``altitude_m`` (raised where the surface requires; goals are clipped so that
their footprint stays inside the scene, as the reference's are); when that leg cannot be
planned or does not fit the budget, or the vehicle already stands at that edge, the next
best border is tried. The defaults are the reference's (``local_image``: 50 m steps and
10 px edges of its 400 px image at 30 m, where its footprint is 60 m).

Strips are scored with the training counts simulated for the images taken before the
current one, and unknown space with the footprint discount of the goal against all images
so far, so the planner does not turn back to where it came from.

Cost of a step: four strip casts and one cast of the image taken, scored from the layers of
the voxels they see; it does not depend on the size of the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from semial.planning.base import (
    PlannerConfig,
    PlanningContext,
    check_at_least,
    register_planner,
)
from semial.planning.information import InformationConfig
from semial.planning.map_based import InformativePlanner, lift_to_floor
from semial.planning.paths import PathPlanningError
from sim3d.camera import Intrinsics, footprint_size

__all__ = [
    "DIRECTIONS",
    "LocalConfig",
    "LocalPlanner",
    "border_intrinsics",
    "clip_to_footprint_inside",
]

DIRECTIONS = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
"""Unit xy directions (4, 2) of the borders top, left, bottom, right (north, west, south,
east), in the order of the yaws 0, 90, 180, 270 degrees."""
_YAWS = np.array([0.0, 90.0, 180.0, 270.0])


def border_intrinsics(intrinsics: Intrinsics, rays: int, border: float) -> Intrinsics:
    """A camera whose ``rays`` x ``max(2, round(rays * border))`` rays span the top
    ``border`` share of the image of ``intrinsics`` (same focal geometry, cropped)."""
    w, h = intrinsics.width, intrinsics.height
    rw, rh = int(rays), max(2, round(rays * border))
    sx, sy = rw / w, rh / (border * h)
    return Intrinsics(
        rw, rh, intrinsics.fx * sx, intrinsics.fy * sy, intrinsics.cx * sx, intrinsics.cy * sy
    )


def clip_to_footprint_inside(
    xy: np.ndarray, size_m: tuple[float, float], footprint_m: tuple[float, float]
) -> np.ndarray:
    """Positions ``xy`` (N, 2) metres moved the least so that a nadir footprint of
    ``footprint_m`` (width, height) metres centred there lies inside the scene of
    ``size_m`` (width, height) metres; along a side shorter than the footprint, its centre
    -> (N, 2)."""
    out = np.array(xy, np.float64).reshape(-1, 2)
    for axis in range(2):
        lo = 0.5 * footprint_m[axis]
        hi = size_m[axis] - lo
        if hi < lo:
            lo = hi = 0.5 * size_m[axis]
        out[:, axis] = np.clip(out[:, axis], lo, hi)
    return out


@register_planner
@dataclass(frozen=True)
class LocalConfig(PlannerConfig):
    """Follow the image border of highest information at a fixed altitude."""

    name: ClassVar[str] = "local"
    uses_map: ClassVar[bool] = True

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """The options that make this planner fly at ``altitude_m`` only (metres above the
        datum): the campaign protocol's hook (:mod:`semial.campaign.protocol`)."""
        return {"altitude_m": altitude_m}

    altitude_m: float = 30.0
    """Flight height above the datum, metres (raised where the surface requires)."""
    step: float = 5 / 6
    """Move per leg, as a share of the footprint along the chosen direction (0, 1] (the
    reference: 50 m of a 60 m footprint)."""
    border: float = 0.025
    """Share of the image each border strip covers, (0, 0.5] (the reference: 10 of 400 px)."""
    max_attempts: int = 4
    """Borders tried (legs planned) per step before the mission ends."""
    information: InformationConfig = field(default_factory=InformationConfig)
    """The information criterion."""

    def __post_init__(self) -> None:
        if not 0 < self.step <= 1:
            raise PathPlanningError(f"step must lie in (0, 1] footprints, got {self.step}")
        if not 0 < self.border <= 0.5:
            raise PathPlanningError(f"border must lie in (0, 0.5], got {self.border}")
        if not math.isfinite(self.altitude_m):
            raise PathPlanningError(f"altitude_m must be finite, got {self.altitude_m}")
        check_at_least("max_attempts", self.max_attempts, 1)

    def build(self, ctx: PlanningContext) -> LocalPlanner:
        return LocalPlanner(self, ctx)


class LocalPlanner(InformativePlanner):
    """Greedy border follower (see the module docstring); one per mission."""

    def __init__(self, config: LocalConfig, ctx: PlanningContext) -> None:
        lo, hi = ctx.altitude_limits
        if not lo <= config.altitude_m <= hi:
            raise PathPlanningError(
                f"local altitude {config.altitude_m} m lies outside the altitude limits "
                f"[{lo}, {hi}] m; change altitude_m or the FlightConfig"
            )
        super().__init__(config, ctx)
        self.strip = border_intrinsics(ctx.intrinsics, config.information.rays, config.border)
        self.last_scores: np.ndarray | None = None
        """Information (4,) of the borders north, west, south, east at the last step."""

    def goals(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The goals ``step`` footprints towards each border, best border first."""
        vmap, cfg = ctx.map, self.config
        self.model.refresh(vmap, self.memory)  # counts of the images before this one
        here = np.repeat(position[None], 4, axis=0)
        strips = self.model.views(vmap, here, _YAWS, self.strip)
        self.record_view(ctx, position)
        fw, fh = footprint_size(ctx.intrinsics, max(position[2] - ctx.ground_z_m, 1.0))
        reach = cfg.step * np.where(DIRECTIONS[:, 0] != 0, fw, fh)
        goals = np.column_stack(
            [position[:2] + DIRECTIONS * reach[:, None], np.full(4, cfg.altitude_m)]
        )
        at_goal = footprint_size(ctx.intrinsics, max(cfg.altitude_m - ctx.ground_z_m, 1.0))
        goals[:, :2] = clip_to_footprint_inside(goals[:, :2], ctx.size_m, at_goal)
        unknown = self.model.unknown_after(goals[:, None], strips.unknown[:, None], self.memory)
        strips = type(strips)(strips.positions, strips.voxel_ids, unknown[:, 0])
        scores = self.model.score(strips)
        self.last_scores = scores
        order = np.argsort(-scores, kind="stable")
        return lift_to_floor(ctx, goals[order])
