"""Planning that knows what was learnt (issue 31; ``CampaignConfig.knowledge``): what the
informative planners are told before they map a world, built from the starting model and
the replay buffer (what :mod:`semial.planning.prior` describes and the information
criterion reads).

* :func:`overview_prior`: the starting model's MC uncertainty on a coarse overview of the
  flown area, binned on a ground grid. A team flying a new place has such an image before
  it flies (a satellite or archive orthophoto, coarser than the drone's camera); here it is
  rendered: north-up nadir tiles at the mission altitude that cover the area, at
  ``overview_coarsening`` times the mission camera's ground sampling, scaled back up to the
  camera's size so the network sees objects at the scale it was trained on. In a sequence
  the starting model is the one the last deployment ended with, so the first mission of a
  new world heads where that model expects to be unsure.
* :func:`buffer_class_counts`: per class, the training images' worth a replay buffer holds
  (each image split between its classes by their shares of its labelled pixels), times
  ``buffer_weight``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from semial.mapping import backproject
from semial.planning.prior import UnknownPrior
from semial.training import IGNORE_INDEX, Sample
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from sim3d.scene import Scene

__all__ = ["CELLS_PER_TILE", "buffer_class_counts", "overview_poses", "overview_prior"]

CELLS_PER_TILE = 4
"""Prior grid cells along each side of one overview tile (a tile is one camera footprint)."""


def overview_poses(size_m: tuple[float, float], footprint_m: float, z_m: float) -> np.ndarray:
    """(n, 4, 4) north-up nadir poses at height ``z_m`` whose square footprints of side
    ``footprint_m`` cover an area of ``size_m`` (x, y) metres: the fewest per axis, evenly
    spaced from edge to edge (neighbours overlap where the sizes do not divide)."""
    centres = []
    for side in size_m:
        n = max(1, math.ceil(side / footprint_m - 1e-9))
        half = min(footprint_m / 2, side / 2)
        centres.append(np.linspace(half, side - half, n) if n > 1 else np.array([side / 2]))
    x, y = (a.ravel() for a in np.meshgrid(*centres))
    return np.stack([camera_pose(a, b, z_m) for a, b in zip(x, y, strict=True)])


def overview_prior(
    area: Scene,
    renderer: Renderer,
    intrinsics: Intrinsics,
    altitude_m: float,
    ground_z_m: float,
    coarsening: int,
    uncertainty,
) -> UnknownPrior:
    """The prior of the module docstring over ``area``.

    intrinsics: the mission camera; altitude_m: the mission altitude above the datum;
    ground_z_m: the reference ground height (footprints are computed at ``altitude_m -
    ground_z_m``); uncertainty: RGB (N, H, W, 3) uint8 at the camera's size -> (N, H, W)
    per-pixel model uncertainty (the campaign's MC mutual information). Cells of
    ``footprint / CELLS_PER_TILE`` metres; a cell no overview pixel falls in takes the mean
    of the others.
    """
    footprint = (altitude_m - ground_z_m) * intrinsics.width / intrinsics.fx
    poses = overview_poses(area.size_m, footprint, altitude_m)
    coarse = intrinsics.scaled(1.0 / coarsening)
    frames = renderer.render_many(poses, coarse)
    size = (intrinsics.width, intrinsics.height)
    rgb = np.stack([cv2.resize(f.rgb, size, interpolation=cv2.INTER_LINEAR) for f in frames])
    low = (coarse.width, coarse.height)
    cell = footprint / CELLS_PER_TILE
    nx, ny = (max(1, math.ceil(s / cell - 1e-9)) for s in area.size_m)
    total, count = np.zeros(nx * ny), np.zeros(nx * ny)
    for start in range(0, len(frames), 8):  # bounded memory for MC inference
        batch = uncertainty(rgb[start : start + 8])
        for f, u in zip(frames[start : start + 8], batch, strict=True):
            u = cv2.resize(np.asarray(u, np.float32), low, interpolation=cv2.INTER_AREA)
            ground, pix = backproject(f.depth, f.pose, coarse)
            i = np.clip((ground[:, 0] / cell).astype(np.int64), 0, nx - 1)
            j = np.clip((ground[:, 1] / cell).astype(np.int64), 0, ny - 1)
            total += np.bincount(j * nx + i, u.reshape(-1)[pix], nx * ny)
            count += np.bincount(j * nx + i, None, nx * ny)
    seen = count > 0
    grid = np.full(nx * ny, total[seen].sum() / max(count[seen].sum(), 1.0))
    grid[seen] = total[seen] / count[seen]
    return UnknownPrior(grid.reshape(ny, nx).astype(np.float32), float(cell))


def buffer_class_counts(samples: list[Sample], num_classes: int, weight: float) -> np.ndarray:
    """(num_classes,) float64: per class, ``weight`` times the images' worth of the class in
    ``samples`` (each image adds its labelled pixels' class shares, summing to 1; an image
    without labels adds nothing)."""
    worth = np.zeros(num_classes)
    for s in samples:
        labels = s.labels[s.labels != IGNORE_INDEX]
        if labels.size:
            worth += np.bincount(labels, minlength=num_classes)[:num_classes] / labels.size
    return weight * worth
