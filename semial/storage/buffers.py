"""Replay buffers on disk: the images a deployment sequence keeps from one deployment to the
next (:mod:`semial.continual.memory` decides which), with their labels and scores."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from semial.storage.arrays import read_arrays
from semial.training import Sample
from sim3d.files import write_atomic

__all__ = ["load_buffer", "save_buffer"]


def save_buffer(
    path: str | os.PathLike, buffer: list[Sample], scores: list[float], seen: int
) -> None:
    """Write ``buffer`` (images, labels, label sources; depth is not kept), one score per
    image and ``seen`` (the images offered so far) atomically as one .npz."""
    if buffer:
        rgb = np.stack([s.rgb for s in buffer])
        labels = np.stack([s.labels for s in buffer])
        source = np.stack([s.source for s in buffer])
    else:
        rgb = np.zeros((0, 1, 1, 3), np.uint8)
        labels = source = np.zeros((0, 1, 1), np.uint8)
    write_atomic(
        path,
        lambda f: np.savez_compressed(
            f,
            rgb=rgb,
            labels=labels,
            source=source,
            score=np.asarray(scores, np.float64),
            seen=np.int64(seen),
        ),
    )


def load_buffer(path: str | os.PathLike) -> tuple[list[Sample], int, list[float]]:
    """The buffer's samples, ``seen`` count and scores, as :func:`save_buffer` wrote them
    (a damaged file is an error naming it)."""
    data = read_arrays(Path(path))
    samples = [
        Sample(rgb, labels, source)
        for rgb, labels, source in zip(data["rgb"], data["labels"], data["source"], strict=True)
    ]
    return samples, int(data["seen"]), [float(v) for v in data["score"]]
