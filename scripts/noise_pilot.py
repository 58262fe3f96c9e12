"""The noise pilot (issue 45): how much does one re-training on identical data vary?

For each finished ``full`` trial named, its training set after a mission is rebuilt from
the waypoints the trial committed (``paths/mission_XX.npz``; no frames needed): every
waypoint image of missions ``0 .. m`` (mission 0's start image, later missions' leg ends),
rendered as the campaign rendered it (a nadir view at the waypoint) with dense labels. It
is re-trained from the pre-trained model at each of ``--seeds`` (training seeds: batch
order, dropout, augmentation) and scored on the trial's test set, with the trial's config
plus ``--set`` values (e.g. the re-training schedule and validation the study will use).

- **Re-training noise**: per trial and mission, the sample spread over the training seeds;
  pooled over trials (:func:`semial.analysis.power.pooled_spread`) it is the noise of one
  re-training on identical data.
- **Validation draw** (``--draws``, with ``validation = "held_out"``): at the first
  training seed, the held-out share drawn again with other streams (the draws ``1 ..``;
  draw 0 is the campaign's), so that the spread over draws is the noise that the choice of
  validation images adds; with ``dense`` validation, the dense views drawn at other seeds.

Resumable: one JSON line per training in ``--out``; a rerun skips those. One torch thread.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/noise_pilot.py \\
        docs/results/study/trials/coverage-full-seed0 ... --mission 5 --seeds 11,12 \\
        --draws 2 --out docs/results/study/pilot/pilot.jsonl [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.analysis.power import pooled_spread
from semial.campaign.campaign import evaluate_model, pretrained_checkpoint, retrain_config
from semial.campaign.config import with_overrides
from semial.campaign.run_folder import RunFolder
from semial.campaign.seeds import HOLDOUT_STREAM, seed_stream
from semial.campaign.world import World
from semial.cli.common import parse_sets
from semial.labelling.validation import split_held_out, validation_cost
from semial.model import load_checkpoint
from semial.pretrain import render_labelled_set
from semial.provenance import git_state
from semial.storage.arrays import read_arrays
from semial.training import LabelledSet, train
from sim3d.camera import camera_pose

__all__ = ["rebuild_training_set"]


def waypoint_poses(trial: Path, missions: int) -> list[np.ndarray]:
    """Per mission ``0 .. missions - 1``: (n_m, 4, 4) poses of its waypoint images."""
    out = []
    for m in range(missions):
        waypoints = read_arrays(trial / "paths" / f"mission_{m:02d}.npz")["waypoints"]
        taken = waypoints if m == 0 else waypoints[1:]  # later missions start where 0 did
        out.append(np.stack([camera_pose(*p) for p in taken]))
    return out


def rebuild_training_set(trial: Path, config, world: World, mission: int, draw: int = 0):
    """(training set, held-out validation or None) of a ``full`` trial after ``mission``:
    the dense waypoint images of missions ``0 .. mission``; with ``validation =
    "held_out"`` each mission's share held out as the campaign holds it out (draw 0), or
    with another stream (draw > 0)."""
    train_samples, held = [], []
    for m, poses in enumerate(waypoint_poses(trial, mission + 1)):
        data = render_labelled_set(world.area, poses, world.intrinsics, world.renderer)
        if config.validation == "held_out":
            stream = (m, HOLDOUT_STREAM) if draw == 0 else (m, HOLDOUT_STREAM, draw)
            rng = seed_stream(config.seed, *stream)
            data, out = split_held_out(data, config.validation_share, rng)
            held += list(out)
        train_samples += list(data)
    return LabelledSet(train_samples), (LabelledSet(held) if held else None)


def run_one(trial: Path, sets: list[str], mission: int, seed: int, draw: int) -> dict:
    """Re-train and score one (trial, mission, training seed, validation draw)."""
    stored = RunFolder.stored_config(trial)
    if stored.labelling.strategy != "full":
        raise SystemExit(f"{trial}: the pilot re-trains full trials only")
    config = with_overrides(stored, parse_sets(sets))
    if draw and config.validation == "dense":
        config = replace(config, seed=config.seed + 1000 * draw)  # other dense views
    world = World(config)
    train_set, held = rebuild_training_set(trial, config, world, mission, draw)
    validation = held if config.validation == "held_out" else world.validation
    base = pretrained_checkpoint(config, torch.device("cpu"), False)
    model = load_checkpoint(base, num_classes=world.scene.classes.num_classes).model
    cfg = retrain_config(config, seed)
    start = time.perf_counter()
    result = train(model, train_set, validation, cfg, progress=False)
    seconds = time.perf_counter() - start
    scores = evaluate_model(config, world, model)
    return dict(
        trial=trial.name,
        mission=mission,
        train_seed=seed,
        draw=draw,
        sets=sets,
        train_images=len(train_set),
        validation=config.validation,
        validation_images=len(validation),
        validation_pixels=validation_cost(validation, config.validation == "held_out").pixels,
        steps=result.steps,
        passes=round(result.steps * cfg.batch_size / len(train_set), 1),
        miou=round(scores["miou"], 4),
        iou=[None if v != v else round(v, 4) for v in scores["iou"]],
        train_s=round(seconds, 1),
        precision=config.precision,
        commit=git_state()[0],
    )


def summary(rows: list[dict]) -> dict:
    """Pooled spreads (``pooled_spread``) over training seeds (draw 0) and over validation
    draws (first seed), of the per-(trial, mission) cells."""

    def groups(select):
        cells: dict[tuple, list[float]] = {}
        for r in rows:
            if select(r):
                cells.setdefault((r["trial"], r["mission"]), []).append(r["miou"])
        return [np.array(v) for v in cells.values() if len(v) >= 2]

    seeds = sorted({r["train_seed"] for r in rows})
    first = seeds[0] if seeds else None
    by_seed = groups(lambda r: r["draw"] == 0)
    by_draw = groups(lambda r: r["train_seed"] == first)
    return {
        "retraining_noise": pooled_spread(by_seed),
        "retraining_cells": len(by_seed),
        "validation_draw_noise": pooled_spread(by_draw)
        if any(r["draw"] for r in rows)
        else math.nan,
        "validation_cells": len(by_draw),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trials", nargs="+", type=Path, help="finished full trial folders")
    parser.add_argument("--mission", type=int, action="append", required=True)
    parser.add_argument("--seeds", default="11,12", help="training seeds, comma-separated")
    parser.add_argument("--draws", type=int, default=0, help="extra validation draws")
    parser.add_argument("--set", action="append", default=[], help="config KEY=VALUE")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(t, m, s, 0) for t in args.trials for m in args.mission for s in seeds]
    jobs += [
        (t, m, seeds[0], d)
        for t in args.trials
        for m in args.mission
        for d in range(1, args.draws + 1)
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(x) for x in args.out.read_text().splitlines()] if args.out.is_file() else []
    done = {(r["trial"], r["mission"], r["train_seed"], r["draw"]) for r in rows}
    for trial, m, seed, draw in jobs:
        if (trial.name, m, seed, draw) in done:
            continue
        row = run_one(trial, args.set, m, seed, draw)
        print(json.dumps(row), flush=True)
        with args.out.open("a") as f:
            f.write(json.dumps(row) + "\n")
        rows.append(row)
    print(json.dumps(summary(rows), indent=1))


if __name__ == "__main__":
    main()
