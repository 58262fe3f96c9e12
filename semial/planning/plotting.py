"""Pictures of planned paths: a mission's legs over the scene's orthomosaic (matplotlib).

Waypoints are coloured by flight height, legs drawn as they are flown (OMPL detours
included); the start is a white square. Matplotlib is imported on first use only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from semial.planning.paths import Leg
from sim3d.scene import Scene

__all__ = ["plot_path", "save_path_png"]


def plot_path(scene: Scene, legs: Sequence[Leg], title: str = "", ax=None, altitude_range=None):
    """Draw ``legs`` over ``scene.rgb`` (north up, metres on the axes) -> the Axes.

    altitude_range (lo, hi) metres fixes the colour scale of the waypoint heights (default:
    the heights flown).
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7), dpi=110)
    w, h = scene.size_m
    ax.imshow(scene.rgb, extent=(0, w, 0, h), interpolation="bilinear")
    if legs:
        points = np.concatenate(
            [leg.points if k == 0 else leg.points[1:] for k, leg in enumerate(legs)]
        )
        ends = np.array([legs[0].start] + [leg.end for leg in legs])
        ax.plot(points[:, 0], points[:, 1], "-", color="white", lw=2.2, alpha=0.8)
        ax.plot(points[:, 0], points[:, 1], "-", color="black", lw=0.8)
        lo, hi = altitude_range or (float(ends[:, 2].min()), float(ends[:, 2].max()) + 1e-6)
        sc = ax.scatter(
            ends[:, 0],
            ends[:, 1],
            c=ends[:, 2],
            cmap="viridis",
            vmin=lo,
            vmax=hi,
            s=28,
            edgecolors="black",
            linewidths=0.5,
            zorder=3,
        )
        ax.plot(*ends[0, :2], "s", color="white", markeredgecolor="black", ms=9, zorder=4)
        plt.colorbar(sc, ax=ax, fraction=0.046, pad=0.04, label="waypoint height (m)")
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(title)
    return ax


def save_path_png(
    scene: Scene,
    legs: Sequence[Leg],
    path: str | os.PathLike,
    title: str = "",
    altitude_range=None,
) -> Path:
    """:func:`plot_path` into a PNG file at ``path`` (folders created) -> the path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    plot_path(scene, legs, title, ax, altitude_range)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
