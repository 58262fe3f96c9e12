"""``semial scene``: build, inspect and render scenes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semial.cli.common import load_scene, print_scene_info
from semial.cli.scene_import import import_app

app = typer.Typer(help="Build, import, inspect and render scenes.", no_args_is_help=True)
build_app = typer.Typer(help="Build a scene procedurally.", no_args_is_help=True)
app.add_typer(build_app, name="build")
app.add_typer(import_app, name="import")


def parse_pose(text: str) -> tuple[float, ...]:
    """'X,Y,Z[,YAW,PITCH]' -> floats (metres, degrees)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"pose {text!r} is not numbers; use X,Y,Z[,YAW,PITCH]") from None
    if len(values) not in (3, 4, 5):
        raise typer.BadParameter(f"pose {text!r} needs 3 to 5 values: X,Y,Z[,YAW,PITCH]")
    return values


@build_app.command("town")
def build_town(
    out: Annotated[Path, typer.Option(help="Scene folder to write.")],
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    size: Annotated[float, typer.Option(help="Side length in metres (100..1000).")] = 300.0,
    style: Annotated[str, typer.Option(help="Look of the town, e.g. source or target.")] = "target",
    gsd: Annotated[float, typer.Option(help="Ground sample distance, m/px.")] = 0.3,
    force: Annotated[bool, typer.Option(help="Replace an existing scene folder.")] = False,
) -> None:
    """Generate a procedural town and save it as a scene folder.

    Example: semial scene build town --seed 0 --size 300 --style target --out scenes_out/town
    """
    from sim3d.files import check_output_folder
    from sim3d.scene import SceneError
    from sim3d.town import TownConfig

    check_output_folder(out, marker="scene.toml", kind="scene folder", force=force)
    try:
        config = TownConfig(size_m=size, gsd=gsd, seed=seed, style=style)
    except ValueError as err:
        raise SceneError(str(err)) from None
    scene = config.build()
    scene.save(out, force=force)
    typer.echo(f"wrote {out} ({scene.shape[1]} x {scene.shape[0]} px at {scene.gsd} m/px)")
    print_scene_info(scene)


@app.command("info")
def info(
    folder: Annotated[str, typer.Argument(help="A scene folder, or a recipe (default).")],
) -> None:
    """Print size, GSD, class fractions and height range of a scene.

    Example: semial scene info default   (a recipe is built and cached on first use)
    """
    print_scene_info(load_scene(folder))


@app.command("render")
def render(
    folder: Annotated[str, typer.Argument(help="A scene folder, or a recipe (default).")],
    pose: Annotated[str, typer.Option(help="Camera pose X,Y,Z[,YAW,PITCH] (m, degrees).")],
    out: Annotated[Path, typer.Option(help="Folder for rgb.png, depth.npy/png, labels.png.")],
    width: Annotated[int, typer.Option(help="Image width, px.")] = 400,
    height: Annotated[int, typer.Option(help="Image height, px.")] = 400,
    fov: Annotated[float, typer.Option(help="Horizontal field of view, degrees.")] = 90.0,
    force: Annotated[bool, typer.Option(help="Replace an existing frame folder.")] = False,
) -> None:
    """Render one RGB-D + label frame of a scene from a pose.

    Example: semial scene render default --pose 150,150,30 --out frames/one
    """
    from sim3d.camera import Intrinsics, camera_pose
    from sim3d.files import check_output_folder
    from sim3d.images import save_frame
    from sim3d.render import Renderer

    values = parse_pose(pose)
    check_output_folder(out, marker="pose.txt", kind="frame folder", force=force)
    scene = load_scene(folder)
    intrinsics = Intrinsics.from_fov(width, height, fov)
    frame = Renderer(scene).render(camera_pose(*values), intrinsics)
    save_frame(frame, out, scene.classes, force=force)
    valid = frame.valid.mean() * 100
    typer.echo(f"wrote {out}/rgb.png, depth.npy, depth.png, labels.png ({valid:.0f} % valid)")
