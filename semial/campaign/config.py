"""Campaign configuration: every setting of a run, saved as ``config.toml`` beside it.

Presets are plain values (``PRESETS``): ``smoke`` (a tiny campaign, minutes in CI),
``quick`` (the CPU default), ``study`` (the reference protocol at CPU scale), ``places``
(the study's protocol on the world that varies by place) and ``paper``
(the reference's numbers: 10 missions of 1800 s at 30 m, 400 px images, the full-width
network; for a GPU). Overrides from the command line or a file are applied with
:func:`with_overrides`.

Configs are validated completely when they are built (pydantic dataclasses, strict; see
:mod:`semial.config_io`): types, tuple lengths, ranges and choices per field, then the
cross-field checks of ``CampaignConfig.__post_init__`` (altitudes inside the flight limits,
known planner, planner options and model preset). So a bad value is refused before
pre-training, Ray, or any folder is touched.
"""

from __future__ import annotations

import os
from dataclasses import field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field
from pydantic.dataclasses import dataclass

from semial.campaign.upgrade import refuse_legacy_overrides
from semial.config_io import STRICT, ConfigError, from_plain, to_plain
from semial.labelling.config import ClickConfig, LabelCostConfig, LabellingConfig
from semial.labelling.strategies import STRATEGIES
from semial.mapping import VoxelMapConfig
from semial.planning.paths import PathPlannerConfig
from semial.pretrain import PretrainConfig
from semial.registry import PluginError
from sim3d.flight import FlightConfig

if TYPE_CHECKING:
    from sim3d.scene import Scene

__all__ = [
    "CampaignConfig",
    "ClickConfig",
    "EvaluationConfig",
    "KnowledgeConfig",
    "LabelCostConfig",
    "LabellingConfig",
    "MissionConfig",
    "PRESETS",
    "PRESET_DESCRIPTIONS",
    "PretrainConfig",
    "PATH_KEYS",
    "RetrainingConfig",
    "absolute_paths",
    "campaign_areas",
    "campaign_preset",
    "check_classes",
    "flown_area",
    "merge_overrides",
    "resolve_threads",
    "with_overrides",
]

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
Positive = Annotated[float, Field(gt=0.0)]


@dataclass(frozen=True, config=STRICT)
class MissionConfig:
    """One flight."""

    budget_s: Annotated[float, Field(gt=0.0, le=86_400.0)] = 300.0
    """Flight-time budget of each mission, seconds (> 0, at most a day: a larger one would
    overflow the flight-time sums rather than describe a real vehicle)."""
    altitude_m: Positive = 30.0
    """Flight altitude above the datum, metres (the reference's 30 m): every planner flies
    here unless ``altitude_choice``; inside the flight limits (``flight.min_altitude_m`` ..
    ``flight.max_altitude_m``)."""
    altitude_choice: bool = False
    """Let planners choose among their own altitudes (frontier, optimisation, sampling);
    False (the reference protocol): all fly at ``altitude_m``, so that altitude is not
    confounded with the planner in a comparison."""
    starts: tuple[tuple[Fraction, Fraction], ...] = ((0.05, 0.95), (0.95, 0.95), (0.05, 0.05))
    """Start positions as fractions (x, y) of the flown area's extent; a run starts every
    mission at ``starts[seed % len(starts)]``, so each seed has its own start, the same for
    every planner and strategy (default: the reference's top-left, top-right and
    bottom-left corners, 30 m in on a 600 m area)."""
    image_size: Annotated[int, Field(ge=16, le=4096)] = 200
    """Side of the square camera images, px (the network sees them as they are)."""
    fov_deg: Annotated[float, Field(gt=0.0, lt=180.0)] = 90.0
    """Horizontal (= vertical) field of view of the camera, degrees, in (0, 180)."""
    stream_interval_s: Annotated[float, Field(ge=0.0)] = 6.0
    """Also capture an image every this many seconds along each leg; they are fused into
    the map and used as pseudo-labelled images (0: images at waypoints only)."""
    max_waypoints: Annotated[int, Field(ge=1)] = 100
    """Safety cap on waypoints per mission."""

    def __post_init__(self) -> None:
        if not self.starts:
            raise ValueError("starts: give at least one start position (x, y)")


@dataclass(frozen=True, config=STRICT)
class EvaluationConfig:
    """The held-out test: an area that is never flown, seen in nadir views."""

    scene: str | None = None
    """Scene folder or recipe of the test area (a separate town with the flown one's kind of
    content); None: a held-out area of the campaign's scene, which is then not flown: the
    strip of ``test_fraction`` along its ``test_side``, or ``test_rect``."""
    test_fraction: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.25
    """Without ``scene``: share of the scene's width (``test_side`` east or west) or height
    (north or south) kept as the test area, in (0, 1)."""
    test_side: Literal["east", "west", "north", "south"] = "east"
    """Without ``scene``: the side of the scene whose strip is the test area; the flown
    area is the rest."""
    test_rect: tuple[float, float, float, float] | None = None
    """Without ``scene``, in place of a strip: the test area as a rectangle (xmin, ymin,
    xmax, ymax) in metres of the scene frame (x east, y north from its south-west corner);
    the flown area is then the largest of the four strips of the scene beside it (west,
    east, south or north of it), which does not overlap it."""
    num_images: Annotated[int, Field(ge=1)] = 24
    """Test images rendered at random nadir poses over the test area (the same in every
    mission and run), each view wholly inside the area."""
    altitude_m: Positive = 30.0
    """Altitude of the test images, metres above the datum."""
    random_yaw: bool = False
    """Random yaw of the test views; False: north-up, as the mission's images."""
    layout: Literal["random", "tiled"] = "random"
    """``random``: ``num_images`` views at random poses (they overlap, and a few views can
    hold most of a rare class); ``tiled``: every footprint of a grid of non-overlapping
    north-up footprints that tiles the test area, so every place is in one view and the
    footprints' class mix on the ground is the area's (``num_images`` and ``random_yaw``
    are then not used). The images' pixel mix still differs: seen at an angle, tall
    objects hide the ground behind them."""
    retrainings: Annotated[int, Field(ge=0, le=10)] = 0
    """Evaluation re-trainings: at each mission of ``retrain_missions`` the mission's
    training set (with the validation set the campaign's own re-training used) is also
    re-trained from the pre-trained model at this many other training seeds
    (:func:`semial.campaign.seeds.evaluation_seed`), each scored on the test images; the
    row's ``eval_miou`` is the mean test mIoU of those and the campaign's own, which scores
    the data a campaign collected rather than one re-training's luck. The campaign's model,
    which guides its next mission, is the same with them as without. 0: none."""
    retrain_missions: Literal["middle_and_last", "last", "every"] = "middle_and_last"
    """The missions of the evaluation re-trainings: the middle one (``(missions - 1) //
    2``) and the last, the last only, or every mission."""

    def evaluates(self, mission: int, missions: int) -> bool:
        """Whether mission ``mission`` (0-based) of ``missions`` has evaluation
        re-trainings."""
        if self.retrainings == 0:
            return False
        last = mission == missions - 1
        return {
            "every": True,
            "last": last,
            "middle_and_last": last or mission == (missions - 1) // 2,
        }[self.retrain_missions]

    def __post_init__(self) -> None:
        if self.scene is not None and (self.test_side != "east" or self.test_rect is not None):
            key = "test_rect" if self.test_rect is not None else "test_side"
            raise ValueError(
                f"{key}: a held-out area of the campaign's scene, but evaluation.scene "
                f"{self.scene!r} names a test scene; set evaluation.scene=none to hold one out"
            )
        if self.test_rect is not None:
            x0, y0, x1, y1 = self.test_rect
            if not (0 <= x0 < x1 and 0 <= y0 < y1):
                raise ValueError(
                    f"test_rect: {list(self.test_rect)} must be [xmin, ymin, xmax, ymax] "
                    "metres with 0 <= xmin < xmax and 0 <= ymin < ymax"
                )

    def areas(self, scene: Scene) -> tuple[Scene, Scene]:
        """(flown area, test area) of ``scene`` for a held-out test area (``scene`` None):
        the strip of ``test_fraction`` along ``test_side``, or ``test_rect``; each a
        sub-scene in its own frame, its offset in ``scene``'s in ``meta["offset_m"]``."""
        if self.test_rect is not None:
            return scene.hold_out(*self.test_rect)
        return scene.split(self.test_fraction, self.test_side)

    def held_out_area(self, scene_spec: str) -> str:
        """The held-out test area in words, for messages: "the eastern 25% of 'town'"."""
        if self.test_rect is not None:
            x0, y0, x1, y1 = self.test_rect
            return f"the rectangle x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m of {scene_spec!r}"
        return f"the {self.test_side}ern {self.test_fraction:.0%} of {scene_spec!r}"


@dataclass(frozen=True, config=STRICT)
class RetrainingConfig:
    """How the network is re-trained after each mission, the same for every strategy. The
    fields reach ``semial.training.TrainConfig`` under the same names, except ``steps`` and
    ``validate_every``, which become its ``epochs`` x ``steps_per_epoch``
    (``semial.campaign.campaign.retrain_config``); the model preset gives the rest."""

    start: Literal["pretrained", "finetune"] = "pretrained"
    """``pretrained``: re-train from the pre-trained checkpoint after each mission (the
    reference); ``finetune``: continue from the current model."""
    steps: Annotated[int, Field(ge=1)] = 600
    """Most optimizer steps of each re-training (the one-cycle schedule is planned for
    them); early stopping usually ends sooner."""
    schedule: Literal["one_cycle", "plateau"] = "one_cycle"
    """Learning-rate schedule: ``one_cycle`` planned for ``steps``, or ``plateau``: the
    rate lowered tenfold whenever ``patience`` validations bring no better validation mIoU,
    stopped at the third plateau, so re-training runs to convergence and ``steps`` only
    caps it."""
    validate_every: Annotated[int, Field(ge=1)] = 25
    """Optimizer steps between two validations (the early-stopping check); with
    ``validate_every_passes`` the least steps between two."""
    validate_every_passes: Annotated[float, Field(ge=0.0)] = 0.0
    """Validate at least every this many passes over the training images
    (``TrainConfig.passes_per_epoch``), so that ``patience`` is a number of passes
    whatever the training set's size; 0: every ``validate_every`` steps, whatever the
    size (a large set then gets fewer passes before each rate drop)."""
    budget_passes: Annotated[float, Field(ge=0.0)] = 0.0
    """The step cap grows with the data: at least this many passes over the training
    images (``TrainConfig.budget_passes``); 0: ``steps`` whatever the size."""
    patience: Annotated[int, Field(ge=1)] = 6
    """Stop after this many validations without a better validation mIoU (the best weights
    are kept): re-training runs to convergence, not to a step count."""
    keep: Literal["best", "last_plateau"] = "best"
    """Whose weights a re-training keeps: ``best``, the best validation of the whole run
    (the reference), or ``last_plateau``, the best since the plateau schedule's last rate
    drop (``TrainConfig.keep``: a peak-rate model has not converged)."""
    class_weighting: Literal["none", "inverse_sqrt"] = "none"
    """Per-class pixel weights of the loss: ``none`` (the reference) or ``inverse_sqrt``
    (rare classes weigh more; see ``TrainConfig.class_weighting``)."""
    frozen_blocks: Annotated[int, Field(ge=0, le=16)] = 0
    """Keep the first this many of the encoder's 16 blocks at their pre-trained weights;
    0: everything is re-trained (the reference)."""
    replay: str | None = None
    """Earlier images to replay: a buffer file (.npz, written by a deployment sequence's
    memory, :mod:`semial.continual.memory`) whose images join, with their human and pseudo
    labels, the training set of every re-training. They cost no new labels and are not
    counted in the run's label figures or ``train_images``; None: no replay."""
    keep_training_set: bool = False
    """Save the last mission's training set as ``training/mission_NN.npz`` (images, labels,
    label sources): what a sequence's memory chooses from."""

    def __post_init__(self) -> None:
        if self.validate_every > self.steps:
            raise ValueError(
                f"validate_every: {self.validate_every} steps exceed steps {self.steps}"
            )

    @property
    def budget(self) -> int:
        """The steps a re-training may take before ``budget_passes`` and
        ``validate_every_passes`` scale it with the data: ``steps`` rounded down to whole
        validation intervals (at least one)."""
        return max(1, self.steps // self.validate_every) * self.validate_every


@dataclass(frozen=True, config=STRICT)
class KnowledgeConfig:
    """What the informative planners know before they map a world (issue 31: planning that
    knows what was learnt; :mod:`semial.campaign.knowledge`). Off by default."""

    prior: Literal["none", "overview"] = "none"
    """``overview``: before the first mission, the starting model (in a sequence, the one
    the last deployment ended with) predicts on a coarse overview of the flown area (the
    satellite or archive image a team has before it flies: nadir tiles at the mission
    altitude rendered ``overview_coarsening`` times coarser and scaled back up), and the
    planners value unknown space by its MC uncertainty there; ``none``: unknown space is
    worth the same everywhere."""
    overview_coarsening: Annotated[int, Field(ge=1, le=16)] = 4
    """How much coarser the overview's ground sampling is than the mission camera's (4:
    1.2 m per pixel at the default 30 m altitude, 90 degree, 200 px camera)."""
    buffer_weight: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    """With ``retraining.replay``: what one buffer image showing only class c is worth as
    in-world training images of each observed voxel of class c (0: the buffer is not
    counted, as without a buffer); views of what the buffer covers then score less."""


@dataclass(frozen=True, config=STRICT)
class CampaignConfig:
    """Everything that decides a campaign's results."""

    preset: str = "quick"
    """The preset this config started from (for the record)."""
    scene: Annotated[str, Field(min_length=1)] = "default"
    """Scene folder or recipe name (``default`` is the embedded target-style town)."""
    planner: str = "frontier"
    """Planner name: one of ``semial.planning.PLANNERS`` (``semial list planners``), or one
    of your own as ``"module:Class"`` (docs/how-to/extend.md); how each is set up per
    mission: :mod:`semial.campaign.protocol`."""
    planner_options: dict[str, Any] = field(default_factory=dict)
    """Fields of the planner's config to change from its defaults."""
    missions: Annotated[int, Field(ge=1)] = 4
    """Number of missions, each followed by labelling, re-training and evaluation."""
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    """Seed of everything random in the run, 0 .. 2**32 - 1 (seeds derived from it for
    torch must fit in 64 bits)."""
    model: str = "cpu"
    """Model preset (``semial.training.MODEL_PRESETS``): network, MC dropout, training."""
    validation_images: Annotated[int, Field(ge=1)] = 16
    """Validation set of early stopping: this many densely human-labelled images at random
    nadir poses over the flown area, fixed per seed and the same for every planner and
    strategy (the reference's fixed validation split); reported apart from the label cost
    of the collected images."""
    validation_layout: Literal["random", "stratified"] = "random"
    """Where the validation views lie: ``random`` poses, or ``stratified``: one view at a
    random position in each cell of a near-square grid over the flown area, so that the
    set spreads over the whole area (every district of a town) instead of clumping."""
    validation: Literal["dense", "held_out"] = "dense"
    """Which labels early stopping and the choice of the kept weights read
    (:mod:`semial.labelling.validation`): ``dense``, the reference's ``validation_images``
    dense views (labels the campaign never paid for; a report adds them to its human
    labels), or ``held_out``: ``validation_share`` of each mission's human-labelled
    waypoint images, with the labels the strategy gave them, never trained on (``self``:
    that share of its warm-up images)."""
    validation_share: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.2
    """``held_out``: the share of each mission's waypoint images held out (at least one of
    two or more, never all)."""
    threads: Annotated[int, Field(ge=0, le=1024)] = 0
    """Torch threads of the run (float sums, hence results, depend on it); 0: the cores
    this process may use, resolved when the run folder is created and saved there."""
    precision: Literal["auto", "float32", "bfloat16"] = "float32"
    """Arithmetic of the network in pre-training, re-training and MC inference: ``float32``,
    ``bfloat16`` (convolutions under autocast; losses, softmax and MC sums in float32), or
    ``auto``: bfloat16 where the device computes it natively (a CPU with AVX-512 BF16 or
    AMX, a GPU that supports it), else float32; resolved when the run folder is created and
    saved there, so a resume keeps it (``semial.model.device.resolve_precision``)."""
    retraining: RetrainingConfig = field(default_factory=RetrainingConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    knowledge: KnowledgeConfig = field(default_factory=KnowledgeConfig)
    labelling: LabellingConfig = field(default_factory=LabellingConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    map: VoxelMapConfig = field(default_factory=VoxelMapConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    """Vehicle limits (speed, acceleration, altitude limits, clearance)."""
    paths: PathPlannerConfig = field(default_factory=PathPlannerConfig)
    """How collision-free legs are planned (OMPL planner, work limits)."""

    def __post_init__(self) -> None:
        # Planners are imported here, not at module level: they pull in heavy libraries.
        from semial.campaign.protocol import mission_planner
        from semial.planning import PLANNERS, MissionSetup
        from semial.training.presets import MODEL_PRESETS

        for key, registry, name in (
            ("planner", PLANNERS, self.planner),
            ("labelling.strategy", STRATEGIES, self.labelling.strategy),
        ):
            try:
                registry.get(name)
            except PluginError as err:
                raise ConfigError(f"{key}: {err}") from None
        if self.model not in MODEL_PRESETS:
            raise ConfigError(
                f"model: unknown model preset {self.model!r}; known: "
                f"{', '.join(sorted(MODEL_PRESETS))}"
            )
        if self.evaluation.retrainings and self.retraining.start != "pretrained":
            raise ConfigError(
                "evaluation.retrainings: evaluation re-trainings start from the pre-trained "
                "model, as the campaign's own must for them to score the same data alike; "
                'set retraining.start = "pretrained" or evaluation.retrainings = 0'
            )
        lo, hi = self.flight.min_altitude_m, self.flight.max_altitude_m
        for key, value in (
            ("mission.altitude_m", self.mission.altitude_m),
            ("evaluation.altitude_m", self.evaluation.altitude_m),
        ):
            if not lo <= value <= hi:
                raise ConfigError(
                    f"{key}: {value} m lies outside the flight limits {lo} .. {hi} m "
                    "(flight.min_altitude_m, flight.max_altitude_m)"
                )
        # The planner's options and its per-mission hook, tried now: a bad option or a
        # planner without the hook fails here, not mid-campaign.
        setup = MissionSetup(
            0, np.zeros(3), (100.0, 100.0), self.mission.altitude_m, self.mission.altitude_choice
        )
        mission_planner(self.planner, self.planner_options, setup)

    def to_dict(self) -> dict:
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> CampaignConfig:
        """The config of plain data (a ``config.toml``, current: an earlier semial's is
        brought up to date once by ``semial upgrade``, :mod:`semial.campaign.upgrade`)."""
        return from_plain(cls, data)


def flown_area(config: CampaignConfig) -> Scene:
    """The area a campaign of ``config`` flies (as :func:`campaign_areas` gives it, without
    loading a test scene): its scene, or the scene less its held-out test area."""
    from sim3d.recipes import resolve_scene

    scene = resolve_scene(config.scene)
    return scene if config.evaluation.scene is not None else config.evaluation.areas(scene)[0]


def campaign_areas(config: CampaignConfig) -> tuple[Scene, Scene, Scene]:
    """The scene of ``config``, the area flown and the test area: a held-out area of the
    scene (``evaluation.scene`` None: a strip or a rectangle, ``EvaluationConfig.areas``)
    or the whole scene and a test scene of the same classes."""
    from sim3d.recipes import resolve_scene

    e = config.evaluation
    scene = resolve_scene(config.scene)
    if e.scene is None:
        return scene, *e.areas(scene)
    test_area = resolve_scene(e.scene)
    if test_area.classes != scene.classes:
        raise ValueError(f"the test scene {e.scene!r} has other classes than {config.scene!r}")
    return scene, scene, test_area


def check_classes(config: CampaignConfig) -> None:
    """SceneError, before anything runs, where the classes of the scenes a campaign uses
    differ: its test scene's, or those of the model it starts from (the pre-training
    scene's, or the ``pretrain.weights`` checkpoint's names) from the flown scene's. An own
    class table pre-trains on a recipe that names the same class file."""
    from semial.model import load_checkpoint
    from sim3d.recipes import scene_classes
    from sim3d.scene import SceneError

    names = scene_classes(config.scene).names
    p = config.pretrain
    if config.evaluation.scene is not None:
        test = scene_classes(config.evaluation.scene).names
        if test != names:
            raise SceneError(
                f"the test scene {config.evaluation.scene!r} has the classes "
                f"{', '.join(test)}, the scene {config.scene!r} {', '.join(names)}; score it on "
                "a scene of its classes, or on a held-out area of its own (evaluation.scene=none)"
            )
    if p.weights is not None:
        start, where = load_checkpoint(p.weights).class_names, f"the weights {p.weights!r}"
    else:
        start, where = scene_classes(p.scene).names, f"the pre-training scene {p.scene!r}"
    if start and tuple(start) != names:
        raise SceneError(
            f"the scene {config.scene!r} has the classes {', '.join(names)}, but {where} "
            f"{', '.join(start)}: the model would predict other classes. Pre-train on a recipe "
            'that names the scene\'s class file (classes = "..." in the recipe; '
            "--set pretrain.scene=RECIPE.toml), or give weights of these classes "
            "(pretrain.weights); docs/how-to/own-data.md"
        )


PATH_KEYS = (
    "scene",
    "evaluation.scene",
    "pretrain.scene",
    "pretrain.weights",
    "retraining.replay",
)
"""The config keys that may name a file or folder (the scene keys also a recipe name)."""


def absolute_paths(config: CampaignConfig, base: str | os.PathLike | None = None) -> CampaignConfig:
    """``config`` with every file and folder it names (:data:`PATH_KEYS`) as an absolute
    path, relative ones taken against ``base`` (default: the working folder): what a run
    folder keeps, so that it reads the same from any folder and after it is moved. Scene
    keys follow :func:`sim3d.recipes.absolute_spec` (a recipe name stays a name); the start
    weights (``~`` expanded, as they are read) and the replay buffer are always paths."""
    from sim3d.recipes import absolute_spec

    here = Path(base or Path.cwd())

    def file(path: str | None, user: bool = False) -> str | None:
        if path is None:
            return None
        return os.path.abspath(here / (Path(path).expanduser() if user else Path(path)))

    e, p, r = config.evaluation, config.pretrain, config.retraining
    return replace(
        config,
        scene=absolute_spec(config.scene, here),
        evaluation=replace(e, scene=None if e.scene is None else absolute_spec(e.scene, here)),
        pretrain=replace(p, scene=absolute_spec(p.scene, here), weights=file(p.weights, True)),
        retraining=replace(r, replay=file(r.replay)),
    )


def resolve_threads(threads: int) -> int:
    """The torch thread count a run uses: ``threads``, or with 0 the cores this process
    may run on."""
    return threads if threads > 0 else len(os.sched_getaffinity(0))


_STUDY = CampaignConfig(
    preset="study",
    scene="study",
    missions=6,
    retraining=RetrainingConfig(
        # Re-training to convergence (docs/results/retraining/README.md): a one-cycle
        # schedule of 400 steps ended 48 of 54 re-trainings at its budget, still gaining
        # (most for the planner with the most images), and a longer one-cycle with early
        # stopping stopped at its peak rate (frontier seed 1: 0.634 -> 0.551). The plateau
        # schedule stopped on its own after ~1050 steps with a higher test mIoU; 2000 steps
        # only cap it.
        steps=2000,
        schedule="plateau",
        validate_every=20,
        patience=5,
        # Patience in passes over the data, a cap that grows with it (issue 44, the
        # pre-registered probe in docs/results/retraining/): with validation every 20 steps
        # a 320-view set got 2.5 passes before each rate drop and scored below 160 views
        # (0.665 vs 0.682); validated every max(20 steps, 2 passes), capped at max(2000
        # steps, 150 passes), 40 / 160 / 320 views score 0.644 / 0.697 / 0.735.
        validate_every_passes=2.0,
        budget_passes=150.0,
        # The best validation since the last rate drop, not of the whole run (issue 44, the
        # world gate's third run, docs/results/world/): on 8 held-out views one lucky
        # validation at the peak rate was kept over every converged one (test 0.527 against
        # 0.641 for the same run's last plateau); over the 8 other trainings where the two
        # rules differ, +0.004 [+0.000, +0.007] test mIoU, so the pre-registered rule took it.
        keep="last_plateau",
        # A deviation from the reference's plain cross entropy: at this scale (200 px, the
        # half-width network, <= 400 steps) cars and clutter are barely learned without it
        # (IoU 0.11 and 0.01 after 400 steps on 64 dense images), which caps the mIoU near
        # 0.54 and leaves the comparison no headroom; with it 0.36 and 0.15 (mIoU 0.59).
        class_weighting="inverse_sqrt",
    ),
    # bfloat16 where the CPU has it (docs/results/retrain-speed/README.md): at three
    # training seeds its test mIoU stayed within the float32 re-training's noise
    # (0.647 +- 0.015 against 0.637 +- 0.023) at 1.37x the speed on one core.
    precision="auto",
    mission=MissionConfig(budget_s=600.0, stream_interval_s=10.0),
    evaluation=EvaluationConfig(scene="study-test", num_images=100),
    pretrain=PretrainConfig(num_train=256, num_val=32, epochs=60),
)
"""The ``study`` preset; ``places`` is it on another world."""

PRESETS: dict[str, CampaignConfig] = {
    "smoke": CampaignConfig(
        preset="smoke",
        scene="smoke",
        missions=2,
        retraining=RetrainingConfig(steps=40, validate_every=10, patience=2),
        validation_images=4,
        mission=MissionConfig(budget_s=90.0, altitude_m=25.0, image_size=96),
        labelling=LabellingConfig(self_warmup_images=2),
        evaluation=EvaluationConfig(num_images=6, altitude_m=25.0),
        pretrain=PretrainConfig(
            scene="smoke-source", crop_size=64, num_train=48, num_val=4, epochs=20
        ),
        map=VoxelMapConfig(resolution_xy=0.5, resolution_z=0.5),
    ),
    "quick": CampaignConfig(
        preset="quick",
        retraining=RetrainingConfig(steps=200, validate_every=20, patience=3),
        evaluation=EvaluationConfig(scene="default-test", num_images=48),
    ),
    "study": _STUDY,
    # The study's protocol on the places world (issue 29; docs/results/world/): a town whose
    # appearance and content vary by place, pre-trained on a source town that lacks its
    # industry, construction, depot and parking content; scored on a test town tiled by
    # non-overlapping footprints, stopped early on 49 stratified views.
    "places": replace(
        _STUDY,
        preset="places",
        scene="places",
        validation_images=49,
        validation_layout="stratified",
        # Every label the study uses is counted (issue 44): a fifth of each mission's
        # human-labelled images validates, with the strategy's own labels, never trained
        # on; the reference's 49 dense views (1.96 M labels no campaign pays for) are
        # validation = "dense".
        validation="held_out",
        evaluation=EvaluationConfig(scene="places-test", layout="tiled"),
        pretrain=replace(_STUDY.pretrain, scene="places-source"),
    ),
    "paper": CampaignConfig(
        preset="paper",
        scene="paper",
        missions=10,
        model="paper",
        # plateau as the study: early stopping never at the peak rate
        retraining=RetrainingConfig(steps=5000, schedule="plateau", validate_every=100, patience=5),
        validation_images=50,
        mission=MissionConfig(
            budget_s=1800.0, altitude_m=30.0, image_size=400, stream_interval_s=5.0
        ),
        evaluation=EvaluationConfig(scene="paper-test", num_images=100),
        pretrain=PretrainConfig(crop_size=400, num_train=400, num_val=50, epochs=50),
        map=VoxelMapConfig(resolution_xy=0.15, resolution_z=0.3),
    ),
}
"""Campaign presets by name."""

PRESET_DESCRIPTIONS = {
    "smoke": "seconds: a 120 m town, 96 px images, 2 short missions (tests, CI)",
    "quick": "minutes on a laptop CPU: the default town, 4 missions of 300 s",
    "study": "the reference protocol at CPU scale on the procedural town (docs/results/study-town)",
    "places": "the study's protocol on the world that varies by place (docs/results/study)",
    "paper": "the reference's numbers: 10 missions of 1800 s, 400 px, full width (a GPU)",
}
"""One line per preset, for ``semial list presets``."""


def campaign_preset(name: str) -> CampaignConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None


def merge_overrides(base: dict, new: dict) -> dict:
    """``base`` with ``new``'s keys set, tables merged key by key (``planner_options`` is
    replaced as a whole: its keys depend on the planner)."""
    out = dict(base)
    for key, value in new.items():
        nested = isinstance(value, dict) and isinstance(base.get(key), dict)
        if nested and key != "planner_options":
            out[key] = merge_overrides(base[key], value)
        else:
            out[key] = value
    return out


def with_overrides(config: CampaignConfig, overrides: dict) -> CampaignConfig:
    """``config`` with some (nested) fields replaced; unknown keys and values that are not
    allowed raise ConfigError naming the key.

    The test set follows the flown scene: overrides that change ``scene`` but name no
    ``evaluation.scene`` score the campaign on a held-out strip of the new scene
    (``evaluation.scene`` None), not on the test town the preset chose for its own scene (a
    user's imported scene was scored on a procedural town before, silently)."""
    if not isinstance(overrides, dict):
        raise ConfigError(f"overrides must be a table of config keys, got {overrides!r}")
    refuse_legacy_overrides(overrides)
    merged = merge_overrides(to_plain(config), overrides)
    evaluation = overrides.get("evaluation")
    names_test = isinstance(evaluation, dict) and "scene" in evaluation
    scored_on = merged.get("evaluation", {})
    moved = "scene" in overrides and overrides["scene"] != config.scene and not names_test
    if moved and isinstance(scored_on, dict):  # not a table: from_plain names the key
        merged["evaluation"] = {**scored_on, "scene": None}
    return from_plain(CampaignConfig, merged)
