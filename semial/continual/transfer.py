"""What continual learning reports over a sequence of deployments: the accuracy matrix and
the transfer measures read from it (issue 31).

The accuracy matrix ``R`` has one row per model and one column per world of the sequence:
row 0 is the model before the first deployment (the pre-trained one), row ``i + 1`` the
model after deployment ``i``; ``R[i, j]`` is that model's test score (mIoU) on world ``j``.
With T deployments, ``R`` is (T + 1, T). The measures are those of Lopez-Paz & Ranzato
(GEM, NeurIPS 2017) and Chaudhry et al. (RWalk, ECCV 2018), with the pre-trained model as
the reference a world is scored against before any of its data was seen:

* average accuracy ``ACC = mean_j R[T, j]``: the final model on every world;
* backward transfer ``BWT = mean_{j < T-1} (R[T, j] - R[j + 1, j])``: what later
  deployments did to each earlier world (negative: forgetting);
* forward transfer ``FWT = mean_{j >= 1} (R[j, j] - R[0, j])``: what the deployments before
  world ``j`` did for it before it was flown, against the pre-trained model;
* forgetting of world ``j < T-1``: ``max_{l in j+1 .. T-1} R[l, j] - R[T, j]``, the best
  score it ever had after it was learnt minus its final one (RWalk's ``f_j``; negative
  where later deployments improved it).

NaN scores (a world not scored) propagate into the measures that read them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TransferMeasures", "transfer_measures"]


@dataclass(frozen=True)
class TransferMeasures:
    """The measures of one accuracy matrix (see the module docstring); ``forgetting`` has
    one entry per world but the last, ``backward``, ``forward`` and ``forgetting`` are NaN
    for a sequence of one deployment, where there is nothing to transfer."""

    average_accuracy: float
    backward_transfer: float
    forward_transfer: float
    forgetting: tuple[float, ...]

    @property
    def mean_forgetting(self) -> float:
        return float(np.mean(self.forgetting)) if self.forgetting else float("nan")


def check_accuracy_matrix(scores: np.ndarray) -> np.ndarray:
    """``scores`` as a float (T + 1, T) matrix, T >= 1; a clear error otherwise."""
    r = np.asarray(scores, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] < 1 or r.shape[0] != r.shape[1] + 1:
        raise ValueError(
            "the accuracy matrix needs one row per model (the pre-trained one, then one per "
            f"deployment) and one column per world: shape (T + 1, T), got {r.shape}"
        )
    return r


def transfer_measures(scores: np.ndarray) -> TransferMeasures:
    """The transfer measures of accuracy matrix ``scores`` (T + 1, T); see the module."""
    r = check_accuracy_matrix(scores)
    t = r.shape[1]
    final = r[t]
    if t == 1:
        nan = float("nan")
        return TransferMeasures(float(final[0]), nan, nan, ())
    learnt = np.array([r[j + 1, j] for j in range(t - 1)])  # world j just after its deployment
    backward = float(np.mean(final[: t - 1] - learnt))
    forward = float(np.mean([r[j, j] - r[0, j] for j in range(1, t)]))
    forgetting = tuple(float(np.max(r[j + 1 : t, j]) - final[j]) for j in range(t - 1))
    return TransferMeasures(float(np.mean(final)), backward, forward, forgetting)
