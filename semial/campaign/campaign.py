"""A campaign: M missions, each followed by labelling, re-training, re-fusing all stored
images into a fresh map with the new model (the informed map prior), and evaluation on a
held-out test area that is never flown.

Each mission is the same named steps (:class:`_Campaign`: ``fly``, ``label``, ``retrain``,
``fuse_again``, ``record``). Same config and seed, same results, also across ``--resume``:
every random draw comes from a stream of :mod:`semial.campaign.seeds` (mission m's from
``[seed, m]``), and the model and map a mission starts from are the ones written to the
run folder by the mission before.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from semial.campaign.config import CampaignConfig, check_classes
from semial.campaign.knowledge import buffer_class_counts, overview_prior
from semial.campaign.mission import FlightPlan, MissionLog, Perception, Sensor, fly_mission
from semial.campaign.protocol import mission_planner
from semial.campaign.records import MissionRow
from semial.campaign.run_folder import RunFolder
from semial.campaign.seeds import (
    CLICK_STREAM,
    HOLDOUT_STREAM,
    WARMUP_STREAM,
    evaluation_seed,
    mission_seed,
    seed_stream,
)
from semial.campaign.tracking import (
    Callbacks,
    CampaignCallback,
    Examples,
    LogFile,
    StatusFile,
    TensorBoardLog,
    time_left_s,
)
from semial.campaign.world import TEST_SEED, World
from semial.config_io import ConfigError
from semial.labelling.clicks import Answers
from semial.labelling.strategies import Strategy, strategy_for
from semial.labelling.training_set import (
    add_training_counts,
    human_seconds,
    label_by_human,
    pseudo_confusion,
    training_set,
)
from semial.labelling.validation import ValidationCost, hold_out, split_held_out, validation_cost
from semial.mapping import VoxelMap, load_map, save_map
from semial.mapping.threads import torch_threads
from semial.metrics import IGNORE_INDEX, score
from semial.model import ERFNet, load_checkpoint, save_checkpoint
from semial.model.device import autocast_of, device_info, native_bfloat16, resolve_device
from semial.planning import MissionSetup, PlanningContext, UnknownPrior
from semial.pretrain import random_poses, render_labelled_set
from semial.provenance import provenance
from semial.storage.arrays import read_arrays
from semial.storage.buffers import load_buffer
from semial.storage.frames import FrameStore
from semial.terminal import make_console, shows_live, sigterm_as_interrupt
from semial.training import MODEL_PRESETS, LabelledSet, Sample, TrainConfig, train
from semial.training.dataset import SOURCE_PSEUDO
from semial.training.trainer import TrainResult
from sim3d.camera import Intrinsics
from sim3d.files import write_atomic
from sim3d.recipes import check_scene

__all__ = [
    "CampaignResult",
    "environment",
    "evaluate_images",
    "evaluate_model",
    "image_uncertainty",
    "pretrained_checkpoint",
    "retrain_config",
    "run_campaign",
    "scene_roles",
]


@dataclass(frozen=True)
class CampaignResult:
    run: Path
    rows: list[dict]


def _predictor(config: CampaignConfig, model: ERFNet):
    preset = MODEL_PRESETS[config.model]
    # Images are rendered at the network's resolution, so no resizing on the way in.
    inference = replace(preset.inference, input_size=None, autocast=autocast_of(config.precision))
    return inference.build(model)


def evaluate_model(config: CampaignConfig, world: World, model: ERFNet) -> dict:
    """The model's scores on the world's test images (MC inference as the campaign's, with
    the fixed test seed): mIoU, accuracy, ECE and per-class IoU (NaN: a class absent)."""
    return evaluate_images(config, world.test_rgb, world.test_labels, model)


def evaluate_images(
    config: CampaignConfig, rgb: np.ndarray, labels: np.ndarray, model: ERFNet
) -> dict:
    """:func:`evaluate_model` on any labelled images: RGB (N, H, W, 3) uint8 at the mission
    camera's size, labels (N, H, W)."""
    probs = _predictor(config, model)(rgb, seed=TEST_SEED).probs
    s = score(labels, probs)
    return {"miou": s.miou, "accuracy": s.accuracy, "ece": s.ece, "iou": list(s.iou)}


def example_images(config: CampaignConfig, world: World, model: ERFNet, n: int = 2) -> Examples:
    """The first ``n`` test images with the model's prediction and uncertainty (MC
    inference as the campaign's, with the fixed test seed), for loggers."""
    out = _predictor(config, model)(world.test_rgb[:n], seed=TEST_SEED)
    return Examples(
        rgb=world.test_rgb[:n],
        truth=world.test_labels[:n],
        prediction=out.labels,
        uncertainty=out.mutual_info,
    )


def image_uncertainty(config: CampaignConfig, model: ERFNet, rgb: np.ndarray) -> np.ndarray:
    """Per image of ``rgb`` (N, H, W, 3), the mean MC-dropout mutual information (nats) of
    the model's prediction, MC inference as the campaign's with the fixed test seed: (N,)."""
    return _predictor(config, model)(rgb, seed=TEST_SEED).mutual_info.mean(axis=(1, 2))


def _planner(config: CampaignConfig, mission: int, world: World, ctx: PlanningContext):
    """Mission ``mission``'s planner, built on ``ctx`` (the world's, with the planners'
    prior knowledge; the map reaches the planner with each step's context)."""
    m = config.mission
    setup = MissionSetup(mission, world.start, world.area.size_m, m.altitude_m, m.altitude_choice)
    return mission_planner(config.planner, config.planner_options, setup).build(ctx)


def retrain_config(config: CampaignConfig, seed: int) -> TrainConfig:
    """The model preset's training with the campaign's ``retraining`` section: at most
    ``steps`` steps (or ``budget_passes`` passes), validated every ``validate_every`` steps
    (or ``validate_every_passes`` passes, whichever is more), stopped after ``patience``
    validations without improvement (``plateau``: after the last of its learning-rate
    drops); the same for every strategy, in the run's precision."""
    r = config.retraining
    return replace(
        MODEL_PRESETS[config.model].training,
        epochs=r.budget // r.validate_every,
        steps_per_epoch=r.validate_every,
        passes_per_epoch=r.validate_every_passes,
        budget_passes=r.budget_passes,
        patience=r.patience,
        schedule=r.schedule,
        keep=r.keep,
        class_weighting=r.class_weighting,
        frozen_blocks=r.frozen_blocks,
        image_size=None,
        autocast=autocast_of(config.precision),
        seed=seed,
    )


def _fuse_again(
    vmap: VoxelMap,
    store: FrameStore,
    perceive: Perception,
    intrinsics: Intrinsics,
    progress: Progress,
    batch: int = 16,
) -> None:
    """Rebuild the map's belief and uncertainty from every stored frame."""
    keys = store.keys()
    task = progress.add_task(f"re-fusing {len(keys)} images", total=len(keys))

    def frames():
        for start in range(0, len(keys), batch):
            chunk = [store.load(k) for k in keys[start : start + batch]]
            probs, unc = perceive(np.stack([f.rgb for f in chunk]))
            for f, p, u in zip(chunk, probs, unc, strict=True):
                yield f.depth, f.pose, intrinsics, p, u
            progress.advance(task, len(chunk))

    vmap.recompute(frames())
    progress.remove_task(task)


def environment(device: torch.device) -> dict:
    """What a run records about where it ran: threads, device (and whether it computes
    bfloat16 natively), code and library versions."""
    return {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "threads": torch.get_num_threads(),
        **device_info(device),
        "native_bfloat16": native_bfloat16(device),
        **provenance(),
    }


def _bar(console: Console) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
        disable=not shows_live(console),  # in a log file, a bar is only blank lines
    )


def scene_roles(config: CampaignConfig) -> list[str]:
    """What the campaign flies, is scored on and pre-trains on, one line each; a warning
    line where an imported scene (a folder) is scored on a procedural test town."""
    e = config.evaluation
    if e.scene is not None:
        test = repr(e.scene)
    elif e.test_rect is not None:
        test = f"a held-out area of {config.scene!r} ({e.held_out_area(config.scene)}, not flown)"
    else:
        share = "width" if e.test_side in ("east", "west") else "height"
        side = "" if e.test_side == "east" else f", its {e.test_side}ern side"
        test = (
            f"a held-out strip of {config.scene!r} ({e.test_fraction:.0%} of its {share}{side}, "
            "not flown)"
        )
    w = config.pretrain.weights
    start = (
        f"starting from the weights {w!r}" if w else f"pre-training on {config.pretrain.scene!r}"
    )
    lines = [f"flying {config.scene!r}; test set: {test}; {start}"]
    imported = (Path(config.scene) / "scene.toml").is_file()
    if imported and e.scene is not None and not (Path(e.scene) / "scene.toml").is_file():
        lines.append(
            f"warning: the imported scene {config.scene!r} is scored on the procedural test "
            f"town {e.scene!r}; set evaluation.scene=none for a held-out strip of its own"
        )
    return lines


def run_campaign(
    config: CampaignConfig | None,
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    on_waypoint: Callable[[int, MissionLog, VoxelMap], None] | None = None,
    console: Console | None = None,
    device: str = "auto",
    wait: bool = False,
    callbacks: Sequence[CampaignCallback] = (),
    tensorboard: bool = True,
) -> CampaignResult:
    """Run (or resume) a campaign into the run folder ``out``; returns its metrics rows.

    Bad input is refused before anything is written: the config is validated when built,
    the scene specs and the device (``auto``: CUDA when available, else the CPU; ``cpu``,
    ``cuda`` or ``cuda:N``; this session's choice, so a resume may move to another machine,
    and every session's device is recorded in state.json) are checked here,
    and the run folder refuses a folder it must not change, or one that another process is
    running (``wait``: wait for that process instead). Torch runs on the config's thread
    count (restored afterwards). SIGTERM stops the run as Ctrl-C does
    (:func:`semial.terminal.sigterm_as_interrupt`, where the caller has no handler of its
    own): it raises :class:`semial.terminal.Terminated` and the loggers record the stop.

    The run folder gets ``log.txt``, ``status.json`` and (``tensorboard``) TensorBoard
    event files (:mod:`semial.campaign.tracking`); ``callbacks`` are called beside them."""
    console = console or make_console(quiet=not progress)
    if config is None:  # a resume: the scenes and files the run folder names are there
        stored = RunFolder.stored_config(out)
        RunFolder.check_paths(out, stored)
    else:
        stored = config
        for spec in (config.scene, config.pretrain.scene, config.evaluation.scene):
            if spec is not None:
                check_scene(spec)
    check_classes(stored)
    where = resolve_device(device)
    with (
        sigterm_as_interrupt(),  # a kill -TERM ends as Ctrl-C: status.json says "stopped"
        RunFolder.open(out, config, resume=resume, force=force, wait=wait, device=where) as run,
        torch_threads(run.config.threads),  # results depend on the thread count
    ):
        loggers: list[CampaignCallback] = [
            LogFile(run.root),
            StatusFile(run.root, run.config.missions, run.state()["missions"]),
        ]
        if tensorboard:
            loggers.append(TensorBoardLog(run.root, run.state()["missions"]))
        hooks = Callbacks([*loggers, *callbacks])
        try:
            rows = _run(run, where, progress, on_waypoint, console, hooks)
        except BaseException as err:
            with contextlib.suppress(Exception):  # a logger never hides what stopped the run
                hooks.on_end(err)
            raise
        hooks.on_end(None)
    return CampaignResult(run.root, rows)


@dataclass
class _Campaign:
    """What the steps of a mission share: the run, its world and model, and what the
    missions so far have built (the map, the human labels, the rows)."""

    run: RunFolder
    world: World
    store: FrameStore
    strategy: Strategy
    device: torch.device
    base: Path
    """The checkpoint every re-training starts from (``retraining.start = "pretrained"``)."""
    model: ERFNet
    vmap: VoxelMap
    human: dict[str, np.ndarray]
    rows: list[dict]
    warm: dict
    replay: list[Sample]
    """Earlier images joining every re-training (``retraining.replay``)."""
    knowledge: dict
    """What the planners are told of earlier learning (``knowledge``): PlanningContext
    fields ``unknown_prior`` and ``class_counts``, each None when off."""
    progress: bool
    console: Console
    on_waypoint: Callable[[int, MissionLog, VoxelMap], None] | None
    callbacks: Callbacks
    held_out: list[str]
    """``validation = "held_out"``: the keys of the waypoint images held out so far."""
    warm_validation: LabelledSet | None
    """``held_out`` with ``self``: its held-out warm-up images (None otherwise)."""
    warm_train: LabelledSet | None
    """``self`` with ``labelling.self_keep_warmup``: the warm-up images it trained on, which
    join every re-training (None otherwise)."""
    val_cost: ValidationCost | None = None
    """The labels of the last re-training's validation set."""
    pseudo_conf: np.ndarray | None = None
    """(K, K) the last training set's pseudo labels against the truth (a measurement)."""
    trained_on: tuple[LabelledSet, LabelledSet | None] | None = None
    """The last re-training's training and validation sets (the evaluation re-trainings
    train on them again)."""

    @property
    def config(self) -> CampaignConfig:
        return self.run.config

    def validation_set(self) -> LabelledSet | None:
        """What the re-training validates on (``CampaignConfig.validation``): the dense
        views, ``self``'s held-out warm-up images, or the held-out waypoint images with
        the labels the strategy gave them (None while none has a labelled pixel)."""
        if self.config.validation == "dense":
            return self.world.validation
        if self.strategy.warms_up:
            return self.warm_validation
        samples = []
        for key in self.held_out:
            frame = self.store.load(key)
            view = (
                self.vmap.render(frame.pose, self.world.intrinsics)
                if self.strategy.needs_map_view
                else None
            )
            labels = self.strategy.human_of(key, self.human, view, self.vmap)
            if labels is not None and (labels != IGNORE_INDEX).any():
                samples.append(Sample.from_labels(frame.rgb, labels))
        return LabelledSet(samples) if samples else None

    def say(self, text: str) -> None:
        _say(self.console, self.callbacks, text)

    def mission(self, m: int) -> dict:
        """Mission ``m``: fly, label, re-train, re-fuse, evaluate, record; returns its row.
        The mission stream's draws come in this order: the flight, the human labels, the
        training set."""
        t0 = time.perf_counter()
        rng = seed_stream(self.config.seed, m)
        phase = self.callbacks.on_phase
        phase(m, "flying")
        log = self.fly(m, rng)
        phase(m, "labelling")
        answers, clicks = self.label(m, log, rng)
        phase(m, "training")
        train_data, result, train_time = self.retrain(m, log, answers, rng)
        phase(m, "re-fusing")
        self.fuse_again(m, log)
        phase(m, "evaluating")
        return self.record(m, log, train_data, result, clicks, t0, train_time)

    def validation_seconds(self) -> float:
        """Human seconds of the last validation set's labels by the config's cost model:
        dense views as dense images; held-out images as the strategy charges its labels
        (already in ``human_seconds``; ``self``'s as its dense warm-up images)."""
        cost, v = self.config.labelling.cost, self.val_cost
        if v is None:
            return 0.0
        if not v.paid:
            return cost.seconds(v.images, 0, 0)
        return self.strategy.seconds(cost, v.images, v.pixels, 0)

    def fly(self, m: int, rng: np.random.Generator) -> MissionLog:
        """Fly mission ``m`` under the budget, fusing every image into the map."""
        config, world, vmap = self.config, self.world, self.vmap
        perceive = Perception(_predictor(config, self.model), seed=mission_seed(config.seed, m))
        with _bar(self.console) as bar:
            task = bar.add_task(
                f"mission {m}: flying ({config.planner})", total=config.mission.budget_s
            )

            def waypoint(lg: MissionLog) -> None:
                bar.update(task, completed=lg.flight_time_s)
                if self.on_waypoint is not None:
                    self.on_waypoint(m, lg, vmap)

            informed = replace(world.ctx, **self.knowledge)  # world.ctx when knowledge is off
            plan = FlightPlan(
                m,
                world.start,
                config.mission.budget_s,
                stream_interval_s=config.mission.stream_interval_s,
                max_waypoints=config.mission.max_waypoints,
                capture_start=m == 0,  # later missions start where mission 0 did
            )
            log = fly_mission(
                plan,
                replace(informed, map=vmap),
                _planner(config, m, world, informed),
                Sensor(world.renderer, world.intrinsics, perceive),
                vmap,
                self.store,
                rng,
                on_waypoint=waypoint,
            )
        self.say(f"mission {m}: flew {log.flight_time_s:.0f} s, {log.num_images} images")
        return log

    def label(
        self, m: int, log: MissionLog, rng: np.random.Generator
    ) -> tuple[Answers | None, int]:
        """The human's labels of mission ``m``'s images and, for ``clicks``, the answered
        map segments; returns the answers (or None) and the clicks so far."""
        k = self.world.scene.classes.num_classes
        new = label_by_human(self.store, log.frame_keys, self.strategy, k, rng)
        self.human.update(new)
        self.run.save_labels(m, new)
        if self.config.validation == "held_out" and not self.strategy.warms_up:
            self.held_out += held_out_keys(self.store, self.config, m)
        clicks = int(self.rows[-1].get("human_clicks", 0)) if self.rows else 0
        with self.console.status(f"mission {m}: questions to the annotator"):
            answers = self.strategy.answer_segments(
                self.vmap,
                self.store,
                self.world.intrinsics,
                seed_stream(self.config.seed, m, CLICK_STREAM),
            )
        if answers is not None:
            self.run.save_arrays("clicks", m, **answers.to_arrays())
            clicks += len(answers)
            self.say(f"mission {m}: {len(answers)} segments answered")
        return answers, clicks

    def retrain(
        self, m: int, log: MissionLog, answers: Answers | None, rng: np.random.Generator
    ) -> tuple[LabelledSet, TrainResult, float]:
        """Re-train on the strategy's training set, count the training data into the map
        and save the model; returns the training set, the training result and its
        seconds."""
        config, world, vmap = self.config, self.world, self.vmap
        train_data, train_keys = training_set(
            self.store,
            self.human,
            vmap,
            self.strategy,
            world.intrinsics,
            rng,
            exclude=set(self.held_out),
        )
        validation = self.validation_set()
        self.val_cost = validation_cost(validation, paid=config.validation == "held_out")
        k = world.scene.classes.num_classes
        self.pseudo_conf = pseudo_confusion(train_data, train_keys, self.store, k)
        if self.warm_train is not None:  # self's human warm-up images, paid for already
            train_data = LabelledSet([*train_data, *self.warm_train])
        mission_keys = set(log.frame_keys)
        add_training_counts(
            vmap, self.store, [key for key in train_keys if key in mission_keys], world.intrinsics
        )
        if answers is not None:  # every answered voxel counts once more
            vmap.add_train_counts(answers.voxel_ids, 1.0)
        self.say(f"mission {m}: training on {len(train_data)} images")
        classes = world.scene.classes
        if config.retraining.start == "pretrained":
            self.model = load_checkpoint(
                self.base, num_classes=classes.num_classes, device=self.device
            ).model
        t_train = time.perf_counter()
        self.trained_on = (
            LabelledSet([*train_data, *self.replay]) if self.replay else train_data,
            validation,
        )
        result = train(
            self.model,
            *self.trained_on,
            retrain_config(config, mission_seed(config.seed, m)),
            progress=self.progress,
            on_epoch=lambda record, total: self.callbacks.on_train_epoch(m, record, total),
            progress_file=self.run.training_progress_path,
        )
        # a re-training cut off and resumed counts its earlier sessions' seconds too
        train_time = time.perf_counter() - t_train + result.resumed_seconds
        if result.resumed_steps:
            self.say(
                f"mission {m}: re-training went on from step {result.resumed_steps} "
                f"({result.resumed_seconds:.0f} s of it done before)"
            )
        save_checkpoint(
            self.run.path("checkpoints", m, ".pt"),
            self.model,
            class_names=classes.names,
            preset=config.model,
            metadata={"train": result.to_dict()},
        )
        self.run.save_history(m, [asdict(record) for record in result.history])
        if config.retraining.keep_training_set and m == config.missions - 1:
            self.run.save_arrays(
                "training",
                m,
                rgb=np.stack([s.rgb for s in train_data]),
                labels=np.stack([s.labels for s in train_data]),
                source=np.stack([s.source for s in train_data]),
            )
        return train_data, result, train_time

    def evaluation_retrainings(self, m: int) -> tuple[list[float] | None, float]:
        """The test mIoU of each of mission ``m``'s evaluation re-trainings
        (``evaluation.retrainings`` at ``evaluation.retrain_missions``; None where the
        mission has none) and their training seconds. The campaign's own model is not
        touched, and each training keeps a progress file of its own, so a run cut off in
        one goes on from it."""
        config = self.config
        if self.trained_on is None or not config.evaluation.evaluates(m, config.missions):
            return None, 0.0
        mious, total_s = [], 0.0
        for j in range(config.evaluation.retrainings):
            self.say(
                f"mission {m}: evaluation re-training {j + 1} of {config.evaluation.retrainings}"
            )
            miou, seconds = _evaluation_retraining(
                config,
                self.base,
                self.world,
                self.device,
                self.trained_on,
                evaluation_seed(config.seed, m, j),
                self.run.evaluation_progress_path(j),
            )
            mious.append(miou)
            total_s += seconds
        return mious, total_s

    def fuse_again(self, m: int, log: MissionLog) -> None:
        """Rebuild the map from every stored image with the new model (the informed
        prior of the next mission) and save it with the mission's path."""
        with _bar(self.console) as bar:
            _fuse_again(
                self.vmap,
                self.store,
                Perception(
                    _predictor(self.config, self.model), seed=mission_seed(self.config.seed, m)
                ),
                self.world.intrinsics,
                bar,
            )
        save_map(self.vmap, self.run.path("maps", m, ".npz"))
        self.run.save_arrays("paths", m, path=log.path_array(), waypoints=np.array(log.waypoints))

    def record(
        self,
        m: int,
        log: MissionLog,
        train_data: LabelledSet,
        result: TrainResult,
        clicks: int,
        t0: float,
        train_time: float,
    ) -> dict:
        """Score the model on the test images and commit mission ``m``'s row."""
        config = self.config
        with self.console.status(
            f"mission {m}: evaluating on {len(self.world.test_rgb)} test images"
        ):
            scores = evaluate_model(config, self.world, self.model)
        eval_mious, eval_train_time = self.evaluation_retrainings(m)
        labelled = self.strategy.labelled_pixels(train_data, self.human)
        human_images = sum(1 for n in labelled if n) + self.warm["images"]
        human_pixels = sum(labelled) + self.warm["pixels"]
        row = MissionRow(
            mission=m,
            planner=config.planner,
            strategy=config.labelling.strategy,  # the name the config resolves
            seed=config.seed,
            human_images=human_images,
            human_pixels=human_pixels,
            pseudo_pixels=int(sum(s.count(SOURCE_PSEUDO) for s in train_data)),
            train_images=len(train_data),
            train_steps=result.steps,
            miou=round(scores["miou"], 5),
            accuracy=round(scores["accuracy"], 5),
            ece=round(scores["ece"], 5),
            flight_time_s=round(log.flight_time_s, 2),
            human_clicks=clicks,
            human_seconds=round(
                human_seconds(config.labelling, human_images, human_pixels, clicks), 1
            ),
            # the labels that chose the weights (dense: not in human_*; held_out: in them)
            validation_images=self.val_cost.images if self.val_cost else 0,
            validation_pixels=self.val_cost.pixels if self.val_cost else 0,
            validation_seconds=round(self.validation_seconds(), 1),
            # the pseudo labels against the simulator's truth (measured, never trained on)
            pseudo_accuracy=_accuracy(self.pseudo_conf),
            wall_time_s=round(time.perf_counter() - t0 + result.resumed_seconds, 2),
            train_time_s=round(train_time, 2),
            images=log.num_images,
            iou=[round(v, 5) if v == v else None for v in scores["iou"]],
            pseudo_confusion=None if self.pseudo_conf is None else self.pseudo_conf.tolist(),
            eval_mious=eval_mious,
            eval_miou=(
                None
                if eval_mious is None
                else round(float(np.mean([round(scores["miou"], 5), *eval_mious])), 5)
            ),
            eval_train_time_s=round(eval_train_time, 2),
        ).to_dict()
        self.run.commit_mission(row)
        self.rows.append(row)
        left_s = time_left_s([r.get("wall_time_s", 0.0) for r in self.rows], config.missions)
        self.say(
            f"mission {m}: mIoU {row['miou']:.3f}, accuracy {row['accuracy']:.3f}, "
            f"{row['human_images']} human images / {row['human_pixels']} px; "
            f"{row['wall_time_s'] / 60:.1f} min, about {left_s / 60:.0f} min left "
            f"({config.missions - len(self.rows)} to go)"
        )
        examples = None
        if self.callbacks.wants_examples:
            examples = example_images(config, self.world, self.model)
        self.callbacks.on_mission_end(row, result, examples)
        return row


def _evaluation_retraining(
    config: CampaignConfig,
    base: Path,
    world: World,
    device: torch.device,
    sets: tuple[LabelledSet, LabelledSet | None],
    seed: int,
    progress_file: Path,
) -> tuple[float, float]:
    """One evaluation re-training: the pre-trained model ``base`` re-trained on ``sets``
    (training, validation) at torch seed ``seed``, scored on the test images; returns its
    test mIoU and the wall seconds of its training (a resumed one's earlier ones too)."""
    model = load_checkpoint(base, num_classes=world.scene.classes.num_classes, device=device).model
    t0 = time.perf_counter()
    result = train(
        model, *sets, retrain_config(config, seed), progress=False, progress_file=progress_file
    )
    seconds = time.perf_counter() - t0 + result.resumed_seconds
    return round(evaluate_model(config, world, model)["miou"], 5), seconds


def _accuracy(conf: np.ndarray | None) -> float | None:
    """Share of a confusion matrix's pixels on its diagonal, rounded; None without pixels."""
    if conf is None or conf.sum() == 0:
        return None
    return round(float(np.trace(conf) / conf.sum()), 5)


def _say(console: Console, callbacks: Callbacks, text: str) -> None:
    """Show ``text`` on the terminal and hand it to the loggers (log.txt)."""
    console.log(text)
    callbacks.on_message(text)


def _run(
    run: RunFolder,
    device: torch.device,
    progress: bool,
    on_waypoint: Callable[[int, MissionLog, VoxelMap], None] | None,
    console: Console,
    callbacks: Callbacks,
) -> list[dict]:
    loop = _start(run, device, progress, on_waypoint, console, callbacks)
    for m in range(run.completed, run.config.missions):
        loop.mission(m)
    return loop.rows


def _start(
    run: RunFolder,
    device: torch.device,
    progress: bool,
    on_waypoint: Callable[[int, MissionLog, VoxelMap], None] | None,
    console: Console,
    callbacks: Callbacks,
) -> _Campaign:
    """The campaign's world and the model and map its next mission starts from: after the
    pre-trained model's baseline for a new run, read back from the run folder for a
    resumed one."""
    config = run.config
    with console.status(f"scene {config.scene!r}, test and validation images..."):
        world = World(config)
    classes = world.scene.classes
    k = classes.num_classes
    store = FrameStore(run.root / "frames")
    done = run.completed
    human: dict[str, np.ndarray] = {}
    strategy = strategy_for(config.labelling)
    # held_out: waypoint images are held out (self holds out warm-up images instead)
    held_out = (
        [key for m in range(done) for key in held_out_keys(store, config, m)]
        if config.validation == "held_out" and not strategy.warms_up
        else []
    )
    saved_prior = None
    if done:
        # Everything a resume reads back, read before anything is written: a damaged file
        # is named now, not after a mission's flight and training.
        model = load_checkpoint(run.path("checkpoints", done - 1, ".pt"), num_classes=k).model
        vmap = load_map(run.path("maps", done - 1, ".npz"))
        for m in range(done):
            human.update(run.load_labels(m))
        for key in store.keys():
            store.load(key)
        if config.knowledge.prior == "overview":
            saved_prior = read_arrays(run.prior_path)
        model = model.to(device)
    # The loggers start once everything is read back: a refused resume changes no file.
    callbacks.on_start(config, classes, done)
    for line in scene_roles(config):
        _say(console, callbacks, line)
    run.record_session(environment(device))
    if "class_names" not in run.state():  # metrics.csv's per-class IoU columns
        run.set_state("class_names", list(classes.names))
    if "mixes" not in run.state():
        run.set_state("mixes", world.mixes())
    pretrained = pretrained_checkpoint(config, device, progress)
    # self's warm-up images (8 renders): its warm-up trains on them, and held-out
    # validation and self_keep_warmup read them in every re-training
    warm_train, warm_validation = warmup_sets(config, world) if strategy.warms_up else (None, None)
    if done == 0:
        model = load_checkpoint(pretrained, num_classes=k, device=device).model
        if strategy.warms_up:
            _say(console, callbacks, "warming up (self): training on dense labels before mission 0")
            model = _self_warmup(config, world, model, run, progress, warm_train, warm_validation)
            save_checkpoint(
                run.warmup_path,
                model,
                class_names=classes.names,
                preset=config.model,
            )
        run.save_baseline(evaluate_model(config, world, model))
        vmap = world.empty_map(config)
    else:
        _say(console, callbacks, f"resuming after mission {done - 1}")
    replay = _replay(config)
    knowledge = _knowledge(config, world, model, run, replay, saved_prior, console)
    return _Campaign(
        run=run,
        world=world,
        store=store,
        strategy=strategy,
        device=device,
        # Re-training starts from the pre-trained model (``self``: the warmed-up one).
        base=run.warmup_path if strategy.warms_up else pretrained,
        model=model,
        vmap=vmap,
        human=human,
        rows=list(run.state()["missions"]),
        warm=run.state().get("warmup_cost", {"images": 0, "pixels": 0}),
        replay=replay,
        knowledge=knowledge,
        progress=progress,
        console=console,
        on_waypoint=on_waypoint,
        callbacks=callbacks,
        held_out=held_out,
        warm_validation=warm_validation,
        warm_train=warm_train if config.labelling.self_keep_warmup else None,
    )


WARMUP_HOLDOUT = (WARMUP_STREAM, HOLDOUT_STREAM)
"""The stream of ``self``'s held-out warm-up images."""


def held_out_keys(store: FrameStore, config: CampaignConfig, m: int) -> list[str]:
    """The keys of mission ``m``'s waypoint images held out of training
    (``validation = "held_out"``): ``validation_share`` of them, drawn from the mission's
    hold-out stream, so a resume holds out what the first session did."""
    rng = seed_stream(config.seed, m, HOLDOUT_STREAM)
    return hold_out(store.keys(mission=m, kind="waypoint"), config.validation_share, rng)


def warmup_sets(config: CampaignConfig, world: World) -> tuple[LabelledSet, LabelledSet | None]:
    """``self``'s dense warm-up images as (training, validation): all of them and None with
    ``dense`` validation (the dense views validate), a held-out share with ``held_out``;
    the same images and split whenever asked (a resume rebuilds them)."""
    rng = seed_stream(config.seed, WARMUP_STREAM)
    n = config.labelling.self_warmup_images
    alt = config.mission.altitude_m
    poses = random_poses(world.area, n, (alt, alt), rng, random_yaw=False)
    data = render_labelled_set(world.area, poses, world.intrinsics, world.renderer)
    if config.validation == "dense":
        return data, None
    return split_held_out(data, config.validation_share, seed_stream(config.seed, *WARMUP_HOLDOUT))


def pretrained_checkpoint(
    config: CampaignConfig, device: torch.device, progress: bool = True
) -> Path:
    """The checkpoint a run of ``config`` starts from (``pretrain.weights``, or the cached
    pre-training for its model, mission camera and resolved precision)."""
    return config.pretrain.checkpoint(
        config.model,
        config.mission.image_size,
        config.mission.fov_deg,
        progress=progress,
        device=device,
        precision=config.precision,
    )


def _replay(config: CampaignConfig) -> list[Sample]:
    """The images of ``retraining.replay`` (none without it); a buffer of images of another
    size than the mission camera's is refused."""

    if config.retraining.replay is None:
        return []
    samples, _, _ = load_buffer(config.retraining.replay)
    size = config.mission.image_size
    if samples and samples[0].rgb.shape[:2] != (size, size):
        raise ConfigError(
            f"retraining.replay: {config.retraining.replay} holds "
            f"{samples[0].rgb.shape[1]} x {samples[0].rgb.shape[0]} px images; the mission "
            f"camera takes {size} x {size}"
        )
    return samples


def _knowledge(
    config: CampaignConfig,
    world: World,
    model: ERFNet,
    run: RunFolder,
    replay: list[Sample],
    saved_prior: dict | None,
    console: Console,
) -> dict:
    """The planners' prior knowledge (``config.knowledge``, :mod:`semial.campaign.knowledge`):
    the overview prior is made from the model mission 0 starts with and kept in the run
    folder (``prior.npz``), so a resume plans with the one read back (``saved_prior``)."""
    know = config.knowledge
    out: dict = {"unknown_prior": None, "class_counts": None}
    if know.prior == "overview":
        if saved_prior is not None:
            out["unknown_prior"] = UnknownPrior.from_arrays(saved_prior)
        else:
            with console.status("the starting model on the area's overview"):
                m = config.mission
                predict = _predictor(config, model)
                prior = overview_prior(
                    world.area,
                    world.renderer,
                    world.intrinsics,
                    m.altitude_m,
                    world.ctx.ground_z_m,
                    know.overview_coarsening,
                    lambda rgb: predict(rgb, seed=TEST_SEED).mutual_info,
                )
            write_atomic(run.prior_path, lambda f: np.savez_compressed(f, **prior.to_arrays()))
            out["unknown_prior"] = prior
    if know.buffer_weight > 0 and replay:
        k = world.scene.classes.num_classes
        out["class_counts"] = buffer_class_counts(replay, k, know.buffer_weight)
    return out


def _self_warmup(
    config: CampaignConfig,
    world: World,
    model: ERFNet,
    run: RunFolder,
    progress: bool,
    data: LabelledSet,
    held: LabelledSet | None,
) -> ERFNet:
    """``self`` strategy: adapt the pre-trained model on a few dense human-labelled images
    of the flown area before the first mission (the reference's small in-domain set),
    validated and stopped like every re-training; ``data``, ``held``: its images to train
    and to validate on (``warmup_sets``)."""
    train(
        model,
        data,
        world.validation if held is None else held,
        retrain_config(config, config.seed),
        progress=progress,
        progress_file=run.training_progress_path,  # a cut warm-up goes on where it stopped
    )
    cost = LabelledSet([*data, *(held or [])]).label_cost()  # the human labelled them all
    run.set_state("warmup_cost", {"images": cost.images, "pixels": cost.pixels})
    return model
