"""Campaign configuration: every setting of a run, saved as ``config.toml`` beside it.

Presets are plain values (``PRESETS``): ``smoke`` (a tiny campaign, minutes in CI),
``quick`` (the CPU default) and ``paper`` (the reference protocol: 10 missions of 1800 s at
30 m, 400 px images, the full-width network; for a GPU). Overrides from the command line or
a file are applied with :func:`with_overrides`, which refuses keys that do not exist.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from semial.config_io import ConfigError, from_plain, to_plain
from semial.mapping import VoxelMapConfig

__all__ = [
    "STRATEGIES",
    "CampaignConfig",
    "EvaluationConfig",
    "LabellingConfig",
    "MissionConfig",
    "PRESETS",
    "PretrainConfig",
    "campaign_preset",
    "with_overrides",
]

STRATEGIES = ("full", "semi", "self")
"""Labelling strategies: dense human labels; sparse human + sparse pseudo; pseudo only."""


@dataclass(frozen=True)
class MissionConfig:
    """One flight."""

    budget_s: float = 300.0
    """Flight-time budget of each mission, seconds (> 0)."""
    altitude_m: float = 30.0
    """Start altitude above the datum; fixed-altitude planners (coverage) fly here, metres."""
    start_xy: tuple[float, float] = (0.1, 0.1)
    """Start position as fractions (x, y) of the flown area's extent."""
    image_size: int = 200
    """Side of the square camera images, px (the network sees them as they are)."""
    fov_deg: float = 90.0
    """Horizontal (= vertical) field of view of the camera, degrees."""
    stream_interval_s: float = 6.0
    """Also capture an image every this many seconds along each leg; they are fused into
    the map and used as pseudo-labelled images (0: images at waypoints only)."""
    max_waypoints: int = 100
    """Safety cap on waypoints per mission."""

    def __post_init__(self) -> None:
        if not self.budget_s > 0:
            raise ConfigError(f"mission.budget_s must be positive seconds, got {self.budget_s}")
        if self.image_size < 16:
            raise ConfigError(f"mission.image_size must be at least 16 px, got {self.image_size}")
        if self.stream_interval_s < 0:
            raise ConfigError("mission.stream_interval_s must be >= 0 (0 turns it off)")
        if not all(0 <= f <= 1 for f in self.start_xy):
            raise ConfigError(f"mission.start_xy are fractions in [0, 1], got {self.start_xy}")


@dataclass(frozen=True)
class LabellingConfig:
    """Who labels what after each mission."""

    strategy: str = "semi"
    """``full`` dense human labels; ``semi`` sparse human + sparse pseudo; ``self`` pseudo
    labels only, after an in-domain warm-up on a few dense human-labelled images."""
    human_alpha: int = 1000
    """Sparse human labels: pixels per image drawn at random from the top human_beta."""
    human_beta: float = 0.05
    """Fraction of pixels with the highest region impurity to draw human labels from."""
    pseudo_alpha: int = 1000
    """Sparse pseudo labels: pixels per image drawn from the lowest-uncertainty pseudo_beta."""
    pseudo_beta: float = 0.05
    """Fraction of observed pixels with the lowest map uncertainty to draw pseudo labels from."""
    self_warmup_images: int = 8
    """``self`` only: dense human-labelled images (random poses in the flown area) used to
    adapt the pre-trained model before the first mission; counted as label cost."""

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ConfigError(
                f"unknown strategy {self.strategy!r}; choose one of {', '.join(STRATEGIES)}"
            )


@dataclass(frozen=True)
class EvaluationConfig:
    """The held-out test: a strip of the scene that is never flown."""

    test_fraction: float = 0.25
    """Share of the scene's width kept as the test area (its eastern strip)."""
    num_images: int = 24
    """Test images rendered at random poses over the test area (the same in every mission)."""
    altitude_m: float = 30.0
    """Altitude of the test images, metres above the datum."""


@dataclass(frozen=True)
class PretrainConfig:
    """Source-domain pre-training (stands in for the reference's Cityscapes pre-training)."""

    scene: str = "source"
    """Scene recipe or folder of the source domain."""
    image_size: int = 96
    """Side of the pre-training images, px: centre crops of the mission camera's view (the
    same metres per pixel), about 4x cheaper per step than 200 px frames. Measured on the
    2-core CPU: 800 steps on 96 px crops reach a validation mIoU of ~0.48 in ~3 minutes,
    where 320 steps on 128 px full frames reached ~0.24."""
    num_train: int = 128
    """Training images rendered at random poses."""
    num_val: int = 16
    """Validation images (early stopping)."""
    altitude_range_m: tuple[float, float] = (25.0, 40.0)
    """Altitudes of the random poses, metres above the datum."""
    epochs: int = 50
    """Training epochs (early stopping may end sooner)."""

    def checkpoint(
        self, model_preset: str, image_size: int, progress: bool = True, out=None
    ) -> Path:
        """The pre-trained checkpoint of these settings for ``model_preset`` and mission
        images of ``image_size`` px (cached; trained on first use, or written to ``out``)."""
        from semial.pretrain import pretrained_checkpoint

        return pretrained_checkpoint(
            model_preset,
            self.scene,
            image_size=image_size,
            num_train=self.num_train,
            num_val=self.num_val,
            altitude_range_m=self.altitude_range_m,
            epochs=self.epochs,
            crop_size=min(self.image_size, image_size),
            progress=progress,
            out=out,
        )


@dataclass(frozen=True)
class CampaignConfig:
    """Everything that decides a campaign's results."""

    preset: str = "quick"
    """The preset this config started from (for the record)."""
    scene: str = "default"
    """Scene folder or recipe name (``default`` is the embedded target-style town)."""
    planner: str = "frontier"
    """Planner name (see ``semial.planning.PLANNERS``)."""
    planner_options: dict = field(default_factory=dict)
    """Fields of the planner's config to change from its defaults."""
    missions: int = 4
    """Number of missions, each followed by labelling, re-training and evaluation."""
    seed: int = 0
    """Seed of everything random in the run."""
    model: str = "cpu"
    """Model preset (``semial.model.MODEL_PRESETS``): network, MC dropout, training."""
    epochs: int = 7
    """Re-training epochs after each mission (early stopping may end sooner). 7 keeps the
    quick demo (4 missions of ``semi``, 200+ training images by the last) within 10 minutes
    on a 2-core CPU; 10 took ~11.5."""
    min_steps_per_epoch: int = 10
    """At least this many optimizer steps per epoch, however few images there are yet (with
    a dozen images an epoch is otherwise 2 steps, and re-training changes nothing)."""
    retrain: str = "pretrained"
    """``pretrained``: re-train from the pre-trained checkpoint after each mission (the
    reference); ``finetune``: continue from the current model."""
    mission: MissionConfig = field(default_factory=MissionConfig)
    labelling: LabellingConfig = field(default_factory=LabellingConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    map: VoxelMapConfig = field(default_factory=VoxelMapConfig)

    def __post_init__(self) -> None:
        if self.missions < 1:
            raise ConfigError(f"missions must be at least 1, got {self.missions}")
        if self.retrain not in ("pretrained", "finetune"):
            raise ConfigError(f"retrain is 'pretrained' or 'finetune', got {self.retrain!r}")

    def validate(self) -> None:
        """Checks against the registries (planners, model presets, planner options);
        called before a run touches its folder."""
        from semial.model.presets import MODEL_PRESETS
        from semial.planning import PLANNERS

        if self.planner not in PLANNERS:
            raise ConfigError(
                f"unknown planner {self.planner!r}; known planners: {', '.join(sorted(PLANNERS))}"
            )
        if self.model not in MODEL_PRESETS:
            raise ConfigError(
                f"unknown model preset {self.model!r}; known: {', '.join(sorted(MODEL_PRESETS))}"
            )
        from semial.planning import planner_config

        planner_config(self.planner, **self.planner_options)

    def to_dict(self) -> dict:
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> CampaignConfig:
        return from_plain(cls, data)


PRESETS: dict[str, CampaignConfig] = {
    "smoke": CampaignConfig(
        preset="smoke",
        scene="smoke",
        missions=2,
        epochs=4,
        mission=MissionConfig(budget_s=90.0, altitude_m=25.0, image_size=96, start_xy=(0.2, 0.2)),
        labelling=LabellingConfig(human_alpha=300, pseudo_alpha=300, self_warmup_images=2),
        evaluation=EvaluationConfig(num_images=6, altitude_m=25.0),
        pretrain=PretrainConfig(
            scene="smoke-source", image_size=64, num_train=48, num_val=4, epochs=20
        ),
        map=VoxelMapConfig(resolution_xy=0.5, resolution_z=0.5),
    ),
    "quick": CampaignConfig(preset="quick"),
    "paper": CampaignConfig(
        preset="paper",
        missions=10,
        model="paper",
        epochs=100,
        mission=MissionConfig(budget_s=1800.0, altitude_m=30.0, image_size=400),
        evaluation=EvaluationConfig(num_images=100),
        pretrain=PretrainConfig(image_size=400, num_train=400, num_val=50, epochs=50),
        map=VoxelMapConfig(resolution_xy=0.15, resolution_z=0.3),
    ),
}
"""Campaign presets by name."""


def campaign_preset(name: str) -> CampaignConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None


def with_overrides(config: CampaignConfig, overrides: dict) -> CampaignConfig:
    """``config`` with some (nested) fields replaced; unknown keys raise ConfigError that
    names the keys that exist."""
    data = to_plain(config)

    def merge(base: dict, new: dict, where: str) -> dict:
        out = dict(base)
        for key, value in new.items():
            if (
                isinstance(value, dict)
                and isinstance(base.get(key), dict)
                and key != "planner_options"
            ):
                out[key] = merge(base[key], value, f"{where}.{key}")
            else:
                out[key] = value
        return out

    merged = merge(data, overrides, "config")
    return dataclasses.replace(from_plain(CampaignConfig, merged))
