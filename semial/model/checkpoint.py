"""Checkpoints: a network's weights with its configuration, stored as plain data.

The file is ``torch.save`` of a dict of tensors, strings, numbers and lists only: the
state dict, the architecture config as a dict, class names, the preset name and free
training metadata. No config object is ever pickled, and loading uses
``torch.load(weights_only=True)``. Writes are atomic (temporary file, then rename). A
SHA-256 of the weights is stored beside them and checked on load: torch reads a file with
flipped bytes in its tensor data without complaint, so without it a bad disk or a damaged
copy would give other weights silently (files written before the checksum load unchecked).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from semial.model.device import resolve_device
from semial.model.erfnet import ERFNet, ERFNetConfig
from sim3d.errors import UserError
from sim3d.files import write_atomic

__all__ = [
    "Checkpoint",
    "CheckpointError",
    "load_checkpoint",
    "save_checkpoint",
    "weights_digest",
]

FORMAT = "semial.erfnet"
VERSION = 1


class CheckpointError(UserError, ValueError):
    """A checkpoint is unreadable or does not match what the run asks for."""


@dataclass
class Checkpoint:
    """A loaded checkpoint."""

    model: ERFNet
    """The network, weights loaded, in eval mode, on the requested device."""
    class_names: tuple[str, ...] = ()
    preset: str | None = None
    metadata: dict = field(default_factory=dict)

    @property
    def config(self) -> ERFNetConfig:
        return self.model.config


def _check_plain(value: object, where: str) -> None:
    if value is None or isinstance(value, bool | int | float | str):
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise CheckpointError(f"metadata key {where}.{k!r} must be a string")
            _check_plain(v, f"{where}.{k}")
        return
    raise CheckpointError(
        f"metadata {where} is a {type(value).__name__}; store plain data only (numbers, "
        "strings, lists, dicts), e.g. a config's to_dict()"
    )


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 (hex) of a state dict: each tensor's name, dtype, shape and bytes, by name."""
    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def save_checkpoint(
    path: str | os.PathLike,
    model: ERFNet,
    *,
    class_names: tuple[str, ...] | list[str] = (),
    preset: str | None = None,
    metadata: dict | None = None,
) -> Path:
    """Write ``model`` with its config to ``path`` (atomically); returns the path.

    class_names, when given, must have one name per output class; metadata must be plain
    data (e.g. ``TrainResult.to_dict()``)."""
    path = Path(path)
    names = [str(n) for n in class_names]
    if names and len(names) != model.num_classes:
        raise CheckpointError(
            f"{len(names)} class names given for a model with {model.num_classes} classes"
        )
    metadata = dict(metadata or {})
    _check_plain(metadata, "metadata")
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": model.config.to_dict(),
        "class_names": names,
        "preset": preset,
        "metadata": metadata,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    payload["sha256"] = weights_digest(payload["state_dict"])
    return write_atomic(path, lambda f: torch.save(payload, f))


def _mismatches(found: ERFNetConfig, expected: ERFNetConfig) -> list[str]:
    out = []
    if found.num_classes != expected.num_classes:
        out.append(
            f"checkpoint has {found.num_classes} classes, the run asks for {expected.num_classes}"
        )
    names = ("in_channels", "width", "dropout", "rgb_mean", "rgb_std", "depth_mean", "depth_std")
    for name in names:
        a, b = getattr(found, name), getattr(expected, name)
        same = math.isclose(a, b) if isinstance(a, float) else a == b
        if not same:
            out.append(f"checkpoint has {name} {a}, the run asks for {b}")
    return out


def load_checkpoint(
    path: str | os.PathLike,
    expected: ERFNetConfig | None = None,
    *,
    num_classes: int | None = None,
    device: str | torch.device = "cpu",
) -> Checkpoint:
    """Read a checkpoint written by ``save_checkpoint``.

    ``expected``: the architecture the run asks for; every differing field is reported in
    one ``CheckpointError``. ``num_classes``: check only the class count. To fine-tune on
    another class set, load without either and call ``model.replace_head(k)``.
    ``device``: where the model goes ("auto", "cpu", "cuda", "cuda:N"; checked first, so a
    missing GPU fails before the file is read).
    """
    dev = resolve_device(device)
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or foreign files
        raise CheckpointError(f"{path} is not a readable checkpoint: {err}") from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a semial ERFNet checkpoint (format {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {payload.get('version')}; this semial reads {VERSION}"
        )
    stored = payload.get("sha256")
    state = payload.get("state_dict")
    if stored is not None and (not isinstance(state, dict) or weights_digest(state) != stored):
        raise CheckpointError(
            f"{path} is damaged: its weights do not match the checksum saved with them (a "
            "truncated copy or a bad disk?); restore the file, or delete it if it is a cache "
            "entry (it is then built again)"
        )
    try:
        config = ERFNetConfig.from_dict(payload["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path} holds an invalid config: {err}") from err
    problems = []
    if expected is not None:
        problems += _mismatches(config, expected)
    if (
        num_classes is not None
        and config.num_classes != num_classes
        and (expected is None or expected.num_classes != num_classes)
    ):
        problems.append(
            f"checkpoint has {config.num_classes} classes, the run asks for {num_classes}"
        )
    if problems:
        raise CheckpointError(
            f"{path} does not match the run: "
            + "; ".join(problems)
            + ". Use a matching preset, or load without expectations and call "
            "model.replace_head(k) to fine-tune on another class set"
        )
    model = config.build(device="cpu")
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the stored config: {err}") from err
    model.eval()
    return Checkpoint(
        model=model.to(dev),
        class_names=tuple(payload.get("class_names", ())),
        preset=payload.get("preset"),
        metadata=dict(payload.get("metadata", {})),
    )
