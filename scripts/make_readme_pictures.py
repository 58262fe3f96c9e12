"""Makes the README's pictures in docs/ from the project itself:

    .venv/bin/python scripts/make_readme_pictures.py RUN_FOLDER

frame.png (a rendered RGB / depth / label triple of the default scene), paths.png (the
run's flown paths over the orthomosaic) and map.png (headless Chromium's screenshot of
``semial viz``'s HTML of the run). Small PNGs: they are committed.
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from semial.analysis.report import write_report
from semial.viz import export_run_html
from sim3d.camera import Intrinsics, camera_pose
from sim3d.images import depth_preview
from sim3d.recipes import resolve_scene
from sim3d.render import Renderer

DOCS = Path(__file__).resolve().parents[1] / "docs"


def save(path: Path, rgb: np.ndarray, width: int) -> None:
    h, w = rgb.shape[:2]
    small = cv2.resize(rgb, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print("wrote", path, path.stat().st_size // 1024, "KiB")


def main(run: Path) -> None:
    DOCS.mkdir(exist_ok=True)
    scene = resolve_scene("default")
    frame = Renderer(scene).render(
        camera_pose(150, 140, 55, yaw_deg=15, pitch_deg=20), Intrinsics.from_fov(400, 400, 90)
    )
    triple = np.hstack(
        [frame.rgb, depth_preview(frame.depth), scene.classes.colourise(frame.labels)]
    )
    save(DOCS / "frame.png", triple, 900)

    with tempfile.TemporaryDirectory() as tmp:
        write_report([run], tmp)
        paths = cv2.cvtColor(
            cv2.imread(str(Path(tmp) / f"paths_{run.name}.png")), cv2.COLOR_BGR2RGB
        )
        save(DOCS / "paths.png", paths, 500)
        html = export_run_html(run, Path(tmp) / "run.html")
        shot = Path(tmp) / "shot.png"
        subprocess.run(
            [
                "chromium",
                "--headless=new",
                "--no-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={tmp}/chrome",
                "--window-size=900,650",
                "--virtual-time-budget=10000",
                f"--screenshot={shot}",
                html.as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
        save(DOCS / "map.png", cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2RGB), 700)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
