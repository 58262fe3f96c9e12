"""Hand-made test scenes for the mapping tests: flat ground with box buildings."""

from __future__ import annotations

import numpy as np

from sim3d.classes import IGNORE
from sim3d.scene import Scene

GSD = 0.15
SIZE_PX = 480  # 72 m x 72 m
K = 6


def box_scene() -> Scene:
    """Ground (impervious, a low-vegetation patch) with buildings, a tree block and a car."""
    n = SIZE_PX
    dsm = np.zeros((n, n), np.float32)
    labels = np.zeros((n, n), np.uint8)
    labels[300:420, 40:200] = 2
    # (row0, row1, col0, col1, height, label); rows grow southwards.
    boxes = [
        (60, 140, 60, 150, 10.0, 1),
        (200, 260, 250, 330, 15.0, 1),
        (320, 400, 300, 420, 6.0, 1),
        (80, 130, 330, 380, 4.0, 3),
        (350, 362, 100, 127, 1.5, 4),
    ]
    for r0, r1, c0, c1, h, lab in boxes:
        dsm[r0:r1, c0:c1] = h
        labels[r0:r1, c0:c1] = lab
    rgb = np.zeros((n, n, 3), np.uint8)
    return Scene(rgb=rgb, dsm=dsm, labels=labels, gsd=GSD, name="boxes")


def one_hot(labels: np.ndarray, k: int = K) -> np.ndarray:
    """labels (H, W) uint8 -> probabilities (H, W, k) float32; ignore pixels get uniform."""
    probs = np.zeros((*labels.shape, k), np.float32)
    valid = labels != IGNORE
    probs[valid, labels[valid]] = 1.0
    probs[~valid] = 1.0 / k
    return probs
