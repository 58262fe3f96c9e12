"""What a campaign needs from its scenes, built once per process: the flown area and its
renderer and planning context, the start, the held-out test set and the fixed validation
set.

Test set: nadir views at ``evaluation.altitude_m`` of the test area: a separate scene
(``evaluation.scene``, e.g. another town of the same recipe, so that its districts and
classes mix like the flown area's) or else a held-out area of the campaign's scene, which
is then not flown: a strip along any side (``test_side``, ``test_fraction``; the eastern
25 % by default) or a rectangle (``test_rect``), :meth:`EvaluationConfig.areas`. A flown
area, a test area, test images or dense validation views without a labelled pixel are
refused when the world is built, before anything is flown.

Test views, ``layout = "random"``: ``num_images`` views wholly inside the area, north-up
like the mission's images unless ``random_yaw``, their poses from one fixed seed, so every
run and planner is scored on the same images; ``layout = "tiled"``: the non-overlapping
footprints that tile the area, so the test pixels mix like the area's.

Validation set: ``validation_images`` densely labelled nadir views of the flown area at the
mission altitude, at random poses or one per cell of a grid (``validation_layout``), from a
seed of the run's own, the same for every planner and strategy at that seed (the
reference's fixed validation split); early stopping of the re-training reads it.
"""

from __future__ import annotations

import math

import numpy as np

from semial.campaign.config import CampaignConfig, campaign_areas
from semial.campaign.protocol import start_position
from semial.campaign.seeds import VALIDATION_STREAM, seed_stream
from semial.mapping import VoxelMap
from semial.metrics import IGNORE_INDEX
from semial.planning import PlanningContext
from semial.pretrain import random_poses, render_labelled_set
from semial.training import LabelledSet
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from sim3d.scene import Scene, SceneError

__all__ = [
    "TEST_SEED",
    "World",
    "class_mix",
    "held_out_images",
    "nadir_views",
    "stratified_views",
    "tiled_views",
]

TEST_SEED = 20_240_101
"""Seed of the test poses: the same test images for every run seed and planner."""


def class_mix(labels: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    """Share of each class among the labelled pixels of ``labels`` (any shape)."""
    counts = np.bincount(labels.ravel(), minlength=256)[: len(names)]
    total = max(int(counts.sum()), 1)
    return {n: round(float(c) / total, 4) for n, c in zip(names, counts, strict=True)}


class World:
    """The scenes of one campaign config (see the module docstring)."""

    def __init__(self, config: CampaignConfig) -> None:
        m = config.mission
        self.scene, self.area, self.test_area = campaign_areas(config)
        _check_labelled(config, self.area, self.test_area)
        self.intrinsics = Intrinsics.from_fov(m.image_size, m.image_size, m.fov_deg)
        self.renderer = Renderer(self.area)
        self.flight = config.flight
        self.ctx = PlanningContext.from_scene(
            self.area, config.flight, config.paths, intrinsics=self.intrinsics
        )
        self.start = start_position(m.starts, config.seed, self.area.size_m, m.altitude_m)
        half = m.altitude_m * math.tan(math.radians(m.fov_deg) / 2)
        self.test_rgb, self.test_labels = _test_images(config, self.test_area, self.intrinsics)
        rng = seed_stream(config.seed, VALIDATION_STREAM)
        views = stratified_views if config.validation_layout == "stratified" else nadir_views
        poses = views(self.area, config.validation_images, m.altitude_m, half, rng, False)
        self.validation: LabelledSet = render_labelled_set(
            self.area, poses, self.intrinsics, self.renderer
        )
        _check_rendered(config, self.test_labels, self.validation)

    def mixes(self) -> dict:
        """Class mix of the flown area, the test area and the test images, and the district
        mix of each scene where its generator recorded one."""
        names = self.area.classes.names
        out = {
            "flown_area": class_mix(self.area.labels, names),
            "test_area": class_mix(self.test_area.labels, names),
            "test_images": class_mix(self.test_labels, names),
        }
        whole = self.area is self.scene  # a strip's meta holds the whole town's districts
        for key, scene in (("flown_districts", self.area), ("test_districts", self.test_area)):
            if whole and "district_fractions" in scene.meta:
                out[key] = {k: round(v, 4) for k, v in scene.meta["district_fractions"].items()}
        return out

    def empty_map(self, config: CampaignConfig) -> VoxelMap:
        sx, sy = self.area.size_m
        lo = np.array([0.0, 0.0, float(self.area.dsm.min()) - 2.0])
        hi = np.array([sx, sy, self.flight.max_altitude_m])
        return config.map.build(lo, hi, self.area.classes.num_classes)


def _test_images(
    config: CampaignConfig, test_area: Scene, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """The test views of ``test_area`` by ``config.evaluation``: RGB (N, H, W, 3) uint8 and
    ground-truth labels (N, H, W) uint8."""
    e, m = config.evaluation, config.mission
    half = m.altitude_m * math.tan(math.radians(m.fov_deg) / 2)
    if e.layout == "tiled":
        poses = tiled_views(test_area, e.altitude_m, 2 * half)
    else:
        poses = nadir_views(
            test_area,
            e.num_images,
            e.altitude_m,
            half,
            np.random.default_rng(TEST_SEED),
            e.random_yaw,
        )
    frames = Renderer(test_area).render_many(poses, intrinsics)
    return np.stack([f.rgb for f in frames]), np.stack([f.labels for f in frames])


def _check_labelled(config: CampaignConfig, area: Scene, test_area: Scene) -> None:
    """SceneError before anything is flown when the flown area or the test area has no
    labelled pixel: the simulated human labels from the flown area's ground truth, and a
    test area without labels scores nothing (mIoU NaN)."""
    if not (area.labels != IGNORE_INDEX).any():
        raise SceneError(
            f"the flown area of {config.scene!r} has no labelled pixel: the simulated human "
            "and the validation views label from its ground truth; import the scene with "
            "its labels"
        )
    if not (test_area.labels != IGNORE_INDEX).any():
        raise SceneError(
            f"the test area ({_test_area_words(config)}) has no labelled pixel, so nothing "
            f"could be scored; {_TEST_FIX}"
        )


_TEST_FIX = (
    "set evaluation.test_side and evaluation.test_fraction, or evaluation.test_rect "
    "(metres), to a labelled part of the scene, or evaluation.scene to a labelled test scene"
)


def _test_area_words(config: CampaignConfig) -> str:
    e = config.evaluation
    return e.held_out_area(config.scene) if e.scene is None else repr(e.scene)


def _check_rendered(config: CampaignConfig, test_labels: np.ndarray, validation) -> None:
    """SceneError before anything is flown when the test images or the dense validation
    views see no labelled pixel although their areas hold some (labels only near the edges,
    which the views keep a margin from)."""
    if not (test_labels != IGNORE_INDEX).any():
        raise SceneError(
            f"the {len(test_labels)} test images of the test area ({_test_area_words(config)}) "
            f"see no labelled pixel, so nothing could be scored; {_TEST_FIX}"
        )
    if config.validation == "dense" and not any(
        (s.labels != IGNORE_INDEX).any() for s in validation
    ):
        raise SceneError(
            f"the {len(validation)} validation views of the flown area of {config.scene!r} see "
            "no labelled pixel, so re-training could not stop early; label the flown area, "
            "move the test area (evaluation.test_side, evaluation.test_rect) or validate on "
            "the campaign's own labels (validation=held_out)"
        )


def held_out_images(config: CampaignConfig) -> tuple[np.ndarray, np.ndarray]:
    """The test images of ``config``'s world alone (as :class:`World` has them, without its
    renderer, planning context and validation set): RGB (N, H, W, 3) uint8 and labels
    (N, H, W) uint8."""
    m = config.mission
    intrinsics = Intrinsics.from_fov(m.image_size, m.image_size, m.fov_deg)
    return _test_images(config, campaign_areas(config)[2], intrinsics)


def nadir_views(
    scene: Scene,
    n: int,
    altitude_m: float,
    half_footprint_m: float,
    rng: np.random.Generator,
    random_yaw: bool,
) -> np.ndarray:
    """(n, 4, 4) nadir poses at ``altitude_m`` over ``scene``, each view's footprint wholly
    inside it (a margin of ``half_footprint_m``), north-up unless ``random_yaw``."""
    return random_poses(
        scene,
        n,
        (altitude_m, altitude_m),
        rng,
        margin_m=min(half_footprint_m, 0.45 * min(scene.size_m)),
        random_yaw=random_yaw,
    )


def tiled_views(scene: Scene, altitude_m: float, footprint_m: float) -> np.ndarray:
    """(n, 4, 4) north-up nadir poses whose square footprints of side ``footprint_m`` tile
    ``scene`` without overlap: as many whole footprints as fit along each axis, the grid
    centred (the uncovered margin, under one footprint, split between both edges), row by
    row; each at least 5 m above the surface under it."""
    sx, sy = scene.size_m
    nx, ny = int(sx / footprint_m + 1e-9), int(sy / footprint_m + 1e-9)
    if nx < 1 or ny < 1:
        raise SceneError(
            f"scene {scene.name!r} of {sx:.0f} x {sy:.0f} m holds no whole footprint of "
            f"{footprint_m:g} m; use a larger test area or a lower altitude"
        )
    xs = (sx - nx * footprint_m) / 2 + footprint_m * (np.arange(nx) + 0.5)
    ys = (sy - ny * footprint_m) / 2 + footprint_m * (np.arange(ny) + 0.5)
    x, y = (a.ravel() for a in np.meshgrid(xs, ys))
    z = np.maximum(altitude_m, scene.height_at(x, y) + 5.0)
    return np.stack([camera_pose(*v) for v in zip(x, y, z, strict=True)])


def stratified_views(
    scene: Scene,
    n: int,
    altitude_m: float,
    half_footprint_m: float,
    rng: np.random.Generator,
    random_yaw: bool = False,
) -> np.ndarray:
    """(n, 4, 4) nadir poses at ``altitude_m``, one at a random position inside each of
    ``n`` cells of a k x k grid (k = ceil(sqrt(n)); ``n`` of its cells drawn at random
    where n < k * k) over ``scene`` less a margin of ``half_footprint_m``, so the views
    spread over the whole area; north-up unless ``random_yaw``."""
    sx, sy = scene.size_m
    margin = min(half_footprint_m, 0.45 * min(sx, sy))
    k = math.ceil(math.sqrt(n))
    cells = np.sort(rng.permutation(k * k)[:n])
    cx, cy = cells % k, cells // k
    wx, wy = (sx - 2 * margin) / k, (sy - 2 * margin) / k
    x = margin + (cx + rng.uniform(0, 1, n)) * wx
    y = margin + (cy + rng.uniform(0, 1, n)) * wy
    yaw = rng.uniform(-180, 180, n) if random_yaw else np.zeros(n)
    z = np.maximum(altitude_m, scene.height_at(x, y) + 5.0)
    return np.stack([camera_pose(*v) for v in zip(x, y, z, yaw, strict=True)])
