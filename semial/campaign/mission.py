"""One mission: fly under the budget with a planner; at every waypoint render, predict
with MC dropout, fuse into the map and re-plan.

Optionally images are also captured along each leg, every ``stream_interval_s`` seconds of
flight at full speed (the reference's in-between images); they are fused and kept as
pseudo-labelled training images. Every frame goes to the :class:`FrameStore`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from semial.mapping import VoxelMap
from semial.metrics import IGNORE_INDEX
from semial.model import Predictor
from semial.planning import Planner, PlanningContext, check_start
from semial.storage.frames import FrameStore
from sim3d.camera import Intrinsics, camera_pose
from sim3d.flight import Budget
from sim3d.render import Frame, Renderer

__all__ = ["FlightPlan", "MissionLog", "Perception", "Sensor", "fly_mission", "stream_points"]


@dataclass
class MissionLog:
    """What a mission did: waypoints (M, 3) and the flown path (N, 3) in metres."""

    waypoints: list[np.ndarray] = field(default_factory=list)
    path: list[np.ndarray] = field(default_factory=list)
    frame_keys: list[str] = field(default_factory=list)
    flight_time_s: float = 0.0

    @property
    def num_images(self) -> int:
        return len(self.frame_keys)

    def path_array(self) -> np.ndarray:
        return np.concatenate(self.path) if self.path else np.zeros((0, 3))


class Perception:
    """The robot's vision in a mission: MC-dropout prediction of a batch of frames.

    ``uncertainty`` is ``"mutual_info"`` (epistemic, the default) or ``"entropy"``."""

    def __init__(self, predictor: Predictor, uncertainty: str = "mutual_info", seed: int = 0):
        if uncertainty not in ("mutual_info", "entropy"):
            raise ValueError(f"uncertainty is 'mutual_info' or 'entropy', got {uncertainty!r}")
        self.predictor = predictor
        self.uncertainty = uncertainty
        self.seed = seed
        self.calls = 0

    def __call__(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rgb (N, H, W, 3) -> probs (N, H, W, K), uncertainty (N, H, W); seeded per call."""
        pred = self.predictor(rgb, seed=self.seed * 100_003 + self.calls)
        self.calls += 1
        unc = pred.mutual_info if self.uncertainty == "mutual_info" else pred.entropy
        return pred.probs, unc


def stream_points(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Positions (n, 3) every ``spacing_m`` metres along the polyline ``points`` (N, 3),
    excluding its start and end (those are waypoints)."""
    seg = np.diff(points, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    total = float(lengths.sum())
    if spacing_m <= 0 or total <= spacing_m:
        return np.zeros((0, 3))
    s = np.arange(spacing_m, total - 1e-6, spacing_m)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[i]) / np.maximum(lengths[i], 1e-12)
    return points[i] + t[:, None] * seg[i]


@dataclass(frozen=True)
class FlightPlan:
    """What a mission is asked to fly."""

    mission: int
    """Index of the mission in its campaign (the frames' keys carry it)."""
    start: np.ndarray
    """(3,) start position, metres."""
    budget_s: float
    """Flight-time budget, seconds."""
    stream_interval_s: float = 0.0
    """Seconds of flight at full speed between the images taken along a leg (0: none)."""
    max_waypoints: int = 100
    capture_start: bool = True
    """False: the start's image is not taken again (every mission of a campaign starts
    where the first one did)."""


@dataclass(frozen=True)
class Sensor:
    """The robot's camera and the vision that reads it."""

    renderer: Renderer
    intrinsics: Intrinsics
    perceive: Perception


def fly_mission(
    plan: FlightPlan,
    ctx: PlanningContext,
    planner: Planner,
    sensor: Sensor,
    vmap: VoxelMap,
    store: FrameStore,
    rng: np.random.Generator,
    on_waypoint: Callable[[MissionLog], None] | None = None,
) -> MissionLog:
    """Fly ``plan`` with ``planner``, every image into ``vmap`` and ``store``; returns the
    mission's log. ``ctx.map`` must be ``vmap`` for map-based planners; ``on_waypoint``
    is called after every leg."""
    mission, max_waypoints = plan.mission, plan.max_waypoints
    renderer, intrinsics, perceive = sensor.renderer, sensor.intrinsics, sensor.perceive
    position = check_start(ctx, plan.start)
    budget = Budget(plan.budget_s)
    log = MissionLog()
    spacing = plan.stream_interval_s * ctx.flight.config.max_speed_mps

    def capture(positions: list[np.ndarray], kinds: list[str]) -> None:
        poses = [camera_pose(*p) for p in positions]
        frames: list[Frame] = renderer.render_many(poses, intrinsics)
        probs, unc = perceive(np.stack([f.rgb for f in frames]))
        for f, p, u, kind in zip(frames, probs, unc, kinds, strict=True):
            vmap.fuse(f.depth, f.pose, intrinsics, p, u)
            pred = p.argmax(-1).astype(np.uint8)
            pred[~f.valid] = IGNORE_INDEX
            key = store.add(mission, kind, f.rgb, f.depth, f.labels, pred, f.pose)
            log.frame_keys.append(key)

    if plan.capture_start:
        capture([position], ["waypoint"])
    log.waypoints.append(position.copy())
    for _ in range(max_waypoints):
        leg = planner.next_leg(ctx, position, budget.remaining_s, rng)
        if leg is None:
            break
        budget.charge(leg.time_s)
        log.flight_time_s = budget.spent_s
        points = np.asarray(leg.points)
        log.path.append(points)
        between = list(stream_points(points, spacing)) if spacing > 0 else []
        position = points[-1].copy()
        capture([*between, position], ["stream"] * len(between) + ["waypoint"])
        log.waypoints.append(position.copy())
        if on_waypoint is not None:
            on_waypoint(log)
    return log
