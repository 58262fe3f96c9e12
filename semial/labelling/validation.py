"""Which labels choose the re-trained weights (``CampaignConfig.validation``), and what they
cost.

* ``dense`` (the reference): ``validation_images`` densely labelled views of the flown
  area, fixed per seed (:class:`~semial.campaign.world.World`). The campaign never paid a
  human for them, so they are counted apart: a report adds them to the human labels.
* ``held_out``: a share of each mission's human-labelled images, with exactly the labels
  the strategy gave them (sparse pixels for ``semi``, segments for ``clicks``, dense for
  ``full``), is held out of every training set and validates every later re-training.
  ``self``'s human images are its dense warm-up set: a share of it is held out instead.
  Their labels are already in the campaign's human figures; a report shows them apart.

Holding out draws from its own stream (``[seed, m, HOLDOUT_STREAM]``), so a campaign with
``dense`` draws what it drew before the setting existed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from semial.metrics import IGNORE_INDEX
from semial.training import LabelledSet

__all__ = ["ValidationCost", "hold_out", "split_held_out", "validation_cost"]


def hold_out(keys: list[str], share: float, rng: np.random.Generator) -> list[str]:
    """The keys of one mission's human-labelled images to hold out: ``round(share * n)``
    of the ``n`` keys, at least one when ``n >= 2`` and ``share > 0``, never all of them,
    drawn by ``rng``; in the order of ``keys``."""
    n = len(keys)
    if n < 2 or share <= 0:
        return []
    k = min(n - 1, max(1, round(share * n)))
    chosen = set(rng.choice(n, size=k, replace=False).tolist())
    return [key for i, key in enumerate(keys) if i in chosen]


def split_held_out(
    data: LabelledSet, share: float, rng: np.random.Generator
) -> tuple[LabelledSet, LabelledSet]:
    """A labelled set as (training, held-out validation), as :func:`hold_out` splits a
    mission's images (``self``'s warm-up images, the world gate's views)."""
    names = [str(i) for i in range(len(data))]
    held = {int(i) for i in hold_out(names, share, rng)}
    train = LabelledSet([data[i] for i in range(len(data)) if i not in held])
    return train, LabelledSet([data[i] for i in sorted(held)])


@dataclass(frozen=True)
class ValidationCost:
    """The labels of a validation set."""

    images: int
    """Images with at least one labelled pixel."""
    pixels: int
    """Labelled pixels."""
    paid: bool
    """Whether the campaign's human labelled them (``held_out``: they are part of the
    campaign's human figures; ``dense``: not, a report adds them)."""

    def to_dict(self) -> dict:
        return asdict(self)


def validation_cost(data: LabelledSet | None, paid: bool) -> ValidationCost:
    """What the validation set ``data`` (None: none) labels."""
    if data is None:
        return ValidationCost(0, 0, paid)
    counts = [int((s.labels != IGNORE_INDEX).sum()) for s in data]
    return ValidationCost(sum(1 for c in counts if c), sum(counts), paid)
