"""``semial demo``: the main job on the embedded default scene."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def demo(
    out: Annotated[Path, typer.Option(help="Folder for the demo's outputs.")] = Path("runs/demo"),
    scene: Annotated[str, typer.Option(help="Scene folder or recipe name.")] = "default",
) -> None:
    """Build (or load the cached) default scene and render a few frames along a lawnmower."""
    import numpy as np

    from sim3d.camera import Intrinsics, camera_pose
    from sim3d.images import save_frame, write_png
    from sim3d.recipes import resolve_scene
    from sim3d.render import Renderer

    world = resolve_scene(scene)
    typer.echo(f"scene {world.name}: {world.size_m[0]:.0f} x {world.size_m[1]:.0f} m")
    out.mkdir(parents=True, exist_ok=True)
    write_png(out / "orthomosaic.png", world.rgb)
    write_png(out / "labels.png", world.classes.colourise(world.labels))
    renderer = Renderer(world)
    intrinsics = Intrinsics.from_fov(400, 400, 90)
    sx, sy = world.size_m
    views = [
        (sx * fx, sy * fy, 30.0, yaw, pitch)
        for fx, fy, yaw, pitch in [
            (0.25, 0.25, 0, 0),
            (0.5, 0.5, 0, 0),
            (0.75, 0.6, 30, 0),
            (0.4, 0.2, 0, 45),
        ]
    ]
    for i, view in enumerate(views):
        x, y, z = view[:3]
        z = max(z, float(world.height_at(x, y)) + 10.0)
        frame = renderer.render(camera_pose(x, y, z, *view[3:]), intrinsics)
        save_frame(frame, out / f"frame_{i:02d}", world.classes)
        share = {
            world.classes.names[k]: float(np.mean(frame.labels == k))
            for k in np.unique(frame.labels)
            if k < world.classes.num_classes
        }
        top = ", ".join(
            f"{n} {100 * v:.0f}%" for n, v in sorted(share.items(), key=lambda t: -t[1])[:3]
        )
        typer.echo(f"frame {i}: pose {tuple(round(v, 1) for v in view)} -> {top}")
    typer.echo(f"wrote the orthomosaic, labels and {len(views)} frames to {out.resolve()}")
