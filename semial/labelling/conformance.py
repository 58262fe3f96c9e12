"""Conformance check of labelling strategies: every per-image hook of a
:class:`~semial.labelling.strategies.Strategy`, run on a synthetic waypoint frame and map
view without a campaign, against the rules the campaign relies on. Every registered
strategy is run through it in the tests, as planners are through
:func:`semial.planning.conformance.check_planner`.

Checked:

* ``label_frame`` gives None (``labels_waypoints = False`` strategies always) or (H, W)
  uint8 labels that are the truth where set (the simulated human does not lie), never on a
  pixel the truth leaves unlabelled, and the same labels under the same seed;
* ``human_of`` gives None or (H, W) uint8 labels of known classes;
* ``wants_pseudo`` answers a bool for both kinds of image, with and without human labels;
* ``pseudo_candidates`` lies inside the pixels the map observed;
* ``pseudo_selection`` is a :class:`~semial.labelling.selection.LabelSelection`;
* ``labelled_pixels`` gives one non-negative count per human-labelled image;
* ``seconds`` is non-negative, zero for no work, and never falls as work is added.
"""

from __future__ import annotations

import numpy as np

from semial.labelling.config import LabelCostConfig, LabellingConfig
from semial.labelling.selection import LabelSelection
from semial.labelling.strategies import Strategy
from semial.mapping import MapRender, VoxelMap, VoxelMapConfig
from semial.metrics import IGNORE_INDEX
from semial.storage.frames import StoredFrame
from semial.training import SOURCE_HUMAN, LabelledSet, Sample

__all__ = ["StrategyConformanceError", "check_strategy"]

SIZE = 32
"""Edge of the synthetic images, pixels."""


class StrategyConformanceError(AssertionError):
    """A strategy broke a rule of the strategy protocol; the message says which."""


def _fail(strategy: Strategy, rule: str) -> None:
    raise StrategyConformanceError(f"strategy {strategy.name!r}: {rule}")


def synthetic_frame(num_classes: int, rng: np.random.Generator) -> StoredFrame:
    """A waypoint frame of blocks of classes, its prediction wrong in a tenth of the pixels
    and its truth unlabelled in a strip (as an image's border or a no-data area)."""
    blocks = rng.integers(0, num_classes, (4, 4)).astype(np.uint8)
    truth = np.kron(blocks, np.ones((SIZE // 4, SIZE // 4), np.uint8))
    pred = truth.copy()
    wrong = rng.random(truth.shape) < 0.1
    pred[wrong] = rng.integers(0, num_classes, int(wrong.sum()))
    truth[:, :3] = IGNORE_INDEX
    return StoredFrame(
        key="mission_00/0000",
        mission=0,
        kind="waypoint",
        rgb=rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8),
        depth=np.full((SIZE, SIZE), 30.0, np.float32),
        labels=truth,
        pred=pred,
        pose=np.eye(4),
    )


def synthetic_view(num_classes: int, rng: np.random.Generator) -> MapRender:
    """A map view that observes all but the image's lower third."""
    observed = np.ones((SIZE, SIZE), bool)
    observed[2 * SIZE // 3 :] = False
    labels = np.where(observed, rng.integers(0, num_classes, (SIZE, SIZE)), 255).astype(np.uint8)
    probs = np.zeros((SIZE, SIZE, num_classes), np.float32)
    probs[observed, labels[observed]] = 1.0
    return MapRender(
        labels=labels,
        probs=probs,
        uncertainty=np.where(observed, rng.random((SIZE, SIZE)), np.nan).astype(np.float32),
        observed=observed,
        depth=np.where(observed, 30.0, np.nan).astype(np.float32),
        voxel_ids=np.full((SIZE, SIZE), -1, np.int64),  # an empty map: no voxel behind it
    )


def check_strategy(
    cls: type[Strategy], config: LabellingConfig | None = None, num_classes: int = 6, seed: int = 0
) -> None:
    """Run ``cls``'s hooks (built on ``config``, default settings otherwise) against the
    rules of the module docstring; raises :class:`StrategyConformanceError` naming the
    first rule broken."""
    config = config if config is not None else LabellingConfig(strategy=cls.name)
    strategy = cls(config)
    rng = np.random.default_rng(seed)
    frame = synthetic_frame(num_classes, rng)
    view = synthetic_view(num_classes, rng)
    vmap = VoxelMap(VoxelMapConfig(), np.zeros(3), np.full(3, 10.0), num_classes)

    def label() -> np.ndarray | None:
        return strategy.label_frame(frame, num_classes, np.random.default_rng(seed))

    human = label()
    if human is not None:
        if not cls.labels_waypoints:
            _fail(strategy, "labels_waypoints is False, yet label_frame labelled pixels")
        if human.shape != frame.labels.shape or human.dtype != np.uint8:
            _fail(strategy, f"label_frame gave {human.dtype} {human.shape}, not uint8 (H, W)")
        set_ = human != IGNORE_INDEX
        if np.any(frame.labels[set_] == IGNORE_INDEX):
            _fail(strategy, "label_frame labelled pixels the truth leaves unlabelled")
        if np.any(human[set_] != frame.labels[set_]):
            _fail(strategy, "label_frame gave labels other than the truth")
        if not np.array_equal(human, label()):
            _fail(strategy, "label_frame gave other labels under the same seed")
    humans = {} if human is None else {frame.key: human}
    of = strategy.human_of(frame.key, humans, view if cls.needs_map_view else None, vmap)
    if of is not None:
        if of.shape != frame.labels.shape or of.dtype != np.uint8:
            _fail(strategy, f"human_of gave {of.dtype} {of.shape}, not uint8 (H, W)")
        if np.any((of != IGNORE_INDEX) & (of >= num_classes)):
            _fail(strategy, "human_of gave labels of unknown classes")
    for kind in ("waypoint", "stream"):
        for has_human in (False, True):
            if not isinstance(strategy.wants_pseudo(kind, has_human), bool | np.bool_):
                _fail(strategy, f"wants_pseudo({kind!r}, {has_human}) is not a bool")
    candidates = strategy.pseudo_candidates(view, of)
    if candidates.shape != view.observed.shape or candidates.dtype != bool:
        _fail(strategy, "pseudo_candidates is not an (H, W) bool mask")
    if np.any(candidates & ~view.observed):
        _fail(strategy, "pseudo_candidates holds pixels the map never observed")
    if not isinstance(strategy.pseudo_selection(SIZE * SIZE), LabelSelection):
        _fail(strategy, "pseudo_selection is not a LabelSelection")
    labels = human if human is not None else np.full_like(frame.labels, IGNORE_INDEX)
    source = np.where(labels != IGNORE_INDEX, SOURCE_HUMAN, 0).astype(np.uint8)
    train = LabelledSet([Sample(frame.rgb, labels, source)])
    counts = strategy.labelled_pixels(train, humans)
    if any(int(c) != c or c < 0 for c in counts):
        _fail(strategy, f"labelled_pixels gave {counts}, not non-negative counts")
    cost = LabelCostConfig()
    if strategy.seconds(cost, 0, 0, 0) != 0:
        _fail(strategy, "seconds of no work is not 0")
    work = [(0, 0, 0), (1, 0, 0), (1, 100, 0), (1, 100, 5)]
    spent = [strategy.seconds(cost, *w) for w in work]
    if any(s < 0 for s in spent) or any(b < a for a, b in zip(spent, spent[1:], strict=False)):
        _fail(strategy, f"seconds fell or went negative as work was added: {spent}")
