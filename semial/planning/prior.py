"""What the planners may know before a world is mapped (issue 31, planning that knows what
was learnt): a prior over unknown space, and training counts a replay buffer lends.

* :class:`UnknownPrior`: a ground grid of the model's expected uncertainty where the map
  has seen nothing yet. The information criterion (:mod:`semial.planning.information`)
  values a ray ending in unknown space at ``c_u`` times the prior's *relative* value at the
  ray's ground point (the grid over its mean), so unknown space the carried model is
  unsure of is worth more than unknown space it knows, and the mean value of unknown space
  stays ``c_u``.
* ``class_counts`` (K,): per class, training images' worth of that class held by a replay
  buffer (see :func:`semial.campaign.knowledge.buffer_class_counts`); they are added to the
  training count of every observed voxel of that (mapped) class, so views of what the
  buffer already covers score less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["UnknownPrior"]


@dataclass(frozen=True, eq=False)
class UnknownPrior:
    """grid (ny, nx) float32 >= 0: cell (j, i) covers x in [i, i + 1) * cell_m, y in
    [j, j + 1) * cell_m of the scene frame (metres); its value is the expected model
    uncertainty there, in any unit (only ratios to the grid's mean are used)."""

    grid: np.ndarray
    cell_m: float

    def __post_init__(self) -> None:
        g = np.asarray(self.grid)
        if g.ndim != 2 or not g.size or not np.all(np.isfinite(g)) or np.any(g < 0):
            raise ValueError(f"the prior grid must be a finite (ny, nx) array >= 0, got {g.shape}")
        if not (np.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"cell_m must be > 0, got {self.cell_m}")

    def relative(self, xy: np.ndarray) -> np.ndarray:
        """xy (n, 2) metres -> (n,) float64: the prior at each point over the grid's mean (1
        everywhere for a constant grid or a grid of zeros); points outside the grid take its
        nearest cell."""
        grid = np.asarray(self.grid, np.float64)
        mean = grid.mean()
        if mean <= 0:
            return np.ones(len(xy))
        ny, nx = grid.shape
        i = np.clip((np.asarray(xy[:, 0]) / self.cell_m).astype(np.int64), 0, nx - 1)
        j = np.clip((np.asarray(xy[:, 1]) / self.cell_m).astype(np.int64), 0, ny - 1)
        return grid[j, i] / mean

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"grid": np.asarray(self.grid, np.float32), "cell_m": np.float64(self.cell_m)}

    @classmethod
    def from_arrays(cls, arrays) -> UnknownPrior:
        return cls(np.asarray(arrays["grid"], np.float32), float(arrays["cell_m"]))
