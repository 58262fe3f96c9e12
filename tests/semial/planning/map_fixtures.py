"""Small scenes and voxel maps with a known uncertainty landscape, for the planner tests
(import as ``tests.semial.planning.map_fixtures``)."""

from collections.abc import Callable

import numpy as np

from semial.mapping import VoxelMap, VoxelMapConfig, backproject
from semial.planning import PlanningContext
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from sim3d.scene import Scene

NUM_CLASSES = 3
CAMERA = Intrinsics.from_fov().scaled(0.2)  # 80 x 80 px frames for fusion
TOWER = (50, 70, 35, 55, 45.0)
"""The box (x0, x1, y0, y1, top) of the planner tests' default scene (see conftest.py)."""


def box_scene(boxes=(), size=(120, 90), gsd=1.0) -> Scene:
    """Flat ground at z = 0 of size (x, y) metres with boxes (x0, x1, y0, y1, top) labelled 1."""
    w, h = round(size[0] / gsd), round(size[1] / gsd)
    dsm = np.zeros((h, w), np.float32)
    labels = np.zeros((h, w), np.uint8)
    for x0, x1, y0, y1, top in boxes:
        rows = slice(h - round(y1 / gsd), h - round(y0 / gsd))
        cols = slice(round(x0 / gsd), round(x1 / gsd))
        dsm[rows, cols], labels[rows, cols] = top, 1
    return Scene(np.zeros((h, w, 3), np.uint8), dsm, labels, gsd)


def empty_map(scene: Scene, resolution: float = 1.0) -> VoxelMap:
    w, h = scene.size_m
    top = float(scene.dsm.max()) + 5.0
    return VoxelMapConfig(
        resolution_xy=resolution, resolution_z=resolution, initial_capacity=1 << 18
    ).build([0.0, 0.0, -3.0], [w, h, top], NUM_CLASSES)


def fuse_at(
    vmap: VoxelMap,
    renderer: Renderer,
    positions,
    uncertainty: Callable[[np.ndarray, np.ndarray], np.ndarray],
    camera: Intrinsics = CAMERA,
) -> VoxelMap:
    """Fuse nadir frames from ``positions`` (N, 3) with one-hot ground-truth probabilities and
    the uncertainty ``uncertainty(x, y)`` of each pixel's surface point."""
    for x, y, z in np.asarray(positions, float).reshape(-1, 3):
        frame = renderer.render(camera_pose(x, y, z), camera)
        labels = np.where(frame.valid, frame.labels, 0).astype(np.int64)
        probs = np.eye(NUM_CLASSES, dtype=np.float32)[np.minimum(labels, NUM_CLASSES - 1)]
        u = np.zeros(frame.depth.shape, np.float32)
        points, pix = backproject(frame.depth, frame.pose, camera)
        u.reshape(-1)[pix] = uncertainty(points[:, 0], points[:, 1])
        vmap.fuse(frame.depth, frame.pose, camera, probs, u)
    return vmap


def east_uncertain(x, y):
    """Uncertainty 0.8 east of x = 60 m, 0.1 west of it."""
    return np.where(x > 60.0, 0.8, 0.1).astype(np.float32)


def fuse_leg_end(
    renderer: Renderer,
    uncertainty: Callable[[np.ndarray, np.ndarray], np.ndarray] = east_uncertain,
) -> Callable:
    """The ``fuse(ctx, leg)`` of :func:`fly`: fuse the nadir frame at the leg's end into
    ``ctx.map``."""
    return lambda ctx, leg: fuse_at(ctx.map, renderer, leg.end[None], uncertainty)


def lawn(scene: Scene, z: float = 30.0, spacing: float = 40.0) -> np.ndarray:
    """A coverage-like grid of positions (N, 3) over the scene at height z."""
    w, h = scene.size_m
    xs = np.arange(spacing / 2, w, spacing)
    ys = np.arange(spacing / 2, h, spacing)
    xx, yy = np.meshgrid(xs, ys)
    return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])


def mapped_context(
    scene: Scene,
    renderer: Renderer,
    uncertainty: Callable[[np.ndarray, np.ndarray], np.ndarray] = east_uncertain,
) -> PlanningContext:
    """A fresh context whose map is fused from ``lawn(scene)`` with ``uncertainty``."""
    vmap = fuse_at(empty_map(scene), renderer, lawn(scene, 30.0, 40.0), uncertainty)
    return PlanningContext.from_scene(scene, map=vmap)


def fly(planner, ctx, start, budget_s: float, seed: int = 0, fuse=None, max_legs: int = 200):
    """Fly a whole mission -> (legs, Budget); ``fuse(ctx, leg)`` after every leg."""
    from sim3d.flight import Budget

    budget = Budget(budget_s)
    rng = np.random.default_rng(seed)
    position = np.asarray(start, float)
    legs = []
    for _ in range(max_legs):
        leg = planner.next_leg(ctx, position, budget.remaining_s, rng)
        if leg is None:
            break
        budget.charge(leg.time_s)  # raises if a leg overdraws the budget
        legs.append(leg)
        position = leg.end
        if fuse is not None:
            fuse(ctx, leg)
    return legs, budget
