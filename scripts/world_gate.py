"""The learning-curve gate of a study world (issue 29), pre-registered: does more data, and
data from more places, still pay on this world?

The study network is re-trained as the study re-trains it (from its pre-trained model, the
campaign's re-training config: plateau schedule, early stopping on the validation set) on
N densely labelled nadir views of the flown town at the mission altitude:

- ``spread``: N views at random over the whole town (nested: the 40 are the first 40 of
  the 160, which are the first 160 of the 320);
- ``clustered``: the first N views of coverage's lawnmower from the corner nearest the
  campaign's start (lanes one footprint less the overlap apart, a view every
  ``max_speed * stream_interval`` metres along them), as coverage's first mission sees
  the town: one contiguous strip.

Each at two training seeds, scored on the preset's test town. The gate's own evaluation,
the same for every world it judges so that only the world differs: the test set tiles the
test town with non-overlapping footprints, and the validation set is 49 views, one per
cell of a 7 x 7 grid over the flown town. With ``--set validation=held_out`` (the
campaign setting, :mod:`semial.labelling.validation`) a ``validation_share`` of the N views
validates instead and is never trained on: N counts every labelled view, as a campaign's
human images do.

The world passes when, in means over the training seeds,

    spread(160) - spread(40)    >= 0.04 mIoU   (more data keeps paying), and
    spread(40)  - clustered(40) >= 0.03 mIoU   (where the data comes from matters),

about twice the re-training noise (``semial.analysis.findings.RETRAINING_NOISE``).
These settings and thresholds were committed before the gate's first run on any world;
they are not tuned. ``--capacity`` adds one run of the paper's full-width network on
400 px views at N = 320 (its own pre-training), ``--capacity-200`` the full-width network
on the study's 200 px views at N = 160 and 320 (issue 44; its own pre-training at 200 px),
to tell the network's capacity apart from
the world's: if it gains much over the study network at 320 views, the study network is
what saturates.

``--seeds K`` runs the cells of the two terms at training seeds 1..K (spread 320, in no
term, stays at 1 and 2). Every row scores the kept weights (``miou``, by the run's
``retraining.keep``) and, with ``--set retraining.keep=last_plateau``, the whole run's best
as well (``miou_run_best``): both rules from one training, paired (the schedule does not
depend on the rule). ``--carry EARLIER.jsonl`` copies the rows of an earlier gate of the
same world and settings in which both rules keep the same epoch (their history says so),
marked ``carried_from``; the others run again, and each rerun records whether it
reproduced the earlier row's validation history (``reproduces_carried``).

Resumable: one JSON line per training is appended to ``--out`` as it finishes, and a
rerun skips the trainings already there, and refuses to add trainings in another
precision than the file's (``auto`` resolves per machine; ``--set precision=float32``
pins it); ``gate.md`` beside it is rewritten with the table and the verdict after every
line. One torch thread.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/world_gate.py --preset study \\
        --out docs/results/world/study/gate.jsonl [--set KEY=VALUE ...] [--capacity]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.analysis.findings import RETRAINING_NOISE, sample_std
from semial.analysis.power import paired_interval
from semial.campaign.campaign import evaluate_model, retrain_config
from semial.campaign.config import CampaignConfig, campaign_preset, with_overrides
from semial.campaign.seeds import HOLDOUT_STREAM
from semial.campaign.world import World, nadir_views
from semial.cli.common import parse_sets
from semial.labelling.validation import split_held_out, validation_cost
from semial.model import load_checkpoint
from semial.model.device import resolve_precision
from semial.planning.coverage import CoverageConfig, lane_positions, lawnmower, nearest_corner
from semial.pretrain import render_labelled_set
from semial.provenance import git_state
from semial.training import train
from sim3d.recipes import cache_dir

SPREAD_SIZES = (40, 160, 320)
"""Training-set sizes of the spread views."""
CLUSTERED_SIZES = (40,)
"""Training-set sizes of the clustered views."""
TRAIN_SEEDS = (1, 2)
"""Training seeds (batch order, dropout) of every training."""
POSE_SEED = 29
"""Seed of the spread views' positions (the same for every world and training seed)."""
CAPACITY_SIZE = 320
"""Training-set size of the ``--capacity`` run."""
CAPACITY_200_SIZES = (160, 320)
"""Training-set sizes of the ``--capacity-200`` runs (training seed 1)."""
MORE_DATA_PAYS = 0.04
"""Least spread(160) - spread(40), mIoU."""
PLACE_MATTERS = 0.03
"""Least spread(40) - clustered(40), mIoU."""
GATE_EVALUATION = {
    "evaluation": {"layout": "tiled"},
    "validation_images": 49,
    "validation_layout": "stratified",
}
"""The gate's evaluation, the same on every world (see the module docstring)."""


def gate_config(preset: str, sets: dict) -> CampaignConfig:
    """The preset with the command line's ``--set`` values and the gate's evaluation."""
    config = with_overrides(with_overrides(campaign_preset(preset), sets), GATE_EVALUATION)
    return replace(config, precision=resolve_precision(config.precision, torch.device("cpu")))


def capacity_config(config: CampaignConfig, model: str = "paper") -> CampaignConfig:
    """``config`` with the paper's full-width network: ``paper`` on 400 px views,
    pre-trained on 400 px crops; ``paper-200`` on the config's own views and crops."""
    if model == "paper-200":
        return with_overrides(config, {"model": "paper"})
    return with_overrides(
        config,
        {"model": "paper", "mission": {"image_size": 400}, "pretrain": {"crop_size": 400}},
    )


def spread_poses(world: World, config: CampaignConfig, n: int) -> np.ndarray:
    """(n, 4, 4) nadir views at random over the flown area, mission altitude, north-up."""
    m = config.mission
    half = m.altitude_m * math.tan(math.radians(m.fov_deg) / 2)
    rng = np.random.default_rng([POSE_SEED, 0])
    return nadir_views(world.area, n, m.altitude_m, half, rng, False)


def clustered_poses(world: World, config: CampaignConfig, n: int) -> np.ndarray:
    """(n, 4, 4) the first ``n`` views of a lawnmower from the corner nearest the start:
    lanes a footprint less coverage's overlap apart, a view every ``max_speed *
    stream_interval`` metres along them (coverage's image stream)."""
    from sim3d.camera import camera_pose

    m, cov = config.mission, CoverageConfig()
    footprint = 2 * m.altitude_m * math.tan(math.radians(m.fov_deg) / 2)
    step = config.flight.max_speed_mps * m.stream_interval_s
    sx, sy = world.area.size_m
    lanes = [lane_positions(0, s, footprint, footprint * (1 - cov.overlap)) for s in (sx, sy)]
    along = [lane_positions(0, s, footprint, step) for s in (sx, sy)]
    xs, ys = (along[0], lanes[1]) if cov.orientation == "x" else (lanes[0], along[1])
    xy = lawnmower(xs, ys, cov.orientation, nearest_corner(world.start[:2], (sx, sy)))[:n]
    if len(xy) < n:
        raise SystemExit(f"the lawnmower has only {len(xy)} views, {n} asked for")
    z = np.maximum(m.altitude_m, world.area.height_at(xy[:, 0], xy[:, 1]) + 5.0)
    return np.stack([camera_pose(x, y, h) for (x, y), h in zip(xy, z, strict=True)])


def trainings(capacity: bool, capacity_200: bool = False, seeds: int | None = None) -> list[dict]:
    """Every training of the gate as (variant, images, train_seed, model) keys, in the order
    they run: the gate's terms (spread 40 and 160, clustered 40; at training seeds 1 to
    ``seeds``; None: ``TRAIN_SEEDS``) before spread 320 (at ``TRAIN_SEEDS``)."""
    # The cells of the two gate terms first, then the rest of the curve.
    terms = [("spread", n) for n in SPREAD_SIZES[:2]] + [("clustered", n) for n in CLUSTERED_SIZES]
    term_seeds = TRAIN_SEEDS if seeds is None else tuple(range(1, seeds + 1))
    out = [
        dict(variant=v, images=n, train_seed=s, model="study") for v, n in terms for s in term_seeds
    ]
    out += [
        dict(variant="spread", images=n, train_seed=s, model="study")
        for n in SPREAD_SIZES[2:]
        for s in TRAIN_SEEDS
    ]
    if capacity:
        out.append(dict(variant="spread", images=CAPACITY_SIZE, train_seed=1, model="paper"))
    if capacity_200:
        out += [
            dict(variant="spread", images=n, train_seed=1, model="paper-200")
            for n in CAPACITY_200_SIZES
        ]
    return out


def key_of(row: dict) -> tuple:
    return (row["variant"], row["images"], row["train_seed"], row["model"])


def read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def mean_of(rows: list[dict], variant: str, images: int) -> tuple[float, float, int]:
    """Mean, sample spread and count of the study network's test mIoU of one cell."""
    values = [
        r["miou"]
        for r in rows
        if (r["variant"], r["images"], r["model"]) == (variant, images, "study")
    ]
    if not values:
        return math.nan, math.nan, 0
    return float(np.mean(values)), float(sample_std(np.array(values))), len(values)


def scored(rows: list[dict], score: str) -> list[dict]:
    """``rows`` with ``miou`` replaced by their ``score`` (``miou``: the kept weights;
    ``miou_run_best``: the whole run's best, where the row has it)."""
    return [dict(r, miou=r.get(score, r["miou"])) for r in rows]


def verdict(rows: list[dict]) -> dict:
    """The two gate terms, each with its threshold and whether it is met; ``passes`` None
    while a term lacks its runs."""
    s40, s160 = mean_of(rows, "spread", 40)[0], mean_of(rows, "spread", 160)[0]
    c40 = mean_of(rows, "clustered", 40)[0]
    terms = {
        "more data pays: spread(160) - spread(40)": (s160 - s40, MORE_DATA_PAYS),
        "place matters: spread(40) - clustered(40)": (s40 - c40, PLACE_MATTERS),
    }
    out = {name: (value, least, value >= least) for name, (value, least) in terms.items()}
    measured = all(np.isfinite(v) for v, _, _ in out.values())
    return {"terms": out, "passes": all(ok for _, _, ok in out.values()) if measured else None}


def paired_terms(rows: list[dict]) -> dict:
    """Each gate term paired by training seed (the same views at both sizes or kinds): its
    mean difference with the 95 % t interval over the seeds both cells have."""

    def by_seed(variant: str, n: int) -> dict[int, float]:
        return {
            r["train_seed"]: r["miou"]
            for r in rows
            if (r["variant"], r["images"], r["model"]) == (variant, n, "study")
        }

    pairs = {
        "more data pays": (by_seed("spread", 160), by_seed("spread", 40)),
        "place matters": (by_seed("spread", 40), by_seed("clustered", 40)),
    }
    return {
        name: paired_interval(np.array([hi[k] - lo[k] for k in sorted(hi.keys() & lo.keys())]))
        for name, (hi, lo) in pairs.items()
    }


def last_plateau_start(history: list) -> int:
    """Index of the first validation after the last learning-rate drop of a row's
    ``history`` ([val mIoU, lr] per validation); 0 without a drop."""
    start = 0
    for i in range(1, len(history)):
        if history[i][1] < history[i - 1][1] * 0.5:  # a drop (the warm-up only rises)
            start = i
    return start


def kept_epochs(history: list) -> tuple[int, int]:
    """(whole run's best, last plateau's best) validation index of a row's ``history``:
    the first of equal maxima, as the trainer keeps them."""
    values = [v for v, _ in history]
    start = last_plateau_start(history)
    best = max(range(len(values)), key=lambda i: (values[i], -i))
    plateau = max(range(start, len(values)), key=lambda i: (values[i], -i))
    return best, plateau


def carried(earlier: list[dict], config: CampaignConfig, sets: list[str]) -> list[dict]:
    """The rows of an earlier gate that this one would record alike: the same world,
    settings (but ``retraining.keep``) and precision, and both keep rules keeping the
    same epoch; each marked with the commit it ran at (``carried_from``)."""
    keep_set = [x for x in sets if x.split("=")[0].strip() != "retraining.keep"]
    out = []
    for row in earlier:
        same = (row["scene"], row["test_scene"], row["precision"], row["sets"]) == (
            config.scene,
            config.evaluation.scene,
            config.precision,
            keep_set,
        )
        if row.get("keep", "best") != "best" or not same:
            continue
        best, plateau = kept_epochs(row["history"])
        if row["model"] == "study" and best == plateau:
            out.append(
                dict(
                    row,
                    sets=sets,
                    keep=config.retraining.keep,
                    kept_epoch=plateau,
                    run_best_epoch=best,
                    miou_run_best=row["miou"],
                    iou_run_best=row["iou"],
                    carried_from=row["commit"],
                )
            )
    return out


def rule_comparison(rows: list[dict]) -> list[str]:
    """Markdown lines: the trainings where the two keep rules kept different epochs, each
    paired difference ``last_plateau - best`` in test mIoU and their mean with its 95 %
    interval (the world page's adoption rule reads it, leaving out the case that
    suggested the rule: layout b, spread 40, seed 2)."""
    differ = [r for r in rows if "miou_run_best" in r and r["kept_epoch"] != r["run_best_epoch"]]
    if not differ:
        return []
    lines = [
        "",
        f"The two keep rules keep different epochs in {len(differ)} of "
        f"{sum('miou_run_best' in r for r in rows)} trainings (test mIoU; validation index "
        "of the kept weights):",
        "",
        "| views | N | seed | last_plateau | best | difference |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in sorted(differ, key=key_of):
        lines.append(
            f"| {r['variant']} | {r['images']} | {r['train_seed']} | {r['miou']:.3f} "
            f"({r['kept_epoch']}) | {r['miou_run_best']:.3f} ({r['run_best_epoch']}) | "
            f"{r['miou'] - r['miou_run_best']:+.3f} |"
        )
    ci = paired_interval(np.array([r["miou"] - r["miou_run_best"] for r in differ]))
    lines += ["", f"Mean difference {ci.mean:+.3f} [{ci.low:+.3f}, {ci.high:+.3f}] ({ci.n})."]
    return lines


def markdown(rows: list[dict], world: str) -> str:
    lines = [
        f"# World gate: {world}",
        "",
        "Written by `scripts/world_gate.py` (its docstring holds the protocol); test mIoU on the",
        "tiled test set, mean ± sample spread over the training seeds.",
        "",
        "| views | N | network | training seeds | test mIoU | mIoU per seed | steps | "
        "train time (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    cells = sorted({(r["variant"], r["images"], r["model"]) for r in rows})
    for variant, n, model in cells:
        mine = [r for r in rows if (r["variant"], r["images"], r["model"]) == (variant, n, model)]
        mine.sort(key=lambda r: r["train_seed"])
        values = np.array([r["miou"] for r in mine])
        lines.append(
            f"| {variant} | {n} | {model} | {', '.join(str(r['train_seed']) for r in mine)} | "
            f"{values.mean():.3f} ± {sample_std(values):.3f} | "
            f"{', '.join(f'{v:.3f}' for v in values)} | "
            f"{', '.join(str(r['steps']) for r in mine)} | "
            f"{', '.join(str(round(r['train_s'])) for r in mine)} |"
        )
    v = verdict(rows)
    lines += ["", "| gate term | measured | at least | met |", "| --- | --- | --- | --- |"]
    for name, (value, least, ok) in v["terms"].items():
        shown = f"{value:+.3f}" if np.isfinite(value) else "not yet run"
        lines.append(f"| {name} | {shown} | {least:.2f} | {'yes' if ok else 'no'} |")
    result = {None: "not decided yet", True: "passes", False: "fails"}[v["passes"]]
    lines += ["", f"The world **{result}** the gate (re-training noise {RETRAINING_NOISE})."]
    lines += ["", "Paired by training seed, 95 % t intervals:", ""]
    for name, ci in paired_terms(rows).items():
        lines.append(f"- {name}: {ci.mean:+.3f} [{ci.low:+.3f}, {ci.high:+.3f}] ({ci.n} seeds)")
    if any("miou_run_best" in r for r in rows):
        other = verdict(scored(rows, "miou_run_best"))
        shown = ", ".join(f"{value:+.3f}" for value, _, _ in other["terms"].values())
        result = {None: "not decided yet", True: "passes", False: "fails"}[other["passes"]]
        lines += ["", f"Under `keep = best` (each run's best): terms {shown}; it {result}."]
        lines += rule_comparison(rows)
    per_class = [r for r in rows if r["model"] == "study"]
    if per_class and "class_names" in per_class[0]:
        names = per_class[0]["class_names"]
        lines += ["", "| views | N | " + " | ".join(names) + " |"]
        lines += ["| --- | --- |" + " --- |" * len(names)]
        for variant, n, model in cells:
            if model != "study":
                continue
            iou = np.array(
                [
                    [np.nan if x is None else x for x in r["iou"]]
                    for r in rows
                    if (r["variant"], r["images"], r["model"]) == (variant, n, model)
                ],
                float,
            )
            lines.append(
                f"| {variant} | {n} | " + " | ".join(f"{x:.3f}" for x in np.nanmean(iou, 0)) + " |"
            )
    return "\n".join(lines) + "\n"


def check_precision(rows: list[dict], precision: str, out: Path, more: bool) -> None:
    """Refuse to add trainings in another precision than the rows already in ``out``:
    ``auto`` resolves per machine (bfloat16 on a CPU with AVX-512 BF16), and one table
    would mix two arithmetics."""
    ran = sorted({r["precision"] for r in rows if "precision" in r})
    if more and ran and ran != [precision]:
        raise SystemExit(
            f"the trainings in {out} ran in {', '.join(ran)}, these would run in {precision}; "
            f"pass --set precision={ran[0]} to go on as they ran, or another --out"
        )


def run_training(
    job: dict, config: CampaignConfig, world: World, preset: str, sets: list[str]
) -> dict:
    """Re-train the pre-trained model of ``config`` on the views of ``job`` (one of
    ``trainings``), score it on the test town and return the gate's row for it."""
    m = config.mission
    draw = spread_poses if job["variant"] == "spread" else clustered_poses
    poses = draw(world, config, max(SPREAD_SIZES) if draw is spread_poses else job["images"])
    data = render_labelled_set(world.area, poses[: job["images"]], world.intrinsics)
    base = config.pretrain.checkpoint(
        config.model, m.image_size, m.fov_deg, progress=False, precision=config.precision
    )
    model = load_checkpoint(base, num_classes=world.scene.classes.num_classes).model
    train_config = retrain_config(config, job["train_seed"])
    validation = world.validation
    if config.validation == "held_out":  # a share of the N views validates, never trains
        rng = np.random.default_rng([POSE_SEED, HOLDOUT_STREAM, job["images"]])
        data, validation = split_held_out(data, config.validation_share, rng)
    start = time.perf_counter()
    # a training cut off (a session's end) goes on from its progress file on this machine
    name = "-".join(str(v) for v in key_of(job)) + f"-{config.scene}-{config.precision}"
    progress_file = cache_dir() / "gate-progress" / f"{name}.pt"
    progress_file.parent.mkdir(parents=True, exist_ok=True)
    result = train(model, data, validation, train_config, progress_file=progress_file)
    trained = time.perf_counter()
    scores = evaluate_model(config, world, model)
    run_best = scores
    if result.run_best_state is not None:  # keep = last_plateau kept other weights
        model.load_state_dict(result.run_best_state)
        run_best = evaluate_model(config, world, model)
    return dict(
        job,
        scene=config.scene,
        test_scene=config.evaluation.scene,
        preset=preset,
        sets=sets,
        image_size=m.image_size,
        precision=config.precision,
        steps=result.steps,
        # passes over the training images, and steps between two validations
        passes=round(result.steps * train_config.batch_size / len(data), 1),
        validate_every=train_config.plan(len(data))[1],
        stopped_early=result.stopped_early,
        # each validation's mIoU and learning rate: where the schedule dropped and stopped
        history=[[round(h.val_miou, 4), h.lr] for h in result.history],
        best_val_miou=round(result.best_val_miou, 4),
        miou=round(scores["miou"], 4),
        accuracy=round(scores["accuracy"], 4),
        iou=[None if v != v else round(v, 4) for v in scores["iou"]],
        keep=train_config.keep,
        kept_epoch=result.best_epoch,
        run_best_epoch=result.run_best_epoch,
        miou_run_best=round(run_best["miou"], 4),
        iou_run_best=[None if v != v else round(v, 4) for v in run_best["iou"]],
        class_names=list(world.scene.classes.names),
        test_images=len(world.test_rgb),
        validation=config.validation,
        validation_images=len(validation),
        validation_pixels=validation_cost(validation, config.validation == "held_out").pixels,
        train_s=round(trained - start, 1),
        test_s=round(time.perf_counter() - trained, 1),
        commit=git_state()[0],
        dirty=git_state()[1],
        cpu=platform.processor() or platform.machine(),
    )


def run_trainings(
    jobs: list[dict],
    config: CampaignConfig,
    out: Path,
    preset: str,
    sets: list[str],
    carry: Path | None = None,
) -> list[dict]:
    """Run the ``jobs`` not yet in ``out`` (one JSON line each, appended as it finishes);
    returns every row of ``out``. Refuses to mix precisions (``check_precision``). With
    ``carry``, the rows of that earlier gate that ``carried`` takes are written first, and a
    rerun of one it does not take records whether it reproduced it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    earlier = {key_of(r): r for r in read_rows(carry)} if carry else {}
    rows = read_rows(out)
    done = {key_of(r) for r in rows}
    wanted = {key_of(t) for t in jobs}
    taken = [r for r in carried(list(earlier.values()), config, sets) if key_of(r) in wanted]
    with out.open("a") as f:
        for row in taken:
            if key_of(row) not in done:
                f.write(json.dumps(row) + "\n")
    rows = read_rows(out)
    done = {key_of(r) for r in rows}
    todo = [t for t in jobs if key_of(t) not in done]
    check_precision(rows, config.precision, out, bool(todo))
    worlds: dict[str, tuple[CampaignConfig, World]] = {}
    for job in todo:
        if job["model"] not in worlds:
            cfg = config if job["model"] == "study" else capacity_config(config, job["model"])
            worlds[job["model"]] = (cfg, World(cfg))
        row = run_training(job, *worlds[job["model"]], preset, sets)
        if key_of(job) in earlier:  # run again: the same run as before, or every row is
            row["reproduces_carried"] = row["history"] == earlier[key_of(job)]["history"]
        print(json.dumps(row), flush=True)
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")
        (out.parent / "gate.md").write_text(markdown(read_rows(out), config.scene))
    return read_rows(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="study", help="campaign preset of the world")
    parser.add_argument("--set", action="append", default=[], help="config KEY=VALUE")
    parser.add_argument("--out", type=Path, required=True, help="JSON-lines file to append to")
    parser.add_argument("--capacity", action="store_true", help="add the full-width run")
    parser.add_argument(
        "--seeds", type=int, default=None, help="training seeds of the terms' cells (1..K)"
    )
    parser.add_argument(
        "--carry", type=Path, default=None, help="an earlier gate.jsonl whose rows to reuse"
    )
    parser.add_argument(
        "--capacity-200", action="store_true", help="add the full-width runs at 200 px"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = gate_config(args.preset, parse_sets(args.set))
    if args.seeds is not None and args.seeds < 1:
        raise SystemExit(f"--seeds must be >= 1, got {args.seeds}")
    if args.carry is not None and not args.carry.is_file():
        raise SystemExit(f"--carry {args.carry}: no such file")
    jobs = trainings(args.capacity, args.capacity_200, args.seeds)
    rows = run_trainings(jobs, config, args.out, args.preset, args.set, args.carry)
    if rows:
        (args.out.parent / "gate.md").write_text(markdown(rows, config.scene))
        print(markdown(rows, config.scene))


if __name__ == "__main__":
    main()
