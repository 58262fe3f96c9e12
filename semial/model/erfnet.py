"""Bayesian ERFNet: ERFNet (Romera et al., 2018) with dropout in its residual blocks.

The encoder stacks downsampler blocks (a strided 3x3 convolution concatenated with a max
pool) and non-bottleneck-1d blocks (factorised 3x1 / 1x3 convolutions, the second pair
dilated); the decoder uses transposed-convolution upsamplers. By default the 8 dilated
encoder blocks at 1/8 resolution (of 17 non-bottleneck-1d blocks) end in ``Dropout2d(p)``
on their residual branch (``dropout_everywhere``: all 17), so that keeping only the dropout
layers in train mode at test time gives Monte-Carlo dropout samples (see
``semial.model.inference``).

Input normalisation is part of the network: ``forward`` takes raw inputs (RGB in [0, 1],
depth in metres, see ``network_inputs``) and subtracts the config's mean / divides by its std,
so that training and inference can never disagree about it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from semial.model.device import resolve_device, to_device

__all__ = [
    "ERFNet",
    "ERFNetConfig",
    "mc_dropout",
    "network_inputs",
    "seeded",
]


@dataclass(frozen=True)
class ERFNetConfig:
    """Architecture of a Bayesian ERFNet; ``build()`` makes the network."""

    num_classes: int = 6
    """Number of semantic classes K (the output channels)."""
    in_channels: int = 3
    """3 for RGB, 4 for RGB + depth."""
    width: float = 1.0
    """Channel multiplier: 1.0 gives the paper's 16 / 64 / 128 channels, 0.5 halves them."""
    dropout: float = 0.5
    """Dropout2d probability p (MC dropout at test time)."""
    dropout_everywhere: bool = False
    """False: dropout in the 8 dilated encoder blocks at 1/8 resolution, the network's
    centre (as Bayesian SegNet places it); True: in all 17 non-bottleneck-1d blocks. With
    p = 0.5 everywhere the network barely learns in a few hundred steps (measured: it could
    not fit 8 images in 100 steps), so the default keeps the shallow layers deterministic."""
    rgb_mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    """Per-channel mean subtracted from RGB in [0, 1]."""
    rgb_std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    """Per-channel std dividing RGB in [0, 1]."""
    depth_mean: float = 30.0
    """Mean subtracted from depth in metres (in_channels = 4 only); ~ the flight altitude."""
    depth_std: float = 10.0
    """Std dividing depth in metres (in_channels = 4 only)."""

    def __post_init__(self) -> None:
        if self.num_classes < 1:
            raise ValueError(f"num_classes must be >= 1, got {self.num_classes}")
        if self.in_channels not in (3, 4):
            raise ValueError(
                f"in_channels must be 3 (RGB) or 4 (RGB + depth), got {self.in_channels}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.channels[0] <= self.in_channels:
            raise ValueError(
                f"width {self.width} gives {self.channels[0]} channels in the first block, "
                f"which must exceed in_channels = {self.in_channels}; use a larger width"
            )

    @property
    def channels(self) -> tuple[int, int, int]:
        """Channels of the three encoder stages: round(width * (16, 64, 128))."""
        return tuple(max(1, round(self.width * c)) for c in (16, 64, 128))  # type: ignore[return-value]

    def to_dict(self) -> dict:
        """Plain data (lists, numbers) for checkpoints and TOML."""
        data = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict) -> ERFNetConfig:
        """Inverse of ``to_dict``; unknown keys are an error (they mean another version)."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"unknown ERFNetConfig fields {sorted(unknown)}; known: {sorted(known)}"
            )
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def build(self, seed: int = 0, device: str | torch.device = "cpu") -> ERFNet:
        """A freshly initialised network on ``device`` (see ``resolve_device``: "auto",
        "cpu", "cuda", "cuda:N"); the same seed gives the same weights on every device (they
        are drawn on the CPU, then moved)."""
        dev = resolve_device(device)
        with seeded(seed):
            model = ERFNet(self)
        return model.to(dev)


class _Downsampler(nn.Module):
    """(N, C_in, H, W) -> (N, C_out, H/2, W/2): strided conv (C_out - C_in) ++ max pool."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out - c_in, 3, stride=2, padding=1, bias=True)
        self.pool = nn.MaxPool2d(2, stride=2)
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(torch.cat([self.conv(x), self.pool(x)], dim=1)))


class _NonBottleneck1d(nn.Module):
    """Residual block of factorised 3x1 / 1x3 convolutions, the second pair dilated."""

    def __init__(self, c: int, dropout: float, dilation: int) -> None:
        super().__init__()
        d = dilation
        self.conv3x1_1 = nn.Conv2d(c, c, (3, 1), padding=(1, 0))
        self.conv1x3_1 = nn.Conv2d(c, c, (1, 3), padding=(0, 1))
        self.bn1 = nn.BatchNorm2d(c, eps=1e-3)
        self.conv3x1_2 = nn.Conv2d(c, c, (3, 1), padding=(d, 0), dilation=(d, 1))
        self.conv1x3_2 = nn.Conv2d(c, c, (1, 3), padding=(0, d), dilation=(1, d))
        self.bn2 = nn.BatchNorm2d(c, eps=1e-3)
        self.dropout = nn.Dropout2d(dropout) if dropout > 0 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.conv3x1_1(x))
        y = F.relu(self.bn1(self.conv1x3_1(y)))
        y = F.relu(self.conv3x1_2(y))
        y = self.dropout(self.bn2(self.conv1x3_2(y)))
        return F.relu(y + x)


class _Upsampler(nn.Module):
    """(N, C_in, H, W) -> (N, C_out, 2H, 2W) by a 3x3 transposed convolution."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.ConvTranspose2d(c_in, c_out, 3, stride=2, padding=1, output_padding=1)
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


class ERFNet(nn.Module):
    """Bayesian ERFNet; build it with ``ERFNetConfig(...).build()``.

    ``forward``: x (N, C, H, W) float raw inputs (RGB in [0, 1], depth in metres) ->
    logits (N, K, H, W). Any H, W work: inputs are reflect-padded to a multiple of 8 and the
    logits cropped back.
    """

    def __init__(self, config: ERFNetConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3 = config.channels
        p = config.dropout
        enc: list[nn.Module] = [_Downsampler(config.in_channels, c1), _Downsampler(c1, c2)]
        p_shallow = p if config.dropout_everywhere else 0.0
        enc += [_NonBottleneck1d(c2, p_shallow, 1) for _ in range(5)]
        enc.append(_Downsampler(c2, c3))
        for _ in range(2):
            enc += [_NonBottleneck1d(c3, p, d) for d in (2, 4, 8, 16)]
        self.encoder = nn.Sequential(*enc)
        self.decoder = nn.Sequential(
            _Upsampler(c3, c2),
            _NonBottleneck1d(c2, p_shallow, 1),
            _NonBottleneck1d(c2, p_shallow, 1),
            _Upsampler(c2, c1),
            _NonBottleneck1d(c1, p_shallow, 1),
            _NonBottleneck1d(c1, p_shallow, 1),
        )
        self.head = nn.ConvTranspose2d(c1, config.num_classes, 2, stride=2)
        mean = list(config.rgb_mean) + ([config.depth_mean] if config.in_channels == 4 else [])
        std = list(config.rgb_std) + ([config.depth_std] if config.in_channels == 4 else [])
        # Derived from the config, so not part of the state dict.
        self.register_buffer("mean", torch.tensor(mean).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, -1, 1, 1), persistent=False)

    @property
    def num_classes(self) -> int:
        return self.config.num_classes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.config.in_channels:
            raise ValueError(
                f"ERFNet expects (N, {self.config.in_channels}, H, W) inputs, got "
                f"{tuple(x.shape)}; build inputs with network_inputs(...)"
            )
        h, w = x.shape[-2:]
        x = (x - self.mean) / self.std
        ph, pw = (-h) % 8, (-w) % 8
        if ph or pw:
            mode = "reflect" if h > ph and w > pw else "replicate"
            x = F.pad(x, (0, pw, 0, ph), mode=mode)
        logits = self.head(self.decoder(self.encoder(x)))
        return logits[..., :h, :w]

    def replace_head(self, num_classes: int, seed: int = 0) -> None:
        """Swap the output layer for a fresh one with ``num_classes`` outputs (seeded init),
        keeping encoder and decoder weights; ``config.num_classes`` follows."""
        c1 = self.config.channels[0]
        ref = self.head.weight
        with seeded(seed):
            head = nn.ConvTranspose2d(c1, num_classes, 2, stride=2)
        self.head = head.to(device=ref.device, dtype=ref.dtype)
        self.config = replace(self.config, num_classes=num_classes)


@contextlib.contextmanager
def seeded(seed: int, device: str | torch.device = "cpu") -> Iterator[None]:
    """Within the block, torch's random generator of ``device`` starts from ``seed``; the
    generator state from before is restored afterwards, so global random state is never
    changed. Dropout masks and weight initialisation drawn inside are reproducible."""
    dev = torch.device(device)
    if dev.type == "cuda":
        index = dev.index if dev.index is not None else torch.cuda.current_device()
        with torch.random.fork_rng(devices=[index]):
            torch.cuda.default_generators[index].manual_seed(seed)
            torch.default_generator.manual_seed(seed)
            yield
    else:
        with torch.random.fork_rng(devices=[]):
            torch.default_generator.manual_seed(seed)
            yield


@contextlib.contextmanager
def mc_dropout(model: nn.Module) -> Iterator[nn.Module]:
    """Within the block: the model in eval mode (batch norm uses running statistics) except
    its dropout layers, which sample masks; every module's mode is restored afterwards."""
    modes = {m: m.training for m in model.modules()}
    model.eval()
    for m in model.modules():
        if isinstance(m, nn.modules.dropout._DropoutNd):
            m.train()
    try:
        yield model
    finally:
        for m, mode in modes.items():
            m.train(mode)


def network_inputs(
    rgb: np.ndarray,
    depth: np.ndarray | None = None,
    device: torch.device | str = "cpu",
    memory_format: torch.memory_format = torch.contiguous_format,
) -> torch.Tensor:
    """Network inputs from images, on ``device``.

    rgb (N, H, W, 3) or (H, W, 3), uint8 (scaled by 1/255) or float in [0, 1]; depth
    (N, H, W) or (H, W) float metres, optional -> (N, C, H, W) float32 raw inputs with
    C = 3 or 4 (normalisation happens inside ``ERFNet.forward``). The images cross to the
    device as they are (uint8 RGB is a quarter of the bytes of float32; pinned on CUDA) and
    are scaled and stacked there (on the CPU bit for bit what numpy's ``rgb / 255`` in
    float32 gives). ``memory_format``: the layout of the result (channels-last for a model
    in that format, see ``semial.model.device.memory_format``); the values are the same.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim == 3:
        rgb = rgb[None]
        depth = None if depth is None else np.asarray(depth)[None]
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (N, H, W, 3) or (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8 and not np.issubdtype(rgb.dtype, np.floating):
        raise TypeError(f"rgb must be uint8 or float in [0, 1], got dtype {rgb.dtype}")
    if depth is not None:
        depth = np.asarray(depth, np.float32)
        if depth.shape != rgb.shape[:-1]:
            raise ValueError(f"depth has shape {depth.shape}, expected {rgb.shape[:-1]}")
        if not np.isfinite(depth).all():
            raise ValueError(
                f"depth has {int((~np.isfinite(depth)).sum())} non-finite pixels; fill invalid "
                "pixels (e.g. with the flight altitude) before feeding the network"
            )
    dev = torch.device(device)
    if rgb.dtype == np.uint8:
        x = to_device(rgb, dev).float() / 255.0
    else:
        x = to_device(rgb.astype(np.float32, copy=False), dev)
    x = x.permute(0, 3, 1, 2)
    if depth is not None:
        x = torch.cat([x, to_device(depth, dev)[:, None]], dim=1)
    return x.contiguous(memory_format=memory_format)
