"""Pictures and statistics of the study worlds, old (``study``) and new (``places``), for
``docs/results/world/``: how much a town's appearance and content vary by place.

For each recipe: the orthophoto and its class map as JPEG pictures, and in ``worlds.md``:

- per district kind: its share of the area and its class mix;
- per region (a 3 x 3 grid of the town): the class mix and the mean colour of roofs and
  lawns, and the spread of those means over the regions;
- the spread over superblocks of the mean roof and lawn colour (variety by place);
- the share of the town in cast shadow under the style's sun;
- the share of 60 m footprints (the study's nadir view at 30 m) that hold cars, and that
  hold clutter, and how concentrated clutter is (the share of its pixels in the 5 % of
  footprints that hold most of it).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/world_figures.py [--out docs/results/world]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from sim3d.classes import POTSDAM
from sim3d.recipes import load_recipe
from sim3d.textures import STYLES, cast_shadows
from sim3d.town import DISTRICTS, TownConfig, generate_layout, generate_town

RECIPES = ("study", "study-test", "source", "places", "places-test", "places-source")
FOOTPRINT_M = 60.0
BUILDING, LOW_VEG, CAR, CLUTTER = 1, 2, 4, 5
CLASS_COLOURS = np.array(
    [[255, 255, 255], [0, 0, 255], [0, 255, 255], [0, 255, 0], [255, 255, 0], [255, 0, 0]],
    np.uint8,
)
"""The Potsdam label colours (impervious white, building blue, low vegetation cyan, tree
green, car yellow, clutter red)."""


def percent(x: float) -> str:
    return f"{100 * x:.1f} %"


def class_mix(labels: np.ndarray) -> list[float]:
    counts = np.bincount(labels.ravel(), minlength=256)[: len(POTSDAM.names)]
    return list(counts / max(counts.sum(), 1))


def mean_colour(rgb: np.ndarray, sel: np.ndarray) -> np.ndarray:
    return rgb[sel].mean(axis=0) if sel.any() else np.full(3, np.nan)


def footprints(labels: np.ndarray, gsd: float) -> list[np.ndarray]:
    """The town's labels cut into non-overlapping 60 m footprints."""
    k = int(round(FOOTPRINT_M / gsd))
    n = labels.shape[0] // k
    return [labels[i * k : (i + 1) * k, j * k : (j + 1) * k] for i in range(n) for j in range(n)]


def stats(name: str) -> tuple[dict, np.ndarray, np.ndarray]:
    town = TownConfig(**load_recipe(name)["town"])
    scene, layout = generate_town(town), generate_layout(town)
    rgb, labels = scene.rgb.astype(np.float32), scene.labels
    style = STYLES[town.style]
    lit = cast_shadows(scene.dsm, town.gsd, style.sun_azimuth_deg, style.sun_elevation_deg)
    out: dict = {"name": name, "style": town.style, "size_m": town.size_m}
    out["shadow"] = float((lit < 0.5).mean())
    districts = {}
    for k, kind in enumerate(DISTRICTS):
        sel = layout.districts == k
        if sel.any():
            districts[kind] = (float(sel.mean()), class_mix(labels[sel]))
    out["districts"] = districts
    n = labels.shape[0]
    regions = []
    for i in range(3):
        for j in range(3):
            win = (slice(i * n // 3, (i + 1) * n // 3), slice(j * n // 3, (j + 1) * n // 3))
            lab, col = labels[win], rgb[win]
            regions.append(
                (
                    class_mix(lab),
                    mean_colour(col, lab == BUILDING),
                    mean_colour(col, lab == LOW_VEG),
                )
            )
    out["regions"] = regions
    zone_roofs, zone_lawns = [], []
    for z in np.unique(layout.zones[layout.zones > 0]):
        sel = layout.zones == z
        if (sel & (labels == BUILDING)).sum() > 2000:
            zone_roofs.append(mean_colour(rgb, sel & (labels == BUILDING)))
        if (sel & (labels == LOW_VEG)).sum() > 2000:
            zone_lawns.append(mean_colour(rgb, sel & (labels == LOW_VEG)))
    out["zone_spread"] = (
        float(np.std(zone_roofs, axis=0).mean()),
        float(np.std(zone_lawns, axis=0).mean()),
    )
    views = footprints(labels, town.gsd)
    clutter = np.array([(v == CLUTTER).sum() for v in views], float)
    top = np.sort(clutter)[::-1][: max(1, len(views) // 20)]
    out["footprints"] = (
        len(views),
        float(np.mean([(v == CAR).any() for v in views])),
        float(np.mean(clutter > 0.01 * views[0].size)),
        float(top.sum() / max(clutter.sum(), 1)),
    )
    return out, scene.rgb, CLASS_COLOURS[np.minimum(labels, 5)]


def picture(path: Path, image: np.ndarray, side: int = 600) -> None:
    small = cv2.resize(image, (side, side), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])


def markdown(all_stats: list[dict]) -> str:
    names = POTSDAM.names
    lines = ["# The study worlds by place", "", "Written by `scripts/world_figures.py`.", ""]
    lines += [
        "| recipe | style | side (m) | in cast shadow | roof colour spread over superblocks "
        "(RGB) | lawn colour spread (RGB) | 60 m footprints | with cars | with > 1 % clutter "
        "| clutter in the top 5 % of footprints |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in all_stats:
        n, cars, clutter, top = s["footprints"]
        roof, lawn = s["zone_spread"]
        lines.append(
            f"| {s['name']} | {s['style']} | {s['size_m']:.0f} | {percent(s['shadow'])} | "
            f"{roof:.1f} | {lawn:.1f} | {n} | {percent(cars)} | {percent(clutter)} | "
            f"{percent(top)} |"
        )
    for s in all_stats:
        lines += [
            "",
            f"## {s['name']}",
            "",
            f"![{s['name']}]({s['name']}.jpg) ![{s['name']} classes]({s['name']}-classes.jpg)",
            "",
        ]
        lines += ["| district | area | " + " | ".join(names) + " |"]
        lines += ["| --- | --- |" + " --- |" * len(names)]
        for kind, (share, mix) in s["districts"].items():
            lines.append(f"| {kind} | {percent(share)} | " + " | ".join(map(percent, mix)) + " |")
        lines += ["", "| region (row, column) | " + " | ".join(names) + " | roof RGB | lawn RGB |"]
        lines += ["| --- |" + " --- |" * (len(names) + 2)]
        for r, (mix, roof, lawn) in enumerate(s["regions"]):
            lines.append(
                f"| {r // 3}, {r % 3} | " + " | ".join(map(percent, mix)) + " | "
                f"{', '.join(f'{v:.0f}' for v in roof)} | {', '.join(f'{v:.0f}' for v in lawn)} |"
            )
        roofs = np.array([roof for _, roof, _ in s["regions"]])
        lawns = np.array([lawn for _, _, lawn in s["regions"]])
        lines += [
            "",
            f"Spread of the regions' mean colour: roofs {np.nanstd(roofs, axis=0).mean():.1f}, "
            f"lawns {np.nanstd(lawns, axis=0).mean():.1f} RGB.",
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/world"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    all_stats = []
    for name in RECIPES:
        s, rgb, classes = stats(name)
        picture(args.out / f"{name}.jpg", rgb)
        picture(args.out / f"{name}-classes.jpg", classes)
        all_stats.append(s)
        print(name, "done", flush=True)
    (args.out / "worlds.md").write_text(markdown(all_stats))


if __name__ == "__main__":
    main()
