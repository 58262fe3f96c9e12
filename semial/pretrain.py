"""Source-domain pre-training and the domain-gap check.

Stands in for the reference's Cityscapes pre-training: images rendered at random poses
over a ``source``-style procedural town (training images from its western part, validation
images from its disjoint eastern strip) train a fresh network, and the checkpoint carries
its architecture, classes and preset. The domain gap is measured on one town layout
rendered in both styles from the same poses, so only appearance differs.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from semial.metrics import score
from semial.model import ERFNet, load_checkpoint, save_checkpoint
from semial.model.presets import MODEL_PRESETS, ModelPreset
from semial.training import LabelledSet, Sample, train
from sim3d.camera import Intrinsics, camera_pose
from sim3d.recipes import cache_dir, resolve_scene
from sim3d.render import Renderer
from sim3d.scene import Scene

__all__ = [
    "crop_intrinsics",
    "random_poses",
    "render_labelled_set",
    "pretrain",
    "domain_gap",
    "pretrained_checkpoint",
]


def random_poses(
    scene: Scene,
    n: int,
    altitude_range_m: tuple[float, float],
    rng: np.random.Generator,
    margin_m: float = 5.0,
) -> np.ndarray:
    """(n, 4, 4) nadir poses at random positions, altitudes and yaws over ``scene``; each at
    least 5 m above the surface under it."""
    sx, sy = scene.size_m
    if min(sx, sy) <= 2 * margin_m:
        raise ValueError(f"scene of {sx:.0f} x {sy:.0f} m is too small for random poses")
    x = rng.uniform(margin_m, sx - margin_m, n)
    y = rng.uniform(margin_m, sy - margin_m, n)
    z = rng.uniform(*altitude_range_m, n)
    yaw = rng.uniform(-180, 180, n)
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
    seed: int = 0,
    fov_deg: float = 90.0,
    progress: bool = True,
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
    model = preset.build(scene.classes.num_classes, seed=seed)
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
    num_images: int = 16,
    altitude_range_m: tuple[float, float] = (25.0, 40.0),
    seed: int = 123,
) -> dict[str, float]:
    """mIoU of ``model`` on one layout in the source and the target style, same poses."""
    source, target = resolve_scene("gap-source"), resolve_scene("gap-target")
    poses = random_poses(source, num_images, altitude_range_m, np.random.default_rng(seed))
    intrinsics = Intrinsics.from_fov(image_size, image_size, 90.0)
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


def pretrained_checkpoint(
    model_preset: str,
    scene: str,
    *,
    image_size: int,
    num_train: int,
    num_val: int,
    altitude_range_m: tuple[float, float],
    epochs: int,
    crop_size: int | None = None,
    progress: bool = True,
    out: str | os.PathLike | None = None,
) -> Path:
    """The cached pre-trained checkpoint for these settings, trained on first use.

    Cached under ``cache_dir()/models`` by a hash of the settings (or written to ``out``).
    """
    preset = MODEL_PRESETS[model_preset]
    settings = {
        "model": model_preset,
        "network": asdict(preset.network),
        "training": preset.training.to_dict(),
        "scene": scene,
        "image_size": image_size,
        "num_train": num_train,
        "num_val": num_val,
        "altitude_range_m": list(altitude_range_m),
        "epochs": epochs,
        "crop_size": crop_size,
    }
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    path = Path(out) if out else cache_dir() / "models" / f"pretrained-{model_preset}-{digest}.pt"
    if path.is_file():
        load_checkpoint(path)  # a damaged cache file fails here, loudly
        return path
    world = resolve_scene(scene)
    model, report = pretrain(
        preset,
        world,
        image_size=image_size,
        num_train=num_train,
        num_val=num_val,
        altitude_range_m=altitude_range_m,
        epochs=epochs,
        crop_size=crop_size,
        progress=progress,
    )
    save_checkpoint(
        path,
        model,
        class_names=world.classes.names,
        preset=model_preset,
        metadata={"pretrain": report, "settings": settings},
    )
    return path
