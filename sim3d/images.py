"""Writing frames as pictures: RGB, a depth preview and class-coloured labels."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from sim3d.classes import ClassTable
from sim3d.render import Frame

__all__ = ["depth_preview", "save_frame", "write_png"]


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 RGB or (H, W) grey image as PNG, creating folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
    return path


def depth_preview(depth: np.ndarray) -> np.ndarray:
    """depth (H, W) metres, NaN invalid -> (H, W, 3) uint8 colour map (near bright), invalid
    black."""
    valid = np.isfinite(depth)
    out = np.zeros((*depth.shape, 3), np.uint8)
    if not valid.any():
        return out
    lo, hi = np.percentile(depth[valid], [1, 99])
    scaled = np.clip((hi - np.nan_to_num(depth, nan=hi)) / max(hi - lo, 1e-6), 0, 1)
    coloured = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    out[valid] = cv2.cvtColor(coloured, cv2.COLOR_BGR2RGB)[valid]
    return out


def save_frame(frame: Frame, folder: str | os.PathLike, classes: ClassTable) -> Path:
    """Write rgb.png, depth.npy, depth.png (preview), labels.png (class colours) and
    pose.txt (T_world_cam) into ``folder``."""
    folder = Path(folder)
    write_png(folder / "rgb.png", frame.rgb)
    np.save(folder / "depth.npy", frame.depth)
    write_png(folder / "depth.png", depth_preview(frame.depth))
    write_png(folder / "labels.png", classes.colourise(frame.labels))
    np.savetxt(folder / "pose.txt", frame.pose, fmt="%.6f")
    return folder
