"""A re-training's progress on disk, so that a training cut off (a killed process, the end
of a session) goes on where it stopped instead of starting over.

``train(..., progress_file=PATH)`` writes the loop's whole state at the end of an epoch
(the weights, the optimizer and schedule, every random generator, early stopping, the best
weights so far, the history) and a later call finds it there. The file names the training
it belongs to by a fingerprint of what decides the result (the config, the starting
weights, the training and validation images, the device and thread count), so a file of
another training is never resumed from; the resumed call returns the weights the
uninterrupted one would have, byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from sim3d.files import write_atomic

__all__ = ["fingerprint", "load_progress", "save_progress"]

FORMAT = 1
"""Version of the file's layout; a file of another version is not resumed from."""


def _update_array(h: hashlib._Hash, array: np.ndarray | None) -> None:
    if array is None:
        h.update(b"none")
        return
    array = np.ascontiguousarray(array)
    h.update(f"{array.dtype.str}{array.shape}".encode())
    h.update(memoryview(array).cast("B"))


def fingerprint(model: torch.nn.Module, train_set, val_set, config_dict: dict) -> str:
    """sha256 hex of what decides a training's result: ``config_dict`` (the TrainConfig),
    the model's current weights and buffers, every image of ``train_set`` and ``val_set``
    (LabelledSets or None; rgb, depth, labels, label sources), the device type and torch's
    thread count (other kernels sum in another order)."""
    h = hashlib.sha256()
    h.update(json.dumps(config_dict, sort_keys=True).encode())
    device = next(model.parameters()).device
    h.update(f"{FORMAT} {device.type} {torch.get_num_threads()}".encode())
    for name, tensor in model.state_dict().items():
        h.update(name.encode())
        _update_array(h, tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy())
    for data in (train_set, val_set):
        h.update(b"set")
        for sample in data or ():
            for array in (sample.rgb, sample.depth, sample.labels, sample.source):
                _update_array(h, array)
    return h.hexdigest()


def save_progress(path: Path, state: dict) -> None:
    """Write ``state`` (tensors, numbers, strings, lists and dicts of them) to ``path``
    atomically: a cut-off write leaves the previous file."""
    write_atomic(path, lambda f: torch.save({"format": FORMAT, **state}, f))


def load_progress(path: Path, key: str, device: torch.device) -> dict | None:
    """The state saved at ``path`` if it is there, readable and of the training
    ``key`` (its ``fingerprint``), on ``device``; None otherwise (a damaged or foreign
    file is reported as a warning and left to be replaced)."""
    if not path.exists():
        return None
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # a damaged file costs the progress, nothing else
        warnings.warn(f"{path}: unreadable ({err}); training starts over", stacklevel=3)
        return None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        warnings.warn(f"{path}: not a training-progress file; training starts over", stacklevel=3)
        return None
    if state.get("fingerprint") != key:
        return None  # another training's (other data, config or start): start afresh
    return state
