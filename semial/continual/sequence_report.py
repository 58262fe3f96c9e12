"""The report of deployment sequences (``semial report SEQUENCE...``): per group of
sequences that differ only in their seed, the mean accuracy matrix as a table and a heat
map, the transfer measures with their spread over the seeds, and per deployment the
human labels, replayed images and memory size.

Spreads are sample standard deviations over the seeds (ddof = 1; 0 for one seed), as in
the campaign report (:func:`semial.analysis.findings.sample_std`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semial.analysis.findings import sample_std
from semial.analysis.report import install_report
from semial.campaign.run_folder import RunFolderError
from semial.continual.sequence import MARKER, SequenceConfig, stored_sequence
from semial.continual.transfer import TransferMeasures, transfer_measures
from sim3d.files import check_output_folder, new_folder

__all__ = ["is_sequence_folder", "write_sequence_report"]

REPORT = "transfer_report.md"


def is_sequence_report_file(name: str) -> bool:
    """Whether a file of this name is one :func:`write_sequence_report` makes (and
    replaces); any other file in a report folder stays."""
    return name == REPORT or (name.startswith("transfer_") and name.endswith(".png"))


def is_sequence_folder(path: str | os.PathLike) -> bool:
    return (Path(path) / MARKER).is_file()


@dataclass(frozen=True)
class SequenceRecord:
    root: Path
    config: SequenceConfig
    worlds: list[str]
    rows: list[dict]

    @property
    def finished(self) -> bool:
        return len(self.rows) == len(self.config.deployments) + 1

    @property
    def group(self) -> str:
        """What the sequence is, but its seed: memory, planner, strategy and worlds."""
        c = self.config
        memory = c.memory if c.memory in ("none", "full") else f"{c.memory} {c.buffer_size}"
        strategy = c.campaign.labelling.strategy
        return f"{c.campaign.planner} / {strategy}, memory {memory}: {' -> '.join(self.worlds)}"


def load_sequence(root: str | os.PathLike) -> SequenceRecord:
    root = Path(root)
    if not is_sequence_folder(root):
        raise RunFolderError(f"{root} is not a sequence folder (no {MARKER})")
    config = stored_sequence(root)
    path = root / "transfer.json"
    data = json.loads(path.read_text()) if path.is_file() else {"worlds": [], "rows": []}
    worlds = data["worlds"] or [d.scene for d in config.deployments]
    return SequenceRecord(root, config, worlds, data["rows"])


def _heat_map(scores: np.ndarray, worlds: list[str], title: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = scores.shape[1]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * t, 1.2 + 0.6 * (t + 1)))
    image = ax.imshow(scores, vmin=0.0, vmax=max(1e-6, float(np.nanmax(scores))), cmap="viridis")
    for (i, j), v in np.ndenumerate(scores):
        ax.text(j, i, f"{v:.3f}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(t), worlds, rotation=20, fontsize=8)
    ax.set_yticks(range(t + 1), ["pre-trained", *(f"after {w}" for w in worlds)], fontsize=8)
    ax.set_xlabel("test world")
    ax.set_title(title, fontsize=8)
    fig.colorbar(image, ax=ax, label="test mIoU")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _spread(values: list[float]) -> str:
    a = np.asarray(values, float)
    return f"{a.mean():+.3f} ± {sample_std(a):.3f}"


def write_sequence_report(
    folders: list[str | os.PathLike], out: str | os.PathLike, force: bool = False
) -> Path:
    """``transfer_report.md`` and one heat map per group of the given sequence folders as
    the folder ``out``; returns the report. Unfinished sequences are listed, not scored."""
    records = [load_sequence(f) for f in folders]
    done = [r for r in records if r.finished]
    if not done:
        raise RunFolderError("none of the sequences has finished; nothing to report")
    out = Path(out)
    check_output_folder(out, marker=REPORT, kind="report folder", force=force)
    tmp = new_folder(out)
    groups: dict[str, list[SequenceRecord]] = {}
    for r in done:
        groups.setdefault(r.group, []).append(r)
    lines = [
        "# Deployment sequences",
        "",
        "Accuracy matrix: test mIoU of the model before the first deployment and after each,",
        "on every world (mean over the seeds). ACC: the final model's mean; BWT: what later",
        "deployments did to earlier worlds; FWT: what earlier deployments did for a world",
        "before it was flown (against the pre-trained model); forgetting: best score after",
        "learning minus the final one. Mean ± sample spread over the seeds.",
        "",
    ]
    try:
        for n, (name, members) in enumerate(groups.items()):
            scores = np.stack([np.array([r["miou"] for r in m.rows]) for m in members])
            measures: list[TransferMeasures] = [transfer_measures(s) for s in scores]
            worlds = members[0].worlds
            seeds = sorted(m.config.campaign.seed for m in members)
            figure = _heat_map(scores.mean(0), worlds, name, tmp / f"transfer_{n}.png")
            lines += [f"## {name}", "", f"seeds {seeds}; ![accuracy matrix]({figure.name})", ""]
            lines += ["| model | " + " | ".join(worlds) + " |"]
            lines += ["| --- |" + " --- |" * len(worlds)]
            mean, spread = scores.mean(0), sample_std(scores, axis=0)
            for i, label in enumerate(["pre-trained", *(f"after {w}" for w in worlds)]):
                cells = [f"{mean[i, j]:.3f} ± {spread[i, j]:.3f}" for j in range(len(worlds))]
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
            lines += [
                "",
                f"ACC {np.mean([m.average_accuracy for m in measures]):.3f} ± "
                f"{sample_std([m.average_accuracy for m in measures]):.3f}, "
                f"BWT {_spread([m.backward_transfer for m in measures])}, "
                f"FWT {_spread([m.forward_transfer for m in measures])}, "
                f"forgetting {_spread([m.mean_forgetting for m in measures])}",
                "",
                "| deployment | human images | human seconds | replayed images | "
                "memory images | memory MB | wall min |",
                "| --- | --- | --- | --- | --- | --- | --- |",
            ]
            for d, w in enumerate(worlds):
                rows = [m.rows[d + 1] for m in members]
                lines.append(
                    f"| {w} | {np.mean([r['human_images'] for r in rows]):.0f} | "
                    f"{np.mean([r['human_seconds'] for r in rows]):.0f} | "
                    f"{np.mean([r.get('replayed_images', 0) for r in rows]):.0f} | "
                    f"{np.mean([r.get('memory_images', 0) for r in rows]):.0f} | "
                    f"{np.mean([r.get('memory_bytes', 0) for r in rows]) / 1e6:.1f} | "
                    f"{np.mean([r.get('wall_time_s', np.nan) for r in rows]) / 60:.1f} |"
                )
            lines.append("")
        unfinished = [r for r in records if not r.finished]
        if unfinished:
            lines += ["Not finished (not scored): " + ", ".join(str(r.root) for r in unfinished)]
        (tmp / REPORT).write_text("\n".join(lines) + "\n")
        install_report(tmp, out, is_sequence_report_file, REPORT)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / REPORT
