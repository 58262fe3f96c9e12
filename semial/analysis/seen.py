"""What a run's human images saw: the ground under the footprints of its human-labelled
waypoint images, by class and by district, against the flown area's.

Where a planner flies decides what its model sees; this measures it from what a run folder
keeps (the waypoints in ``paths/mission_XX.npz``), without the frames. Every waypoint image
of a strategy that labels waypoint images (``full``, ``semi``; not ``self``, whose
human labels a warm-up set, nor ``clicks``, whose human answers on the map) is a north-up
nadir view; its footprint is the square of side ``2 h tan(fov / 2)`` about the waypoint, ``h``
the waypoint's height above the datum (the towns' ground lies within about a metre of it).
The start's image is taken in mission 0 only: later missions start there again without a
new image, so their first waypoint is left out, which makes the footprints count exactly the
run's ``human_images``.

The shares are of the ground seen at least once (the union of the footprints), from straight
above, like the report's "flown area" mix: the class mix of that ground, and for a generated
town the share of each district's area that lies under a human image.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from semial.campaign.config import CampaignConfig
from semial.labelling.strategies import STRATEGIES
from semial.storage.arrays import read_arrays
from sim3d.scene import Scene, SceneError

__all__ = ["district_raster", "human_footprints", "seen_mask", "seen_shares"]


def human_footprints(root: Path, config: CampaignConfig, missions: int) -> np.ndarray:
    """Footprints of the human-labelled waypoint images of missions ``0 .. missions - 1``
    of the run folder ``root``: (n, 4) float rows of (mission, x, y, half side), metres in
    scene coordinates (x east, y north). Empty (0, 4) for a strategy that labels no
    waypoint image (``self``) or a run with no stored paths."""
    if not STRATEGIES.get(config.labelling.strategy).labels_waypoints:
        return np.zeros((0, 4))
    tan_half = math.tan(math.radians(config.mission.fov_deg) / 2)
    rows = []
    for m in range(missions):
        path = root / "paths" / f"mission_{m:02d}.npz"
        if not path.is_file():
            break
        waypoints = read_arrays(path)["waypoints"]
        for x, y, z in waypoints[0 if m == 0 else 1 :]:
            rows.append((m, x, y, z * tan_half))
    return np.array(rows, float).reshape(-1, 4)


def seen_mask(scene: Scene, footprints: np.ndarray) -> np.ndarray:
    """(H, W) bool over ``scene``'s rasters: the pixels whose centre lies under at least
    one footprint (rows of :func:`human_footprints`)."""
    h, w = scene.shape
    mask = np.zeros((h, w), bool)
    for _, x, y, half in footprints:
        c0, r1 = scene.to_pixel(x - half, y - half)  # south-west corner: the last row
        c1, r0 = scene.to_pixel(x + half, y + half)
        # pixel centres inside [c0, c1] x [r0, r1]
        cols = slice(max(int(np.ceil(c0)), 0), min(int(np.floor(c1)) + 1, w))
        rows = slice(max(int(np.ceil(r0)), 0), min(int(np.floor(r1)) + 1, h))
        mask[rows, cols] = True
    return mask


def district_raster(scene: Scene) -> tuple[np.ndarray, tuple[str, ...]] | None:
    """(H, W) uint8 district index of each pixel of a generated town and the district
    names, regenerated from the town's recipe (the layout only, about a second for a 600 m
    town); None where the scene is no generated town or its recipe no longer gives its
    labels."""
    if scene.meta.get("generator") != "sim3d.town" or "recipe" not in scene.meta:
        return None
    from sim3d.recipes import load_recipe, town_config
    from sim3d.town.generate import DISTRICTS, generate_layout

    try:
        layout = generate_layout(town_config(load_recipe(scene.meta["recipe"])))
    except SceneError:
        return None
    if layout.labels.shape != scene.labels.shape or not np.array_equal(layout.labels, scene.labels):
        return None
    return layout.districts, DISTRICTS


def seen_shares(
    area: Scene,
    footprints: np.ndarray,
    districts: tuple[np.ndarray, tuple[str, ...]] | None = None,
) -> dict:
    """What the ground under ``footprints`` holds, in the flown ``area``: ``"area"`` the
    share of the area under at least one footprint, ``"classes"`` the class mix of that
    ground (shares summing to 1 over the labelled pixels), and with a district raster of
    the area (:func:`district_raster`) ``"districts"``: the share of each district's area
    that is under a footprint (NaN for a district the area does not hold)."""
    mask = seen_mask(area, footprints)
    names = area.classes.names
    counts = np.bincount(area.labels[mask], minlength=256)[: len(names)]
    total = max(int(counts.sum()), 1)
    out = {
        "area": float(mask.mean()),
        "classes": {n: float(c) / total for n, c in zip(names, counts, strict=True)},
    }
    if districts is not None:
        raster, kinds = districts
        size = np.bincount(raster.ravel(), minlength=len(kinds))[: len(kinds)]
        under = np.bincount(raster[mask], minlength=len(kinds))[: len(kinds)]
        out["districts"] = {
            k: float(u) / s if s else math.nan for k, u, s in zip(kinds, under, size, strict=True)
        }
    return out
