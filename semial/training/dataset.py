"""Training data: collected images with sparse labels and the source of every label.

A ``Sample`` is one image: RGB (H, W, 3) uint8, optional depth (H, W) float32 metres, label
ids (H, W) uint8 (``IGNORE_INDEX`` = 255 where unlabelled) and a per-pixel source mask
(H, W) uint8 (``SOURCE_NONE`` 0, ``SOURCE_HUMAN`` 1, ``SOURCE_PSEUDO`` 2) so that losses can
weigh human and pseudo labels. A pixel has a label exactly when its source is not none.

Geometry is only ever changed identically for image, depth, labels and sources: flips and
90 degree rotations (exact), and resizing with nearest for labels and sources (never
interpolated) and area / linear for RGB and depth.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from semial.metrics import IGNORE_INDEX
from semial.model.device import to_device
from semial.model.erfnet import network_inputs

__all__ = [
    "IGNORE_INDEX",
    "SOURCE_HUMAN",
    "SOURCE_NONE",
    "SOURCE_PSEUDO",
    "LabelCost",
    "LabelledSet",
    "Sample",
    "augment",
    "collate",
    "dihedral",
    "merge_labels",
    "random_dihedral",
]

SOURCE_NONE = 0
"""Source id of unlabelled pixels."""
SOURCE_HUMAN = 1
"""Source id of human (oracle) labels."""
SOURCE_PSEUDO = 2
"""Source id of pseudo labels rendered from the map."""


@dataclass(frozen=True, eq=False)
class Sample:
    """One training image with its labels; validated on construction."""

    rgb: np.ndarray
    """(H, W, 3) uint8 RGB."""
    labels: np.ndarray
    """(H, W) uint8 class ids, ``IGNORE_INDEX`` where unlabelled."""
    source: np.ndarray
    """(H, W) uint8 label source per pixel: 0 none, 1 human, 2 pseudo."""
    depth: np.ndarray | None = None
    """(H, W) float32 z-depth in metres, or None."""

    def __post_init__(self) -> None:
        rgb, labels, source, depth = self.rgb, self.labels, self.source, self.depth
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        hw = rgb.shape[:2]
        for name, a in (("labels", labels), ("source", source)):
            if a.shape != hw or a.dtype != np.uint8:
                raise ValueError(f"{name} must be {hw} uint8 like rgb, got {a.shape} {a.dtype}")
        if depth is not None:
            if depth.shape != hw or depth.dtype != np.float32:
                raise ValueError(
                    f"depth must be {hw} float32 metres, got {depth.shape} {depth.dtype}"
                )
            if not np.isfinite(depth).all():
                raise ValueError(
                    f"depth has {int((~np.isfinite(depth)).sum())} non-finite pixels; fill them "
                    "before adding the image to a training set"
                )
        if source.max(initial=0) > SOURCE_PSEUDO:
            raise ValueError("source holds ids other than 0 (none), 1 (human), 2 (pseudo)")
        unlabelled = labels == IGNORE_INDEX
        orphan = int((~unlabelled & (source == SOURCE_NONE)).sum())
        if orphan:
            raise ValueError(
                f"{orphan} pixels have a label but source 0 (none); set their source to 1 "
                "(human) or 2 (pseudo), e.g. with Sample.from_labels"
            )
        empty = int((unlabelled & (source != SOURCE_NONE)).sum())
        if empty:
            raise ValueError(
                f"{empty} pixels have a source but label {IGNORE_INDEX} (ignore); set their "
                "source to 0, e.g. with Sample.from_labels"
            )

    @classmethod
    def from_labels(
        cls,
        rgb: np.ndarray,
        labels: np.ndarray,
        source: int = SOURCE_HUMAN,
        depth: np.ndarray | None = None,
    ) -> Sample:
        """A sample whose labelled pixels (labels != 255) all come from ``source``."""
        labels = np.asarray(labels, np.uint8)
        mask = np.where(labels != IGNORE_INDEX, source, SOURCE_NONE).astype(np.uint8)
        return cls(np.asarray(rgb), labels, mask, depth)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in px."""
        return self.rgb.shape[:2]

    def count(self, source: int) -> int:
        """Number of pixels labelled by ``source``."""
        return int((self.source == source).sum())

    def resized(self, size: tuple[int, int]) -> Sample:
        """The sample at size (H, W): RGB and depth by area (shrinking) or linear (growing),
        labels and sources by nearest neighbour only."""
        if tuple(size) == self.shape:
            return self
        h, w = size
        shrink = h < self.shape[0] or w < self.shape[1]
        smooth = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        return Sample(
            rgb=cv2.resize(self.rgb, (w, h), interpolation=smooth),
            labels=cv2.resize(self.labels, (w, h), interpolation=cv2.INTER_NEAREST),
            source=cv2.resize(self.source, (w, h), interpolation=cv2.INTER_NEAREST),
            depth=None
            if self.depth is None
            else cv2.resize(self.depth, (w, h), interpolation=smooth),
        )


def merge_labels(human: np.ndarray, pseudo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """human, pseudo (H, W) uint8 ids (255 = none) -> labels, source (H, W) uint8; a human
    label wins where both exist."""
    human = np.asarray(human, np.uint8)
    pseudo = np.asarray(pseudo, np.uint8)
    has_h = human != IGNORE_INDEX
    has_p = (pseudo != IGNORE_INDEX) & ~has_h
    labels = np.where(has_h, human, pseudo).astype(np.uint8)
    source = np.select([has_h, has_p], [SOURCE_HUMAN, SOURCE_PSEUDO], SOURCE_NONE).astype(np.uint8)
    return labels, source


@dataclass(frozen=True)
class LabelCost:
    """Human labelling effort of a training set."""

    images: int
    """Images with at least one human-labelled pixel."""
    pixels: int
    """Human-labelled pixels."""


class LabelledSet:
    """An ordered collection of ``Sample``s (the images collected so far)."""

    def __init__(self, samples: Iterable[Sample] = ()) -> None:
        self._samples: list[Sample] = []
        for s in samples:
            self.add(s)

    def add(self, sample: Sample) -> None:
        if not isinstance(sample, Sample):
            raise TypeError(f"a LabelledSet holds Sample objects, got {type(sample).__name__}")
        if self._samples and (sample.depth is None) != (self._samples[0].depth is None):
            raise ValueError("either every sample of a set has depth or none has")
        self._samples.append(sample)

    def __len__(self) -> int:
        return len(self._samples)

    def __getitem__(self, i: int) -> Sample:
        return self._samples[i]

    def __iter__(self) -> Iterator[Sample]:
        return iter(self._samples)

    @property
    def has_depth(self) -> bool:
        return bool(self._samples) and self._samples[0].depth is not None

    def pools(self) -> tuple[np.ndarray, np.ndarray]:
        """(human, pseudo) sample indices: an image with any human label is a human sample,
        one with only pseudo labels a pseudo sample; unlabelled images are in neither."""
        human = [i for i, s in enumerate(self._samples) if s.count(SOURCE_HUMAN)]
        pseudo = [
            i
            for i, s in enumerate(self._samples)
            if not s.count(SOURCE_HUMAN) and s.count(SOURCE_PSEUDO)
        ]
        return np.asarray(human, np.int64), np.asarray(pseudo, np.int64)

    def label_cost(self) -> LabelCost:
        counts = [s.count(SOURCE_HUMAN) for s in self._samples]
        return LabelCost(images=sum(c > 0 for c in counts), pixels=sum(counts))

    def resized(self, size: tuple[int, int] | None) -> LabelledSet:
        """Every sample at size (H, W) (see ``Sample.resized``); None keeps the sizes."""
        if size is None:
            return self
        return LabelledSet(s.resized(size) for s in self._samples)


def dihedral(array: np.ndarray, flip: bool, k: int) -> np.ndarray:
    """array (H, W, ...) -> mirrored left-right if ``flip``, then rotated k x 90 degrees
    counter-clockwise (np.rot90 in the (H, W) plane). Exact: no pixel is resampled."""
    out = array[:, ::-1] if flip else array
    return np.ascontiguousarray(np.rot90(out, k, axes=(0, 1)))


def random_dihedral(rng: np.random.Generator, square: bool) -> tuple[bool, int]:
    """A uniformly random (flip, k) of the 8 symmetries of a square, or of the 4 that keep a
    non-square image's shape (k in {0, 2})."""
    flip = bool(rng.integers(2))
    k = int(rng.integers(4)) if square else 2 * int(rng.integers(2))
    return flip, k


def augment(sample: Sample, rng: np.random.Generator) -> Sample:
    """Random flip + 90 degree rotation applied identically to rgb, depth, labels, source."""
    h, w = sample.shape
    flip, k = random_dihedral(rng, square=h == w)
    if not flip and k == 0:
        return sample
    return Sample(
        rgb=dihedral(sample.rgb, flip, k),
        labels=dihedral(sample.labels, flip, k),
        source=dihedral(sample.source, flip, k),
        depth=None if sample.depth is None else dihedral(sample.depth, flip, k),
    )


def collate(
    samples: Sequence[Sample],
    device: str | torch.device = "cpu",
    memory_format: torch.memory_format = torch.contiguous_format,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Samples of one size -> inputs (B, C, H, W) float32 raw (see ``network_inputs``),
    labels (B, H, W) int64 (255 = ignore), source (B, H, W) uint8, on ``device``.

    The batch crosses to the device in one copy per array, as uint8 where it can (pinned
    on CUDA); scaling and the int64 labels are made there. ``memory_format``: the inputs'
    layout (see ``network_inputs``)."""
    shapes = {s.shape for s in samples}
    if len(shapes) != 1:
        raise ValueError(
            f"samples of one batch must share a size, got {sorted(shapes)}; resize the set "
            "first (LabelledSet.resized or TrainConfig.image_size)"
        )
    dev = torch.device(device)
    rgb = np.stack([s.rgb for s in samples])
    depth = None if samples[0].depth is None else np.stack([s.depth for s in samples])
    x = network_inputs(rgb, depth, dev, memory_format)
    labels = to_device(np.stack([s.labels for s in samples]), dev).long()
    source = to_device(np.stack([s.source for s in samples]), dev)
    return x, labels, source
