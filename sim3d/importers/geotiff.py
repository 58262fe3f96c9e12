"""Reading georeferenced rasters: GeoTIFF tags, PNG/JPEG images and NumPy arrays.

A raster's georeference is a :class:`GeoGrid`: the source CRS coordinates of the raster's
north-west *corner* (not the first pixel's centre) and the pixel size in CRS units
(metres for the projected CRSs that aerial data sets use). It is read from the GeoTIFF
tags ModelPixelScale (33550) and ModelTiepoint (33922), or from ModelTransformation
(34264) when it holds no rotation; GTRasterTypeGeoKey ``PixelIsPoint`` shifts the tie
point by half a pixel. GDAL's no-data tag (42113) is read too. PNG, JPEG and ``.npy``
files carry no georeference.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim3d.scene import SceneError

__all__ = ["GeoGrid", "Raster", "SceneImportError", "read_raster"]

TAG_PIXEL_SCALE = 33550
TAG_TIEPOINT = 33922
TAG_TRANSFORMATION = 34264
TAG_GEOKEYS = 34735
TAG_GEOASCII = 34737
TAG_GDAL_NODATA = 42113

_KEY_RASTER_TYPE = 1025  # GTRasterTypeGeoKey: 1 PixelIsArea, 2 PixelIsPoint
_KEY_PROJECTED_CRS = 3072  # ProjectedCSTypeGeoKey (EPSG code)
_KEY_GEOGRAPHIC_CRS = 2048  # GeographicTypeGeoKey (EPSG code)


class SceneImportError(SceneError):
    """Input files for a scene importer are missing, unreadable or inconsistent."""


@dataclass(frozen=True)
class GeoGrid:
    """Placement of a north-up raster in its source CRS.

    ``x0``, ``y0``: CRS coordinates (metres) of the raster's north-west corner;
    ``gsd_x``, ``gsd_y``: pixel width and height (metres, both positive);
    ``crs``: a free-form name of the CRS (e.g. ``"EPSG:2056"``), empty when unknown.
    """

    x0: float
    y0: float
    gsd_x: float
    gsd_y: float
    crs: str = ""

    def __post_init__(self) -> None:
        if not all(np.isfinite([self.x0, self.y0, self.gsd_x, self.gsd_y])):
            raise SceneImportError(
                f"the georeference is not finite (corner {self.x0}, {self.y0}, pixel "
                f"{self.gsd_x} x {self.gsd_y}); the file's geo tags may be damaged"
            )
        if not (self.gsd_x > 0 and self.gsd_y > 0):
            raise SceneImportError(
                f"pixel sizes must be positive, got {self.gsd_x} x {self.gsd_y}; "
                "only north-up rasters are supported"
            )

    def bounds(self, shape: tuple[int, int]) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) CRS metres of a raster of ``shape`` (H, W)."""
        h, w = shape[:2]
        return self.x0, self.y0 - h * self.gsd_y, self.x0 + w * self.gsd_x, self.y0

    def to_pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CRS metres -> continuous (col, row) with integer values at pixel centres."""
        col = (np.asarray(x) - self.x0) / self.gsd_x - 0.5
        row = (self.y0 - np.asarray(y)) / self.gsd_y - 0.5
        return col, row


@dataclass(frozen=True, eq=False)
class Raster:
    """A raster read from a file.

    ``data`` (H, W) or (H, W, C) as stored; ``geo`` its georeference or None;
    ``nodata`` the file's no-data value or None; ``path`` where it came from.
    """

    data: np.ndarray
    geo: GeoGrid | None
    nodata: float | None
    path: Path

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape[:2]


def read_raster(path: str | os.PathLike) -> Raster:
    """Read a GeoTIFF/TIFF (with tags), a PNG/JPEG (RGB order) or a ``.npy`` array; one
    that is not (H, W) or (H, W, C) with H, W > 0 (a damaged file's) is refused."""
    raster = _read_any(Path(path))
    shape = raster.data.shape
    if raster.data.ndim not in (2, 3) or 0 in shape:
        raise SceneImportError(
            f"{raster.path} holds an array of shape {shape}, not an image (H, W) or "
            "(H, W, C); the file may be damaged"
        )
    return raster


def _read_any(path: Path) -> Raster:
    if not path.is_file():
        raise SceneImportError(f"raster file {path} does not exist; check the path")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return _read_tiff(path)
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as err:  # a damaged header fails in numpy's parser, any type
            raise SceneImportError(f"cannot read {path} as a NumPy array: {err}") from None
        return Raster(data, None, None, path)
    if suffix in (".png", ".jpg", ".jpeg"):
        data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if data is None:
            raise SceneImportError(f"cannot read {path} as an image; the file may be damaged")
        if data.ndim == 3 and data.shape[2] == 3:
            data = cv2.cvtColor(data, cv2.COLOR_BGR2RGB)
        elif data.ndim == 3 and data.shape[2] == 4:
            data = cv2.cvtColor(data, cv2.COLOR_BGRA2RGBA)
        return Raster(data, None, None, path)
    raise SceneImportError(
        f"unsupported raster format {suffix!r} of {path}; use GeoTIFF, PNG, JPEG or .npy"
    )


def _read_tiff(path: Path) -> Raster:
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            data = page.asarray()
            tags = {tag.code: tag.value for tag in page.tags.values()}
    except Exception as err:  # tifffile raises many types for a damaged file
        raise SceneImportError(f"cannot read {path} as a TIFF: {err}") from None
    if data.ndim == 3 and data.shape[0] in (3, 4) and data.shape[2] not in (3, 4):
        data = np.moveaxis(data, 0, -1)  # planar (C, H, W) -> (H, W, C)
    nodata = None
    if TAG_GDAL_NODATA in tags:
        text = str(tags[TAG_GDAL_NODATA]).strip().strip("\x00")
        try:
            nodata = float(text)
        except ValueError:
            raise SceneImportError(
                f"{path} has a GDAL no-data tag {text!r} that is not a number"
            ) from None
    return Raster(data, _georef(tags, path), nodata, path)


def _georef(tags: dict, path: Path) -> GeoGrid | None:
    keys = _geokeys(tags.get(TAG_GEOKEYS), path)
    crs = ""
    if _KEY_PROJECTED_CRS in keys and keys[_KEY_PROJECTED_CRS] not in (0, 32767):
        crs = f"EPSG:{keys[_KEY_PROJECTED_CRS]}"
    elif _KEY_GEOGRAPHIC_CRS in keys and keys[_KEY_GEOGRAPHIC_CRS] not in (0, 32767):
        crs = f"EPSG:{keys[_KEY_GEOGRAPHIC_CRS]}"
    if not crs and TAG_GEOASCII in tags:
        crs = str(tags[TAG_GEOASCII]).split("|")[0].strip()
    point = keys.get(_KEY_RASTER_TYPE) == 2
    if TAG_PIXEL_SCALE in tags and TAG_TIEPOINT in tags:
        sx, sy = (float(v) for v in tags[TAG_PIXEL_SCALE][:2])
        tie = [float(v) for v in tags[TAG_TIEPOINT]]
        if len(tie) < 6:
            raise SceneImportError(f"{path} has a ModelTiepoint tag of {len(tie)} values, not 6")
        i, j, _, x, y, _ = tie[:6]
        x0, y0 = x - i * sx, y + j * sy
    elif TAG_TRANSFORMATION in tags:
        m = np.asarray(tags[TAG_TRANSFORMATION], float).reshape(4, 4)
        if abs(m[0, 1]) > 1e-12 or abs(m[1, 0]) > 1e-12 or m[1, 1] >= 0:
            raise SceneImportError(
                f"{path} is rotated or not north-up (ModelTransformation {m[:2, :2].tolist()}); "
                "warp it to a north-up grid first (e.g. gdalwarp)"
            )
        sx, sy, x0, y0 = m[0, 0], -m[1, 1], m[0, 3], m[1, 3]
    else:
        return None
    if point:  # tie point at the pixel's centre: move to its corner
        x0, y0 = x0 - 0.5 * sx, y0 + 0.5 * sy
    return GeoGrid(float(x0), float(y0), float(sx), float(sy), crs)


def _geokeys(values, path: Path) -> dict[int, int]:
    """GeoKeyDirectory -> {key id: short value} (keys stored in other tags are skipped)."""
    if values is None:
        return {}
    v = [int(x) for x in values]
    if len(v) < 4 or len(v) < 4 + 4 * v[3]:
        raise SceneImportError(
            f"{path} has a damaged GeoKeyDirectory (tag 34735: {len(v)} values for "
            f"{v[3] if len(v) >= 4 else '?'} keys); re-export the file"
        )
    out = {}
    for k in range(v[3]):
        key, loc, _, val = v[4 + 4 * k : 8 + 4 * k]
        if loc == 0:
            out[key] = val
    return out
