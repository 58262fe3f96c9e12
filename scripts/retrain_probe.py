"""Re-train one mission of a finished ``full``-strategy run with other step budgets and score
each on the run's test set: does the campaign's re-training budget bind?

The training set is rebuilt from the run folder (its frames and its human labels up to
the mission), the model starts from the run's pre-trained checkpoint, and training uses
the campaign's own re-training config (seed, validation set, early stopping, one-cycle
schedule planned for the budget), so the run's own budget reproduces its mIoU; ``--set``
changes re-training keys of the run's config (e.g. ``retraining.schedule=plateau``). One torch
thread; one JSON line per budget and training seed on stdout and appended to ``--out``.

Two questions besides the budget: ``--train-seed`` re-trains the same data with other
training seeds (batch order, dropout: the noise of one re-training, without the planner's
path changing), and ``--pool`` adds every human-labelled image of other ``full`` runs of the
same world (seed, scene, mission settings) to the training set: where a model of this
scale saturates on the scene (the headroom a planner can gain in).

Cheaper re-training is probed with the same data: ``--set precision=bfloat16``,
``--set retraining.frozen_blocks=7``, ``--warm-start`` (start from the run's model after the
mission before, as ``retrain = "finetune"`` does, instead of the pre-trained one) and
``--batch-size`` (a larger batch, the peak rate scaled by the square root of its factor).
Every variant starts from the run's own pre-trained checkpoint (its stored config's), so
only re-training differs.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/retrain_probe.py RUN MISSION STEPS... \
        [--set KEY=VALUE ...] [--train-seed N ...] [--pool OTHER_RUN ...] [--warm-start]
        [--batch-size N] [--label NAME] [--out probe.jsonl]
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.campaign.campaign import evaluate_model, retrain_config
from semial.campaign.config import CampaignConfig, with_overrides
from semial.campaign.run_folder import RunFolder
from semial.campaign.seeds import mission_seed
from semial.campaign.world import World
from semial.cli.common import parse_sets
from semial.labelling.training_set import training_set
from semial.model import load_checkpoint
from semial.model.device import resolve_precision
from semial.storage.frames import FrameStore
from semial.training import LabelledSet, train


def mission_training_set(run: RunFolder, mission: int) -> LabelledSet:
    """What the campaign trained on after ``mission``: the human labels of missions
    0 .. ``mission`` (``full``: no pseudo labels, so the map is not needed)."""
    human: dict[str, np.ndarray] = {}
    for m in range(mission + 1):
        human.update(run.load_labels(m))
    store = FrameStore(run.root / "frames")
    rng = np.random.default_rng(0)  # unused: full labels draw nothing
    data, _ = training_set(store, human, None, run.config.labelling, None, rng)
    return data


def same_world(a: CampaignConfig, b: CampaignConfig) -> bool:
    """Whether two runs' configs differ in nothing but the planner (and its options), so
    that they flew the same scene from the same start with the same test and validation
    views."""
    return replace(b, planner=a.planner, planner_options=a.planner_options) == a


def pooled_training_set(own: LabelledSet, run: RunFolder, others: list[RunFolder]) -> LabelledSet:
    """``own`` (a mission's training set of ``run``) plus the last mission's training set
    of every run in ``others``, which must be ``full`` runs of the same world as ``run``."""
    samples = list(own)
    for other in others:
        if other.config.labelling.strategy != "full":
            raise SystemExit(f"{other.root}: only full-strategy runs can be pooled")
        if not same_world(run.config, other.config):
            raise SystemExit(
                f"{other.root}: another world than {run.root} (not only the planner differs)"
            )
        last = len(other.state()["missions"]) - 1
        if last < 0:
            raise SystemExit(f"{other.root}: no finished mission to pool")
        samples += list(mission_training_set(other, last))
    return LabelledSet(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("mission", type=int)
    parser.add_argument("steps", type=int, nargs="+", help="re-training budgets to try")
    parser.add_argument("--set", action="append", default=[], help="config KEY=VALUE")
    parser.add_argument(
        "--train-seed",
        type=int,
        action="append",
        help="training seed(s) to try (default: the campaign's, seed * 1000 + mission)",
    )
    parser.add_argument(
        "--pool", type=Path, nargs="+", default=[], help="full runs of the same world to add"
    )
    parser.add_argument(
        "--warm-start", action="store_true", help="start from the model after mission - 1"
    )
    parser.add_argument("--batch-size", type=int, help="images per step (rate scaled)")
    parser.add_argument("--label", default="", help="name of the variant, for the table")
    parser.add_argument("--out", type=Path, help="JSON-lines file to append to")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = RunFolder(args.run, RunFolder.stored_config(args.run))
    config = with_overrides(run.config, parse_sets(args.set))
    config = replace(config, precision=resolve_precision(config.precision, torch.device("cpu")))
    if config.labelling.strategy != "full":
        raise SystemExit(f"{args.run}: a full-strategy run is needed (pseudo labels are not kept)")
    row = run.state()["missions"][args.mission]
    own = mission_training_set(run, args.mission)
    if len(own) != row["train_images"]:
        raise SystemExit(f"rebuilt {len(own)} training images, the run had {row['train_images']}")
    others = [RunFolder(p, RunFolder.stored_config(p)) for p in args.pool]
    data = pooled_training_set(own, run, others)
    seeds = args.train_seed or [mission_seed(config.seed, args.mission)]
    world = World(config)
    stored, m = run.config, run.config.mission
    base = stored.pretrain.checkpoint(
        stored.model, m.image_size, m.fov_deg, progress=False, precision=stored.precision
    )
    if args.warm_start:
        if args.mission == 0:
            raise SystemExit("--warm-start needs a mission before this one")
        base = run.path("checkpoints", args.mission - 1, ".pt")
    k = world.scene.classes.num_classes
    for steps, train_seed in itertools.product(args.steps, seeds):
        cfg = replace(config, retraining=replace(config.retraining, steps=steps))
        model = load_checkpoint(base, num_classes=k, device="cpu").model
        train_config = retrain_config(cfg, train_seed)
        if args.batch_size:
            factor = args.batch_size / train_config.batch_size
            train_config = replace(
                train_config,
                batch_size=args.batch_size,
                human_per_batch=round(train_config.human_per_batch * factor),
                max_lr=train_config.max_lr * factor**0.5,
            )
        start = time.perf_counter()
        result = train(model, data, world.validation, train_config)
        trained = time.perf_counter()
        scores = evaluate_model(cfg, world, model)
        out = dict(
            run=args.run.name,
            label=args.label,
            mission=args.mission,
            images=len(data),
            pooled=[p.name for p in args.pool],
            budget=steps,
            train_seed=train_seed,
            schedule=cfg.retraining.schedule,
            precision=cfg.precision,
            frozen_blocks=cfg.retraining.frozen_blocks,
            warm_start=args.warm_start,
            batch_size=train_config.batch_size,
            steps=result.steps,
            stopped_early=result.stopped_early,
            best_val_miou=round(result.best_val_miou, 4),
            miou=round(scores["miou"], 4),
            accuracy=round(scores["accuracy"], 4),
            iou=[round(v, 3) for v in scores["iou"]],
            run_miou=row["miou"],
            train_s=round(trained - start, 1),
            test_s=round(time.perf_counter() - trained, 1),
        )
        print(json.dumps(out), flush=True)
        if args.out:
            with args.out.open("a") as f:
                f.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
