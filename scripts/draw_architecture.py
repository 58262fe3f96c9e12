"""Draw docs/architecture.png: semial's packages by layer with the imports between them, read
from the source (every import, as tests/test_layers.py counts them; a package's row is its
longest chain of imports below it), beside the flow of one mission. Re-run after moving
code:

    .venv/bin/python scripts/draw_architecture.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.test_layers import graph, layer_of  # noqa: E402 (the one reading of the imports)

OUT = ROOT / "docs" / "architecture.png"

WHAT = {
    "semial.cli": "commands",
    "semial.sweep": "sweeps on Ray",
    "semial.viz": "meshcat views",
    "semial.continual": "sequences, memories",
    "semial.analysis": "report, findings, power",
    "semial.campaign": "the loop, config, run folder",
    "semial.labelling": "strategies, selection, clicks",
    "semial.planning": "planners, OMPL legs",
    "semial.pretrain": "pre-training",
    "semial.storage": "frames, arrays, buffers",
    "semial.mapping": "voxel map, raycasting",
    "semial.training": "re-training",
    "semial.model": "Bayesian ERFNet, MC dropout",
    "sim3d": "the world: scenes, rendering",
    "semial.metrics": "mIoU, ECE",
    "semial.config_io": "configs as data",
    "semial.registry": "plug-ins by name",
}

STEPS = (
    ("fly", "planner picks legs under the budget;\nrender RGB-D, MC-dropout predict,\n"
     "fuse into the voxel map"),
    ("label", "the strategy: human labels\n(region impurity) on waypoint images,\n"
     "clicks on map segments"),
    ("re-train", "from the pre-trained model on human\n+ pseudo labels rendered from the "
     "map;\nvalidate, keep the best weights"),
    ("re-fuse", "predict every image again with the\nnew model; rebuild the map"),
    ("evaluate", "score the test area; commit the\nmission's row to the run folder"),
)  # fmt: skip
"""The five steps of ``semial.campaign.campaign._Campaign.mission``."""


def package_imports() -> set[tuple[str, str]]:
    """(importer, imported) package pairs: the module graph tests/test_layers.py checks,
    read at the package level."""
    return {
        (layer_of(a), layer_of(b))
        for a, others in graph().items()
        for b in others
        if layer_of(a) in WHAT and layer_of(b) in WHAT and layer_of(a) != layer_of(b)
    }


def layered(pairs: set[tuple[str, str]]) -> tuple[list[list[str]], set[tuple[str, str]]]:
    """Rows of packages from the top down, each a package's longest chain of imports below
    it, and the imports no chain of others implies (the transitive reduction: what is drawn)."""
    names = sorted({n for pair in pairs for n in pair} | set(WHAT))
    below = {n: {b for a, b in pairs if a == n} for n in names}
    depth: dict[str, int] = {}

    def rank(n: str) -> int:
        if n not in depth:
            depth[n] = 1 + max((rank(b) for b in below[n]), default=-1)
        return depth[n]

    top = max(rank(n) for n in names)
    rows = [sorted(n for n in names if depth[n] == r) for r in range(top, -1, -1)]

    def reaches(a: str, b: str, skip: tuple[str, str]) -> bool:
        stack, seen = [a], set()
        while stack:
            n = stack.pop()
            for m in below[n]:
                if (n, m) == skip or m in seen:
                    continue
                if m == b:
                    return True
                seen.add(m)
                stack.append(m)
        return False

    drawn = {(a, b) for a, b in pairs if not reaches(a, b, (a, b))}
    return rows, drawn


def main() -> None:
    fig = plt.figure(figsize=(15, 8.5))
    left = fig.add_axes((0.0, 0.0, 0.62, 1.0))
    right = fig.add_axes((0.63, 0.0, 0.37, 1.0))
    for ax in (left, right):
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.axis("off")

    rows, drawn = layered(package_imports())
    box_w, box_h = 0.2, 0.07
    step = 0.84 / max(len(rows) - 1, 1)
    centre: dict[str, tuple[float, float]] = {}
    for r, row in enumerate(rows):
        for c, name in enumerate(row):
            centre[name] = ((c + 0.5) / len(row), 0.91 - r * step)
    for a, b in sorted(drawn):
        if a in centre and b in centre:
            (x0, y0), (x1, y1) = centre[a], centre[b]
            left.add_patch(
                FancyArrowPatch(
                    (x0, y0 - box_h / 2),
                    (x1, y1 + box_h / 2),
                    arrowstyle="-|>",
                    mutation_scale=8,
                    color="0.7",
                    lw=0.6,
                    zorder=1,
                )
            )
    for name, (x, y) in centre.items():
        loop = name == "semial.campaign"
        left.add_patch(
            FancyBboxPatch(
                (x - box_w / 2, y - box_h / 2),
                box_w,
                box_h,
                boxstyle="round,pad=0.005",
                fc="#ffe8b3" if loop else "#dbe9f6",
                ec="0.3",
                zorder=2,
            )
        )
        left.text(x, y + 0.011, name, ha="center", va="center", fontsize=9, weight="bold")
        left.text(x, y - 0.016, WHAT[name], ha="center", va="center", fontsize=7.5)
    left.text(
        0.5,
        0.985,
        "packages by layer; an arrow: an import no chain of other imports implies",
        ha="center",
        fontsize=10,
    )

    right.text(0.5, 0.985, "one mission (semial.campaign)", ha="center", fontsize=10)
    for i, (step, text) in enumerate(STEPS):
        y = 0.86 - i * 0.175
        right.add_patch(
            FancyBboxPatch(
                (0.05, y - 0.06), 0.9, 0.12, boxstyle="round,pad=0.005", fc="#ffe8b3", ec="0.3"
            )
        )
        right.text(0.1, y, f"{i + 1}. {step}", va="center", fontsize=10, weight="bold")
        right.text(0.36, y, text, va="center", fontsize=8)
        if i < len(STEPS) - 1:
            right.add_patch(
                FancyArrowPatch(
                    (0.5, y - 0.06), (0.5, y - 0.115), arrowstyle="-|>", mutation_scale=10
                )
            )
    right.text(
        0.5,
        0.04,
        "then the next mission, from where this one ended",
        ha="center",
        fontsize=8,
        style="italic",
    )
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
