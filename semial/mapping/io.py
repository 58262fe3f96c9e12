"""Saving and loading voxel maps, and top-down PNG pictures of their layers.

A map file is one ``.npz`` (no pickles): the layers of :meth:`VoxelMap.state`, the bounds,
the number of classes, a format version and the config as TOML text. Pictures are
north-up like the scene rasters (row 0 is the northern edge, column 0 the western edge)
and show each column's top observed voxel; unobserved columns are black.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from semial.mapping.voxel_map import MapError, VoxelMap, VoxelMapConfig
from sim3d.classes import POTSDAM, ClassTable
from sim3d.files import write_atomic
from sim3d.images import write_png

__all__ = ["FORMAT_VERSION", "export_pngs", "load_map", "save_map", "topdown_layers"]

FORMAT_VERSION = 1
_LAYERS = ("keys", "log_probs", "uncertainty", "hits", "train_counts")
_OPTIONAL = ("human_class",)
"""Layers a map file holds only when they hold something (fixed human classes)."""


def save_map(vmap: VoxelMap, path: str | os.PathLike) -> Path:
    """Write ``vmap`` to ``path`` (.npz appended if missing), atomically."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    lo, _ = vmap.bounds
    arrays = vmap.state()
    arrays["bounds_min"] = lo
    arrays["bounds_max"] = vmap.requested_max
    arrays["num_classes"] = np.array(vmap.num_classes)
    arrays["format_version"] = np.array(FORMAT_VERSION)
    arrays["config_toml"] = np.array(tomli_w.dumps(vmap.config.to_dict()))
    return write_atomic(path, lambda f: np.savez(f, **arrays))


def load_map(path: str | os.PathLike) -> VoxelMap:
    """Read a map written by :func:`save_map`."""
    path = Path(path)
    if not path.is_file():
        raise MapError(f"no map file at {path}; write one with semial.mapping.save_map(vmap, path)")
    try:
        return _load_map(path)
    except Exception as err:  # zipfile, zlib and numpy's header parser raise many types
        if isinstance(err, MapError):
            raise
        raise MapError(f"map file {path} is damaged ({err}); re-create it") from None


def _load_map(path: Path) -> VoxelMap:
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in (*_LAYERS, "bounds_min", "config_toml") if k not in data]
        if missing:
            raise MapError(f"{path} is not a voxel map file (lacks {', '.join(missing)})")
        version = int(data["format_version"])
        if version != FORMAT_VERSION:
            raise MapError(
                f"{path} has map format {version}, this semial reads {FORMAT_VERSION}; "
                "re-create the map or load it with a matching semial version"
            )
        config = VoxelMapConfig(**tomllib.loads(str(data["config_toml"])))
        state = {k: data[k] for k in (*_LAYERS, *_OPTIONAL) if k in data}
        return VoxelMap.from_state(
            config, data["bounds_min"], data["bounds_max"], int(data["num_classes"]), state
        )


def topdown_layers(vmap: VoxelMap) -> dict[str, np.ndarray]:
    """Per column (nx, ny), of the top observed voxel: labels uint8 (255 unobserved),
    uncertainty float32 (NaN), hits float32 and train_counts float32 (0 unobserved)."""
    top = vmap.top_ids()
    known = top >= 0
    ids = top[known]
    labels = np.full(top.shape, 255, np.uint8)
    labels[known] = np.argmax(vmap.probs_of(ids), axis=1)
    unc = np.full(top.shape, np.nan, np.float32)
    unc[known] = vmap.uncertainty_of(ids)
    hits = np.zeros(top.shape, np.float32)
    hits[known] = vmap.hits_of(ids)
    train = np.zeros(top.shape, np.float32)
    train[known] = vmap.train_count_of(ids)
    return {"labels": labels, "uncertainty": unc, "hits": hits, "train_counts": train}


def _north_up(grid: np.ndarray) -> np.ndarray:
    """(nx, ny, ...) x east / y north -> (ny, nx, ...) image rows north to south."""
    return np.ascontiguousarray(np.swapaxes(grid, 0, 1)[::-1])


def _heat(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """values (H, W) >= 0 -> RGB (H, W, 3) uint8 (colour map scaled to the maximum)."""
    top = float(np.max(values[known])) if np.any(known) else 0.0
    scaled = np.zeros(values.shape, np.uint8)
    if top > 0:
        scaled[known] = np.clip(values[known] / top * 255, 0, 255).astype(np.uint8)
    img = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    img[~known] = 0
    return img


def export_pngs(
    vmap: VoxelMap, folder: str | os.PathLike, classes: ClassTable | None = None
) -> list[Path]:
    """Write belief.png (class colours), uncertainty.png, hits.png and train_counts.png
    (log scale) into ``folder``; returns the paths. ``classes`` gives the colours (default
    Potsdam's for 6 classes, else a generated palette)."""
    if classes is None:
        classes = POTSDAM if vmap.num_classes == POTSDAM.num_classes else _palette(vmap.num_classes)
    if classes.num_classes != vmap.num_classes:
        raise MapError(
            f"class table has {classes.num_classes} classes but the map {vmap.num_classes}; "
            "pass the table the map was fused with"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    layers = {k: _north_up(v) for k, v in topdown_layers(vmap).items()}
    known = layers["labels"] != 255
    images = {
        "belief.png": classes.colourise(layers["labels"]),
        "uncertainty.png": _heat(np.nan_to_num(layers["uncertainty"]), known),
        "hits.png": _heat(np.log1p(layers["hits"]), known),
        "train_counts.png": _heat(np.log1p(layers["train_counts"]), known),
    }
    paths = []
    for name, img in images.items():
        paths.append(write_png(folder / name, img))
    return paths


def _palette(k: int) -> ClassTable:
    hues = (np.arange(k) * 180 // k).astype(np.uint8)
    hsv = np.stack([hues, np.full(k, 200, np.uint8), np.full(k, 255, np.uint8)], -1)
    rgb = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]
    return ClassTable(tuple(f"class_{i}" for i in range(k)), tuple(map(tuple, rgb.tolist())))
