"""Collected frames on disk: every image a mission captured, with what the simulated
annotator needs (its ground truth) and what the mission saw (the prediction).

Layout: ``frames/mission_XX/NNNN.npz`` holding rgb (H, W, 3) uint8, depth (H, W) float32
metres (NaN invalid), labels (H, W) uint8 ground truth (255 ignore), pred (H, W) uint8 the
model's argmax during the flight, pose (4, 4), kind ("waypoint" or "stream"). Each file is
written to a temporary name and renamed (``sim3d.files.write_atomic``), so a killed run
never leaves half a frame.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim3d.errors import UserError
from sim3d.files import drop_temporaries, write_atomic

__all__ = ["FrameStore", "FrameStoreError", "StoredFrame"]

KINDS = ("waypoint", "stream")


class FrameStoreError(UserError, ValueError):
    """A stored frame is missing or damaged."""


@dataclass(frozen=True, eq=False)
class StoredFrame:
    """One collected image; ``key`` is "mission_XX/NNNN"."""

    key: str
    mission: int
    kind: str
    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    pred: np.ndarray
    pose: np.ndarray


class FrameStore:
    """The frames of a run folder, by mission."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def mission_dir(self, mission: int) -> Path:
        return self.root / f"mission_{mission:02d}"

    def add(
        self,
        mission: int,
        kind: str,
        rgb: np.ndarray,
        depth: np.ndarray,
        labels: np.ndarray,
        pred: np.ndarray,
        pose: np.ndarray,
    ) -> str:
        if kind not in KINDS:
            raise ValueError(f"frame kind must be one of {KINDS}, got {kind!r}")
        folder = self.mission_dir(mission)
        folder.mkdir(parents=True, exist_ok=True)
        index = len(list(folder.glob("[0-9]*.npz")))
        path = folder / f"{index:04d}.npz"
        arrays = dict(rgb=rgb, depth=depth, labels=labels, pred=pred, pose=pose)
        write_atomic(path, lambda f: np.savez_compressed(f, kind=np.array(kind), **arrays))
        return f"{folder.name}/{path.stem}"

    def keys(self, mission: int | None = None, kind: str | None = None) -> list[str]:
        """Keys of the stored frames in capture order, of one mission or of all."""
        folders = (
            [self.mission_dir(mission)]
            if mission is not None
            else sorted(p for p in self.root.glob("mission_*") if p.is_dir())
        )
        keys = [f"{d.name}/{p.stem}" for d in folders for p in sorted(d.glob("[0-9]*.npz"))]
        if kind is not None:
            keys = [k for k in keys if self.load(k).kind == kind]
        return keys

    def load(self, key: str) -> StoredFrame:
        path = self.root / f"{key}.npz"
        if not path.is_file():
            raise FrameStoreError(f"no stored frame {key} in {self.root}")
        try:
            with np.load(path, allow_pickle=False) as data:
                return StoredFrame(
                    key=key,
                    mission=int(key.split("/")[0].split("_")[1]),
                    kind=str(data["kind"]),
                    rgb=data["rgb"],
                    depth=data["depth"],
                    labels=data["labels"],
                    pred=data["pred"],
                    pose=data["pose"],
                )
        except Exception as err:  # zipfile, zlib and numpy's header parser raise many types
            raise FrameStoreError(
                f"stored frame {path} is damaged ({err}); start the run over with --force"
            ) from None

    def drop_missions_from(self, mission: int) -> None:
        """Remove the frames of ``mission`` and later (an unfinished mission on resume)."""
        for d in self.root.glob("mission_*"):
            if d.is_dir() and int(d.name.split("_")[1]) >= mission:
                shutil.rmtree(d)
            elif d.is_dir():
                drop_temporaries(d)  # left by a write that was cut off
