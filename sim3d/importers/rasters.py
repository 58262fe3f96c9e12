"""Scenes from an orthophoto and a DSM raster (+ an optional label raster).

This is what photogrammetry tools such as OpenDroneMap write (``odm_orthophoto.tif``,
``dsm.tif``). The scene's grid is the orthophoto's: its GSD and origin come from its
georeference where it has one (read through rasterio, see :mod:`sim3d.importers.geotiff`:
any compression GDAL knows; a CRS in degrees or feet is refused with the reprojection to
run), else from ``RastersConfig.gsd``. The DSM is placed on that grid as follows:

* both georeferenced: the DSM must be in the orthophoto's CRS (two named CRSs that differ
  are refused, naming both); of another size or placement it is resampled onto the grid
  (bilinear, with no-data kept by nearest); where it does not reach, no-data;
* either without georeference: only a DSM of the orthophoto's size is taken, pixel for
  pixel, with a warning; one of another size is refused (it was stretched before).

A label raster must already lie on the grid (labels are never interpolated): the same size
and, where both are georeferenced, the same CRS and placement. Its ids (or colours) are
read by a class file (``RastersConfig.classes``; default the Potsdam classes, ids 0..5,
255 ignore).

No-data (orthophoto alpha 0 or mask, DSM no-data value or non-finite, label no-data)
becomes the ignore label; no-data DSM cells are filled from the nearest valid cell up to
``fill_radius_px`` and with the ground level beyond, because a scene's DSM is finite; a
warning (:class:`~sim3d.importers.geotiff.SceneImportWarning`) counts them and
``meta["dsm_filled_px"]`` keeps the count.

Heights and provenance, shared by all importers (``Scene.meta``):

* ``height_shift_m``: the scene's z is the source height minus this value, chosen as a low
  percentile of the valid DSM (``ground_percentile``) so that the ground lies near z = 0;
  add it back for absolute heights. 0 when ``shift_ground`` is off.
* ``origin_crs_m``: source CRS (x, y) in metres of the scene's south-west corner, i.e. of
  the scene frame's origin (absent when the input has no georeference); ``crs`` its name.
* ``importer``, ``sources`` (input files), ``nodata_fraction`` (share of no-data pixels).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from sim3d.classes import DEFAULT_CLASSES, IGNORE, POTSDAM, ClassFile, ClassTable
from sim3d.importers.geotiff import (
    GeoGrid,
    Raster,
    SceneImportError,
    SceneImportWarning,
    read_raster,
    same_crs,
)
from sim3d.scene import Scene

__all__ = [
    "RastersConfig",
    "decode_label_colours",
    "dsm_values",
    "fill_nodata",
    "finish_scene",
    "grid_maps",
    "resample_to_grid",
    "to_rgb8",
]

BOUNDARY_COLOUR = (0, 0, 0)
"""Label colour of the ISPRS boundary (eroded edges), imported as ignore."""


@dataclass(frozen=True)
class RastersConfig:
    """An orthophoto + DSM (+ labels) import; ``build()`` returns the Scene."""

    rgb: Path
    """Orthophoto: GeoTIFF, PNG/JPEG or .npy; RGB, RGBA (alpha 0 = no-data) or grey."""
    dsm: Path
    """Surface heights in metres: GeoTIFF or .npy (float). Georeferenced in the
    orthophoto's CRS, any size and placement (resampled onto the orthophoto's grid);
    without georeference only of the orthophoto's size (taken as aligned, with a warning)."""
    labels: Path | None = None
    """Optional label raster on the orthophoto's grid: (H, W) label ids or (H, W, 3)
    colours, both as ``classes`` gives them (default: ids 0..5 of the Potsdam classes, 255
    ignore; the Potsdam colours, black = boundary = ignore)."""
    classes: ClassFile = DEFAULT_CLASSES
    """The scene's classes and the label ids of ``labels`` (a class file,
    :func:`sim3d.classes.read_class_file`)."""
    gsd: float | None = None
    """Metres per pixel; needed only when the orthophoto has no GeoTIFF georeference."""
    dsm_nodata: float | None = -9999.0
    """DSM no-data value besides the file's GDAL no-data tag and NaN (OpenDroneMap: -9999)."""
    fill_radius_px: int = 3
    """No-data DSM cells within this many pixels of valid ones take the nearest value; the
    others the ground level. Either way their labels are ignore, and a warning counts them."""
    shift_ground: bool = True
    """Shift heights so the ground level is near z = 0 (see ``height_shift_m``)."""
    ground_percentile: float = 1.0
    """Percentile of the valid DSM taken as the ground level."""
    name: str = "rasters"
    """Scene name."""

    def build(self) -> Scene:
        ortho = read_raster(self.rgb, "orthophoto")
        rgb, valid = to_rgb8(ortho)
        h, w = rgb.shape[:2]
        geo = ortho.geo
        if geo is None:
            if self.gsd is None:
                raise SceneImportError(
                    f"orthophoto {ortho.path} has no GeoTIFF georeference; pass its "
                    "ground sample distance (gsd=..., --gsd) in metres per pixel"
                )
            geo = GeoGrid(0.0, h * self.gsd, self.gsd, self.gsd)
            georeferenced = False
        else:
            georeferenced = True
        if abs(geo.gsd_x - geo.gsd_y) > 1e-6 * geo.gsd_x:
            raise SceneImportError(
                f"orthophoto {ortho.path} has non-square pixels ({geo.gsd_x} x {geo.gsd_y} m); "
                "resample it to square pixels first"
            )
        gsd = geo.gsd_x

        dem = read_raster(self.dsm, "DSM")
        dsm, dsm_ok = dsm_values(dem, self.dsm_nodata)
        placement = _place_dsm(ortho, dem, geo if georeferenced else None)
        if placement == "georeferenced":
            dsm, dsm_ok = resample_to_grid(dsm, dsm_ok, dem.geo, geo, (h, w))
            if not dsm_ok.any():
                raise SceneImportError(
                    f"DSM {dem.path} does not overlap the orthophoto {ortho.path} "
                    f"(DSM bounds {dem.geo.bounds(dem.shape)}, orthophoto {geo.bounds((h, w))}); "
                    "check that both are in one CRS"
                )
        missing = int(np.count_nonzero(~dsm_ok))
        if missing:
            warnings.warn(
                f"DSM {dem.path}: {missing} of the scene's {h * w} cells "
                f"({missing / (h * w):.1%}) have no height (no-data or outside the DSM); "
                f"filled from the nearest measured cell within {self.fill_radius_px} px, "
                "beyond at the ground level, and labelled ignore",
                SceneImportWarning,
                stacklevel=2,
            )
        valid &= dsm_ok

        if self.labels is not None:
            lab = read_raster(self.labels, "label raster")
            _check_label_grid(lab, ortho, geo if georeferenced else None)
            labels = _label_ids(lab, self.classes)
        else:
            labels = np.zeros((h, w), np.uint8)
            labels[:] = IGNORE
        labels = np.where(valid, labels, IGNORE).astype(np.uint8)

        dsm, _ = fill_nodata(dsm, dsm_ok, self.fill_radius_px, floor=None)
        meta = {
            "importer": "rasters",
            "sources": [str(p) for p in (self.rgb, self.dsm, self.labels) if p is not None],
            "nodata_fraction": float(1 - valid.mean()),
            "dsm_filled_px": missing,
        }
        if placement != "same grid":
            meta["dsm_resampled" if placement == "georeferenced" else "dsm_placement"] = placement
        if not georeferenced:
            geo = None
        return finish_scene(
            rgb,
            dsm,
            labels,
            gsd,
            geo,
            name=self.name,
            meta=meta,
            valid=dsm_ok,
            shift_ground=self.shift_ground,
            ground_percentile=self.ground_percentile,
            classes=self.classes.table,
        )


def _place_dsm(ortho: Raster, dem: Raster, geo: GeoGrid | None) -> str:
    """How the DSM lies on the orthophoto's grid ``geo`` (None: not georeferenced):
    ``"same grid"``, ``"georeferenced"`` (to be resampled) or ``"assumed aligned"`` (no
    georeference to relate the two, the same size: a warning says so). A DSM in another
    CRS, or one of another size that no georeference places, is refused."""
    (h, w), (dh, dw) = ortho.shape, dem.shape
    if dem.geo is None or geo is None:
        if dem.geo is None and geo is None:
            missing = "neither the orthophoto nor the DSM has a georeference"
        else:
            missing = f"the {'DSM' if dem.geo is None else 'orthophoto'} has no georeference"
        if (dh, dw) != (h, w):
            raise SceneImportError(
                f"{missing}, so the DSM {dem.path} ({dw} x {dh} px) "
                f"cannot be placed on the orthophoto {ortho.path} ({w} x {h} px); give both "
                f"as GeoTIFFs in one CRS, or resample the DSM to {w} x {h} px over the "
                "orthophoto's extent first"
            )
        warnings.warn(
            f"{missing}: the DSM {dem.path} is taken to lie on the "
            f"orthophoto's grid pixel for pixel (both {w} x {h} px)",
            SceneImportWarning,
            stacklevel=3,
        )
        return "assumed aligned"
    if not same_crs(dem.geo.crs, geo.crs):
        target = geo.crs if geo.crs.startswith("EPSG:") else "<the orthophoto's CRS>"
        raise SceneImportError(
            f"the orthophoto {ortho.path} is in {geo.crs} but the DSM {dem.path} in "
            f"{dem.geo.crs}; reproject the DSM to the orthophoto's CRS first, e.g. "
            f"`gdalwarp -t_srs {target} -r bilinear {dem.path} "
            f"{dem.path.with_name(dem.path.stem + '-reprojected' + dem.path.suffix)}`"
        )
    if not (dem.geo.crs and geo.crs):
        named = geo.crs or dem.geo.crs
        if named:
            warnings.warn(
                f"{'the DSM' if not dem.geo.crs else 'the orthophoto'} names no CRS: it is "
                f"taken to be {named}, as {'the orthophoto' if geo.crs else 'the DSM'}'s",
                SceneImportWarning,
                stacklevel=3,
            )
    if (dh, dw) == (h, w) and dem.geo.same_placement(geo, (h, w)):
        return "same grid"
    return "georeferenced"


def _check_label_grid(lab: Raster, ortho: Raster, geo: GeoGrid | None) -> None:
    """A label raster must lie on the orthophoto's grid: the same size and, where both are
    georeferenced, the same CRS and placement (labels are never interpolated)."""
    (h, w) = ortho.shape
    if lab.shape != (h, w):
        raise SceneImportError(
            f"label raster {lab.path} is {lab.shape[1]} x {lab.shape[0]} px but the "
            f"orthophoto is {w} x {h} px; resample the labels to the orthophoto's grid "
            "by nearest neighbour (never bilinear) first"
        )
    if lab.geo is None or geo is None:
        return
    if not same_crs(lab.geo.crs, geo.crs):
        raise SceneImportError(
            f"the orthophoto {ortho.path} is in {geo.crs} but the label raster {lab.path} "
            f"in {lab.geo.crs}; reproject the labels onto the orthophoto's grid first, by "
            "nearest neighbour (e.g. `gdalwarp -r near -t_srs ... -te ... -ts ...`)"
        )
    if not lab.geo.same_placement(geo, (h, w)):
        raise SceneImportError(
            f"label raster {lab.path} lies at {lab.geo.bounds((h, w))} but the orthophoto "
            f"{ortho.path} at {geo.bounds((h, w))} (CRS metres); resample the labels onto "
            "the orthophoto's grid by nearest neighbour first"
        )


# --- shared raster helpers ----------------------------------------------------------------


def to_rgb8(raster: Raster) -> tuple[np.ndarray, np.ndarray]:
    """An orthophoto raster -> (rgb (H, W, 3) uint8, valid (H, W) bool).

    Grey images are repeated to three channels; a fourth channel is alpha (0 = no-data);
    16-bit images are scaled to 8 bits; pixels equal to the no-data value in every band,
    and those the file's mask band masks, are no-data.
    """
    data = np.asarray(raster.data)
    if data.ndim == 2:
        data = data[..., None].repeat(3, axis=2)
    if data.ndim != 3 or data.shape[2] not in (3, 4) or min(data.shape[:2]) < 2:
        raise SceneImportError(
            f"orthophoto {raster.path} has shape {data.shape}; expected (H, W), (H, W, 3) "
            "or (H, W, 4) with H, W >= 2"
        )
    valid = np.ones(data.shape[:2], bool) if raster.mask is None else raster.mask.copy()
    if data.shape[2] == 4:
        valid &= data[..., 3] > 0
        data = data[..., :3]
    if raster.nodata is not None:
        valid &= ~np.all(data == raster.nodata, axis=2)
    if data.dtype == np.uint8:
        rgb = data
    elif np.issubdtype(data.dtype, np.integer):
        top = 65535 if int(data.max()) > 255 else 255
        rgb = np.clip(data.astype(np.float32) * (255.0 / top), 0, 255).round().astype(np.uint8)
    elif np.issubdtype(data.dtype, np.floating):
        finite = np.isfinite(data).all(axis=2)
        valid &= finite
        top = 1.0 if np.nanmax(np.where(finite[..., None], data, 0)) <= 1.0 else 255.0
        scaled = np.nan_to_num(data, nan=0.0) * (255.0 / top)
        rgb = np.clip(scaled, 0, 255).round().astype(np.uint8)
    else:
        raise SceneImportError(f"orthophoto {raster.path} has unsupported type {data.dtype}")
    return np.ascontiguousarray(rgb), valid


def decode_label_colours(
    rgb: np.ndarray,
    classes: ClassTable = POTSDAM,
    tolerance: int = 0,
    source: str = "labels",
    ignore_colour: tuple[int, int, int] = BOUNDARY_COLOUR,
) -> np.ndarray:
    """Colour-coded labels (H, W, 3) uint8 -> class ids (H, W) uint8.

    Each class's display colour gives its id; ``ignore_colour`` (black: the ISPRS
    boundary) gives ignore.
    With ``tolerance`` > 0, a colour within that many levels (in every channel) of a table
    colour counts as that colour. Any other colour raises an error that names the colours
    and their pixel counts.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise SceneImportError(f"{source}: colour labels must be (H, W, 3), got {rgb.shape}")
    rgb = rgb[..., :3].astype(np.int32)
    table = [(c, k) for k, c in enumerate(classes.colours)] + [(tuple(ignore_colour), IGNORE)]
    out = np.full(rgb.shape[:2], IGNORE, np.uint8)
    known = np.zeros(rgb.shape[:2], bool)
    for colour, k in table:
        diff = np.abs(rgb - np.asarray(colour, np.int32)).max(axis=2)
        sel = (diff <= tolerance) & ~known
        out[sel] = k
        known |= sel
    if not known.all():
        bad = rgb[~known]
        colours, counts = np.unique(bad, axis=0, return_counts=True)
        order = np.argsort(-counts)[:5]
        listed = ", ".join(
            f"{tuple(int(v) for v in colours[i])} in {int(counts[i])} pixel"
            f"{'s' if counts[i] != 1 else ''}"
            for i in order
        )
        more = f" and {len(colours) - 5} more colours" if len(colours) > 5 else ""
        names = ", ".join(f"{n} {c}" for n, c in zip(classes.names, classes.colours, strict=True))
        raise SceneImportError(
            f"{source}: unknown label colour {listed}{more}; the table is {names}, "
            f"{tuple(ignore_colour)} = ignore. Fix the label raster or pass a colour "
            "tolerance (colour_tolerance=..., --colour-tolerance) for nearly-matching colours"
        )
    return out


def fill_nodata(
    dsm: np.ndarray, valid: np.ndarray, radius_px: float, floor: np.ndarray | float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Fill no-data DSM cells: from the nearest valid cell within ``radius_px``, beyond
    from ``floor`` ((H, W) metres or a scalar; None = the 1st percentile of valid cells).

    dsm (H, W) float metres, valid (H, W) bool -> (filled dsm (H, W) float32,
    far (H, W) bool: cells further than ``radius_px`` from any valid cell).
    """
    if not valid.any():
        raise SceneImportError("the DSM has no valid cell; check its no-data value")
    dist, (rows, cols) = ndimage.distance_transform_edt(
        ~valid, return_distances=True, return_indices=True
    )
    far = dist > radius_px
    out = np.asarray(dsm, np.float32)[rows, cols]
    if far.any():
        if floor is None:
            floor = np.float32(np.percentile(dsm[valid], 1.0))
        out = np.where(far, floor, out).astype(np.float32)
    return out, far


def resample_to_grid(
    values: np.ndarray, valid: np.ndarray, src: GeoGrid, dst: GeoGrid, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a float raster from grid ``src`` onto grid ``dst`` of ``shape`` (H, W).

    Bilinear inside valid data (no-data cells are first filled from their nearest valid
    neighbour so they do not bleed in), validity by nearest; outside ``src`` invalid.
    Returns (values (H, W) float32, valid (H, W) bool).
    """
    map_x, map_y = grid_maps(src, dst, shape)
    vals = np.asarray(values, np.float32)
    if valid.any() and not valid.all():
        _, (rr, cc) = ndimage.distance_transform_edt(~valid, return_indices=True)
        vals = vals[rr, cc]
    out = cv2.remap(vals, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    sh, sw = values.shape[:2]
    inside = (map_x > -0.5) & (map_x < sw - 0.5) & (map_y > -0.5) & (map_y < sh - 0.5)
    near_c = np.clip(np.rint(map_x).astype(np.int64), 0, sw - 1)
    near_r = np.clip(np.rint(map_y).astype(np.int64), 0, sh - 1)
    ok = inside & valid[near_r, near_c]
    return out, ok


def grid_maps(src: GeoGrid, dst: GeoGrid, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps: the continuous (col, row) in grid ``src`` of every cell centre of
    grid ``dst`` of ``shape`` (H, W) -> (map_x (H, W), map_y (H, W)) float32."""
    h, w = shape
    xs = dst.x0 + (np.arange(w) + 0.5) * dst.gsd_x
    ys = dst.y0 - (np.arange(h) + 0.5) * dst.gsd_y
    col = (xs - src.x0) / src.gsd_x - 0.5
    row = (src.y0 - ys) / src.gsd_y - 0.5
    map_x = np.broadcast_to(col[None, :], (h, w)).astype(np.float32)
    map_y = np.broadcast_to(row[:, None], (h, w)).astype(np.float32)
    return map_x, map_y


def finish_scene(
    rgb: np.ndarray,
    dsm: np.ndarray,
    labels: np.ndarray,
    gsd: float,
    geo: GeoGrid | None,
    *,
    name: str,
    meta: dict,
    valid: np.ndarray,
    shift_ground: bool = True,
    ground_percentile: float = 1.0,
    classes: ClassTable = POTSDAM,
) -> Scene:
    """Shift heights to the ground level and record the georeference in ``meta``.

    dsm (H, W) float metres (finite), ``valid`` (H, W) bool cells whose height is measured,
    labels (H, W) uint8 rows of ``classes`` (255 ignore).
    """
    shift = float(np.percentile(dsm[valid], ground_percentile)) if shift_ground else 0.0
    shift = round(shift, 3)
    meta = dict(meta, height_shift_m=shift)
    if geo is not None:
        h = rgb.shape[0]
        meta["origin_crs_m"] = [float(geo.x0), float(geo.y0 - h * geo.gsd_y)]
        meta["crs"] = geo.crs
    return Scene(
        rgb=np.ascontiguousarray(rgb, np.uint8),
        dsm=(np.asarray(dsm, np.float64) - shift).astype(np.float32),
        labels=np.ascontiguousarray(labels, np.uint8),
        gsd=float(gsd),
        classes=classes,
        name=name,
        meta=meta,
    )


def dsm_values(raster: Raster, extra_nodata: float | None) -> tuple[np.ndarray, np.ndarray]:
    """A DSM raster -> (heights (H, W) float32 metres, valid (H, W) bool): NaN/inf, the
    file's no-data value, its mask band and ``extra_nodata`` are invalid."""
    data = np.asarray(raster.data)
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim != 2 or min(data.shape) < 2:
        raise SceneImportError(
            f"DSM {raster.path} has shape {data.shape}; expected one band (H, W), H, W >= 2"
        )
    if not np.issubdtype(data.dtype, np.number):
        raise SceneImportError(f"DSM {raster.path} has non-numeric type {data.dtype}")
    dsm = data.astype(np.float32)
    ok = np.isfinite(dsm) if raster.mask is None else np.isfinite(dsm) & raster.mask
    for nd in (raster.nodata, extra_nodata):
        if nd is not None and np.isfinite(nd):
            ok &= dsm != np.float32(nd)
    if not ok.any():
        raise SceneImportError(
            f"DSM {raster.path} holds only no-data values; check the file or dsm_nodata"
        )
    return dsm, ok


def _label_ids(raster: Raster, classes: ClassFile) -> np.ndarray:
    """A label raster -> the scene's class ids (H, W) uint8: colours (H, W, 3) by the
    table's colours, ids (H, W) by the class file's label ids; the raster's no-data value
    is ignore."""
    data = np.asarray(raster.data)
    if data.ndim == 3 and data.shape[2] >= 3:
        return decode_label_colours(
            data, classes.table, source=str(raster.path), ignore_colour=classes.ignore_colour
        )
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if data.ndim != 2 or not np.issubdtype(data.dtype, np.integer):
        raise SceneImportError(
            f"label raster {raster.path} has shape {data.shape} and type {data.dtype}; "
            "expected (H, W) integer class ids or (H, W, 3) colours"
        )
    try:
        return classes.decode(data, raster.nodata, source=f"label raster {raster.path}")
    except ValueError as err:
        raise SceneImportError(str(err)) from None
