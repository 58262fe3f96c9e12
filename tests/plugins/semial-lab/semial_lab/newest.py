"""A memory of one's own: keep the newest ``size`` images of every deployment so far."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semial.continual.memory import Memory
from semial.training import LabelledSet


@dataclass
class NewestReplay(Memory):
    name = "newest"
    description = "the newest buffer_size images of every deployment so far"
    size: int = 64

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        for sample in new:
            self._keep(sample, float("nan"))
        self.buffer, self.scores = self.buffer[-self.size :], self.scores[-self.size :]
        self.seen += len(new)
