"""Monte-Carlo dropout inference: mean softmax, predictive entropy and mutual information.

The T dropout samples of an image are one batched forward pass: the image is repeated T
times along the batch axis (chunked to ``batch_limit`` inputs per pass to bound memory),
instead of the reference's T sequential passes. Only running sums are kept, so memory is
O(batch_limit) activations plus O(N K H W) outputs, whatever T is.

Everything runs on the model's device: the images cross to it once per call (uint8, pinned
on CUDA), the sums stay there, and only the (N, H, W, K) results come back. With
``autocast`` the network runs in bfloat16 / float16 while softmax and the sums stay float32;
on the CPU it runs in channels-last memory format unless ``channels_last`` is False.

Uncertainties are in nats: the predictive entropy H[mean_t p_t] (total uncertainty) and the
mutual information H[mean_t p_t] - mean_t H[p_t] (epistemic, >= 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from semial.model.device import (
    autocast_context,
    check_autocast,
    memory_format,
    model_device,
    reproducible,
)
from semial.model.erfnet import ERFNet, mc_dropout, network_inputs, seeded

__all__ = [
    "MCDropoutConfig",
    "Prediction",
    "Predictor",
    "entropy",
    "mutual_information",
    "predict",
]


@dataclass(frozen=True)
class MCDropoutConfig:
    """Settings of MC-dropout inference; ``build(model)`` gives a ``Predictor``."""

    num_samples: int = 8
    """Number T of dropout samples per image."""
    batch_limit: int = 16
    """Most network inputs per forward pass (the T x N samples are chunked to this)."""
    input_size: int | None = None
    """Side in px of the square the images are resized to (bilinear) before the network;
    outputs are resized back (bilinear). None: use the images as they are."""
    autocast: str | None = None
    """None: float32; "bfloat16" or "float16": the network's forward passes under
    ``torch.autocast`` to that precision (softmax and MC statistics stay float32)."""
    channels_last: bool = True
    """On the CPU, run the network in channels-last memory format (faster oneDNN kernels;
    float sums differ from the NCHW layout's, so it is part of the config)."""

    def __post_init__(self) -> None:
        check_autocast(self.autocast)
        if self.num_samples < 1 or self.batch_limit < 1:
            raise ValueError(
                f"num_samples and batch_limit must be >= 1, got {self.num_samples} and "
                f"{self.batch_limit}"
            )
        if self.input_size is not None and self.input_size < 1:
            raise ValueError(f"input_size must be None or >= 1 px, got {self.input_size}")

    def build(self, model: ERFNet) -> Predictor:
        """``model`` bound to these settings; it predicts on the model's device."""
        return Predictor(model, self)


@dataclass(frozen=True)
class Prediction:
    """MC-dropout outputs; arrays have a leading N axis when the input was a batch."""

    probs: np.ndarray
    """(N, H, W, K) float32 mean softmax over the T samples."""
    entropy: np.ndarray
    """(N, H, W) float32 predictive entropy of ``probs``, nats."""
    mutual_info: np.ndarray
    """(N, H, W) float32 mutual information (epistemic uncertainty), nats, >= 0."""

    @property
    def labels(self) -> np.ndarray:
        """(N, H, W) uint8 most probable class ids."""
        return self.probs.argmax(axis=-1).astype(np.uint8)

    def __getitem__(self, i: int) -> Prediction:
        """The prediction of image ``i`` of a batched prediction."""
        return Prediction(self.probs[i], self.entropy[i], self.mutual_info[i])


def entropy(probs: torch.Tensor, dim: int = 1) -> torch.Tensor:
    """Shannon entropy in nats along ``dim`` (0 log 0 = 0): (..., K, ...) -> (..., ...)."""
    return -torch.special.xlogy(probs, probs).sum(dim)


def mutual_information(samples: torch.Tensor) -> torch.Tensor:
    """samples (T, ..., K) per-sample probabilities -> (...) mutual information in nats:
    H[mean_t p_t] - mean_t H[p_t], clamped at 0 against rounding."""
    mean = samples.mean(0)
    return (entropy(mean, -1) - entropy(samples, -1).mean(0)).clamp_min(0)


def _resize(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    if tuple(x.shape[-2:]) == size:
        return x
    down = size[0] < x.shape[-2] or size[1] < x.shape[-1]
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=down)


def predict(
    model: ERFNet,
    images: np.ndarray,
    *,
    depth: np.ndarray | None = None,
    num_samples: int = MCDropoutConfig.num_samples,
    batch_limit: int = MCDropoutConfig.batch_limit,
    input_size: int | None = MCDropoutConfig.input_size,
    autocast: str | None = MCDropoutConfig.autocast,
    channels_last: bool = MCDropoutConfig.channels_last,
    seed: int = 0,
    device: str | torch.device | None = None,
) -> Prediction:
    """MC-dropout prediction of images.

    images (N, H, W, 3) or (H, W, 3) RGB, uint8 or float in [0, 1]; depth (N, H, W) or
    (H, W) float32 metres, required when the model takes 4 channels -> ``Prediction`` with
    probs (N, H, W, K) (no N axis for a single image). Runs on the model's device;
    ``device``, when given, must name that device. The same seed, T, batch_limit and device
    give identical outputs; the global torch random state is left untouched. Module modes
    are restored afterwards.
    """
    if num_samples < 1 or batch_limit < 1:
        raise ValueError(
            f"num_samples and batch_limit must be >= 1, got {num_samples}, {batch_limit}"
        )
    check_autocast(autocast)
    single = np.asarray(images).ndim == 3
    want = model.config.in_channels
    got = 3 if depth is None else 4
    if got != want:
        raise ValueError(
            f"the model takes {want} input channels but got {got}; "
            + ("pass depth=..." if want == 4 else "drop depth=... or use a 4-channel model")
        )
    dev = model_device(model)
    if device is not None:
        asked = torch.device(device)
        if asked.type != dev.type or asked.index not in (None, dev.index):
            raise ValueError(
                f"the model is on {dev} but device={device!r}; call model.to(...) first"
            )

    fmt = memory_format(model, channels_last)
    x = network_inputs(images, depth, dev)
    n, _, h0, w0 = x.shape
    if input_size is not None:
        x = _resize(x, (input_size, input_size))
    h, w = x.shape[-2:]
    k = model.num_classes
    sum_probs = torch.zeros(n, k, h, w, device=dev)
    sum_entropy = torch.zeros(n, h, w, device=dev)
    order = torch.arange(n, device=dev).repeat_interleave(num_samples)
    with mc_dropout(model), torch.inference_mode(), seeded(seed, dev), reproducible(dev):
        for start in range(0, order.numel(), batch_limit):
            idx = order[start : start + batch_limit]
            with autocast_context(dev, autocast):
                logits = model(x[idx].contiguous(memory_format=fmt))
            p = torch.softmax(logits.float(), dim=1)
            sum_probs.index_add_(0, idx, p)
            sum_entropy.index_add_(0, idx, entropy(p, 1))
        probs = sum_probs / num_samples
        total = entropy(probs, 1)
        mi = (total - sum_entropy / num_samples).clamp_min(0)
        if (h, w) != (h0, w0):
            probs = _resize(probs, (h0, w0))
            probs = probs / probs.sum(1, keepdim=True)
            total = _resize(total[:, None], (h0, w0))[:, 0]
            mi = _resize(mi[:, None], (h0, w0))[:, 0].clamp_min(0)
    out = Prediction(
        probs=probs.permute(0, 2, 3, 1).cpu().numpy().astype(np.float32, copy=False),
        entropy=total.cpu().numpy().astype(np.float32, copy=False),
        mutual_info=mi.cpu().numpy().astype(np.float32, copy=False),
    )
    return out[0] if single else out


class Predictor:
    """A model bound to MC-dropout settings: ``predictor(rgb, depth=None, seed=0)``; it
    predicts on the model's device (move the model, and the predictor follows)."""

    def __init__(self, model: ERFNet, config: MCDropoutConfig) -> None:
        self.model = model
        self.config = config

    def __call__(
        self, images: np.ndarray, depth: np.ndarray | None = None, seed: int = 0
    ) -> Prediction:
        return predict(
            self.model,
            images,
            depth=depth,
            num_samples=self.config.num_samples,
            batch_limit=self.config.batch_limit,
            input_size=self.config.input_size,
            autocast=self.config.autocast,
            channels_last=self.config.channels_last,
            seed=seed,
        )
