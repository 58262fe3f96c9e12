"""Reading georeferenced rasters: GeoTIFFs through rasterio (GDAL), PNG/JPEG images and
NumPy arrays.

A raster's georeference is a :class:`GeoGrid`: the source CRS coordinates of the raster's
north-west *corner* (not the first pixel's centre) and the pixel size in metres. GDAL reads
it from whatever the file holds (ModelPixelScale + ModelTiepoint, ModelTransformation,
PixelIsPoint shifted to the corner, or a ``.tfw`` world file beside it), decodes every
compression it knows (LZW, DEFLATE, JPEG with YCbCr, ZSTD, LERC, WebP...), tiles, strips
and band layouts, and gives the no-data value and any internal mask band.

Refused, each with the command that fixes it: a geographic CRS (degrees) or one whose unit
is not the metre (a reprojection with ``gdalwarp`` or ``rio warp``, to the UTM zone of the
raster's centre), a rotated or south-up grid, a raster placed by ground control points
only. PNG, JPEG and ``.npy`` files carry no georeference. Reading never writes a file (no
``.aux.xml`` beside the input).
"""

from __future__ import annotations

import logging
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim3d.scene import SceneError

__all__ = [
    "GeoGrid",
    "Raster",
    "SceneImportError",
    "SceneImportWarning",
    "read_raster",
    "same_crs",
]


class SceneImportError(SceneError):
    """Input files for a scene importer are missing, unreadable or inconsistent."""


class SceneImportWarning(UserWarning):
    """An import went ahead on an assumption the user should know of (a DSM without
    georeference taken as aligned, no-data heights filled); ``semial scene import`` prints
    each as a ``warning:`` line."""


@dataclass(frozen=True)
class GeoGrid:
    """Placement of a north-up raster in its source CRS.

    ``x0``, ``y0``: CRS coordinates (metres) of the raster's north-west corner;
    ``gsd_x``, ``gsd_y``: pixel width and height (metres, both positive);
    ``crs``: the CRS's name (``"EPSG:2056"``, or its WKT where it has no EPSG code), empty
    when the file names none.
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

    def same_placement(self, other: GeoGrid, shape: tuple[int, int]) -> bool:
        """Whether ``other`` puts a raster of ``shape`` (H, W) on this grid: the same
        corner and pixel size to within a thousandth of a pixel (CRS names aside)."""
        tol = 1e-3 * min(self.gsd_x, self.gsd_y)
        return bool(
            np.allclose(
                [self.x0, self.y0, self.gsd_x * shape[1], self.gsd_y * shape[0]],
                [other.x0, other.y0, other.gsd_x * shape[1], other.gsd_y * shape[0]],
                rtol=0.0,
                atol=tol,
            )
        )


@dataclass(frozen=True, eq=False)
class Raster:
    """A raster read from a file.

    ``data`` (H, W) or (H, W, C) as stored (bands last); ``geo`` its georeference or None;
    ``nodata`` the file's no-data value or None; ``path`` where it came from; ``mask``
    (H, W) bool, True where valid, from the file's own mask band (GDAL's per-dataset mask,
    e.g. ``gdal_translate -mask``), None where it has none (alpha and no-data are read
    from ``data`` and ``nodata``).
    """

    data: np.ndarray
    geo: GeoGrid | None
    nodata: float | None
    path: Path
    mask: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape[:2]


def read_raster(path: str | os.PathLike, kind: str = "raster") -> Raster:
    """Read a GeoTIFF/TIFF (through rasterio), a PNG/JPEG (RGB order) or a ``.npy`` array.

    ``kind`` names the raster in messages (``"orthophoto"``, ``"DSM"``, ``"label raster"``)
    and picks the resampling of a suggested reprojection (nearest for labels, bilinear
    otherwise). One that is not (H, W) or (H, W, C) with H, W > 0 (a damaged file's), or
    that is not georeferenced in metres (see the module docstring), is refused.
    """
    raster = _read_any(Path(path), kind)
    shape = raster.data.shape
    if raster.data.ndim not in (2, 3) or 0 in shape:
        raise SceneImportError(
            f"{raster.path} holds an array of shape {shape}, not an image (H, W) or "
            "(H, W, C); the file may be damaged"
        )
    return raster


def same_crs(a: str, b: str) -> bool:
    """Whether two CRS names (as :attr:`GeoGrid.crs` holds them) are one CRS; an empty name
    (none given) matches any."""
    if not a or not b or a == b:
        return True
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    try:
        return CRS.from_user_input(a) == CRS.from_user_input(b)
    except CRSError:
        return False


def _read_any(path: Path, kind: str) -> Raster:
    if not path.is_file():
        raise SceneImportError(f"{kind} file {path} does not exist; check the path")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return _read_tiff(path, kind)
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


def _read_tiff(path: Path, kind: str) -> Raster:
    import rasterio
    from rasterio._err import CPLE_BaseError
    from rasterio.enums import MaskFlags
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    gdal_said = _GdalWarnings()
    log = logging.getLogger("rasterio")
    log.addHandler(gdal_said)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                gdal_said.check(path)
                geo = _georef(src, path, kind)
                data = src.read()
                nodata = src.nodata
                per_dataset = [MaskFlags.per_dataset in flags for flags in src.mask_flag_enums]
                alpha = [MaskFlags.alpha in flags for flags in src.mask_flag_enums]
                mask = src.dataset_mask() > 0 if any(per_dataset) and not any(alpha) else None
    except SceneImportError:
        raise
    except MemoryError:
        raise SceneImportError(
            f"{path} is too large to read into memory; crop it first (e.g. gdal_translate "
            "-srcwin or -projwin)"
        ) from None
    except (RasterioError, CPLE_BaseError, ValueError) as err:  # GDAL's errors on bad files
        raise SceneImportError(f"cannot read {path} as a TIFF: {err}") from None
    finally:
        log.removeHandler(gdal_said)
    data = data[0] if data.shape[0] == 1 else np.moveaxis(data, 0, -1)
    return Raster(np.ascontiguousarray(data), geo, nodata, path, mask)


class _GdalWarnings(logging.Handler):
    """Collects what GDAL logs while a file is opened: it ignores damaged geo tags with no
    more than a warning, and the raster would then pass as one without georeference."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())

    def check(self, path: Path) -> None:
        for message in self.messages:
            if "corrupt" in message.lower():
                raise SceneImportError(
                    f"{path} has a damaged GeoKeyDirectory or geo tags (GDAL: {message.strip()}); "
                    "re-export the file"
                )


def _georef(src, path: Path, kind: str) -> GeoGrid | None:
    """The GeoGrid of an open rasterio dataset, None where it has no geotransform."""
    t, crs = src.transform, src.crs
    if t.is_identity:  # GDAL's stand-in for "no geotransform", with or without a CRS
        if src.gcps[0] or src.rpcs is not None:
            raise SceneImportError(
                f"{kind} {path} is placed by ground control points or RPCs, not a grid; warp "
                f"it to a north-up grid first, e.g. `gdalwarp -t_srs EPSG:<code> "
                f"{_resampling(kind, 'gdal')} {path} {_out(path)}`"
            )
        return None
    name = ""
    if crs is not None:
        _check_units(src, crs, path, kind)
        code = crs.to_epsg()
        name = f"EPSG:{code}" if code is not None else crs.to_string()
    if abs(t.b) > 1e-12 or abs(t.d) > 1e-12 or t.e >= 0:
        raise SceneImportError(
            f"{kind} {path} is rotated or not north-up (geotransform {tuple(t)[:6]}); warp "
            f"it to a north-up grid first, e.g. `gdalwarp {_resampling(kind, 'gdal')} {path} "
            f"{_out(path)}`"
        )
    return GeoGrid(float(t.c), float(t.f), float(t.a), float(-t.e), name)


def _check_units(src, crs, path: Path, kind: str) -> None:
    """Refuse a CRS that is not in metres, with the reprojection to the UTM zone of the
    raster's centre."""
    if crs.is_geographic:
        what = f"{_crs_name(crs)} (geographic: degrees, not metres)"
    else:
        try:
            unit, factor = crs.linear_units_factor
        except Exception:  # a CRS pyproj cannot give units for: GDAL's message is no help
            unit, factor = "unknown", 0.0
        if math.isclose(factor, 1.0):
            return
        what = f"{_crs_name(crs)} (its unit is the {unit}, not the metre)"
    utm = _utm_zone(src)
    gdal = f"gdalwarp -t_srs EPSG:{utm} {_resampling(kind, 'gdal')} {path} {_out(path)}"
    rio = f"rio warp {path} {_out(path)} --dst-crs EPSG:{utm} {_resampling(kind, 'rio')}"
    raise SceneImportError(
        f"{kind} {path} is in {what}; reproject it to a CRS in metres first, e.g. `{gdal}` "
        f"or `{rio}` (EPSG:{utm} is the UTM zone of its centre; reproject every raster of "
        "the scene to the same CRS)"
    )


def _crs_name(crs) -> str:
    code = crs.to_epsg()
    return f"EPSG:{code}" if code is not None else crs.to_string()


def _utm_zone(src) -> int:
    """EPSG code of the WGS 84 / UTM zone of a dataset's centre (326xx north, 327xx
    south); 32631 where the centre cannot be found."""
    from rasterio.warp import transform

    try:
        cx, cy = src.xy(src.height / 2, src.width / 2)
        (lon,), (lat,) = transform(src.crs, "EPSG:4326", [cx], [cy])
    except Exception:  # a CRS PROJ cannot transform: any zone shows the command's form
        return 32631
    if not (np.isfinite(lon) and np.isfinite(lat)):
        return 32631
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


def _resampling(kind: str, tool: str) -> str:
    """The resampling option of a reprojection: nearest for labels, bilinear otherwise."""
    labels = "label" in kind.lower()
    if tool == "gdal":
        return "-r near" if labels else "-r bilinear"
    return "--resampling nearest" if labels else "--resampling bilinear"


def _out(path: Path) -> Path:
    return path.with_name(f"{path.stem}-metres{path.suffix}")
