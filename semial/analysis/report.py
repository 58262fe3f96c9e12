"""Reports over run folders: the paper's figures, flown paths and markdown tables.

Runs that share planner, strategy and every other config key but the seed (and threads,
device) form one group, named ``planner / strategy`` with ``[key=value, ...]`` where the
runs differ in other keys (a sweep over any key is reported per value, never pooled); the
comparisons between groups are made within one such setting. Seeds are aggregated per mission
as the mean with the spread (sample standard deviation, a band) of mIoU and accuracy, against the
mean number of human-labelled images, of human-labelled pixels, of human seconds (the
labelling cost model, ``labelling.cost``), and per mission. Tables: per group and mission;
the human images each ``full`` group needs to reach the final mIoU of ``coverage / full``,
and its mIoU against coverage's at equal images (:func:`.findings.against_coverage`);
the clicks and seconds each ``clicks`` group needs to reach the final mIoU of ``semi``
(:func:`.findings.clicks_to_reach`); the three findings of the reference
(:mod:`.findings`); what the human images saw, by class and district (:mod:`.seen`); per
run, the steps each re-training took and the wall time; the class and district mix of the
flown and the test area. Figures: the curves, and per run its flown paths over the whole
scene with a held-out test area outlined (``paths_<run>.png``).
"""

from __future__ import annotations

import csv
import os
import shutil
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from semial.analysis.findings import (
    RULES_SET,
    Curves,
    against_coverage,
    clicks_to_reach,
    findings,
    mean_spread,
    sample_std,
)
from semial.analysis.power import paired_interval, seeds_needed
from semial.analysis.seen import district_raster, human_footprints, seen_shares
from semial.campaign.config import CampaignConfig, flown_area
from semial.campaign.run_folder import RunFolder, RunFolderError
from semial.labelling.strategies import STRATEGIES
from semial.storage.arrays import read_arrays
from sim3d.files import check_output_folder, new_folder, replace_folder, write_atomic

if TYPE_CHECKING:
    from sim3d.scene import Scene

__all__ = ["RunRecord", "is_report_file", "load_run", "write_report"]


class RunRecord:
    """A run folder's config and metrics rows."""

    def __init__(self, root: Path, config: CampaignConfig, rows: list[dict]) -> None:
        self.root = root
        self.config = config
        self.rows = rows
        self.setting = ""
        """The config keys besides planner and strategy that set this run apart from other
        runs of the report (``key=value, ...``; see :func:`label_settings`)."""

    @property
    def group(self) -> str:
        """``planner / strategy``, the name the findings know groups by."""
        return f"{self.config.planner} / {self.config.labelling.strategy}"

    @property
    def label(self) -> str:
        """The group with its setting: runs of one label differ only in their seed."""
        return f"{self.group} [{self.setting}]" if self.setting else self.group


_NOT_A_SETTING = {"seed", "threads", "preset", "planner", "labelling.strategy"}
"""Config keys that do not set groups apart: the seed (what a group aggregates over), the
threads and device (how a run computed), the preset's name (its values are compared), and
planner and strategy (the group's own name)."""


def _flat(table: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in table.items():
        if isinstance(value, dict) and key != "planner_options":
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = repr(value)
    return out


def label_settings(runs: list[RunRecord]) -> list[str]:
    """Set each run's ``setting`` to the values of the config keys that differ between the
    runs (besides :data:`_NOT_A_SETTING`; a ``labelling`` key only where it differs between
    runs of one strategy), so that a sweep over any key is reported per value instead of
    pooled as if its runs were seeds. Returns the differing keys."""
    from semial.config_io import to_plain

    flats = [_flat(to_plain(r.config)) for r in runs]
    keys = sorted({k for f in flats for k in f} - _NOT_A_SETTING)

    def differs(key: str) -> bool:
        if not key.startswith("labelling."):
            return len({f.get(key) for f in flats}) > 1
        # A labelling detail that differs only between strategies (clicks' budget beside
        # semi runs) belongs to the strategy, which names the group already.
        by_strategy = defaultdict(set)
        for run, flat in zip(runs, flats, strict=True):
            by_strategy[run.config.labelling.strategy].add(flat.get(key))
        return any(len(values) > 1 for values in by_strategy.values())

    differing = [k for k in keys if differs(k)]
    for run, flat in zip(runs, flats, strict=True):
        run.setting = ", ".join(f"{k}={flat.get(k, '-')}" for k in differing)
    return differing


def load_run(root: str | os.PathLike) -> RunRecord:
    root = Path(root)
    if not (root / "config.toml").is_file():
        raise RunFolderError(f"{root} is not a run folder (no config.toml)")
    config = RunFolder.stored_config(root)
    rows = list(RunFolder(root, config).state()["missions"])
    if rows:
        return RunRecord(root, config, rows)
    path = root / "metrics.csv"
    if path.is_file():
        with path.open() as f:
            for row in csv.DictReader(f):
                # A short line (cut off, or of fewer columns) leaves its missing keys out.
                rows.append({k: _number(v) for k, v in row.items() if v is not None})
    return RunRecord(root, config, rows)


def _number(text: str):
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text else value


_AGGREGATED = (
    "human_images",
    "human_pixels",
    "human_clicks",
    "human_seconds",
    "validation_images",
    "validation_pixels",
    "validation_seconds",
    "miou",
    "accuracy",
    "ece",
)


def _aggregate(runs: list[RunRecord]) -> dict[str, dict[str, np.ndarray]]:
    """group -> per-mission arrays: mean/std of the metrics and label costs."""
    groups: dict[str, list[RunRecord]] = defaultdict(list)
    for run in runs:
        if run.rows:
            groups[run.label].append(run)
    out = {}
    for name, members in sorted(groups.items()):
        n = min(len(r.rows) for r in members)
        table = {}
        per_seed = {}
        for key in (*_AGGREGATED, "own_miou"):
            # Runs written before a column existed give NaN for it.
            values = np.array([[_value(r.rows[m], key) for m in range(n)] for r in members], float)
            per_seed[key] = values
            table[key] = values.mean(0)
            table[key + "_std"] = sample_std(values, axis=0)
        table["iou"] = np.array(  # (S, M, K); NaN where a row holds no per-class IoU
            [[_class_ious(r.rows[m]) for m in range(n)] for r in members], float
        )
        table["seeds"] = np.array([r.config.seed for r in members])
        table["curves"] = Curves(
            seeds=table["seeds"],
            human_images=per_seed["human_images"],
            human_pixels=per_seed["human_pixels"],
            miou=per_seed["miou"],
            human_clicks=per_seed["human_clicks"],
            human_seconds=per_seed["human_seconds"],
            validation_pixels=per_seed["validation_pixels"],
            validation=members[0].config.validation,
        )
        table["evaluated"] = np.array(  # (M,) missions whose mIoU is re-trainings' mean
            [any(r.rows[m].get("eval_miou") is not None for r in members) for m in range(n)]
        )
        table["mission"] = np.arange(n, dtype=float) + 1
        table["lengths"] = {r.root.name: len(r.rows) for r in members}
        table["group"], table["setting"] = members[0].group, members[0].setting
        table["validation"] = members[0].config.validation
        out[name] = table
    return out


def _value(row: dict, key: str) -> float:
    """A row's figure ``key`` for the report: ``miou`` is the mean over the mission's
    evaluation re-trainings and its own where it has them (``eval_miou``), ``own_miou``
    the campaign's own re-training's alone; NaN where the row lacks it."""
    if key == "own_miou":
        key = "miou"
    elif key == "miou" and row.get("eval_miou") is not None:
        key = "eval_miou"
    value = row.get(key)
    return np.nan if value is None else value


def _class_ious(row: dict) -> list[float]:
    """A row's per-class IoU (state.json keeps it, metrics.csv does not); NaN for a class
    absent from the test images (None) and for every class when the row has none."""
    ious = row.get("iou")
    if not isinstance(ious, list):
        return [np.nan] * _MAX_CLASSES
    values = [np.nan if v is None else float(v) for v in ious[:_MAX_CLASSES]]
    return values + [np.nan] * (_MAX_CLASSES - len(values))


_MAX_CLASSES = 32
"""Width of the per-class IoU arrays of the aggregate (more classes than any table has)."""


def _class_table(agg: dict, names: list[str]) -> list[str]:
    """Per group, at its last mission: each class's test IoU (mean ± spread over seeds) and
    the mIoU over the classes other than clutter, where a rare class's swings between
    re-trainings do not dominate."""
    rows = {name: t["iou"][:, -1, : len(names)] for name, t in agg.items()}
    rows = {name: v for name, v in rows.items() if np.isfinite(v).any()}
    if not rows:
        return []
    keep = [i for i, n in enumerate(names) if n != "clutter"]
    lines = [
        "",
        "## Test IoU per class at the last mission",
        "",
        "| planner / strategy | " + " | ".join(names) + " | mIoU without clutter |",
        "| --- |" + " --- |" * (len(names) + 1),
    ]
    for name, iou in rows.items():
        cells = [mean_spread(iou[:, k]) for k in range(len(names))]
        without = np.nanmean(iou[:, keep], axis=1) if keep else np.full(len(iou), np.nan)
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {mean_spread(without)} |")
    return lines


def _class_names(runs: list[RunRecord]) -> list[str]:
    """The classes' names, from the class mix a run recorded (else the Potsdam table)."""
    for run in runs:
        mixes = RunFolder(run.root, run.config).state().get("mixes") or {}
        if "test_images" in mixes:
            return list(mixes["test_images"])
    from sim3d.classes import POTSDAM

    return list(POTSDAM.names)


def _curves(agg: dict, x_key: str, path: Path, xlabel: str, log_x: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, t in agg.items():
        for ax, key in zip(axes, ("miou", "accuracy"), strict=True):
            x, y, s = t[x_key], t[key], t[key + "_std"]
            ax.plot(x, y, marker="o", label=f"{name} (n={len(t['seeds'])})")
            ax.fill_between(x, y - s, y + s, alpha=0.2)
    for ax, key in zip(axes, ("mIoU", "accuracy"), strict=True):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
        if log_x:
            ax.set_xscale("log")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _paths_figure(run: RunRecord, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = sorted((run.root / "paths").glob("mission_*.npz"))
    if not files:
        return None
    from matplotlib.patches import Rectangle

    RunFolder.check_paths(run.root, run.config, ("scene",))  # one line if it has moved
    scene, (dx, dy), test = scene_areas(run.config)
    sx, sy = scene.size_m
    fig, ax = plt.subplots(figsize=(6, 6 * sy / sx))
    ax.imshow(scene.rgb, extent=(0, sx, 0, sy))
    if test is not None:
        tx, ty, tw, th = test
        ax.add_patch(Rectangle((tx, ty), tw, th, fill=True, fc="white", alpha=0.35, lw=0))
        ax.add_patch(
            Rectangle((tx, ty), tw, th, fill=False, ec="white", lw=1.5, ls="--", label="test area")
        )
    colours = plt.cm.plasma(np.linspace(0.1, 0.9, len(files)))
    for f, colour in zip(files, colours, strict=True):
        data = read_arrays(f)
        pts, wps = data["path"], data["waypoints"]
        if len(pts):
            ax.plot(
                pts[:, 0] + dx, pts[:, 1] + dy, color=colour, lw=1.5, label=f.stem.replace("_", " ")
            )
        if len(wps):
            ax.scatter(wps[:, 0] + dx, wps[:, 1] + dy, color=colour, s=12, zorder=3)
    ax.set_xlim(0, sx)
    ax.set_ylim(0, sy)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"{run.root.name}: {run.group}, seed {run.config.seed}")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def scene_areas(
    config: CampaignConfig,
) -> tuple[Scene, tuple[float, float], tuple[float, float, float, float] | None]:
    """What the paths figure draws: the campaign's whole scene, the offset (x, y) metres of
    the flown area's frame in it (paths are stored in that frame) and the held-out test
    area as (x, y, width, height) metres in the scene's frame (None: a separate test
    scene)."""
    from sim3d.recipes import resolve_scene

    e = config.evaluation
    scene = resolve_scene(config.scene)
    if e.scene is not None:
        return scene, (0.0, 0.0), None
    area, test = e.areas(scene)
    return scene, _offset(area, scene), (*_offset(test, scene), *test.size_m)


def _offset(part: Scene, scene: Scene) -> tuple[float, float]:
    """Where a sub-scene of ``scene`` (``Scene.crop``) has its south-west corner in
    ``scene``'s frame, metres."""
    if part is scene:
        return 0.0, 0.0
    inner, outer = part.meta.get("offset_m", [0.0, 0.0]), scene.meta.get("offset_m", [0.0, 0.0])
    return inner[0] - outer[0], inner[1] - outer[1]


def _seen_tables(agg: dict, runs: list[RunRecord]) -> list[str]:
    """Per group whose strategy labels waypoint images, after its first and its last
    mission: the share of the flown area under a human image, the class mix of that ground
    and the share of each district's area under it (:mod:`.seen`), mean ± spread over the
    seeds; the flown area's own class mix as the first row."""
    areas: dict[str, tuple] = {}  # scene spec -> (area, district raster or None)
    rows: list[tuple[str, int, list[dict], Scene]] = []
    for name, t in agg.items():
        members = [r for r in runs if r.label == name and r.rows]
        first = members[0].config
        last = len(t["miou"])
        stored = (r.root / "paths" / f"mission_{last - 1:02d}.npz" for r in members)
        if not STRATEGIES.get(first.labelling.strategy).labels_waypoints or not all(
            p.is_file() for p in stored
        ):  # no human waypoint images, or runs written without their paths
            continue
        if first.scene not in areas:
            RunFolder.check_paths(members[0].root, first, ("scene",))
            area = flown_area(first)
            whole = first.evaluation.scene is not None  # the raster is the whole town's
            areas[first.scene] = (area, district_raster(area) if whole else None)
        area, districts = areas[first.scene]
        for m in sorted({1, last}):
            shares = [
                seen_shares(area, human_footprints(r.root, r.config, m), districts) for r in members
            ]
            rows.append((name, m - 1, shares, area))
    if not rows:
        return []

    def pct(values) -> str:
        return mean_spread(100 * np.asarray(values, float), ".1f")

    area = rows[0][3]
    names = list(area.classes.names)
    lines = [
        "",
        "## What the human images saw",
        "",
        "The ground under the footprints of the human-labelled waypoint images so far, each"
        " place counted once, seen from straight above (from the waypoints the run folders"
        " keep): its share of the flown area, its class mix, and the share of each"
        " district's area it covers. Percent, mean ± spread over the seeds.",
        "",
        "| planner / strategy | mission | seeds | area seen | " + " | ".join(names) + " |",
        "| --- | --- | --- | --- |" + " --- |" * len(names),
    ]
    flown = " | ".join(f"{100 * share:.1f}" for share in area.class_fractions().values())
    lines.append(f"| flown area | - | - | 100.0 | {flown} |")
    for name, m, shares, _ in rows:
        cells = [pct([s["area"] for s in shares])]
        cells += [pct([s["classes"][n] for s in shares]) for n in names]
        lines.append(f"| {name} | {m} | {len(shares)} | " + " | ".join(cells) + " |")
    with_districts = [row for row in rows if "districts" in row[2][0]]
    if with_districts:
        kinds = list(with_districts[0][2][0]["districts"])
        lines += [
            "",
            "| planner / strategy | mission | seeds | " + " | ".join(kinds) + " |",
            "| --- | --- | --- |" + " --- |" * len(kinds),
        ]
        for name, m, shares, _ in with_districts:
            cells = [pct([s["districts"][k] for s in shares]) for k in kinds]
            lines.append(f"| {name} | {m} | {len(shares)} | " + " | ".join(cells) + " |")
    return lines


def _count(value: float) -> str:
    """A rounded count, "-" for a column the run did not record (NaN)."""
    return f"{value:.0f}" if np.isfinite(value) else "-"


def _pm(t: dict, key: str, m: int) -> str:
    """Mean ± spread of ``key`` at mission ``m``; the mean alone for one seed (no spread)."""
    if len(t["seeds"]) == 1:
        return f"{t[key][m]:.3f}"
    return f"{t[key][m]:.3f} ± {t[key + '_std'][m]:.3f}"


def _markdown(agg: dict, runs: list[RunRecord]) -> str:
    lines = ["# semial report", "", f"Runs: {', '.join(r.root.name for r in runs)}", ""]
    lines += [
        "| planner / strategy | mission | seeds | human images | human pixels | clicks | human"
        " seconds | mIoU | accuracy | ECE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, t in agg.items():
        for m in range(len(t["miou"])):
            lines.append(
                f"| {name} | {m} | {len(t['seeds'])} | {t['human_images'][m]:.1f} | "
                f"{t['human_pixels'][m]:.0f} | {_count(t['human_clicks'][m])} | "
                f"{_count(t['human_seconds'][m])} | {_pm(t, 'miou', m)} | "
                f"{_pm(t, 'accuracy', m)} | {t['ece'][m]:.3f} |"
            )
    cut = [
        f"- {name}: missions 0-{len(t['miou']) - 1}, those all {len(t['lengths'])} runs "
        f"reached ({', '.join(f'{run} has {n}' for run, n in t['lengths'].items())})"
        for name, t in agg.items()
        if len(set(t["lengths"].values())) > 1
    ]
    if cut:
        lines += ["", "Groups whose runs completed different numbers of missions are shown "
                  "to the last mission all of them reached:", *cut]  # fmt: skip
    lines += _evaluation_table(agg)
    lines += _labels_table(agg)
    lines += _class_table(agg, _class_names(runs))
    for setting in sorted({t["setting"] for t in agg.values()}):
        part = {t["group"]: t for t in agg.values() if t["setting"] == setting}
        if setting:  # a sweep over another key: the comparisons hold within one value
            lines += ["", f"## At {setting}"]
        lines += _comparisons(part)
    lines += _seen_tables(agg, runs) + _run_table(runs) + _mix_table(runs)
    return "\n".join(lines) + "\n"


def _evaluation_table(agg: dict) -> list[str]:
    """Where missions have evaluation re-trainings (``evaluation.retrainings``): the mIoU
    above is their mean with the campaign's own; this shows the own beside it."""
    evaluated = [(name, t, m) for name, t in agg.items() for m in np.flatnonzero(t["evaluated"])]
    if not evaluated:
        return []
    lines = [
        "",
        "At the missions with evaluation re-trainings, the mIoU above is the mean of each "
        "run's own re-training and its evaluation re-trainings of the same training set "
        "(the data, not one training's luck); the campaign's own re-training, which guided "
        "its next mission, alone:",
        "",
        "| planner / strategy | mission | mIoU (mean of re-trainings) | mIoU (own re-training) |",
        "| --- | --- | --- | --- |",
    ]
    for name, t, m in evaluated:
        lines.append(f"| {name} | {m} | {_pm(t, 'miou', m)} | {_pm(t, 'own_miou', m)} |")
    return lines


def _labels_table(agg: dict) -> list[str]:
    """Every label each group used by its last mission: the human's training labels, the
    validation labels that chose the weights (``dense``: views the campaign did not pay
    for, added here; ``held_out``: part of the human's labels, shown apart), and all."""
    lines = [
        "",
        "## Every label used (last mission)",
        "",
        "Validation `dense`: the reference's dense views, not labelled by the campaign's human;",
        "`held_out`: images held out of the human-labelled ones, never trained on. Means over",
        "the seeds; `-`: a run written before validation labels were recorded.",
        "",
        "| planner / strategy | validation | training: images | training: pixels | "
        "validation: images | validation: pixels | all: images | all: pixels | "
        "all: human seconds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, t in agg.items():
        m = len(t["miou"]) - 1
        images, pixels = t["human_images"][m], t["human_pixels"][m]
        v_images, v_pixels = t["validation_images"][m], t["validation_pixels"][m]
        seconds = t["human_seconds"][m]
        if t["validation"] == "held_out":  # already among the human's labels
            train_images, train_pixels = images - v_images, pixels - v_pixels
            all_images, all_pixels = images, pixels
        else:
            train_images, train_pixels = images, pixels
            all_images, all_pixels = images + v_images, pixels + v_pixels
            seconds = seconds + t["validation_seconds"][m]
        lines.append(
            f"| {name} | {t['validation']} | {_count(train_images)} | {_count(train_pixels)} | "
            f"{_count(v_images)} | {_count(v_pixels)} | {_count(all_images)} | "
            f"{_count(all_pixels)} | {_count(seconds)} |"
        )
    return lines


def _comparisons(agg: dict) -> list[str]:
    """The tables that compare groups of one setting (keyed by ``planner / strategy``):
    clicks to reach semi, images to reach coverage, mIoU at equal images, the findings."""
    lines: list[str] = []
    curves = {name: t["curves"] for name, t in agg.items()}
    lines += _clicks_table(clicks_to_reach(curves))
    results, needed = findings(curves)
    if needed:
        lines += [
            "",
            "## Human images to reach coverage's final mIoU",
            "",
            "| planner / strategy | images needed (mean ± spread) | seeds that reached it |",
            "| --- | --- | --- |",
        ]
        for name, images in needed.items():
            reached = int(np.isfinite(images).sum())
            lines.append(f"| {name} | {mean_spread(images, '.0f')} | {reached}/{len(images)} |")
    lines += _equal_images_table(against_coverage(curves))
    lines += ["", "## The reference's findings", ""]
    lines += [f"Verdict rules as set on {RULES_SET} (`semial/analysis/findings.py`).", ""]
    missions = {name: len(t["miou"]) for name, t in agg.items()}
    if len(set(missions.values())) > 1:
        # A partly finished sweep: "final" means a different mission in each group.
        counts = ", ".join(f"{name} {n}" for name, n in missions.items())
        lines += [f"Groups reach different missions ({counts}): their finals do not compare.", ""]
    lines += ["| claim | measured | verdict |"]
    lines += ["| --- | --- | --- |"]
    lines += [f"| {f.claim} | {f.measured} | {f.verdict} |" for f in results]
    return lines


POWER_GAP = 0.03
"""The paired gap the report sizes designs for (issue 45: a study must detect 0.03 mIoU in
finding 1's equal-images comparison with 80 % power)."""


def _equal_images_table(rows) -> list[str]:
    """Each ``full`` group's mIoU minus coverage's at the same human images and seed, with
    the paired gap's 95 % interval and the seeds a design needs to detect ``POWER_GAP``
    with 80 % power at the paired spread measured here."""
    if not rows:
        return []
    lines = [
        "",
        "## mIoU against coverage's at equal human images",
        "",
        "Coverage's curve at the same seed, read linearly at the planner's image counts"
        " (missions outside coverage's range not compared); positive: above coverage. The"
        " interval is the paired t interval over seeds (`semial/analysis/power.py`); the"
        f" seeds needed detect a paired gap of {POWER_GAP} with 80 % power at the spread of"
        " these differences.",
        "",
        "| planner / strategy | seeds | final images | gap at its final images |"
        " 95 % interval | seeds for 80 % power | gap over its missions (mean) |"
        " missions compared |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        interval = paired_interval(r.final_gap)
        shown = (
            "-" if not np.isfinite(interval.low) else f"[{interval.low:+.3f}, {interval.high:+.3f}]"
        )
        needed = seeds_needed(POWER_GAP, interval.spread) if np.isfinite(interval.spread) else None
        lines.append(
            f"| {r.group} | {len(r.seeds)} | {mean_spread(r.final_images, '.0f')} | "
            f"{mean_spread(r.final_gap, '+.3f')} | {shown} | {needed or '-'} | "
            f"{mean_spread(r.mean_gap, '+.3f')} | {', '.join(str(n) for n in r.compared)} |"
        )
    return lines


def _clicks_table(efforts) -> list[str]:
    """The clicks and seconds each ``clicks`` group needs to reach ``semi``'s final mIoU."""
    if not efforts:
        return []
    lines = [
        "",
        "## Clicks to reach semi's final mIoU",
        "",
        "| clicks group | semi's final mIoU | semi's seconds | clicks needed | seconds needed |"
        " seeds that reached it |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for e in efforts:
        reached = np.isfinite(e.clicks)
        clicks = mean_spread(e.clicks, ".0f")
        seconds = mean_spread(e.seconds, ".0f")
        lines.append(
            f"| {e.group} | {e.level:.3f} | {e.target_seconds:.0f} | {clicks} | {seconds} | "
            f"{int(reached.sum())}/{len(e.clicks)} |"
        )
    return lines


def _run_table(runs: list[RunRecord]) -> list[str]:
    """One row per run: its re-training schedule and step budget, the steps each
    re-training took, how many ended at the budget (not converged by its own rule), and
    the wall time of its completed missions."""
    lines = [
        "",
        "## Runs",
        "",
        "| run | planner / strategy | seed | re-training | steps per mission | at the budget "
        "| wall time (min) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for run in runs:
        c = run.config
        head = f"| {run.root.name} | {run.label} | {c.seed} | "
        head += f"{c.retraining.schedule.replace('_', '-')}, at most {c.retraining.budget} steps"
        if not run.rows:
            lines.append(f"{head} | no mission yet | - | - |")
            continue
        taken = [r.get("train_steps") for r in run.rows]
        steps = ", ".join("?" if n is None else str(n) for n in taken)
        capped = sum(1 for n in taken if n is not None and n >= c.retraining.budget)
        wall = sum(float(r.get("wall_time_s", 0.0)) for r in run.rows) / 60
        lines.append(f"{head} | {steps} | {capped}/{len(taken)} | {wall:.1f} |")
    return lines


def _mix_table(runs: list[RunRecord]) -> list[str]:
    """Class (and district) shares of the flown and test areas, from the first run that
    recorded them."""
    for run in runs:
        mixes = RunFolder(run.root, run.config).state().get("mixes")
        if mixes:
            break
    else:
        return []
    lines = ["", f"## Flown and test area ({run.config.scene} / {run.config.evaluation.scene})"]
    if "test_images" in mixes:
        lines += [
            "",
            "Areas are shares of the label map seen from straight above; test images are"
            " shares of the rendered views' pixels, where crowns, roofs and walls hide ground"
            " seen at an angle (up to the half field of view at an image's edge).",
        ]
    for title, keys in (
        ("classes", ("flown_area", "test_area", "test_images")),
        ("districts", ("flown_districts", "test_districts")),
    ):
        keys = [k for k in keys if k in mixes]
        if not keys:
            continue
        names = list(mixes[keys[0]])
        lines += ["", f"| {title} | " + " | ".join(k.replace("_", " ") for k in keys) + " |"]
        lines += ["| --- |" + " --- |" * len(keys)]
        for n in names:
            row = " | ".join(f"{100 * mixes[k].get(n, 0.0):.1f} %" for k in keys)
            lines.append(f"| {n} | {row} |")
    return lines


def is_report_file(name: str) -> bool:
    """Whether a file of this name is one :func:`write_report` makes (and replaces)."""
    return name == "report.md" or (
        name.endswith(".png") and name.startswith(("curves_vs_", "paths_"))
    )


def install_report(
    tmp: Path, out: Path, is_own: Callable[[str], bool] = is_report_file, last: str = "report.md"
) -> None:
    """Put the finished report folder ``tmp`` in place as ``out``. Over an existing report
    the old report's own files (``is_own``) not made again are deleted and the new ones
    renamed in one by one, ``last`` last (a crash leaves old and new figures, never a lost
    file); every other file of ``out`` stays where it is."""
    if not out.is_dir() or not any(out.iterdir()):
        replace_folder(tmp, out)
        return
    for old in out.iterdir():
        if old.is_file() and is_own(old.name) and not (tmp / old.name).exists():
            old.unlink()
    for name in sorted((p.name for p in tmp.iterdir()), key=lambda n: n == last):
        os.replace(tmp / name, out / name)
    tmp.rmdir()


def write_report(
    runs: list[str | os.PathLike], out: str | os.PathLike, force: bool = False
) -> Path:
    """Figures and ``report.md`` for the given run folders as the folder ``out``; returns
    report.md. ``out`` must be missing, empty, or (with ``force``) a report folder, whose
    report is then replaced: its own files (:func:`is_report_file`) go, anything else in
    it (a page or notes put beside the report) stays."""
    records = [load_run(r) for r in runs]
    label_settings(records)
    if not any(r.rows for r in records):
        raise RunFolderError("none of the runs has a finished mission yet; nothing to report")
    out = Path(out)
    check_output_folder(out, marker="report.md", kind="report folder", force=force)
    tmp = new_folder(out)
    try:
        agg = _aggregate(records)
        figures = [
            _curves(agg, "human_images", tmp / "curves_vs_images.png", "human-labelled images"),
            _curves(agg, "mission", tmp / "curves_vs_missions.png", "missions"),
            _curves(
                agg,
                "human_pixels",
                tmp / "curves_vs_pixels.png",
                "human-labelled pixels",
                log_x=True,
            ),
        ]
        # Runs written before the cost model existed have no seconds to draw.
        if any(np.isfinite(t["human_seconds"]).any() for t in agg.values()):
            figures.append(
                _curves(
                    agg,
                    "human_seconds",
                    tmp / "curves_vs_seconds.png",
                    "human seconds (labelling cost model)",
                    log_x=True,
                )
            )
        drawn: set[str] = set()
        for run in sorted(records, key=lambda r: r.config.seed):
            if run.label in drawn:  # one picture of the paths per group (its lowest seed)
                continue
            fig = _paths_figure(run, tmp / f"paths_{run.root.name}.png")
            if fig is not None:
                figures.append(fig)
                drawn.add(run.label)
        text = _markdown(agg, records)
        text += "\n" + "\n".join(f"![{f.stem}]({f.name})" for f in figures) + "\n"
        write_atomic(tmp / "report.md", text)
        install_report(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / "report.md"
