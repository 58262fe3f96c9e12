"""A campaign: M missions, each followed by labelling, re-training, re-fusing all stored
images into a fresh map with the new model (the informed map prior), and evaluation on a
held-out test area that is never flown.

Same config and seed, same results, also across ``--resume``: every random draw of mission
m comes from generators seeded by (seed, m), and the model and map a mission starts from
are the ones written to the run folder by the mission before.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from semial.campaign.config import CampaignConfig
from semial.campaign.frames import FrameStore
from semial.campaign.labels import (
    add_training_counts,
    human_seconds,
    label_by_human,
    training_set,
)
from semial.campaign.mission import MissionLog, Perception, fly_mission
from semial.campaign.protocol import mission_planner
from semial.campaign.run_folder import RunFolder
from semial.campaign.strategies import strategy_for
from semial.campaign.world import TEST_SEED, World
from semial.mapping import VoxelMap, load_map, save_map
from semial.mapping.threads import torch_threads
from semial.metrics import score
from semial.model import ERFNet, load_checkpoint, save_checkpoint
from semial.model.device import autocast_of, device_info, native_bfloat16, resolve_device
from semial.pretrain import random_poses, render_labelled_set
from semial.provenance import provenance
from semial.training import MODEL_PRESETS, TrainConfig, train
from sim3d.camera import Intrinsics
from sim3d.recipes import check_scene

__all__ = [
    "CampaignResult",
    "environment",
    "evaluate_images",
    "evaluate_model",
    "retrain_config",
    "run_campaign",
    "scene_roles",
]

CLICK_STREAM = 30_000
"""Third entry of the seed of mission m's clicks (``[seed, m, CLICK_STREAM]``): the clicks
draw from their own generator, so the other draws of a mission are those of ``semi``."""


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


def _planner(config: CampaignConfig, mission: int, world: World):
    m = config.mission
    return mission_planner(
        config.planner,
        config.planner_options,
        mission,
        world.start,
        world.area.size_m,
        m.altitude_m,
        m.altitude_choice,
    ).build(world.ctx)


def mission_seed(config: CampaignConfig, mission: int) -> int:
    """The seed of mission ``mission``'s MC dropout and re-training (batch order, dropout),
    distinct per mission and campaign seed."""
    return config.seed * 1000 + mission


def retrain_config(config: CampaignConfig, seed: int) -> TrainConfig:
    """The model preset's training with the campaign's ``retraining`` section: at most
    ``steps`` steps, validated every ``validate_every`` steps, stopped after ``patience``
    validations without improvement (``plateau``: after the last of its learning-rate
    drops); the same for every strategy, in the run's precision."""
    r = config.retraining
    return replace(
        MODEL_PRESETS[config.model].training,
        epochs=r.budget // r.validate_every,
        steps_per_epoch=r.validate_every,
        patience=r.patience,
        schedule=r.schedule,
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
    )


def scene_roles(config: CampaignConfig) -> list[str]:
    """What the campaign flies, is scored on and pre-trains on, one line each; a warning
    line where an imported scene (a folder) is scored on a procedural test town."""
    e = config.evaluation
    test = (
        f"a held-out strip of {config.scene!r} ({e.test_fraction:.0%} of its width, not flown)"
        if e.scene is None
        else repr(e.scene)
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
) -> CampaignResult:
    """Run (or resume) a campaign into the run folder ``out``; returns its metrics rows.

    Bad input is refused before anything is written: the config is validated when built,
    the scene specs and the device (``auto``: CUDA when available, else the CPU; ``cpu``,
    ``cuda`` or ``cuda:N``; this session's choice, so a resume may move to another machine,
    and every session's device is recorded in state.json) are checked here,
    and the run folder refuses a folder it must not change, or one that another process is
    running (``wait``: wait for that process instead). Torch runs on the config's thread
    count (restored afterwards)."""
    console = console or Console(stderr=True, quiet=not progress)
    stored = RunFolder.stored_config(out) if config is None else config
    for spec in (stored.scene, stored.pretrain.scene, stored.evaluation.scene):
        if spec is not None:
            check_scene(spec)
    where = resolve_device(device)
    with (
        RunFolder.open(out, config, resume=resume, force=force, wait=wait, device=where) as run,
        torch_threads(run.config.threads),  # results depend on the thread count
    ):
        rows = _run(run, where, progress, on_waypoint, console)
    return CampaignResult(run.root, rows)


def _run(
    run: RunFolder,
    device: torch.device,
    progress: bool,
    on_waypoint: Callable[[int, MissionLog, VoxelMap], None] | None,
    console: Console,
) -> list[dict]:
    config = run.config
    for line in scene_roles(config):  # once the run folder is open: no error follows it
        console.log(line)
    with console.status(f"scene {config.scene!r}, test and validation images..."):
        world = World(config)
    classes = world.scene.classes
    k = classes.num_classes
    store = FrameStore(run.root / "frames")
    done = run.completed
    human: dict[str, np.ndarray] = {}
    if done:
        # Everything a resume reads back, read before anything is written: a damaged file
        # is named now, not after a mission's flight and training.
        model = load_checkpoint(run.path("checkpoints", done - 1, ".pt"), num_classes=k).model
        vmap = load_map(run.path("maps", done - 1, ".npz"))
        for m in range(done):
            human.update(run.load_labels(m))
        for key in store.keys():
            store.load(key)
        model = model.to(device)
    run.record_session(environment(device))
    if "mixes" not in run.state():
        run.set_state("mixes", world.mixes())
    size = config.mission.image_size
    pretrained = config.pretrain.checkpoint(
        config.model,
        size,
        config.mission.fov_deg,
        progress=progress,
        device=device,
        precision=config.precision,
    )
    strategy = strategy_for(config.labelling)
    if done == 0:
        model = load_checkpoint(pretrained, num_classes=k, device=device).model
        if strategy.warms_up:
            model = _self_warmup(config, world, model, run, progress)
            save_checkpoint(
                run.root / "checkpoints" / "warmup.pt",
                model,
                class_names=classes.names,
                preset=config.model,
            )
        run.save_baseline(evaluate_model(config, world, model))
        vmap = world.empty_map(config)
    else:
        console.log(f"resuming after mission {done - 1}")
    warm = run.state().get("warmup_cost", {"images": 0, "pixels": 0})
    # Re-training starts from the pre-trained model (``self``: the warmed-up one).
    base = run.root / "checkpoints" / "warmup.pt" if strategy.warms_up else pretrained

    rows = list(run.state()["missions"])
    for m in range(done, config.missions):
        t0 = time.perf_counter()
        rng = np.random.default_rng([config.seed, m])
        ctx = replace(world.ctx, map=vmap)
        perceive = Perception(_predictor(config, model), seed=mission_seed(config, m))
        with _bar(console) as bar:
            task = bar.add_task(
                f"mission {m}: flying ({config.planner})", total=config.mission.budget_s
            )

            def waypoint(lg: MissionLog, m: int = m, bar=bar, task=task) -> None:
                bar.update(task, completed=lg.flight_time_s)
                if on_waypoint is not None:
                    on_waypoint(m, lg, vmap)

            log = fly_mission(
                m,
                ctx,
                _planner(config, m, world),
                world.renderer,
                world.intrinsics,
                perceive,
                vmap,
                store,
                world.start,
                config.mission.budget_s,
                rng,
                stream_interval_s=config.mission.stream_interval_s,
                max_waypoints=config.mission.max_waypoints,
                on_waypoint=waypoint,
                capture_start=m == 0,  # later missions start where mission 0 did
            )
        console.log(f"mission {m}: flew {log.flight_time_s:.0f} s, {log.num_images} images")
        new = label_by_human(store, log.frame_keys, strategy, k, rng)
        human.update(new)
        run.save_labels(m, new)
        clicks = int(rows[-1].get("human_clicks", 0)) if rows else 0
        with console.status(f"mission {m}: questions to the annotator"):
            answers = strategy.answer_segments(
                vmap, store, world.intrinsics, np.random.default_rng([config.seed, m, CLICK_STREAM])
            )
        if answers is not None:
            run.save_arrays("clicks", m, **answers.to_arrays())
            clicks += len(answers)
            console.log(f"mission {m}: {len(answers)} segments answered")

        train_data, train_keys = training_set(store, human, vmap, strategy, world.intrinsics, rng)
        mission_keys = set(log.frame_keys)
        add_training_counts(
            vmap, store, [key for key in train_keys if key in mission_keys], world.intrinsics
        )
        if answers is not None:  # every answered voxel counts once more
            vmap.add_train_counts(answers.voxel_ids, 1.0)
        console.log(f"mission {m}: training on {len(train_data)} images")
        if config.retraining.start == "pretrained":
            model = load_checkpoint(base, num_classes=k, device=device).model
        t_train = time.perf_counter()
        result = train(
            model,
            train_data,
            world.validation,
            retrain_config(config, mission_seed(config, m)),
            progress=progress,
        )
        train_time = time.perf_counter() - t_train
        save_checkpoint(
            run.path("checkpoints", m, ".pt"),
            model,
            class_names=classes.names,
            preset=config.model,
            metadata={"train": result.to_dict()},
        )

        with _bar(console) as bar:
            _fuse_again(
                vmap,
                store,
                Perception(_predictor(config, model), seed=mission_seed(config, m)),
                world.intrinsics,
                bar,
            )
        save_map(vmap, run.path("maps", m, ".npz"))
        run.save_arrays("paths", m, path=log.path_array(), waypoints=np.array(log.waypoints))

        with console.status(f"mission {m}: evaluating on {len(world.test_rgb)} test images"):
            scores = evaluate_model(config, world, model)
        labelled = strategy.labelled_pixels(train_data, human)
        human_images = sum(1 for n in labelled if n) + warm["images"]
        human_pixels = sum(labelled) + warm["pixels"]
        row = {
            "mission": m,
            "planner": config.planner,
            "strategy": strategy.name,
            "seed": config.seed,
            "human_images": human_images,
            "human_pixels": human_pixels,
            "pseudo_pixels": int(sum(s.count(2) for s in train_data)),
            "train_images": len(train_data),
            "train_steps": result.steps,
            "miou": round(scores["miou"], 5),
            "accuracy": round(scores["accuracy"], 5),
            "ece": round(scores["ece"], 5),
            "flight_time_s": round(log.flight_time_s, 2),
            "wall_time_s": round(time.perf_counter() - t0, 2),
            "train_time_s": round(train_time, 2),
            "images": log.num_images,
            "iou": [round(v, 5) if v == v else None for v in scores["iou"]],
            "human_clicks": clicks,
            "human_seconds": round(
                human_seconds(config.labelling, human_images, human_pixels, clicks), 1
            ),
        }
        run.commit_mission(row)
        rows.append(row)
        console.log(
            f"mission {m}: mIoU {row['miou']:.3f}, accuracy {row['accuracy']:.3f}, "
            f"{row['human_images']} human images / {row['human_pixels']} px"
        )
    return rows


def _self_warmup(
    config: CampaignConfig, world: World, model: ERFNet, run: RunFolder, progress: bool
) -> ERFNet:
    """``self`` strategy: adapt the pre-trained model on a few dense human-labelled images
    of the flown area before the first mission (the reference's small in-domain set),
    validated and stopped like every re-training."""
    rng = np.random.default_rng([config.seed, 10_000])
    n = config.labelling.self_warmup_images
    alt = config.mission.altitude_m
    poses = random_poses(world.area, n, (alt, alt), rng, random_yaw=False)
    data = render_labelled_set(world.area, poses, world.intrinsics, world.renderer)
    train(model, data, world.validation, retrain_config(config, config.seed), progress=progress)
    cost = data.label_cost()
    run.set_state("warmup_cost", {"images": cost.images, "pixels": cost.pixels})
    return model
