"""Why ``self`` does not learn (issue 44): its pseudo labels measured against the truth, and
its re-training on them under stated variants.

1. **A self campaign.** ``frontier / self`` on the ``places`` preset for ``--missions``
   missions in ``--run`` (float32, one thread; resumable as any run folder), keeping the
   last mission's training set (``retraining.keep_training_set``). ``--set`` values reach
   its config (e.g. ``labelling.self_keep_warmup=true``).
2. **The pseudo labels.** Per mission, from the rows' ``pseudo_confusion``: accuracy, the
   pseudo labels' class mix against the truth's mix of the same pixels, per-class
   precision and recall. From the last mission's map and every stored frame: the map's
   label against the truth on the observed pixels by map-uncertainty decile (the pseudo
   labels are drawn from the lowest ``pseudo_beta``), and the model's own prediction.
   How often each re-training kept the weights of its first validation.
3. **Re-training variants** on the last mission's training set as the campaign saved it
   (``--variants``; the campaign's validation set and test set, its re-training config):

   - ``campaign``: from the warm-up model, pseudo labels only (what ``self`` does);
   - ``no_class_weights``: as ``campaign`` without the inverse-sqrt class weights;
   - ``with_warmup``: from the warm-up model, pseudo labels plus the dense warm-up images;
   - ``pretrained_with_warmup``: as ``with_warmup`` from the pre-trained model;

   and on training sets drawn again from the last mission's saved map (the map after the
   last re-fusion, which the next re-training would draw from), from the warm-up model:

   - ``sparse_rebuilt``: the campaign's rule (alpha of the lowest-uncertainty beta);
   - ``dense_pseudo``: every observed pixel gets the map's label, as the reference's
     self-supervised baseline renders "pixel-wise" pseudo labels
     (``labelling.pseudo_beta = 1``, ``labelling.pseudo_alpha = 160000``).

   A rerun keeps the variants already in ``diagnosis.json`` and trains the others.

Writes ``--out``/diagnosis.json and diagnosis.md. One torch thread.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/self_diagnosis.py --run runs/self-diag \\
        --out docs/results/retraining/self [--missions 3] [--variants campaign,with_warmup]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from semial.campaign import campaign_preset, run_campaign, with_overrides
from semial.campaign.campaign import (
    evaluate_model,
    pretrained_checkpoint,
    retrain_config,
    warmup_sets,
)
from semial.campaign.seeds import mission_seed, seed_stream
from semial.campaign.world import World
from semial.cli.common import parse_sets
from semial.labelling.training_set import training_set
from semial.mapping import load_map
from semial.metrics import IGNORE_INDEX
from semial.model import load_checkpoint
from semial.storage.arrays import read_arrays
from semial.storage.frames import FrameStore
from semial.training import LabelledSet, Sample, train
from semial.training.dataset import SOURCE_PSEUDO

VARIANTS = (
    "campaign",
    "no_class_weights",
    "with_warmup",
    "pretrained_with_warmup",
    "sparse_rebuilt",
    "dense_pseudo",
)
DENSE_PSEUDO = {"labelling": {"pseudo_beta": 1.0, "pseudo_alpha": 160_000}}
"""Every observed pixel a pseudo label: beta takes all of them, alpha (scaled to the image
area, 0.625 % of 400 x 400 per 1000) more than an image has."""


def campaign_config(missions: int, sets: list[str], preset: str = "places"):
    overrides = {
        "planner": "frontier",
        "labelling": {"strategy": "self"},
        "missions": missions,
        "threads": 1,
        "precision": "float32",
        "retraining": {"keep_training_set": True},
    }
    return with_overrides(with_overrides(campaign_preset(preset), overrides), parse_sets(sets))


def pseudo_tables(rows: list[dict], names: list[str]) -> list[dict]:
    """Per mission: accuracy, class mix of the pseudo labels and of the truth under them,
    per-class precision (of pixels labelled c, the share truly c) and recall share."""
    out = []
    for row in rows:
        conf = np.array(row.get("pseudo_confusion") or [], float)
        if conf.size == 0:
            continue
        total = conf.sum()
        out.append(
            dict(
                mission=row["mission"],
                pseudo_pixels=int(total),
                accuracy=float(np.trace(conf) / total),
                pseudo_mix=dict(zip(names, (conf.sum(0) / total).round(4).tolist(), strict=True)),
                truth_mix=dict(zip(names, (conf.sum(1) / total).round(4).tolist(), strict=True)),
                precision={
                    n: (None if conf[:, i].sum() == 0 else round(conf[i, i] / conf[:, i].sum(), 4))
                    for i, n in enumerate(names)
                },
            )
        )
    return out


def by_uncertainty(run: Path, mission: int, k: int, intrinsics, bins: int = 10) -> dict:
    """The last map's labels against the truth on every stored frame's observed pixels, by
    map-uncertainty decile (0: most certain), and the model's own predictions."""
    store = FrameStore(run / "frames")
    vmap = load_map(run / "maps" / f"mission_{mission:02d}.npz")
    unc, right, pred_right = [], [], []
    for key in store.keys():
        frame = store.load(key)
        view = vmap.render(frame.pose, intrinsics)
        ok = view.observed & (view.labels != IGNORE_INDEX) & (frame.labels != IGNORE_INDEX)
        ok &= np.isfinite(view.uncertainty)
        unc.append(view.uncertainty[ok])
        right.append(view.labels[ok] == frame.labels[ok])
        valid = frame.labels != IGNORE_INDEX
        pred_right.append(frame.pred[valid] == frame.labels[valid])
    u, r = np.concatenate(unc), np.concatenate(right)
    edges = np.quantile(u, np.linspace(0, 1, bins + 1))
    which = np.clip(np.searchsorted(edges, u, side="right") - 1, 0, bins - 1)
    return dict(
        observed_pixels=int(u.size),
        map_accuracy=float(r.mean()),
        model_accuracy=float(np.concatenate(pred_right).mean()),
        deciles=[
            dict(decile=b, upper=float(edges[b + 1]), accuracy=float(r[which == b].mean()))
            for b in range(bins)
        ],
    )


def kept_first(run: Path, missions: int) -> list[dict]:
    """Per re-training: the epoch whose weights were kept and whether it is the first."""
    out = []
    for m in range(missions):
        path = run / "history" / f"mission_{m:02d}.csv"
        if not path.is_file():
            continue
        lines = path.read_text().splitlines()[1:]
        val = np.array([float(line.split(",")[2]) for line in lines])
        best = int(np.argmax(val))
        out.append(
            dict(
                mission=m,
                epochs=len(val),
                kept_epoch=best,
                first=best == 0,
                first_val=round(float(val[0]), 4),
                best_val=round(float(val[best]), 4),
            )
        )
    return out


def variant(name: str, config, world: World, run: Path, last: int) -> dict:
    """Re-train one variant on the last mission's saved training set; its scores."""
    k = world.scene.classes.num_classes
    if name in ("sparse_rebuilt", "dense_pseudo"):
        drawn = with_overrides(config, DENSE_PSEUDO) if name == "dense_pseudo" else config
        vmap = load_map(run / "maps" / f"mission_{last:02d}.npz")
        store = FrameStore(run / "frames")
        rng = seed_stream(config.seed, last)
        data, _ = training_set(store, {}, vmap, drawn.labelling, world.intrinsics, rng)
        samples = list(data)
    else:
        saved = read_arrays(run / "training" / f"mission_{last:02d}.npz")
        samples = [
            Sample(rgb, lab, src)
            for rgb, lab, src in zip(saved["rgb"], saved["labels"], saved["source"], strict=True)
        ]
    warm, _ = warmup_sets(config, world)
    if name in ("with_warmup", "pretrained_with_warmup"):
        samples += list(warm)  # dense human labels
    base = (
        pretrained_checkpoint(config, torch.device("cpu"), False)
        if name == "pretrained_with_warmup"
        else run / "checkpoints" / "warmup.pt"
    )
    model = load_checkpoint(base, num_classes=k).model
    cfg = retrain_config(config, mission_seed(config.seed, last))
    if name == "no_class_weights":
        cfg = replace(cfg, class_weighting="none")
    start = time.perf_counter()
    result = train(model, LabelledSet(samples), world.validation, cfg, progress=False)
    seconds = time.perf_counter() - start
    scores = evaluate_model(config, world, model)
    history = [h.val_miou for h in result.history]
    return dict(
        variant=name,
        train_images=len(samples),
        pseudo_pixels=int(sum((s.source == SOURCE_PSEUDO).sum() for s in samples)),
        steps=result.steps,
        kept_epoch=result.best_epoch,
        first_val=round(history[0], 4),
        best_val=round(result.best_val_miou, 4),
        test_miou=round(scores["miou"], 4),
        iou=[None if v != v else round(v, 4) for v in scores["iou"]],
        train_s=round(seconds, 1),
    )


def markdown(report: dict) -> str:
    names = report["class_names"]
    lines = [
        "# Why `self` does not learn: the measurements",
        "",
        "Written by `scripts/self_diagnosis.py` (its docstring holds the protocol).",
        "",
    ]
    lines += ["## Pseudo labels against the truth", ""]
    lines += [
        "| mission | pseudo pixels | accuracy | "
        + " | ".join(f"{n}: pseudo / truth share" for n in names)
        + " |"
    ]
    lines += ["| --- | --- | --- |" + " --- |" * len(names)]
    for t in report["pseudo"]:
        mix = " | ".join(f"{t['pseudo_mix'][n]:.3f} / {t['truth_mix'][n]:.3f}" for n in names)
        lines.append(f"| {t['mission']} | {t['pseudo_pixels']} | {t['accuracy']:.3f} | {mix} |")
    lines += ["", "| mission | " + " | ".join(f"{n} precision" for n in names) + " |"]
    lines += ["| --- |" + " --- |" * len(names)]
    for t in report["pseudo"]:
        cells = " | ".join(
            "-" if t["precision"][n] is None else f"{t['precision'][n]:.3f}" for n in names
        )
        lines.append(f"| {t['mission']} | {cells} |")
    u = report.get("uncertainty")
    if u:
        lines += [
            "",
            f"Last map against the truth on {u['observed_pixels']} observed pixels of "
            f"every stored frame: accuracy {u['map_accuracy']:.3f} (the model's own "
            f"prediction of those frames: {u['model_accuracy']:.3f}).",
            "",
            "| map-uncertainty decile | upper bound | accuracy |",
            "| --- | --- | --- |",
        ]
        lines += [
            f"| {d['decile']} | {d['upper']:.4f} | {d['accuracy']:.3f} |" for d in u["deciles"]
        ]
    lines += [
        "",
        "## The campaign's re-trainings",
        "",
        "| mission | validations | kept | first validation mIoU | best |",
        "| --- | --- | --- | --- | --- |",
    ]
    for h in report["kept"]:
        lines.append(
            f"| {h['mission']} | {h['epochs']} | {h['kept_epoch']}"
            f"{' (the first)' if h['first'] else ''} | {h['first_val']:.3f} | "
            f"{h['best_val']:.3f} |"
        )
    if report["variants"]:
        lines += [
            "",
            "## Re-training variants on the last mission's training set",
            "",
            f"The warm-up model alone: test mIoU {report['baseline']:.3f}.",
            "",
            "| variant | images | pseudo pixels | steps | kept validation | first val | "
            "best val | test mIoU | train s |",
            "| --- |" + " --- |" * 8,
        ]
        for v in report["variants"]:
            lines.append(
                f"| {v['variant']} | {v['train_images']} | {v['pseudo_pixels']} | "
                f"{v['steps']} | {v['kept_epoch']} | {v['first_val']:.3f} | "
                f"{v['best_val']:.3f} | {v['test_miou']:.3f} | {v['train_s']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="the self campaign's folder")
    parser.add_argument("--out", type=Path, required=True, help="folder of the results")
    parser.add_argument("--missions", type=int, default=3)
    parser.add_argument("--preset", default="places", help="campaign preset (smoke: a test)")
    parser.add_argument("--set", action="append", default=[], help="campaign KEY=VALUE")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = campaign_config(args.missions, args.set, args.preset)
    resume = (args.run / "config.toml").is_file()
    run_campaign(config, args.run, resume=resume, progress=False, tensorboard=False)
    state = json.loads((args.run / "state.json").read_text())
    names = state["class_names"]
    world = World(config)
    last = args.missions - 1
    report = dict(
        config_sets=args.set,
        class_names=names,
        baseline=state["baseline"]["miou"],
        rows=[
            {k: r[k] for k in ("mission", "miou", "train_steps", "pseudo_accuracy")}
            for r in state["missions"]
        ],
        pseudo=pseudo_tables(state["missions"], names),
        uncertainty=by_uncertainty(args.run, last, len(names), world.intrinsics),
        kept=kept_first(args.run, args.missions),
        variants=[],
    )
    args.out.mkdir(parents=True, exist_ok=True)
    earlier = args.out / "diagnosis.json"
    if earlier.is_file():  # a rerun keeps what it measured before
        report["variants"] = json.loads(earlier.read_text()).get("variants", [])
    done = {v["variant"] for v in report["variants"]}
    for name in [v for v in args.variants.split(",") if v]:
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}")
        if name in done:
            continue
        report["variants"].append(variant(name, config, world, args.run, last))
        print(json.dumps(report["variants"][-1]), flush=True)
        (args.out / "diagnosis.json").write_text(json.dumps(report, indent=1))
        (args.out / "diagnosis.md").write_text(markdown(report))
    (args.out / "diagnosis.json").write_text(json.dumps(report, indent=1))
    (args.out / "diagnosis.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
