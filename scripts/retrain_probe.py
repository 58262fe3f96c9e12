"""Re-train one mission of a finished ``full``-strategy run with other step budgets and score
each on the run's test set: does the campaign's re-training budget bind?

The training set is rebuilt from the run folder (its frames and its human labels up to
the mission), the model starts from the run's pre-trained checkpoint, and training uses
the campaign's own re-training config (seed, validation set, early stopping, one-cycle
schedule planned for the budget), so the run's own budget reproduces its mIoU; ``--set``
changes re-training keys of the run's config (e.g. ``retrain_schedule=plateau``). One torch
thread; one JSON line per budget on stdout and appended to ``--out``.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/retrain_probe.py RUN MISSION STEPS... \
        [--set KEY=VALUE ...] [--out probe.jsonl]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.campaign.campaign import _evaluate, _train_config
from semial.campaign.config import with_overrides
from semial.campaign.frames import FrameStore
from semial.campaign.labels import training_set
from semial.campaign.run_folder import RunFolder
from semial.campaign.world import World
from semial.cli.common import parse_sets
from semial.model import load_checkpoint
from semial.training import LabelledSet, train


def mission_training_set(run: RunFolder, mission: int) -> LabelledSet:
    """What the campaign trained on after ``mission``: the human labels of missions
    0 .. ``mission`` (``full``: no pseudo labels, so the map is not needed)."""
    human: dict[str, np.ndarray] = {}
    for m in range(mission + 1):
        data = run.load_arrays("labels", m)
        human.update({key.replace("|", "/"): v for key, v in data.items()})
    store = FrameStore(run.root / "frames")
    rng = np.random.default_rng(0)  # unused: full labels draw nothing
    data, _ = training_set(store, human, None, run.config.labelling, None, rng)
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("mission", type=int)
    parser.add_argument("steps", type=int, nargs="+", help="re-training budgets to try")
    parser.add_argument("--set", action="append", default=[], help="config KEY=VALUE")
    parser.add_argument("--out", type=Path, help="JSON-lines file to append to")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = RunFolder(args.run, RunFolder.stored_config(args.run))
    config = with_overrides(run.config, parse_sets(args.set))
    if config.labelling.strategy != "full":
        raise SystemExit(f"{args.run}: a full-strategy run is needed (pseudo labels are not kept)")
    row = run.state()["missions"][args.mission]
    data = mission_training_set(run, args.mission)
    if len(data) != row["train_images"]:
        raise SystemExit(f"rebuilt {len(data)} training images, the run had {row['train_images']}")
    world = World(config)
    m = config.mission
    base = config.pretrain.checkpoint(config.model, m.image_size, m.fov_deg, progress=False)
    k = world.scene.classes.num_classes
    for steps in args.steps:
        cfg = replace(config, retrain_steps=steps)
        model = load_checkpoint(base, num_classes=k, device="cpu").model
        start = time.perf_counter()
        result = train(
            model, data, world.validation, _train_config(cfg, config.seed * 1000 + args.mission)
        )
        scores = _evaluate(cfg, world, model)
        out = dict(
            run=args.run.name,
            mission=args.mission,
            images=len(data),
            budget=steps,
            schedule=cfg.retrain_schedule,
            steps=result.steps,
            stopped_early=result.stopped_early,
            best_val_miou=round(result.best_val_miou, 4),
            miou=round(scores["miou"], 4),
            accuracy=round(scores["accuracy"], 4),
            iou=[round(v, 3) for v in scores["iou"]],
            run_miou=row["miou"],
            train_s=round(time.perf_counter() - start, 1),
        )
        print(json.dumps(out), flush=True)
        if args.out:
            with args.out.open("a") as f:
                f.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
