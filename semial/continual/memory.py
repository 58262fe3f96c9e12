"""Memory strategies of a deployment sequence: which earlier images, with their human and
pseudo labels, a robot keeps and replays in the re-trainings of later deployments (issue
31). Each is a small class, registered by name in ``MEMORIES``.

After each deployment the strategy updates the buffer from the deployment's last training
set (every image it was trained on, with the labels it was trained with); the next
deployment adds the buffer's images to each of its re-trainings. The buffer is what has to
be stored between deployments, and what every later re-training pays for in compute:

* ``none``: keeps nothing (fine-tuning on the new world only);
* ``full``: keeps everything (experience replay as the paper's cited method: storage and
  compute grow with every deployment);
* ``reservoir``: a uniform sample of fixed size over every image seen so far (reservoir
  sampling, Vitter's algorithm R), so each earlier deployment is represented in proportion
  to its images, at a constant cost;
* ``uncertain``: the fixed number of images the robot was least sure of: the highest mean
  epistemic uncertainty (MC-dropout mutual information, the quantity the map fuses) under
  the model that ended the image's deployment, scored once when the image is offered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from semial.registry import Registry
from semial.training import LabelledSet, Sample

__all__ = [
    "MEMORIES",
    "FullReplay",
    "Memory",
    "NoMemory",
    "ReservoirReplay",
    "UncertainReplay",
    "memory_for",
]


@dataclass
class Memory:
    """The buffer of a sequence and how it is updated. ``seen`` counts every image offered
    to it so far (what reservoir sampling needs)."""

    name: ClassVar[str] = "base"
    description: ClassVar[str] = ""
    """One line for ``semial list memories``."""
    needs_scores: ClassVar[bool] = False
    """Whether :meth:`update` needs each new image's uncertainty."""
    buffer: list[Sample]
    seen: int = 0
    scores: list[float] = field(default_factory=list)
    """Per buffered image, its uncertainty when it was offered (NaN: not scored)."""
    size: int = 0
    """The most images a bounded memory keeps (the sequence's ``buffer_size``; an unbounded
    one, ``none`` or ``full``, ignores it)."""

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        """Offer a deployment's training images to the buffer (``scores``: per image, its
        mean uncertainty under the deployment's final model, for ``needs_scores``)."""
        raise NotImplementedError

    def _keep(self, sample: Sample, score: float) -> None:
        self.buffer.append(sample)
        self.scores.append(score)


MEMORIES: Registry[Memory] = Registry("memory", "semial.memories", base=Memory)
"""Memory strategies by name (:mod:`semial.registry`: ``"module:Class"`` names and the
``semial.memories`` entry points work too)."""


def _scores_of(new: LabelledSet, scores: np.ndarray | None) -> np.ndarray:
    return np.full(len(new), np.nan) if scores is None else np.asarray(scores, float)


@MEMORIES.register
class NoMemory(Memory):
    name = "none"
    description = "keeps nothing: fine-tuning on the new world only"

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        self.seen += len(new)


@MEMORIES.register
class FullReplay(Memory):
    name = "full"
    description = "keeps every earlier image (experience replay)"

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        for sample, score in zip(new, _scores_of(new, scores), strict=True):
            self._keep(sample, float(score))
        self.seen += len(new)


@MEMORIES.register
@dataclass
class ReservoirReplay(Memory):
    """A uniform sample of ``size`` images of all seen so far: the i-th image offered
    (0-based) replaces a random slot with probability ``size / (i + 1)`` once the buffer is
    full."""

    name = "reservoir"
    description = "a uniform sample of buffer_size images of all seen so far"
    size: int = 64

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        for sample, score in zip(new, _scores_of(new, scores), strict=True):
            if len(self.buffer) < self.size:
                self._keep(sample, float(score))
            else:
                slot = int(rng.integers(0, self.seen + 1))
                if slot < self.size:
                    self.buffer[slot], self.scores[slot] = sample, float(score)
            self.seen += 1


@MEMORIES.register
@dataclass
class UncertainReplay(Memory):
    """The ``size`` images of the highest uncertainty so far (ties: the earlier image)."""

    name = "uncertain"
    description = "the buffer_size images of highest model uncertainty"
    needs_scores = True
    size: int = 64

    def update(
        self, new: LabelledSet, rng: np.random.Generator, scores: np.ndarray | None = None
    ) -> None:
        if scores is None or len(scores) != len(new):
            raise ValueError("the uncertain memory needs one uncertainty per new image")
        samples = [*self.buffer, *new]
        values = np.array([*self.scores, *np.asarray(scores, float)])
        order = np.argsort(-values, kind="stable")[: self.size]
        self.buffer = [samples[i] for i in order]
        self.scores = [float(values[i]) for i in order]
        self.seen += len(new)


def memory_for(name: str, size: int) -> Memory:
    """An empty memory of strategy ``name`` (``size``: the bounded buffers' images)."""
    return MEMORIES.get(name)(buffer=[], size=size)
