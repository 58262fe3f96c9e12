"""Memory strategies: what each keeps of the images offered to it."""

import numpy as np
import pytest

from semial.continual.memory import (
    FullReplay,
    NoMemory,
    ReservoirReplay,
    UncertainReplay,
    memory_for,
)
from semial.training import LabelledSet, Sample


def images(first: int, n: int) -> LabelledSet:
    """n 4 x 4 images whose pixels all hold their index (first, first + 1, ...)."""
    out = []
    for i in range(first, first + n):
        rgb = np.full((4, 4, 3), i % 256, np.uint8)
        labels = np.full((4, 4), i % 6, np.uint8)
        source = np.full((4, 4), 1 + i % 2, np.uint8)  # human and pseudo alternately
        out.append(Sample(rgb, labels, source))
    return LabelledSet(out)


def ids(memory) -> list[int]:
    return [int(s.rgb[0, 0, 0]) for s in memory.buffer]


def test_none_keeps_nothing_and_full_keeps_everything():
    rng = np.random.default_rng(0)
    none, full = memory_for("none", 8), memory_for("full", 8)
    assert isinstance(none, NoMemory) and isinstance(full, FullReplay)
    for memory in (none, full):
        memory.update(images(0, 5), rng)
        memory.update(images(5, 7), rng)
    assert ids(none) == [] and none.seen == 12
    assert ids(full) == list(range(12)) and full.seen == 12  # grows with every deployment


def test_the_reservoir_stays_at_its_size_and_samples_uniformly():
    memory = memory_for("reservoir", 10)
    assert isinstance(memory, ReservoirReplay)
    memory.update(images(0, 6), np.random.default_rng(0))
    assert ids(memory) == list(range(6))  # not full yet: everything kept
    # over many seeds, each of 100 images offered in 4 deployments is kept with
    # probability 10 / 100, the first deployment's as often as the last's
    kept = np.zeros(100)
    for seed in range(400):
        memory, rng = memory_for("reservoir", 10), np.random.default_rng(seed)
        for first in (0, 25, 50, 75):
            memory.update(images(first, 25), rng)
        assert len(memory.buffer) == 10 and memory.seen == 100
        kept[ids(memory)] += 1
    share = kept / 400
    assert share.mean() == pytest.approx(0.1)
    # per deployment (25 images x 400 seeds = 10,000 draws): 0.1 within 4 sigma
    for block in share.reshape(4, 25):
        assert block.mean() == pytest.approx(0.1, abs=4 * np.sqrt(0.1 * 0.9 / 10_000))


def test_same_seed_same_reservoir():
    a, b = memory_for("reservoir", 5), memory_for("reservoir", 5)
    for memory in (a, b):
        rng = np.random.default_rng(3)
        memory.update(images(0, 20), rng)
        memory.update(images(20, 20), rng)
    assert ids(a) == ids(b)


def test_the_uncertain_memory_keeps_the_least_certain_images():
    memory = memory_for("uncertain", 3)
    assert isinstance(memory, UncertainReplay) and memory.needs_scores
    rng = np.random.default_rng(0)
    memory.update(images(0, 4), rng, np.array([0.1, 0.5, 0.3, 0.2]))
    assert ids(memory) == [1, 2, 3] and memory.scores == [0.5, 0.3, 0.2]
    # a later deployment's more uncertain images push the earlier ones out, ties keep
    # the earlier image
    memory.update(images(4, 3), rng, np.array([0.4, 0.05, 0.3]))
    assert ids(memory) == [1, 4, 2] and memory.seen == 7
    with pytest.raises(ValueError, match="needs one uncertainty per new image"):
        memory.update(images(7, 2), rng)


def test_an_unknown_memory_is_refused():
    with pytest.raises(ValueError, match="unknown memory 'lifelong'; choose one of none"):
        memory_for("lifelong", 4)
