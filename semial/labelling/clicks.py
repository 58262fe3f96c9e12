"""One-click labels in 3D (strategy ``clicks``): a human labels a map segment once, and
every stored image that sees it gets the label.

After a mission the current map is cut into segments (:func:`semial.mapping.map_segments`:
connected voxels of one most likely class, bounded in size). Segments of at least
``min_voxels`` that some stored image sees are ranked by their score (ties broken at
random) and shown, best first, to the simulated annotator until the mission's click budget
is spent. A segment is shown in the stored image that sees most of its voxels, rendered
from the map; the annotator answers the majority ground-truth class of the pixels it covers
there (the segment's surface), and with probability ``confusion_rate`` a wrong class
instead, uniformly among the others. One answer is one click; a segment whose shown pixels
have no ground truth (all ignore) is skipped and costs nothing.

An answer fixes the class of the segment's voxels in the map
(:meth:`~semial.mapping.VoxelMap.set_human_class`): later fusion and re-computation never
change it. Rendering any stored pose then turns the answered voxels it sees into human
labels for that image's pixels (:func:`click_labels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semial.labelling.config import ClickConfig
from semial.mapping import MapRender, VoxelMap, map_segments, segment_scores
from semial.metrics import IGNORE_INDEX
from semial.storage.frames import FrameStore
from sim3d.camera import Intrinsics

__all__ = ["Answers", "annotate", "answer_segments", "best_views", "click_labels"]


@dataclass(frozen=True, eq=False)
class Answers:
    """The segments answered after one mission, in the order they were shown.

    voxel_ids (n,) int64 answered voxels, answer ``b`` holding
    ``voxel_ids[offsets[b]:offsets[b + 1]]``; offsets (B + 1,) int64; answer (B,) uint8 the
    class answered; truth (B,) uint8 the majority ground-truth class of the shown pixels;
    purity (B,) float32 their share of that class; score (B,) float64; image (B,) str key of
    the stored image the segment was shown in.
    """

    voxel_ids: np.ndarray
    offsets: np.ndarray
    answer: np.ndarray
    truth: np.ndarray
    purity: np.ndarray
    score: np.ndarray
    image: np.ndarray

    def __len__(self) -> int:
        return len(self.answer)

    def voxels(self, b: int) -> np.ndarray:
        return self.voxel_ids[self.offsets[b] : self.offsets[b + 1]]

    def voxel_classes(self) -> np.ndarray:
        """(n,) uint8 the answered class of every voxel of ``voxel_ids``."""
        return np.repeat(self.answer, np.diff(self.offsets)).astype(np.uint8)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "voxel_ids": self.voxel_ids,
            "offsets": self.offsets,
            "answer": self.answer,
            "truth": self.truth,
            "purity": self.purity,
            "score": self.score,
            "image": self.image.astype(str),
        }

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray]) -> Answers:
        return cls(**{k: np.asarray(data[k]) for k in cls.__dataclass_fields__})


def click_labels(view: MapRender, vmap: VoxelMap) -> np.ndarray:
    """A map render -> (H, W) uint8 human labels: the fixed human class of the voxel each
    pixel sees, IGNORE_INDEX where the voxel has none or the pixel sees no observed voxel."""
    ids = view.voxel_ids
    out = np.full(ids.shape, IGNORE_INDEX, np.uint8)
    seen = ids >= 0
    out[seen] = vmap.human_class_of(ids[seen])
    return out


def best_views(
    vmap: VoxelMap,
    store: FrameStore,
    keys: list[str],
    intrinsics: Intrinsics,
    segment_of: np.ndarray,
    count: int,
) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``count`` segments (``segment_of`` (num_voxels,) int32, -1 none): the
    index into ``keys`` of the stored image that sees most of its voxels (the first such
    image on ties) and that number of voxels, (count,) int64 each (-1 and 0 if no image
    sees it)."""
    best = np.full(count, -1, np.int64)
    seen = np.zeros(count, np.int64)
    for i, key in enumerate(keys):
        view = vmap.render(store.load(key).pose, intrinsics)
        ids = np.unique(view.voxel_ids[view.observed])
        segs = segment_of[ids]
        n = np.bincount(segs[segs >= 0], minlength=count)
        better = n > seen
        best[better], seen[better] = i, n[better]
    return best, seen


def annotate(
    truth: np.ndarray, num_classes: int, confusion_rate: float, rng: np.random.Generator
) -> tuple[int, int, float] | None:
    """The simulated annotator shown the ground truth ``truth`` (n,) uint8 of a segment's
    pixels -> (answer, majority class, its share among the labelled pixels), None when no
    pixel is labelled. The majority (lowest class id on ties) is answered, or with
    probability ``confusion_rate`` another class, uniformly; one uniform draw per answer
    (two when confused)."""
    truth = truth[truth != IGNORE_INDEX]
    if not truth.size:
        return None
    counts = np.bincount(truth, minlength=num_classes)
    majority = int(np.argmax(counts))
    answer = majority
    if rng.random() < confusion_rate and num_classes > 1:
        answer = (majority + 1 + int(rng.integers(num_classes - 1))) % num_classes
    return answer, majority, float(counts[majority] / truth.size)


def answer_segments(
    vmap: VoxelMap,
    store: FrameStore,
    intrinsics: Intrinsics,
    config: ClickConfig,
    rng: np.random.Generator,
) -> Answers:
    """Segment the map, show the best-scored segments to the simulated annotator until
    ``config.per_mission`` answers, fix their voxels' classes in ``vmap``; see the module
    docstring."""
    segments = map_segments(vmap, config.segments)
    scores = segment_scores(segments, config.score, rng)
    keys = store.keys()
    segment_of = segments.segment_of(vmap.num_voxels)
    best, seen = best_views(vmap, store, keys, intrinsics, segment_of, len(segments))
    shuffle = rng.permutation(len(segments))  # random order among equal scores
    ranked = shuffle[np.argsort(-scores[shuffle], kind="stable")]
    ranked = ranked[(segments.sizes[ranked] >= config.min_voxels) & (seen[ranked] > 0)]

    chosen: list[tuple[int, int, int, float, str]] = []
    views: dict[str, tuple[MapRender, np.ndarray]] = {}
    for s in ranked:
        if len(chosen) >= config.per_mission:
            break
        key = keys[best[s]]
        if key not in views:
            frame = store.load(key)
            views[key] = (vmap.render(frame.pose, intrinsics), frame.labels)
        view, labels = views[key]
        ids = view.voxel_ids
        shown = (ids >= 0) & (segment_of[np.maximum(ids, 0)] == s)
        result = annotate(labels[shown], vmap.num_classes, config.confusion_rate, rng)
        if result is not None:
            chosen.append((int(s), *result, key))
    parts = [segments.voxels(s) for s, *_ in chosen]
    answers = Answers(
        voxel_ids=np.concatenate(parts) if parts else np.zeros(0, np.int64),
        offsets=np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64),
        answer=np.array([c[1] for c in chosen], np.uint8),
        truth=np.array([c[2] for c in chosen], np.uint8),
        purity=np.array([c[3] for c in chosen], np.float32),
        score=np.array([scores[c[0]] for c in chosen], np.float64),
        image=np.array([c[4] for c in chosen], str),
    )
    if len(answers):
        vmap.set_human_class(answers.voxel_ids, answers.voxel_classes())
    return answers
