"""Source-domain pre-training and the domain-gap check.

Stands in for the reference's Cityscapes pre-training: images rendered at random poses
over a ``source``-style procedural town (training images from its western part, validation
images from its disjoint eastern strip) train a fresh network, and the checkpoint carries
its architecture, classes and preset. The domain gap is measured on one town layout
rendered in both styles from the same poses, so only appearance differs.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
from contextlib import nullcontext
from dataclasses import asdict, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from pydantic import Field
from pydantic.dataclasses import dataclass
from rich.console import Console

from semial.config_io import STRICT, to_plain
from semial.metrics import score
from semial.model import CheckpointError, ERFNet, load_checkpoint, save_checkpoint
from semial.model.device import autocast_of, resolve_device
from semial.terminal import make_console
from semial.training import MODEL_PRESETS, LabelledSet, ModelPreset, Sample, train
from sim3d.camera import Intrinsics, camera_pose
from sim3d.files import check_output_file, locked
from sim3d.recipes import cache_dir, resolve_scene
from sim3d.render import Renderer
from sim3d.scene import Scene, SceneError

__all__ = [
    "CODE_VERSION",
    "PretrainConfig",
    "crop_intrinsics",
    "random_poses",
    "render_labelled_set",
    "pretrain",
    "domain_gap",
    "pretrained_checkpoint",
]

CODE_VERSION = 4
"""Revision of the pre-training code's behaviour, part of the cache key of pre-trained
models: bump it when a change here or in training would give another model for the same
settings, so that caches built before are not reused."""


@dataclass(frozen=True, config=STRICT)
class PretrainConfig:
    """Source-domain pre-training (stands in for the reference's Cityscapes pre-training)."""

    scene: Annotated[str, Field(min_length=1)] = "source"
    """Scene recipe or folder of the source domain."""
    crop_size: Annotated[int, Field(ge=16, le=4096)] = 96
    """Side of the pre-training images, px: centre crops of the mission camera's view (the
    same metres per pixel; at most the mission's image size), about 4x cheaper per step
    than 200 px frames. Measured on the 2-core CPU: 800 steps on 96 px crops reach a
    validation mIoU of ~0.48 in ~3 minutes, where 320 steps on 128 px full frames reached
    ~0.24."""
    num_train: Annotated[int, Field(ge=1)] = 128
    """Training images rendered at random poses."""
    num_val: Annotated[int, Field(ge=1)] = 16
    """Validation images (early stopping)."""
    altitude_range_m: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = (
        25.0,
        40.0,
    )
    """Lowest and highest altitude of the random poses, metres above the datum."""
    epochs: Annotated[int, Field(ge=1)] = 50
    """Training epochs (early stopping may end sooner)."""
    weights: str | None = None
    """A checkpoint file to start from instead of pre-training (``semial pretrain --out``,
    or any semial checkpoint of the model preset's architecture, e.g. trained on real
    data); None: pre-train on ``scene`` (cached)."""

    def __post_init__(self) -> None:
        lo, hi = self.altitude_range_m
        if lo > hi:
            raise ValueError(f"altitude_range_m: lowest {lo} m above highest {hi} m")

    def checkpoint(
        self,
        model_preset: str,
        image_size: int,
        fov_deg: float,
        *,
        progress: bool = True,
        out: str | os.PathLike | None = None,
        force: bool = False,
        device: torch.device | str = "cpu",
        precision: str = "float32",
    ) -> Path:
        """The pre-trained checkpoint of these settings for ``model_preset`` and a mission
        camera of ``image_size`` px and ``fov_deg`` (cached; trained on first use, on
        ``device`` in ``precision`` (float32 or bfloat16), or written to ``out``).

        With ``weights`` (and no ``out``): that file, once it is read and its network
        matches the model preset's in everything but the class count (CheckpointError
        naming every difference otherwise)."""
        if self.weights is not None and out is None:
            return self._given_weights(model_preset)
        return pretrained_checkpoint(
            model_preset,
            self,
            image_size,
            fov_deg,
            progress=progress,
            out=out,
            force=force,
            device=device,
            precision=precision,
        )

    def _given_weights(self, model_preset: str) -> Path:
        from dataclasses import replace

        path = Path(self.weights).expanduser()
        own = load_checkpoint(path).model.config
        expected = replace(MODEL_PRESETS[model_preset].network, num_classes=own.num_classes)
        load_checkpoint(path, expected)
        return path


def random_poses(
    scene: Scene,
    n: int,
    altitude_range_m: tuple[float, float],
    rng: np.random.Generator,
    margin_m: float = 5.0,
    random_yaw: bool = True,
) -> np.ndarray:
    """(n, 4, 4) nadir poses at random positions (``margin_m`` in from the edges), altitudes
    and yaws (north-up without ``random_yaw``) over ``scene``; each at least 5 m above the
    surface under it."""
    sx, sy = scene.size_m
    if min(sx, sy) <= 2 * margin_m:
        raise SceneError(
            f"scene {scene.name!r} of {sx:.0f} x {sy:.0f} m is too small for random poses "
            f"{margin_m:g} m inside its edges; use a larger scene"
        )
    x = rng.uniform(margin_m, sx - margin_m, n)
    y = rng.uniform(margin_m, sy - margin_m, n)
    z = rng.uniform(*altitude_range_m, n)
    yaw = rng.uniform(-180, 180, n) if random_yaw else np.zeros(n)
    z = np.maximum(z, scene.height_at(x, y) + 5.0)
    return np.stack([camera_pose(*v) for v in zip(x, y, z, yaw, strict=True)])


def render_labelled_set(
    scene: Scene, poses: np.ndarray, intrinsics: Intrinsics, renderer: Renderer | None = None
) -> LabelledSet:
    """Frames at ``poses`` with dense ground-truth (human) labels."""
    renderer = renderer or Renderer(scene)
    frames = renderer.render_many(poses, intrinsics)
    return LabelledSet(Sample.from_labels(f.rgb, f.labels) for f in frames)


def pretrain(
    preset: ModelPreset,
    scene: Scene,
    *,
    image_size: int,
    num_train: int,
    num_val: int,
    altitude_range_m: tuple[float, float],
    epochs: int,
    crop_size: int | None = None,
    fov_deg: float,
    seed: int = 0,
    progress: bool = True,
    device: torch.device | str = "cpu",
) -> tuple[ERFNet, dict]:
    """Train a fresh ``preset`` network on ``scene``; returns it and a plain-data report.

    ``image_size`` and ``fov_deg`` describe the mission camera; with ``crop_size`` the
    training images are its centre crops of that many px (same metres per pixel)."""
    rng = np.random.default_rng(seed)
    train_area, val_area = scene.split(0.25)
    intrinsics = crop_intrinsics(image_size, fov_deg, crop_size or image_size)
    train_set = render_labelled_set(
        train_area, random_poses(train_area, num_train, altitude_range_m, rng), intrinsics
    )
    val_set = render_labelled_set(
        val_area, random_poses(val_area, num_val, altitude_range_m, rng), intrinsics
    )
    model = preset.build(scene.classes.num_classes, seed=seed, device=device)
    config = replace(preset.training, epochs=epochs, image_size=None, seed=seed)
    result = train(model, train_set, val_set, config, progress=progress)
    report = {
        "scene": scene.name,
        "num_train": num_train,
        "num_val": num_val,
        "image_size": image_size,
        "crop_size": crop_size or image_size,
        "epochs_run": result.epochs_run,
        "best_val_miou": result.best_val_miou,
    }
    return model, report


def domain_gap(
    model: ERFNet,
    preset: ModelPreset,
    *,
    image_size: int,
    fov_deg: float,
    num_images: int = 16,
    altitude_range_m: tuple[float, float] = (25.0, 40.0),
    seed: int = 123,
) -> dict[str, float]:
    """mIoU of ``model`` on one layout in the source and the target style, same poses."""
    source, target = resolve_scene("gap-source"), resolve_scene("gap-target")
    poses = random_poses(source, num_images, altitude_range_m, np.random.default_rng(seed))
    intrinsics = Intrinsics.from_fov(image_size, image_size, fov_deg)
    predictor = replace(preset.inference, input_size=None).build(model)
    out = {}
    for name, scene in (("source", source), ("target", target)):
        frames = Renderer(scene).render_many(poses, intrinsics)
        probs = predictor(np.stack([f.rgb for f in frames]), seed=seed).probs
        out[name] = score(np.stack([f.labels for f in frames]), probs).miou
    return out


def crop_intrinsics(image_size: int, fov_deg: float, crop_size: int) -> Intrinsics:
    """The camera of a centre crop of ``crop_size`` px from ``image_size`` px images."""
    half = np.degrees(np.arctan(crop_size / image_size * np.tan(np.radians(fov_deg) / 2)))
    return Intrinsics.from_fov(crop_size, crop_size, 2 * half)


def _semial_version() -> str:
    try:
        return importlib.metadata.version("semial")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _usable(path: Path, console: Console) -> bool:
    """Whether the cache entry ``path`` is there and loads (its weights checksum included);
    a damaged one is said and built again, as a missing one is."""
    if not path.is_file():
        return False
    try:
        load_checkpoint(path)
    except CheckpointError as err:
        console.log(f"the cached model is damaged, building it again: {err}")
        return False
    return True


def pretrained_checkpoint(
    model_preset: str,
    config: PretrainConfig,
    image_size: int,
    fov_deg: float,
    *,
    progress: bool = True,
    out: str | os.PathLike | None = None,
    force: bool = False,
    device: torch.device | str = "cpu",
    precision: str = "float32",
) -> Path:
    """The cached pre-trained checkpoint for these settings, trained on first use.

    Cached under ``cache_dir()/models``, keyed by the pre-training config, the mission
    camera, the model preset, the source scene's content hash (in place of its name or
    path), the precision it trains in (float32 or bfloat16, part of the training settings),
    torch's thread count, the kind of device and the code version (``CODE_VERSION`` and
    semial's version), so a changed scene or upgraded code never reuses an old model, and a
    renamed or moved one does. The thread count is part of the key because it changes the
    weights: oneDNN splits the backward pass's sums by thread, so (measured with torch 2.13
    on the CPU) three Adam steps of the ``cpu`` network on one batch of four 64 px images
    gave weights up to 5e-3 apart at 1 and at 2 threads, while either count repeated gave
    them bit for bit (the inference forward pass alone was bit-identical). A run with
    another ``threads`` therefore pre-trains its own model once, and a run's results stay a
    function of its config and thread count. Concurrent processes asking for one key wait
    for one build. With ``out`` the checkpoint is written there instead (an existing file
    only with ``force``). ``semial cache`` lists the entries (:mod:`semial.cache`)."""
    console = make_console(quiet=not progress)
    preset = MODEL_PRESETS[model_preset].with_autocast(autocast_of(precision))
    crop = min(config.crop_size, image_size)
    with console.status(f"source scene {config.scene!r}..."):
        world = resolve_scene(config.scene)
        scene_hash = world.content_hash()
    settings = {
        "model": model_preset,
        "network": asdict(preset.network),
        "training": preset.training.to_dict(),
        # The scene by its content, not by the spec that found it (a folder path or recipe
        # name): the same rasters under another name or place give the same model.
        "pretrain": {k: v for k, v in to_plain(config).items() if k != "scene"},
        "image_size": image_size,
        "crop_size": crop,
        "fov_deg": fov_deg,
        "scene_hash": scene_hash,
        # Float sums, hence the trained weights, depend on torch's thread count (see the
        # docstring) and on the kind of device (CUDA kernels differ from the CPU's).
        "threads": torch.get_num_threads(),
        "device": resolve_device(device).type,
        "code_version": CODE_VERSION,
        "semial": _semial_version(),
    }
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    if out is not None:
        check_output_file(out, suffix=".pt", kind="checkpoint", force=force)
        path = Path(out)
    else:
        path = cache_dir() / "models" / f"pretrained-{model_preset}-{digest}.pt"
        if _usable(path, console):
            return path
    # Only the cache is locked: a lock file beside the user's own --out file would be litter.
    with locked(path) if out is None else nullcontext():
        if out is None and _usable(path, console):  # another process built it meanwhile
            return path
        console.log(f"pre-training the {model_preset} model on {config.scene!r} (first use)")
        model, report = pretrain(
            preset,
            world,
            image_size=image_size,
            num_train=config.num_train,
            num_val=config.num_val,
            altitude_range_m=config.altitude_range_m,
            epochs=config.epochs,
            crop_size=crop,
            fov_deg=fov_deg,
            progress=progress,
            device=resolve_device(device),
        )
        save_checkpoint(
            path,
            model,
            class_names=world.classes.names,
            preset=model_preset,
            metadata={"pretrain": report, "settings": settings},
        )
    return path
