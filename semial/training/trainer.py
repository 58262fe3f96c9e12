"""Training of the Bayesian ERFNet on human and pseudo labels.

AdamW with a one-cycle learning rate whose ``total_steps`` is exactly the number of
optimizer steps the run is planned for (epochs x steps per epoch), or a plateau schedule
(warm-up, then the peak rate divided by ten whenever validation stops improving, stop at
the last plateau: training to convergence whatever the step budget); weight decay
(1 - p) / (2 N) for dropout p and N training images (the MC-dropout prior); batches that mix
human and pseudo samples at a fixed ratio; a per-source pixel weight in a cross entropy that
ignores label 255; early stopping on validation mIoU, restoring the best weights (of the
whole run, or of its last plateau: ``TrainConfig.keep``).

Retraining from the pre-trained checkpoint (the reference) and fine-tuning are the same
call: ``train`` updates the model it is given in place, so pass a fresh copy loaded from the
pre-trained checkpoint to retrain, or the current model to fine-tune.

Training and evaluation run on the model's device: each batch crosses to it in one copy
(see ``collate``), and the loop does not wait for the device between steps (losses are
read once per epoch), so the next batch is prepared on the CPU while the GPU works. With
``TrainConfig.autocast`` the forward pass runs in bfloat16 / float16 (float16 with
gradient scaling); the loss is always computed in float32. On the CPU the network trains in
channels-last memory format (``TrainConfig.channels_last``). The validation images cross to
the device once per ``train`` call, not once per validation.

``TrainConfig.frozen_blocks`` keeps the first encoder blocks as they are (a fixed feature
extractor: no gradient, no weight decay, batch-norm statistics unchanged); the backward
pass then stops at the first trained block.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from torch import nn

from semial.metrics import IGNORE_INDEX, confusion_matrix, mean_iou
from semial.model.device import (
    autocast_context,
    check_autocast,
    memory_format,
    model_device,
    reproducible,
)
from semial.model.erfnet import ERFNet, network_inputs, seeded
from semial.terminal import shows_live
from semial.training.dataset import SOURCE_HUMAN, SOURCE_PSEUDO, LabelledSet, augment, collate
from semial.training.progress import fingerprint, load_progress, save_progress

__all__ = [
    "EarlyStopping",
    "EpochRecord",
    "MixedBatchSampler",
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "evaluation_batches",
    "train",
    "train_step",
    "class_weights",
    "weighted_cross_entropy",
]


@dataclass(frozen=True)
class TrainConfig:
    """How to train; the defaults are the reference's Potsdam settings."""

    epochs: int = 100
    """Most epochs; early stopping may end the run sooner."""
    batch_size: int = 8
    """Images per optimizer step."""
    human_per_batch: int = 6
    """Human samples per batch; the other batch_size - human_per_batch are pseudo samples.
    When one of the two pools is empty, whole batches come from the other."""
    steps_per_epoch: int | None = None
    """Optimizer steps per epoch; None: ceil(training images / batch_size). With
    ``passes_per_epoch`` it is the least steps of an epoch."""
    passes_per_epoch: float = 0.0
    """An epoch (one validation, one unit of ``patience``) is at least this many passes
    over the training images: ``max(steps_per_epoch, ceil(passes_per_epoch * N /
    batch_size))`` steps for N training images, so that the patience before a rate drop is
    the same number of passes whatever the data's size (above the floor). The step budget
    ``epochs x steps_per_epoch`` stays as it is (fewer, longer epochs). 0: epochs of
    ``steps_per_epoch`` steps, whatever N."""
    budget_passes: float = 0.0
    """The step budget is at least this many passes over the training images
    (``ceil(budget_passes * N / batch_size)`` steps where that is more than ``epochs x
    steps_per_epoch``). 0: that budget whatever N."""
    schedule: Literal["one_cycle", "plateau"] = "one_cycle"
    """``one_cycle``: from lr up to max_lr over the first pct_start of the planned steps,
    then down to final_lr at the last one; early stopping ends it wherever it has got to.
    ``plateau``: from lr up to max_lr over warmup_steps, then max_lr until ``patience``
    validations bring no better validation mIoU, then that rate times plateau_factor, and
    so on; the run stops at the plateau that follows the last of plateau_drops drops (or
    at the step budget). A stop always comes after the rate has been lowered, so the kept
    weights are never those of a run cut short at its peak rate, and the steps taken are
    what convergence needed rather than the budget."""
    lr: float = 1e-5
    """Initial learning rate (start of the warm-up)."""
    max_lr: float = 0.05
    """Peak learning rate."""
    final_lr: float = 1e-4
    """Learning rate of the last step of the one-cycle schedule."""
    pct_start: float = 0.3
    """One-cycle: fraction of the steps spent warming up from lr to max_lr."""
    warmup_steps: int = 100
    """Plateau: steps of the linear warm-up from lr to max_lr."""
    plateau_factor: float = 0.1
    """Plateau: the learning rate's factor at each drop."""
    plateau_drops: int = 2
    """Plateau: drops of the learning rate before the final plateau ends the run."""
    keep: Literal["best", "last_plateau"] = "best"
    """Which validation's weights the model keeps: ``best``, the best validation of the
    whole run (the reference); ``last_plateau``, the best since the last learning-rate drop
    (plateau schedule; the same as ``best`` for one-cycle and for a run cut by its budget
    before any drop). A model of the peak rate has not converged, and on a few validation
    views one lucky peak-rate validation can beat every converged one (the world gate's
    layout b, spread 40, training seed 2: validation 0.61 at the peak rate, kept, test 0.527
    against 0.656 at seed 1). Patience counts against the whole run's best either way, so
    both rules choose from the same run, and :attr:`TrainResult.run_best_state` holds the
    other rule's weights to compare them."""
    weight_decay: float | None = None
    """AdamW weight decay; None: (1 - p) / (2 N), dropout p, N training images."""
    human_weight: float = 1.0
    """Loss weight of a human-labelled pixel."""
    pseudo_weight: float = 1.0
    """Loss weight of a pseudo-labelled pixel."""
    patience: int = 20
    """Stop (plateau: lower the learning rate, or stop after the last drop) after this many
    epochs without a better validation mIoU."""
    warmup_without_stopping: bool = True
    """Count patience only after the warm-up (one-cycle: the first ``pct_start`` of the
    epochs; plateau: the epochs of ``warmup_steps``): the validation mIoU dips while the
    learning rate climbs to its peak, and a stop there or just after it keeps an
    unconverged model (pre-training stopped one epoch after its peak with a source-style
    validation mIoU of 0.35)."""
    image_size: int | None = None
    """Train on (image_size, image_size) px images (RGB area/linear, labels nearest);
    None: use the images as they are (they must share a size)."""
    class_weighting: Literal["none", "inverse_sqrt"] = "none"
    """``none``: every labelled pixel weighs the same (the reference); ``inverse_sqrt``: a
    pixel of class k weighs 1 / sqrt(f_k), f_k the class's share of the training set's
    labelled pixels (at least 1e-4), scaled to a mean pixel weight of 1, so that rare
    classes (cars, clutter) are learned within a few hundred steps."""
    augment: bool = True
    """Random flips and 90 degree rotations of every training image."""
    seed: int = 0
    """Seed of batch order, augmentation and dropout masks."""
    autocast: str | None = None
    """None: float32; "bfloat16" or "float16": forward passes (training and validation)
    under ``torch.autocast`` to that precision, float16 with gradient scaling."""
    channels_last: bool = True
    """On the CPU, train (and validate) in channels-last memory format: faster oneDNN
    kernels, other float sums than the NCHW layout's."""
    frozen_blocks: int = 0
    """Keep the first this many of the encoder's 16 blocks fixed (2 downsamplers, 5 blocks
    at 1/4 resolution, a downsampler, 8 dilated blocks at 1/8): no gradient, no weight
    decay, batch norm on its running statistics (dropout in them is off while training). 0
    trains everything (the reference); 7 keeps the stages at 1/2 and 1/4 resolution."""

    def __post_init__(self) -> None:
        check_autocast(self.autocast)
        if not 0 <= self.frozen_blocks <= 16:
            raise ValueError(f"frozen_blocks must be in 0..16, got {self.frozen_blocks}")
        if self.epochs < 1 or self.batch_size < 1 or self.patience < 1:
            raise ValueError("epochs, batch_size and patience must be >= 1")
        if not 0 <= self.human_per_batch <= self.batch_size:
            raise ValueError(
                f"human_per_batch must be in 0..batch_size={self.batch_size}, got "
                f"{self.human_per_batch}"
            )
        if self.steps_per_epoch is not None and self.steps_per_epoch < 1:
            raise ValueError(f"steps_per_epoch must be None or >= 1, got {self.steps_per_epoch}")
        if not (self.passes_per_epoch >= 0 and self.budget_passes >= 0):
            raise ValueError(
                f"passes_per_epoch and budget_passes must be >= 0, got "
                f"{self.passes_per_epoch}, {self.budget_passes}"
            )
        if not 0 < self.lr <= self.max_lr or not 0 < self.final_lr:
            raise ValueError(
                f"need 0 < lr <= max_lr and final_lr > 0, got lr={self.lr}, "
                f"max_lr={self.max_lr}, final_lr={self.final_lr}"
            )
        if self.schedule not in ("one_cycle", "plateau"):
            raise ValueError(f"schedule must be one_cycle or plateau, got {self.schedule!r}")
        if self.keep not in ("best", "last_plateau"):
            raise ValueError(f"keep must be best or last_plateau, got {self.keep!r}")
        if self.warmup_steps < 0 or self.plateau_drops < 0 or not 0 < self.plateau_factor < 1:
            raise ValueError(
                "need warmup_steps >= 0, plateau_drops >= 0 and 0 < plateau_factor < 1, got "
                f"{self.warmup_steps}, {self.plateau_drops}, {self.plateau_factor}"
            )
        if min(self.human_weight, self.pseudo_weight) < 0 or (
            self.human_weight == 0 and self.pseudo_weight == 0
        ):
            raise ValueError("human_weight and pseudo_weight must be >= 0 and not both 0")

    def to_dict(self) -> dict:
        """Plain data (None values dropped, as TOML has no null)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    def plan(self, n_images: int) -> tuple[int, int]:
        """(epochs, steps per epoch) of a training on ``n_images`` images; their product is
        the step budget (see ``passes_per_epoch`` and ``budget_passes``)."""
        per_pass = n_images / self.batch_size
        floor = self.steps_per_epoch or math.ceil(per_pass)
        steps = max(floor, math.ceil(self.passes_per_epoch * per_pass - 1e-9))
        budget = max(self.epochs * floor, math.ceil(self.budget_passes * per_pass - 1e-9))
        return math.ceil(budget / steps), steps


@dataclass(frozen=True)
class EpochRecord:
    epoch: int
    """0-based epoch index."""
    train_loss: float
    """Mean weighted cross entropy of the epoch's steps, nats."""
    val_miou: float
    """Validation mIoU after the epoch (NaN without a validation set)."""
    lr: float
    """Learning rate of the epoch's last step."""


@dataclass(frozen=True)
class TrainResult:
    best_epoch: int
    """Epoch whose weights the model holds now (the last one without a validation set;
    with ``TrainConfig.keep = "last_plateau"`` the best since the last rate drop)."""
    best_val_miou: float
    """Validation mIoU of those weights (NaN without a validation set)."""
    epochs_run: int
    steps: int
    """Optimizer steps taken."""
    total_steps: int
    """The step budget (epochs x steps per epoch; one-cycle: what it was planned for)."""
    stopped_early: bool
    weight_decay: float
    lrs: tuple[float, ...]
    """Learning rate of every optimizer step."""
    history: tuple[EpochRecord, ...]
    resumed_steps: int = 0
    """Steps an earlier, cut-off call had taken when this one went on from its progress
    file (0: trained from the start)."""
    resumed_seconds: float = 0.0
    """Wall seconds of training those earlier calls spent, as their progress file says."""
    run_best_epoch: int = -1
    """Epoch of the whole run's best validation (``best_epoch`` under ``keep = "best"``;
    -1 without a validation set)."""
    run_best_state: dict | None = field(default=None, repr=False, compare=False)
    """With ``keep = "last_plateau"``, the weights of the whole run's best validation where
    they are not the ones kept (what ``keep = "best"`` would have kept, from the same run);
    None otherwise."""

    def to_dict(self) -> dict:
        """Plain data for checkpoint metadata and run tables (per-step lrs and the other
        rule's weights left out)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.pop("lrs")
        data.pop("run_best_state")
        data["history"] = [asdict(record) for record in self.history]
        return data


class EarlyStopping:
    """Track a score to maximise; ``update`` says whether it improved, ``stop`` whether
    ``patience`` updates in a row brought no improvement. NaN never improves."""

    def __init__(self, patience: int) -> None:
        self.patience = patience
        self.best = -math.inf
        self.best_index = -1
        self.bad = 0
        self.updates = 0

    def update(self, value: float) -> bool:
        improved = value > self.best
        if improved:
            self.best, self.best_index, self.bad = value, self.updates, 0
        else:
            self.bad += 1
        self.updates += 1
        return improved

    @property
    def stop(self) -> bool:
        return self.bad >= self.patience


class MixedBatchSampler:
    """Batches of sample indices: ``human_per_batch`` from the human pool and the rest from
    the pseudo pool (all from one pool when the other is empty). Each pool is walked in a
    random order, reshuffled whenever it is used up, so every sample appears once per pass."""

    def __init__(
        self,
        human: np.ndarray,
        pseudo: np.ndarray,
        batch_size: int,
        human_per_batch: int,
        rng: np.random.Generator,
    ) -> None:
        if len(human) == 0 and len(pseudo) == 0:
            raise ValueError("both pools are empty; the training set has no labelled pixel")
        self._pools = [np.asarray(human, np.int64), np.asarray(pseudo, np.int64)]
        if len(pseudo) == 0:
            self.counts = (batch_size, 0)
        elif len(human) == 0:
            self.counts = (0, batch_size)
        else:
            self.counts = (human_per_batch, batch_size - human_per_batch)
        self._rng = rng
        self._order = [np.empty(0, np.int64), np.empty(0, np.int64)]

    def _take(self, pool: int, n: int) -> np.ndarray:
        out = []
        while n > 0:
            if len(self._order[pool]) == 0:
                self._order[pool] = self._rng.permutation(self._pools[pool])
            take = self._order[pool][:n]
            self._order[pool] = self._order[pool][n:]
            out.append(take)
            n -= len(take)
        return np.concatenate(out) if out else np.empty(0, np.int64)

    def next(self) -> np.ndarray:
        """(batch_size,) indices, human ones first."""
        return np.concatenate([self._take(0, self.counts[0]), self._take(1, self.counts[1])])

    def state(self) -> list[torch.Tensor]:
        """What is left of each pool's current pass (for a training's progress file)."""
        return [torch.from_numpy(order.copy()) for order in self._order]

    def restore(self, state: list[torch.Tensor]) -> None:
        """Go on from ``state`` (see ``state``); the generator's state is restored apart."""
        self._order = [t.cpu().numpy().astype(np.int64) for t in state]


def weighted_cross_entropy(
    logits: torch.Tensor,
    labels: torch.Tensor,
    source: torch.Tensor,
    human_weight: float,
    pseudo_weight: float,
    class_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """logits (B, K, H, W), labels (B, H, W) int64 (255 ignored), source (B, H, W) uint8 ->
    scalar sum_i w_i CE_i / sum_i w_i with w = human_weight for human pixels,
    pseudo_weight for pseudo pixels, 0 for unlabelled pixels, times ``class_weights`` (K,)
    of the pixel's class when given."""
    ce = F.cross_entropy(logits, labels, ignore_index=IGNORE_INDEX, reduction="none")
    lut = torch.zeros(256, dtype=ce.dtype, device=ce.device)
    lut[SOURCE_HUMAN] = human_weight
    lut[SOURCE_PSEUDO] = pseudo_weight
    w = lut[source.long()] * (labels != IGNORE_INDEX)
    if class_weights is not None:
        k = class_weights.numel()
        w = w * class_weights.to(ce.dtype)[labels.clamp(0, k - 1)]
    return (ce * w).sum() / w.sum().clamp_min(1e-12)


def class_weights(train_set: LabelledSet, num_classes: int, rule: str) -> np.ndarray | None:
    """(K,) float32 pixel weights per class of ``rule`` (see ``TrainConfig.class_weighting``)
    from the labelled pixels of ``train_set``; None for ``none``."""
    if rule == "none":
        return None
    counts = np.zeros(num_classes, np.float64)
    for sample in train_set:
        lab = sample.labels[sample.labels < num_classes]
        counts += np.bincount(lab.ravel(), minlength=num_classes)[:num_classes]
    freq = counts / max(counts.sum(), 1.0)
    weights = 1.0 / np.sqrt(np.maximum(freq, 1e-4))
    return (weights / max(float((weights * freq).sum()), 1e-12)).astype(np.float32)


def train_step(
    model: ERFNet,
    optimizer: torch.optim.Optimizer,
    batch: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    config: TrainConfig,
    scaler: torch.amp.GradScaler | None = None,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """One optimizer step on a collated batch (inputs, labels, source on the model's
    device, see ``collate``): forward (under ``config.autocast``), weighted cross entropy in
    float32, backward, step (through ``scaler`` when given, for float16). Returns the loss,
    a detached 0-dim tensor on the device; reading it is left to the caller, so the step
    does not wait for the device. ``weights``: per-class pixel weights (``class_weights``)."""
    x, y, src = batch
    with autocast_context(x.device, config.autocast):
        logits = model(x)
    loss = weighted_cross_entropy(
        logits.float(), y, src, config.human_weight, config.pseudo_weight, weights
    )
    optimizer.zero_grad(set_to_none=True)
    if scaler is None:
        loss.backward()
        optimizer.step()
    else:
        scaler.scale(loss).backward()
        scaler.step(optimizer)
        scaler.update()
    return loss.detach()


def evaluation_batches(
    data: LabelledSet,
    device: torch.device,
    batch_size: int = 8,
    fmt: torch.memory_format = torch.contiguous_format,
) -> list[tuple[torch.Tensor, np.ndarray]]:
    """``data`` as network inputs on ``device`` (in memory format ``fmt``) with their host
    labels, ``batch_size`` images a batch: what ``evaluate`` feeds the network, made once."""
    batches = []
    for start in range(0, len(data), batch_size):
        chunk = [data[i] for i in range(start, min(start + batch_size, len(data)))]
        depth = None if chunk[0].depth is None else np.stack([s.depth for s in chunk])
        x = network_inputs(np.stack([s.rgb for s in chunk]), depth, device, fmt)
        batches.append((x, np.stack([s.labels for s in chunk])))
    return batches


def evaluate(
    model: ERFNet,
    data: LabelledSet | list[tuple[torch.Tensor, np.ndarray]],
    batch_size: int = 8,
    autocast: str | None = None,
    channels_last: bool = True,
) -> np.ndarray:
    """Confusion matrix (K, K) int64 of the deterministic prediction (eval mode, no dropout)
    of every labelled pixel of ``data`` (a set, or its ``evaluation_batches``), on the
    model's device (images go there in batches, predicted ids come back as uint8, labels
    never leave the host); the model's train/eval mode is restored."""
    k = model.num_classes
    dev = model_device(model)
    fmt = memory_format(model, channels_last)
    if isinstance(data, LabelledSet):
        data = evaluation_batches(data, dev, batch_size, fmt)
    conf = np.zeros((k, k), np.int64)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode(), reproducible(dev):
            for x, labels in data:
                with autocast_context(dev, autocast):
                    pred = model(x).argmax(1).to(torch.uint8)
                conf += confusion_matrix(labels, pred.cpu().numpy(), k)
    finally:
        model.train(was_training)
    return conf


def _freeze(model: ERFNet, blocks: int) -> list[nn.Module]:
    """Stop gradients into the first ``blocks`` encoder blocks; returns them (to keep in
    eval mode while training)."""
    frozen = list(model.encoder[:blocks])
    for module in frozen:
        module.requires_grad_(False)
    return frozen


def _checked_sets(
    model: ERFNet, train_set: LabelledSet, val_set: LabelledSet | None, config: TrainConfig
) -> tuple[LabelledSet, LabelledSet | None, tuple[np.ndarray, np.ndarray]]:
    """The training and validation sets at the config's image size, and the training set's
    (human, pseudo) sample pools; refused with a clear error when nothing is labelled or the
    depth channel does not match the model."""
    size = None if config.image_size is None else (config.image_size, config.image_size)
    train_set = train_set.resized(size)
    pools = train_set.pools()
    if sum(map(len, pools)) == 0:
        raise ValueError("the training set has no labelled pixel; label some images first")
    expect_depth = model.config.in_channels == 4
    if train_set.has_depth != expect_depth:
        raise ValueError(
            f"the model takes {model.config.in_channels} channels but the training images "
            f"{'have' if train_set.has_depth else 'lack'} depth"
        )
    if val_set is not None:
        val_set = val_set.resized(size)
        if not any((s.labels != IGNORE_INDEX).any() for s in val_set):
            raise ValueError("the validation set has no labelled pixel; pass val_set=None")
    return train_set, val_set, pools


@dataclass
class _Loop:
    """The state of one training loop between its epochs: what a progress file keeps."""

    optimizer: torch.optim.Optimizer
    scaler: torch.amp.GradScaler | None
    rng: np.random.Generator
    sampler: MixedBatchSampler
    stopper: EarlyStopping
    scheduler: torch.optim.lr_scheduler.LRScheduler | None = None
    warmup_epochs: int = 0
    """Epochs of the schedule's rise (``warmup_without_stopping`` counts no patience there)."""
    drops: int = 0
    """Plateau schedule: learning-rate drops so far."""
    best_state: dict | None = None
    """The weights of the best validation so far."""
    plateau_start: int = 0
    """``keep = "last_plateau"``: the first epoch after the last rate drop."""
    plateau_state: dict | None = None
    """``keep = "last_plateau"``: the weights of the best validation since that epoch."""
    lrs: list[float] = field(default_factory=list)
    """The learning rate of every step so far."""
    history: list[EpochRecord] = field(default_factory=list)

    def snapshot(self, model: ERFNet, key: str, dev: torch.device, seconds: float) -> dict:
        """Everything :meth:`restore` needs to go on as if never stopped."""
        return {
            "fingerprint": key,
            "model": model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": None if self.scaler is None else self.scaler.state_dict(),
            "rng": self.rng.bit_generator.state,
            "sampler": self.sampler.state(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state(dev) if dev.type == "cuda" else None,
            "stopper": [
                self.stopper.best,
                self.stopper.best_index,
                self.stopper.bad,
                self.stopper.updates,
            ],
            "drops": self.drops,
            "best_state": self.best_state,
            "plateau": [self.plateau_start, self.plateau_state],
            "lrs": self.lrs,
            "history": [asdict(record) for record in self.history],
            "seconds": seconds,
        }

    def restore(self, model: ERFNet, saved: dict) -> None:
        """The state :meth:`snapshot` saved (the dropout masks' generators are set inside
        the seeded context, by :func:`train`)."""
        model.load_state_dict(saved["model"])
        self.optimizer.load_state_dict(saved["optimizer"])
        self.scheduler.load_state_dict(saved["scheduler"])
        if self.scaler is not None:
            self.scaler.load_state_dict(saved["scaler"])
        self.rng.bit_generator.state = saved["rng"]
        self.sampler.restore(saved["sampler"])
        s = self.stopper
        s.best, s.best_index, s.bad, s.updates = saved["stopper"]
        self.drops, self.best_state, self.lrs = (
            saved["drops"],
            saved["best_state"],
            list(saved["lrs"]),
        )
        self.plateau_start, self.plateau_state = saved["plateau"]
        self.history = [EpochRecord(**record) for record in saved["history"]]

    def plateau_best(self) -> tuple[int, float]:
        """(epoch, validation mIoU) of the best validation since ``plateau_start``; (-1,
        -inf) while it has none that is not NaN."""
        best = (-1, -math.inf)
        for record in self.history[self.plateau_start :]:
            if record.val_miou > best[1]:
                best = (record.epoch, record.val_miou)
        return best

    def track(self, model: ERFNet, miou: float, keep: str) -> None:
        """Keep the weights of a validation (``miou``, not yet in ``history``) that beats
        the whole run's best or, with ``keep = "last_plateau"``, the plateau's."""
        state = None
        if self.stopper.update(miou):
            state = self.best_state = _cloned(model)
        if keep == "last_plateau" and miou > self.plateau_best()[1]:
            self.plateau_state = state if state is not None else _cloned(model)


def _cloned(model: ERFNet) -> dict:
    """A copy of the model's weights that later steps do not change."""
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _new_loop(
    model: ERFNet,
    pools: tuple[np.ndarray, np.ndarray],
    config: TrainConfig,
    epochs: int,
    steps_per_epoch: int,
    weight_decay: float,
) -> _Loop:
    """Optimizer, schedule, sampler (over ``pools``: the human and pseudo samples'
    indices) and early stopping of a fresh training."""
    dev = model_device(model)
    trained = [p for p in model.parameters() if p.requires_grad]
    lr = config.lr if config.schedule == "one_cycle" else config.max_lr
    rng = np.random.default_rng(config.seed)
    human, pseudo = pools
    loop = _Loop(
        optimizer=torch.optim.AdamW(trained, lr=lr, weight_decay=weight_decay),
        scaler=torch.amp.GradScaler(dev.type) if config.autocast == "float16" else None,
        rng=rng,
        sampler=MixedBatchSampler(human, pseudo, config.batch_size, config.human_per_batch, rng),
        stopper=EarlyStopping(config.patience),
    )
    if config.schedule == "one_cycle":
        loop.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            loop.optimizer,
            max_lr=config.max_lr,
            total_steps=epochs * steps_per_epoch,
            pct_start=config.pct_start,
            div_factor=config.max_lr / config.lr,
            final_div_factor=config.lr / config.final_lr,
        )
        loop.warmup_epochs = math.ceil(config.pct_start * epochs)
    else:
        start = config.lr / config.max_lr

        def plateau_scale(step: int) -> float:
            rise = 1.0 if step >= config.warmup_steps else step / config.warmup_steps
            return (start + (1.0 - start) * rise) * config.plateau_factor**loop.drops

        loop.scheduler = torch.optim.lr_scheduler.LambdaLR(loop.optimizer, plateau_scale)
        loop.warmup_epochs = math.ceil(config.warmup_steps / steps_per_epoch)
    return loop


def _train_epoch(
    model: ERFNet,
    loop: _Loop,
    train_set: LabelledSet,
    config: TrainConfig,
    steps_per_epoch: int,
    weights: torch.Tensor | None,
    fmt: torch.memory_format,
    advance: Callable[[], None],
) -> float:
    """One epoch of optimizer steps; its mean loss (a non-finite loss is an error)."""
    dev = model_device(model)
    losses: list[torch.Tensor] = []
    for _ in range(steps_per_epoch):
        batch = [train_set[int(i)] for i in loop.sampler.next()]
        if config.augment:
            batch = [augment(s, loop.rng) for s in batch]
        loop.lrs.append(loop.optimizer.param_groups[0]["lr"])
        batch_tensors = collate(batch, dev, fmt)
        losses.append(
            train_step(model, loop.optimizer, batch_tensors, config, loop.scaler, weights)
        )
        loop.scheduler.step()
        advance()
    values = torch.stack(losses).cpu().numpy().astype(np.float64)  # the one sync
    if not np.isfinite(values).all():
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        epoch = len(loop.history)
        raise FloatingPointError(
            f"training loss became {values[i]} at step {epoch * steps_per_epoch + i}; "
            f"lower max_lr (now {config.max_lr}) or check the inputs"
        )
    return float(values.mean())


def _after_validation(loop: _Loop, config: TrainConfig, epoch: int, validated: bool) -> bool:
    """Patience and the plateau schedule after epoch ``epoch``; True: training stops."""
    if config.warmup_without_stopping and epoch + 1 <= loop.warmup_epochs:
        loop.stopper.bad = 0  # epochs without improvement count from the peak on
    if validated and loop.stopper.stop:
        if config.schedule == "one_cycle" or loop.drops == config.plateau_drops:
            return True
        loop.drops += 1  # the next plateau at a tenth of the rate (plateau_factor)
        for group in loop.optimizer.param_groups:
            group["lr"] *= config.plateau_factor
        loop.stopper.bad = 0
        loop.plateau_start, loop.plateau_state = epoch + 1, None
    return False


def train(
    model: ERFNet,
    train_set: LabelledSet,
    val_set: LabelledSet | None = None,
    config: TrainConfig = TrainConfig(),  # noqa: B008 (frozen, so a shared default is safe)
    *,
    progress: bool = True,
    on_epoch: Callable[[EpochRecord, int], None] | None = None,
    progress_file: Path | None = None,
    save_every_s: float = 300.0,
) -> TrainResult:
    """Train ``model`` in place on ``train_set``; returns what happened.

    ``on_epoch(record, total_steps)`` is called after each epoch (its loss, validation
    mIoU and learning rate; ``total_steps`` the step budget) for loggers and progress.

    ``progress_file``: where the loop keeps its state (``semial.training.progress``),
    written at the end of an epoch once ``save_every_s`` wall seconds have passed since the
    last write. A call that finds the file of the same training there (same config,
    starting weights, images, device and thread count) goes on from it and returns what
    the uninterrupted call would have, the same weights byte for byte; ``on_epoch`` then
    sees only the epochs that are left. A file of another training is replaced. The file
    is removed when training ends.

    Runs on the model's device (move the model there first, e.g. ``load_checkpoint(...,
    device=...)``). With a validation set, the weights of the epoch with the best
    validation mIoU (``TrainConfig.keep``: of the run or of its last plateau) are restored
    at the end and training stops after ``patience`` epochs
    without improvement (counted after the warm-up, see ``warmup_without_stopping``). The same
    config (seed), data and device give the same weights.
    A non-finite loss raises ``FloatingPointError`` at the end of its epoch.
    """
    t_start = time.perf_counter()
    dev = model_device(model)
    train_set, val_set, pools = _checked_sets(model, train_set, val_set, config)
    n_images = sum(map(len, pools))
    key = fingerprint(model, train_set, val_set, config.to_dict()) if progress_file else ""
    fmt = memory_format(model, config.channels_last)
    val_batches = None
    if val_set is not None:
        val_batches = evaluation_batches(val_set, dev, config.batch_size, fmt)
    frozen = _freeze(model, config.frozen_blocks)

    epochs, steps_per_epoch = config.plan(n_images)
    total_steps = epochs * steps_per_epoch
    weight_decay = (
        config.weight_decay
        if config.weight_decay is not None
        else (1.0 - model.config.dropout) / (2.0 * n_images)
    )
    loop = _new_loop(model, pools, config, epochs, steps_per_epoch, weight_decay)
    per_class = class_weights(train_set, model.num_classes, config.class_weighting)
    weights = None if per_class is None else torch.from_numpy(per_class).to(dev)
    saved = load_progress(progress_file, key, dev) if progress_file else None
    resumed_seconds = 0.0
    if saved is not None:
        loop.restore(model, saved)
        resumed_seconds = saved["seconds"]
    resumed_steps = len(loop.lrs)
    last_save = time.perf_counter()

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    bar = Progress(*columns, disable=not (progress and shows_live()), transient=True)
    with bar, seeded(config.seed, dev), reproducible(dev):
        if saved is not None:  # the dropout masks go on where they stopped
            torch.set_rng_state(saved["torch_rng"].cpu())
            if dev.type == "cuda":
                torch.cuda.set_rng_state(saved["cuda_rng"].cpu(), dev)
        task = bar.add_task("training", total=total_steps, completed=resumed_steps)
        for epoch in range(len(loop.history), epochs):
            model.train()
            for module in frozen:
                module.eval()
            mean_loss = _train_epoch(
                model,
                loop,
                train_set,
                config,
                steps_per_epoch,
                weights,
                fmt,
                lambda: bar.advance(task),
            )
            miou = float("nan")
            if val_set is not None:
                conf = evaluate(
                    model, val_batches, autocast=config.autocast, channels_last=config.channels_last
                )
                miou = mean_iou(conf)
                loop.track(model, miou, config.keep)
            loop.history.append(EpochRecord(epoch, mean_loss, miou, loop.lrs[-1]))
            if on_epoch is not None:
                on_epoch(loop.history[-1], total_steps)
            text = f"epoch {epoch + 1} loss {mean_loss:.3f} val mIoU {miou:.3f}"
            bar.update(task, description=text)
            if _after_validation(loop, config, epoch, val_set is not None):
                break
            if progress_file and time.perf_counter() - last_save >= save_every_s:
                seconds = resumed_seconds + time.perf_counter() - t_start
                save_progress(progress_file, loop.snapshot(model, key, dev, seconds))
                last_save = time.perf_counter()
    if progress_file:
        progress_file.unlink(missing_ok=True)
    model.eval()
    for module in frozen:
        module.requires_grad_(True)
    has_best = val_set is not None and loop.best_state is not None
    kept_epoch, kept_miou = loop.stopper.best_index, loop.stopper.best
    run_best_state = None
    if config.keep == "last_plateau" and loop.plateau_state is not None:
        kept_epoch, kept_miou = loop.plateau_best()
        if kept_epoch != loop.stopper.best_index:
            run_best_state = loop.best_state
        model.load_state_dict(loop.plateau_state)
    elif loop.best_state is not None:
        model.load_state_dict(loop.best_state)
    return TrainResult(
        best_epoch=kept_epoch if has_best else len(loop.history) - 1,
        best_val_miou=kept_miou if has_best else float("nan"),
        epochs_run=len(loop.history),
        steps=len(loop.lrs),
        total_steps=total_steps,
        stopped_early=len(loop.history) < epochs,
        weight_decay=weight_decay,
        lrs=tuple(loop.lrs),
        history=tuple(loop.history),
        resumed_steps=resumed_steps,
        resumed_seconds=resumed_seconds,
        run_best_epoch=loop.stopper.best_index if has_best else -1,
        run_best_state=run_best_state,
    )
