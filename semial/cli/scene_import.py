"""``semial scene import``: build scene folders from real data sets.

``potsdam`` reads the ISPRS Potsdam folder layout, ``rasters`` an orthophoto + DSM
(+ labels) such as OpenDroneMap writes, ``pointcloud`` classified LAS/LAZ files. Options
left out take the importer config's defaults (``sim3d.importers``), kept in one place.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated

import typer

from semial.cli.common import print_scene_info

__all__ = ["import_app"]

import_app = typer.Typer(
    help="Import a real data set (Potsdam tiles, orthophoto + DSM rasters, LAS/LAZ).",
    no_args_is_help=True,
)


def _given(**options) -> dict:
    """The options the user set (None = take the config's default)."""
    return {k: v for k, v in options.items() if v is not None}


def _parse_bounds(text: str | None) -> tuple[float, float, float, float] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"bounds {text!r} are not numbers; use XMIN,YMIN,XMAX,YMAX"
        ) from None
    if len(values) != 4:
        raise typer.BadParameter(f"bounds {text!r} need 4 values: XMIN,YMIN,XMAX,YMAX")
    return values  # type: ignore[return-value]


def _check_out(out: Path, force: bool) -> None:
    """Refuse an --out that may not be written before the (slow) import starts."""
    from sim3d.files import check_output_folder

    check_output_folder(out, marker="scene.toml", kind="scene folder", force=force)


def _build(config):
    """``config.build()``, each SceneImportWarning it gives printed as a ``warning:`` line
    on stderr (after the build, so they stand beside the result)."""
    from sim3d.importers import SceneImportWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SceneImportWarning)
        scene = config.build()
    for w in caught:
        if issubclass(w.category, SceneImportWarning):
            typer.echo(f"warning: {w.message}", err=True)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return scene


def _save(scene, out: Path, force: bool) -> None:
    scene.save(out, force=force)
    typer.echo(f"wrote {out} ({scene.shape[1]} x {scene.shape[0]} px at {scene.gsd} m/px)")
    print_scene_info(scene)
    shift = scene.meta.get("height_shift_m", 0.0)
    typer.echo(f"source height = scene z {shift:+.3f} m (meta height_shift_m)")


@import_app.command("potsdam")
def import_potsdam(
    folder: Annotated[Path, typer.Argument(help="Potsdam data set folder (2_Ortho_RGB, ...).")],
    tiles: Annotated[str, typer.Option(help="Tiles ROW_COL, comma-separated, e.g. 2_10,2_11.")],
    out: Annotated[Path, typer.Option(help="Scene folder to write.")],
    heights: Annotated[str | None, typer.Option(help="dsm, ndsm or auto (dsm if present).")] = None,
    ndsm_scale: Annotated[float | None, typer.Option(help="Metres per nDSM grey level.")] = None,
    downscale: Annotated[int | None, typer.Option(help="Integer shrink factor, 3: 0.15 m.")] = None,
    labels_dir: Annotated[str | None, typer.Option(help="Label sub-folder.")] = None,
    colour_tolerance: Annotated[int | None, typer.Option(help="Label colour tolerance.")] = None,
    name: Annotated[str, typer.Option(help="Scene name.")] = "potsdam",
    force: Annotated[bool, typer.Option(help="Replace an existing scene folder.")] = False,
) -> None:
    """Mosaic ISPRS Potsdam tiles (RGB, colour labels, DSM or nDSM) into a scene.

    Example: semial scene import potsdam ISPRS_POTSDAM --tiles 2_10,2_11 --out scenes_out/potsdam
    """
    from sim3d.importers import PotsdamConfig, parse_tiles

    _check_out(out, force)

    config = PotsdamConfig(
        folder=folder,
        tiles=parse_tiles(tiles),
        name=name,
        **_given(
            heights=heights,
            ndsm_scale_m=ndsm_scale,
            downscale=downscale,
            labels_dir=labels_dir,
            colour_tolerance=colour_tolerance,
        ),
    )
    _save(_build(config), out, force)


@import_app.command("rasters")
def import_rasters(
    rgb: Annotated[Path, typer.Option(help="Orthophoto (GeoTIFF, PNG or .npy).")],
    dsm: Annotated[Path, typer.Option(help="DSM in metres (GeoTIFF or .npy).")],
    out: Annotated[Path, typer.Option(help="Scene folder to write.")],
    labels: Annotated[Path | None, typer.Option(help="Labels on the orthophoto grid.")] = None,
    classes: Annotated[
        Path | None,
        typer.Option(help="Class file (TOML/JSON): names, label ids, colours, ignore id."),
    ] = None,
    gsd: Annotated[float | None, typer.Option(help="m/px if the orthophoto has no tags.")] = None,
    dsm_nodata: Annotated[float | None, typer.Option(help="Extra DSM no-data value.")] = None,
    name: Annotated[str, typer.Option(help="Scene name.")] = "rasters",
    force: Annotated[bool, typer.Option(help="Replace an existing scene folder.")] = False,
) -> None:
    """Import an orthophoto + DSM (+ labels), e.g. odm_orthophoto.tif and dsm.tif.

    Without --classes the label ids are the six Potsdam classes: 0 impervious, 1 building,
    2 low_vegetation, 3 tree, 4 car, 5 clutter, 255 ignore.

    Example: semial scene import rasters --rgb ortho.tif --dsm dsm.tif --labels labels.tif
    --out scenes_out/mine
    """
    from sim3d.classes import read_class_file
    from sim3d.importers import RastersConfig, SceneImportError

    _check_out(out, force)
    table = None
    if classes is not None:
        try:
            table = read_class_file(classes)
        except ValueError as err:
            raise SceneImportError(str(err)) from None

    config = RastersConfig(
        rgb=rgb,
        dsm=dsm,
        labels=labels,
        gsd=gsd,
        name=name,
        **_given(dsm_nodata=dsm_nodata, classes=table),
    )
    _save(_build(config), out, force)
    if labels is None:
        typer.echo(
            "warning: no --labels, so every pixel is 'ignore': the scene renders and flies, "
            "but a campaign has no ground truth to label, train or score with; give a label "
            "raster on the orthophoto grid (docs/how-to/own-data.md)",
            err=True,
        )


@import_app.command("pointcloud")
def import_pointcloud(
    files: Annotated[list[Path], typer.Argument(help="LAS/LAZ files, rasterised together.")],
    out: Annotated[Path, typer.Option(help="Scene folder to write.")],
    gsd: Annotated[
        float | None, typer.Option(help="Cell size, m (default: the orthophoto's, or auto).")
    ] = None,
    rgb: Annotated[Path | None, typer.Option(help="Georeferenced orthophoto GeoTIFF.")] = None,
    bounds: Annotated[
        str | None, typer.Option(help="XMIN,YMIN,XMAX,YMAX in the source CRS, metres.")
    ] = None,
    fill_radius: Annotated[int | None, typer.Option(help="Fill empty cells up to this.")] = None,
    style: Annotated[str | None, typer.Option(help="Texture style for uncoloured cells.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the texture synthesis.")] = None,
    name: Annotated[str, typer.Option(help="Scene name.")] = "pointcloud",
    force: Annotated[bool, typer.Option(help="Replace an existing scene folder.")] = False,
) -> None:
    """Rasterise classified LAS/LAZ point clouds (DSM, labels, colours) into a scene.

    Example: semial scene import pointcloud lidar.laz --rgb ortho.tif --out scenes_out/cloud
    """
    from sim3d.importers import PointCloudConfig

    _check_out(out, force)

    config = PointCloudConfig(
        paths=tuple(files),
        gsd=gsd,
        rgb=rgb,
        bounds=_parse_bounds(bounds),
        name=name,
        **_given(fill_radius_px=fill_radius, style=style, seed=seed),
    )
    _save(_build(config), out, force)
