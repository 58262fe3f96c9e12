"""The schedule probe (issue 44), pre-registered: does a re-training schedule counted in
passes over the data let large training sets keep learning?

The old schedule (the ``places`` preset's re-training before this probe) validates every
20 steps and lowers the rate after 5 validations without a better validation mIoU, so
the patience before a rate drop is 100 steps whatever the data: 20 passes over 40 images,
5 over 160, 2.5 over 320. The gate's spread 320 scored below spread 160 on the places world
(0.665 against 0.682) after 30-37 passes against 60-83.

The new schedule, fixed before its first run:

- validate every ``max(20 steps, 2 passes)``: ``retraining.validate_every_passes = 2``
  (20 steps up to 80 images, 40 at 160, 80 at 320), patience 5 as before, so a rate drop
  waits 10 passes at 80 images and more, 20 passes below (as the old schedule);
- a step cap of ``max(2000 steps, 150 passes)``: ``retraining.budget_passes = 150``
  (2000 steps up to 106 images, 6000 at 320); everything else as the old schedule
  (plateau, warm-up 100 steps, two tenfold drops, the study network at 200 px, float32).

The probe re-trains the gate's spread 40, 160 and 320 views of the places world at
training seeds 1 and 2 with the new schedule, exactly as ``scripts/world_gate.py`` trains
and scores them (dense validation on 49 stratified views, the tiled test town), and
compares them with the gate's old-schedule rows (``docs/results/world/places/gate.jsonl``).
With ``NOISE`` the re-training noise (``semial.analysis.findings.RETRAINING_NOISE``,
0.02), on means over the two training seeds, the new schedule is **adopted** for the
``study`` and ``places`` presets when all of:

1. new spread(320) >= new spread(160) - NOISE   (a larger set is not worse),
2. new spread(40)  >= old spread(40)  - NOISE   (small sets do not lose),
3. new spread(160) >= old spread(160) - NOISE and new spread(320) >= old spread(320) - NOISE
   (it costs no large set anything);

otherwise it is **not adopted** and the presets keep the old schedule. At 40 images the
new schedule is the old one (2 passes are 10 steps, under the 20-step floor), so rule 2
measures only the machine's arithmetic: the old rows ran on another CPU.

Reported per training: test mIoU, per-class IoU, steps, passes, steps between
validations, wall seconds. Resumable like the gate (one JSON line per finished training in
``--out``; a rerun skips those). One torch thread.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/schedule_probe.py \\
        --out docs/results/retraining/schedule-probe/gate.jsonl [--only 320]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
from pathlib import Path

import numpy as np
import torch

from semial.analysis.findings import RETRAINING_NOISE, sample_std
from semial.cli.common import parse_sets

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("world_gate", ROOT / "scripts" / "world_gate.py")
gate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gate)

NEW_SCHEDULE = [
    "retraining.validate_every_passes=2",
    "retraining.budget_passes=150",
    "precision=float32",
]
"""The new schedule as ``--set`` values (see the module docstring), in float32 as the old
rows."""
OLD_ROWS = ROOT / "docs" / "results" / "world" / "places" / "gate.jsonl"
"""The gate's old-schedule rows of the places world."""
SIZES = (40, 160, 320)
"""Spread training-set sizes the probe trains."""
NOISE = RETRAINING_NOISE
"""The rules' tolerance, mIoU."""


def jobs(only: int | None = None) -> list[dict]:
    """The probe's trainings (spread views at every size and training seed of the gate)."""
    return [
        dict(variant="spread", images=n, train_seed=s, model="study")
        for n in SIZES
        if only is None or n == only
        for s in gate.TRAIN_SEEDS
    ]


def cell(rows: list[dict], n: int) -> tuple[float, float, int]:
    """Mean, sample spread and count of test mIoU of spread ``n`` with the study network."""
    values = [
        r["miou"]
        for r in rows
        if (r["variant"], r["images"], r["model"]) == ("spread", n, "study")
        and r["train_seed"] in gate.TRAIN_SEEDS
    ]
    if not values:
        return math.nan, math.nan, 0
    return float(np.mean(values)), float(sample_std(np.array(values))), len(values)


def verdict(old: list[dict], new: list[dict]) -> dict:
    """The three rules (each: measured, least, met) and whether the schedule is adopted
    (None while a cell lacks its two trainings)."""
    o = {n: cell(old, n) for n in SIZES}
    w = {n: cell(new, n) for n in SIZES}
    rules = {
        "1. new 320 - new 160": (w[320][0] - w[160][0], -NOISE),
        "2. new 40 - old 40": (w[40][0] - o[40][0], -NOISE),
        "3a. new 160 - old 160": (w[160][0] - o[160][0], -NOISE),
        "3b. new 320 - old 320": (w[320][0] - o[320][0], -NOISE),
    }
    out = {k: (v, least, bool(v >= least)) for k, (v, least) in rules.items()}
    complete = all(c[2] == len(gate.TRAIN_SEEDS) for c in (*o.values(), *w.values()))
    return {"rules": out, "adopted": all(ok for _, _, ok in out.values()) if complete else None}


def markdown(old: list[dict], new: list[dict]) -> str:
    lines = [
        "# Schedule probe: old schedule (steps) against new (passes)",
        "",
        "Written by `scripts/schedule_probe.py` (its docstring holds the pre-registered rule);",
        "spread views of the places world, test mIoU on the tiled test town, mean ± sample",
        "spread over training seeds 1 and 2; per training: steps, passes over the data, steps",
        "between validations and wall seconds.",
        "",
        "| N | schedule | test mIoU | per seed | steps | passes | validate every | train s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for n in SIZES:
        for name, rows in (("old", old), ("new", new)):
            mine = sorted(
                (
                    r
                    for r in rows
                    if (r["variant"], r["images"], r["model"]) == ("spread", n, "study")
                ),
                key=lambda r: r["train_seed"],
            )
            if not mine:
                lines.append(f"| {n} | {name} | not yet run | | | | | |")
                continue
            mean, spread, _ = cell(rows, n)
            per_seed = ", ".join(f"{r['miou']:.3f}" for r in mine)
            passes = [r.get("passes", round(r["steps"] * 8 / n, 1)) for r in mine]
            every = [r.get("validate_every", 20) for r in mine]
            lines.append(
                f"| {n} | {name} | {mean:.3f} ± {spread:.3f} | "
                f"{per_seed} | "
                f"{', '.join(str(r['steps']) for r in mine)} | "
                f"{', '.join(str(p) for p in passes)} | {', '.join(str(e) for e in every)} | "
                f"{', '.join(str(round(r['train_s'])) for r in mine)} |"
            )
    v = verdict(old, new)
    lines += ["", "| rule | measured | at least | met |", "| --- | --- | --- | --- |"]
    for name, (value, least, ok) in v["rules"].items():
        ran = bool(np.isfinite(value))
        shown, met = (f"{value:+.3f}", "yes" if ok else "no") if ran else ("not yet run", "-")
        lines.append(f"| {name} | {shown} | {least:+.2f} | {met} |")
    result = {None: "not decided yet", True: "adopted", False: "not adopted"}[v["adopted"]]
    lines += ["", f"The new schedule is **{result}** (noise {NOISE})."]
    named = [r for r in (*old, *new) if "class_names" in r]
    if named:
        names = named[0]["class_names"]
        lines += ["", "| N | schedule | " + " | ".join(names) + " |"]
        lines += ["| --- | --- |" + " --- |" * len(names)]
        for n in SIZES:
            for name, rows in (("old", old), ("new", new)):
                iou = [
                    [np.nan if x is None else x for x in r["iou"]]
                    for r in rows
                    if (r["variant"], r["images"], r["model"]) == ("spread", n, "study")
                ]
                if iou:
                    means = np.nanmean(np.array(iou, float), 0)
                    lines.append(
                        f"| {n} | {name} | " + " | ".join(f"{x:.3f}" for x in means) + " |"
                    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON-lines file to append to")
    parser.add_argument("--only", type=int, choices=SIZES, help="train only this size")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = gate.gate_config("places", parse_sets(NEW_SCHEDULE))
    new = gate.run_trainings(jobs(args.only), config, args.out, "places", NEW_SCHEDULE)
    text = markdown(gate.read_rows(OLD_ROWS), new)
    (args.out.parent / "probe.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
