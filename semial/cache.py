"""What semial keeps in its cache folder (:func:`sim3d.recipes.cache_dir`: ``$SEMIAL_CACHE``,
else ``~/.cache/semial``), listed with the size and what each entry is, and cleared on
request (``semial cache``, ``semial cache --clear``).

Two kinds of entry, both made again on first use when they are gone:

- ``scenes/<recipe>-<hash>/``: a scene built from a recipe (:func:`sim3d.recipes.resolve_scene`),
  read from its ``scene.toml``: recipe, size, ground sampling, style;
- ``models/pretrained-<preset>-<hash>.pt``: a pre-trained model
  (:func:`semial.pretrain.pretrained_checkpoint`), read from the settings saved in it:
  model preset, source scene, mission camera, crop size, precision, threads and device.

Nothing else in the cache folder is an entry: other files and folders (a script's own, say)
are never listed or removed, and neither are the empty ``.lock`` files beside entries, on
which a process building that entry may be waiting (removing one could let two processes
build one entry at once).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sim3d.recipes import cache_dir

__all__ = ["CacheEntry", "cache_entries", "clear_cache"]

MODEL_GLOB = "pretrained-*.pt"
"""The names of pre-trained models in ``models/`` (as
:func:`semial.pretrain.pretrained_checkpoint` names them)."""


@dataclass(frozen=True)
class CacheEntry:
    """One entry of the cache."""

    path: Path
    kind: Literal["scene", "model"]
    size_bytes: int
    """Bytes on disk (a scene folder: all its files)."""
    about: str
    """What it is, in one line (``damaged: ...`` where it cannot be read)."""


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _scene_about(folder: Path) -> str:
    """``recipe: H x W px at gsd m/px (width x height m), style`` from a scene.toml."""
    try:
        info = tomllib.loads((folder / "scene.toml").read_text())
        h, w = (int(v) for v in info["shape"])
        gsd = float(info["gsd"])
        meta = info.get("meta", {})
    except (OSError, ValueError, KeyError, TypeError, tomllib.TOMLDecodeError) as err:
        return f"damaged: {folder / 'scene.toml'} does not read ({err})"
    recipe = meta.get("recipe", info.get("name", folder.name))
    about = f"recipe {recipe}: {w} x {h} px at {gsd:g} m/px ({w * gsd:.0f} x {h * gsd:.0f} m)"
    if "style" in meta:
        about += f", {meta['style']} style"
    return about


def _model_about(path: Path) -> str:
    """The settings a pre-trained model was made with, from its metadata."""
    from semial.model import CheckpointError, load_checkpoint

    try:
        metadata = load_checkpoint(path).metadata
    except CheckpointError as err:
        return f"damaged: {err}"
    s, report = metadata.get("settings", {}), metadata.get("pretrain", {})
    precision = s.get("training", {}).get("autocast") or "float32"
    about = (
        f"{s.get('model', '?')} model pre-trained on {report.get('scene', '?')}: "
        f"{s.get('image_size', '?')} px camera, {s.get('crop_size', '?')} px crops, "
        f"{s.get('fov_deg', '?')} deg, {precision}, {s.get('threads', '?')} threads on "
        f"{s.get('device', '?')}"
    )
    if isinstance(report.get("best_val_miou"), float):
        about += f", val mIoU {report['best_val_miou']:.3f}"
    return about


def cache_entries(root: str | os.PathLike | None = None) -> list[CacheEntry]:
    """The entries of the cache folder ``root`` (default :func:`sim3d.recipes.cache_dir`):
    scenes, then models, each by name; nothing else there is listed."""
    root = Path(root) if root is not None else cache_dir()
    entries = []
    scenes = root / "scenes"
    for folder in sorted(scenes.iterdir()) if scenes.is_dir() else []:
        if folder.is_dir() and (folder / "scene.toml").is_file():
            entries.append(CacheEntry(folder, "scene", _size(folder), _scene_about(folder)))
    for path in sorted((root / "models").glob(MODEL_GLOB)):
        if path.is_file():
            entries.append(CacheEntry(path, "model", _size(path), _model_about(path)))
    return entries


def clear_cache(entries: list[CacheEntry]) -> tuple[list[CacheEntry], list[CacheEntry]]:
    """Remove ``entries`` (from :func:`cache_entries`); returns (removed, skipped). An entry
    that another process is building right now (its ``.lock`` held) is skipped, not waited
    for. A campaign that is running reads its pre-trained model from the cache at every
    re-training: clear the models only while none runs."""
    removed, skipped = [], []
    for entry in entries:
        lock = entry.path.with_name(entry.path.name + ".lock")
        with open(lock, "a") as f:  # the lock sim3d.files.locked takes to build the entry
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                skipped.append(entry)
                continue
            try:
                if entry.path.is_dir():
                    shutil.rmtree(entry.path)
                else:
                    entry.path.unlink(missing_ok=True)
                removed.append(entry)
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)
    return removed, skipped
