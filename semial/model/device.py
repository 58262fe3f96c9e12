"""Where and in which precision the network runs: the one place devices are chosen.

``resolve_device("auto" | "cpu" | "cuda" | "cuda:N")`` turns what a user or config asks for
into a ``torch.device`` (or a ``DeviceError`` that says what is missing), before any work.
Everything downstream follows the model: ``ERFNetConfig.build(device=...)`` and
``load_checkpoint(device=...)`` place it; inference, training and evaluation run wherever
its parameters are, and move their data there in batches (``to_device``).

Reproducibility: the same seed gives the same results on the same device (``seeded`` forks
the device's own generator); results are not expected to agree bit for bit between the CPU
and CUDA (other kernels, other random streams). On CUDA, ``reproducible`` turns on
``torch.use_deterministic_algorithms(True, warn_only=True)`` for the duration of a call:
cuDNN then picks deterministic convolution and transposed-convolution algorithms (the
non-deterministic ones are the weight-gradient kernels that add with atomics), and any op
without a deterministic CUDA kernel warns instead of failing. What the network uses was
checked against torch's list: ``index_add_`` (MC sums) has a deterministic CUDA path;
cross entropy with ``reduction="none"`` and the max pools of the downsamplers are not on
the list of ops that alert; the bilinear resizes of inference never need a backward pass.
``scripts/device_check.sh`` reports which warnings a real GPU step raised and whether two
runs with one seed agreed bit for bit.

Precision: a run asks for ``auto``, ``float32`` or ``bfloat16`` (``resolve_precision``);
``auto`` is bfloat16 where the device computes it natively (a CPU with AVX-512 BF16 or
AMX-BF16, a GPU that supports it) and float32 elsewhere. bfloat16 means convolutions under
``torch.autocast`` (``autocast_context``) while losses, softmax and MC sums stay float32.
On the CPU the network runs in channels-last memory format (``memory_format``): oneDNN's
convolutions are faster on NHWC tensors in either precision.

Nothing here probes a device at import time.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator

import numpy as np
import torch
from torch import nn

from sim3d.errors import UserError

__all__ = [
    "AUTOCAST_DTYPES",
    "PRECISIONS",
    "autocast_of",
    "native_bfloat16",
    "memory_format",
    "resolve_precision",
    "DEVICE_CHOICES",
    "DeviceError",
    "autocast_context",
    "check_autocast",
    "device_info",
    "is_device_spec",
    "model_device",
    "reproducible",
    "resolve_device",
    "to_device",
]

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N (N = 0, 1, ...)"
"""What ``resolve_device`` accepts, for help texts and error messages."""

AUTOCAST_DTYPES: dict[str, torch.dtype] = {"bfloat16": torch.bfloat16, "float16": torch.float16}
"""Autocast precisions by name; None (the default everywhere) means plain float32."""

PRECISIONS = ("auto", "float32", "bfloat16")
"""What a run may ask for (``resolve_precision``)."""

_CUDA_RE = re.compile(r"cuda(?::(\d+))?")


class DeviceError(UserError, ValueError):
    """A device that does not exist here or a device string that is not understood."""


def is_device_spec(text: str) -> bool:
    """Whether ``text`` is a device string ``resolve_device`` understands (syntax only:
    nothing is probed, so configs can be checked on machines without the device)."""
    return text in ("auto", "cpu") or _CUDA_RE.fullmatch(text) is not None


def _no_cuda_reason() -> str | None:
    """Why CUDA cannot be used here, or None when at least one GPU is visible."""
    if not torch.backends.cuda.is_built():
        return (
            f"this torch ({torch.__version__}) is a CPU-only build; install the CUDA build of "
            f"torch {torch.__version__.split('+')[0]} (scripts/device_check.sh shows how) or "
            "use device 'cpu' or 'auto'"
        )
    if torch.cuda.device_count() == 0:
        return (
            f"this torch ({torch.__version__}, CUDA {torch.version.cuda}) sees no GPU: check "
            "nvidia-smi, the driver and CUDA_VISIBLE_DEVICES, or use device 'cpu' or 'auto'"
        )
    return None


def resolve_device(spec: str | torch.device = "auto") -> torch.device:
    """The torch device for ``spec``, checked to exist here.

    ``"auto"``: the current CUDA GPU when one is visible, else the CPU; ``"cpu"``;
    ``"cuda"``: the current GPU; ``"cuda:N"``: GPU N. CUDA devices come back with their
    index (``cuda:0``), so they compare equal to a parameter's ``.device``. A
    ``torch.device`` of type cpu or cuda is checked the same way. Raises ``DeviceError``
    naming what is missing (no CUDA build of torch, no GPU visible, index out of range) or
    what is allowed.
    """
    if isinstance(spec, torch.device):
        spec = str(spec)
    if not isinstance(spec, str):
        raise DeviceError(f"device must be a string ({DEVICE_CHOICES}), got {spec!r}")
    text = spec.strip().lower()
    if text == "cpu":
        return torch.device("cpu")
    if text == "auto":
        if _no_cuda_reason() is None:
            return torch.device("cuda", torch.cuda.current_device())
        return torch.device("cpu")
    match = _CUDA_RE.fullmatch(text)
    if match is None:
        raise DeviceError(f"unknown device {spec!r}; use {DEVICE_CHOICES}")
    reason = _no_cuda_reason()
    if reason is not None:
        raise DeviceError(f"device {spec!r} asks for CUDA, but {reason}")
    count = torch.cuda.device_count()
    index = torch.cuda.current_device() if match.group(1) is None else int(match.group(1))
    if index >= count:
        raise DeviceError(
            f"device {spec!r} asks for GPU {index}, but only {count} GPU(s) are visible "
            f"(cuda:0..cuda:{count - 1})"
        )
    return torch.device("cuda", index)


def model_device(model: nn.Module) -> torch.device:
    """The device of a model's parameters (where its inputs must go)."""
    try:
        return next(model.parameters()).device
    except StopIteration:
        raise ValueError(f"{type(model).__name__} has no parameters, so no device") from None


def to_device(array: np.ndarray, device: torch.device) -> torch.Tensor:
    """A host array as a tensor on ``device``, in one copy and with its dtype kept.

    On CUDA the array is first copied into pinned (page-locked) host memory, which makes
    the transfer faster and lets it run asynchronously (``non_blocking``); torch's caching
    host allocator reuses those buffers from batch to batch. Elsewhere no pinning (it needs
    CUDA and would only add a copy)."""
    t = torch.from_numpy(np.ascontiguousarray(array))
    if device.type == "cuda":
        return t.pin_memory().to(device, non_blocking=True)
    return t.to(device)


def check_autocast(name: str | None) -> None:
    """Raise ``ValueError`` unless ``name`` is None or a key of ``AUTOCAST_DTYPES``."""
    if name is not None and name not in AUTOCAST_DTYPES:
        raise ValueError(
            f"autocast must be None (float32) or one of {sorted(AUTOCAST_DTYPES)}, got {name!r}"
        )


def autocast_context(device: torch.device, name: str | None) -> contextlib.AbstractContextManager:
    """``torch.autocast`` to precision ``name`` on ``device``; a no-op for None.

    Convolutions then run in bfloat16 / float16 while losses and softmax stay float32
    (callers cast logits with ``.float()``). float16 training needs gradient scaling,
    which ``train`` adds; bfloat16 does not."""
    check_autocast(name)
    if name is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=AUTOCAST_DTYPES[name])


@contextlib.contextmanager
def reproducible(device: torch.device) -> Iterator[None]:
    """Within the block, on CUDA: deterministic algorithms where torch has them (warnings,
    not errors, for ops without one) and no cuDNN autotuning; the previous settings are
    restored afterwards. On other devices nothing changes (the CPU kernels semial uses are
    deterministic already).

    ``CUBLAS_WORKSPACE_CONFIG`` is set to ``:4096:8`` unless already set, as cuBLAS needs
    for deterministic results; it only takes effect if cuBLAS was not initialised yet in
    the process (ERFNet itself makes no cuBLAS calls)."""
    if device.type != "cuda":
        yield
        return
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    was_on = torch.are_deterministic_algorithms_enabled()
    was_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    was_benchmark = torch.backends.cudnn.benchmark
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.benchmark = False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(was_on, warn_only=was_warn)
        torch.backends.cudnn.benchmark = was_benchmark


def device_info(device: torch.device) -> dict:
    """Plain data about ``device`` and this torch, for run folders and reports: device,
    name, torch version, CUDA version ("" for a CPU build), CPU thread count."""
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    return {
        "device": str(device),
        "name": name,
        "torch": torch.__version__,
        "cuda": torch.version.cuda or "",
        "threads": torch.get_num_threads(),
    }


def _cpu_flags() -> set[str]:
    """This CPU's feature flags (Linux ``/proc/cpuinfo``; empty where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 in hardware: a CPU with AVX-512 BF16 or AMX-BF16
    instructions (elsewhere torch emulates it, slower than float32), a CUDA GPU that
    supports it."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return bool(_cpu_flags() & {"avx512_bf16", "amx_bf16"})


def resolve_precision(precision: str, device: torch.device) -> str:
    """``float32`` or ``bfloat16`` for ``precision`` (one of ``PRECISIONS``) on ``device``:
    ``auto`` is bfloat16 where ``native_bfloat16``, else float32."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bfloat16" if native_bfloat16(device) else "float32"
    return precision


def autocast_of(precision: str) -> str | None:
    """The ``autocast`` setting of a resolved precision (None for float32)."""
    if precision not in ("float32", "bfloat16"):
        raise ValueError(f"resolve the precision first (float32 or bfloat16), got {precision!r}")
    return None if precision == "float32" else precision


def memory_format(model: nn.Module, channels_last: bool) -> torch.memory_format:
    """The memory format the network's inputs should have, after putting ``model`` in it:
    channels-last when asked for and the model is on the CPU (oneDNN's NHWC convolutions),
    else the contiguous NCHW layout. On the CPU the model's 4-D weights are put in that
    format either way, so results depend on the setting only, not on what ran before; a
    model already in it costs nothing, and its parameter objects are kept (an optimizer
    holding them is unaffected). On CUDA the model is left as it is."""
    if model_device(model).type != "cpu":
        return torch.contiguous_format
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model.to(memory_format=fmt)
    return fmt
