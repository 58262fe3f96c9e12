"""Scenes from the ISPRS Potsdam benchmark's folder layout.

Expected layout under the data set folder (the benchmark's own names)::

    2_Ortho_RGB/top_potsdam_<row>_<col>_RGB.tif        orthophoto tiles (RGB or RGBIR)
    5_Labels_all/top_potsdam_<row>_<col>_label.tif     colour-coded labels
    1_DSM/dsm_potsdam_<rr>_<cc>.tif                    float DSM, metres
    1_DSM_normalisation/dsm_potsdam_<rr>_<cc>_normalized_lastools.jpg   8-bit nDSM

``<rr>``/``<cc>`` are the tile indices zero-padded to two digits. Label colours map to
ids by the official table (:data:`sim3d.classes.POTSDAM`): impervious (255, 255, 255),
building (0, 0, 255), low vegetation (0, 255, 255), tree (0, 255, 0), car (255, 255, 0),
clutter (255, 0, 0); the boundary colour (0, 0, 0) becomes ignore. Any other colour is an
error naming it and its pixel count.

Heights come from ``1_DSM`` (absolute metres) or from the nDSM JPEGs, whose grey values
are heights above ground times 10 (LAStools' default 8-bit quantisation, 0.1 m per level,
0..25.5 m; override with ``ndsm_scale_m``). A DSM tile of another size than its RGB tile
is resampled bilinearly onto it.

Tiles are placed by their GeoTIFF georeference where every RGB tile has one, else by
their indices: ``<row>`` grows southwards, ``<col>`` eastwards, each tile the RGB tile's
size. Cells of the bounding rectangle that no tile covers are no-data (ignore). The
optional integer ``downscale`` averages RGB and DSM over blocks and takes labels by
nearest (the block's central pixel), never by interpolation.

Metadata as in :mod:`sim3d.importers.rasters` (``height_shift_m``, ``origin_crs_m``
where the tiles are georeferenced), plus ``tiles`` and ``heights`` (``dsm`` or ``ndsm``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim3d.classes import IGNORE, POTSDAM
from sim3d.importers.geotiff import GeoGrid, SceneImportError, read_raster
from sim3d.importers.rasters import (
    decode_label_colours,
    dsm_values,
    fill_nodata,
    finish_scene,
    to_rgb8,
)
from sim3d.scene import Scene

__all__ = ["NDSM_SCALE_M", "POTSDAM_GSD_M", "PotsdamConfig", "parse_tiles"]

POTSDAM_GSD_M = 0.05
"""Ground sample distance of the Potsdam tiles, metres per pixel."""
NDSM_SCALE_M = 0.1
"""Metres per grey level of the 8-bit nDSM JPEGs (LAStools' default height x 10)."""

_TILE = re.compile(r"^\s*(\d+)_(\d+)\s*$")


def parse_tiles(text: str) -> tuple[tuple[int, int], ...]:
    """'2_10,2_11' -> ((2, 10), (2, 11)); a clear error for anything else."""
    tiles = []
    for part in text.split(","):
        m = _TILE.match(part)
        if not m:
            raise SceneImportError(
                f"tile {part!r} is not ROW_COL (e.g. 2_10); give tiles as 2_10,2_11"
            )
        tiles.append((int(m.group(1)), int(m.group(2))))
    if len(set(tiles)) != len(tiles):
        raise SceneImportError(f"tiles {text!r} name a tile twice")
    return tuple(tiles)


@dataclass(frozen=True)
class PotsdamConfig:
    """An import of Potsdam tiles; ``build()`` returns the mosaicked Scene."""

    folder: Path
    """The data set folder holding 2_Ortho_RGB, 5_Labels_all, 1_DSM..."""
    tiles: tuple[tuple[int, int], ...]
    """(row, col) tile indices, e.g. ((2, 10), (2, 11)); see :func:`parse_tiles`."""
    heights: str = "auto"
    """'dsm' (1_DSM), 'ndsm' (1_DSM_normalisation) or 'auto' (dsm if present, else ndsm)."""
    ndsm_scale_m: float = NDSM_SCALE_M
    """Metres per grey level of the nDSM JPEGs."""
    downscale: int = 1
    """Integer factor to shrink by (3 gives 0.15 m/px); labels by nearest only."""
    gsd: float = POTSDAM_GSD_M
    """Metres per pixel of the tiles when they carry no GeoTIFF georeference."""
    labels_dir: str = "5_Labels_all"
    """Label sub-folder (e.g. 5_Labels_all_noBoundary)."""
    colour_tolerance: int = 0
    """Label colours within this many levels per channel of a table colour count as it."""
    shift_ground: bool = True
    """Shift heights so the ground level is near z = 0."""
    name: str = "potsdam"
    """Scene name."""

    def __post_init__(self) -> None:
        if not self.tiles:
            raise SceneImportError("no Potsdam tiles given; name some, e.g. tiles=((2, 10),)")
        if self.heights not in ("auto", "dsm", "ndsm"):
            raise SceneImportError(f"heights must be auto, dsm or ndsm, got {self.heights!r}")
        if int(self.downscale) != self.downscale or self.downscale < 1:
            raise SceneImportError(f"downscale must be an integer >= 1, got {self.downscale}")
        if not self.ndsm_scale_m > 0:
            raise SceneImportError(f"ndsm_scale_m must be positive, got {self.ndsm_scale_m}")

    # --- file names -----------------------------------------------------------------------
    def rgb_path(self, r: int, c: int) -> Path:
        return Path(self.folder) / "2_Ortho_RGB" / f"top_potsdam_{r}_{c}_RGB.tif"

    def label_path(self, r: int, c: int) -> Path:
        return Path(self.folder) / self.labels_dir / f"top_potsdam_{r}_{c}_label.tif"

    def dsm_path(self, r: int, c: int) -> Path:
        return Path(self.folder) / "1_DSM" / f"dsm_potsdam_{r:02d}_{c:02d}.tif"

    def ndsm_path(self, r: int, c: int) -> Path:
        return (
            Path(self.folder)
            / "1_DSM_normalisation"
            / f"dsm_potsdam_{r:02d}_{c:02d}_normalized_lastools.jpg"
        )

    # --- import ---------------------------------------------------------------------------
    def build(self) -> Scene:
        folder = Path(self.folder)
        if not folder.is_dir():
            raise SceneImportError(f"Potsdam folder {folder} does not exist")
        kind = self._height_kind()
        tiles = [self._read_tile(r, c, kind) for r, c in self.tiles]
        th, tw = tiles[0]["rgb"].shape[:2]
        geos = [t["geo"] for t in tiles]
        if all(g is not None for g in geos):
            gsd = geos[0].gsd_x
            x_min = min(g.x0 for g in geos)
            y_max = max(g.y0 for g in geos)
            offsets = [(round((y_max - g.y0) / gsd), round((g.x0 - x_min) / gsd)) for g in geos]
            geo = GeoGrid(x_min, y_max, gsd, gsd, geos[0].crs)
        else:
            for t, (r, c) in zip(tiles, self.tiles, strict=True):
                if t["rgb"].shape[:2] != (th, tw):
                    raise SceneImportError(
                        f"tile {r}_{c} is {t['rgb'].shape[1]} x {t['rgb'].shape[0]} px but "
                        f"tile {self.tiles[0][0]}_{self.tiles[0][1]} is {tw} x {th} px; "
                        "tiles without georeference must share one size"
                    )
            r0 = min(r for r, _ in self.tiles)
            c0 = min(c for _, c in self.tiles)
            offsets = [((r - r0) * th, (c - c0) * tw) for r, c in self.tiles]
            gsd, geo = float(self.gsd), None
        h = max(o[0] + t["rgb"].shape[0] for o, t in zip(offsets, tiles, strict=True))
        w = max(o[1] + t["rgb"].shape[1] for o, t in zip(offsets, tiles, strict=True))
        rgb = np.full((h, w, 3), 128, np.uint8)
        dsm = np.zeros((h, w), np.float32)
        labels = np.full((h, w), IGNORE, np.uint8)
        ok = np.zeros((h, w), bool)
        for (r0_, c0_), t in zip(offsets, tiles, strict=True):
            sh, sw = t["rgb"].shape[:2]
            win = (slice(r0_, r0_ + sh), slice(c0_, c0_ + sw))
            rgb[win], dsm[win], labels[win], ok[win] = t["rgb"], t["dsm"], t["labels"], t["ok"]
        labels[~ok] = IGNORE
        dsm, _ = fill_nodata(dsm, ok, 3, floor=None)
        f = int(self.downscale)
        if f > 1:
            rgb, dsm, labels, ok = _downscale(rgb, dsm, labels, ok, f)
            gsd *= f
            if geo is not None:
                geo = GeoGrid(geo.x0, geo.y0, gsd, gsd, geo.crs)
        meta = {
            "importer": "potsdam",
            "sources": [str(folder)],
            "tiles": [f"{r}_{c}" for r, c in self.tiles],
            "heights": kind,
            "nodata_fraction": float(1 - ok.mean()),
        }
        if kind == "ndsm":
            meta["ndsm_scale_m"] = float(self.ndsm_scale_m)
        return finish_scene(
            rgb,
            dsm,
            labels,
            gsd,
            geo,
            name=self.name,
            meta=meta,
            valid=ok,
            shift_ground=self.shift_ground and kind == "dsm",
        )

    def _height_kind(self) -> str:
        if self.heights != "auto":
            return self.heights
        r, c = self.tiles[0]
        return "dsm" if self.dsm_path(r, c).is_file() else "ndsm"

    def _read_tile(self, r: int, c: int, kind: str) -> dict:
        paths = [self.rgb_path(r, c), self.label_path(r, c)]
        paths.append(self.dsm_path(r, c) if kind == "dsm" else self.ndsm_path(r, c))
        for p in paths:
            if not p.is_file():
                raise SceneImportError(
                    f"Potsdam tile {r}_{c}: {p} does not exist; check the folder layout "
                    "(2_Ortho_RGB, 5_Labels_all, 1_DSM or 1_DSM_normalisation) and the tile name"
                )
        ortho = read_raster(paths[0], "RGB tile")
        rgb, ok = to_rgb8(ortho)
        h, w = rgb.shape[:2]
        lab = read_raster(paths[1], "label tile")
        if lab.shape != (h, w):
            raise SceneImportError(
                f"label tile {paths[1]} is {lab.shape[1]} x {lab.shape[0]} px but its RGB tile "
                f"is {w} x {h} px; the two must be on one grid"
            )
        labels = decode_label_colours(
            np.asarray(lab.data), POTSDAM, self.colour_tolerance, source=str(paths[1])
        )
        dem = read_raster(paths[2], "DSM tile")
        if kind == "dsm":
            dsm, dsm_ok = dsm_values(dem, None)
        else:
            grey = np.asarray(dem.data)
            grey = grey[..., 0] if grey.ndim == 3 else grey
            dsm = grey.astype(np.float32) * np.float32(self.ndsm_scale_m)
            dsm_ok = np.ones(grey.shape, bool)
        if dsm.shape != (h, w):
            dsm = cv2.resize(dsm, (w, h), interpolation=cv2.INTER_LINEAR)
            dsm_ok = cv2.resize(dsm_ok.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
            dsm_ok = dsm_ok.astype(bool)
        geo = ortho.geo
        if geo is not None and abs(geo.gsd_x - geo.gsd_y) > 1e-6 * geo.gsd_x:
            raise SceneImportError(f"RGB tile {paths[0]} has non-square pixels")
        return {"rgb": rgb, "labels": labels, "dsm": dsm, "ok": ok & dsm_ok, "geo": geo}


def _downscale(
    rgb: np.ndarray, dsm: np.ndarray, labels: np.ndarray, ok: np.ndarray, f: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Shrink by an integer factor: RGB and DSM block means, labels and validity by the
    block's central pixel (nearest)."""
    h, w = (dsm.shape[0] // f) * f, (dsm.shape[1] // f) * f
    if h < 2 * f or w < 2 * f:
        raise SceneImportError(
            f"downscale {f} leaves fewer than 2 x 2 pixels of the {dsm.shape[1]} x "
            f"{dsm.shape[0]} px mosaic; use a smaller factor"
        )
    rgb_s = cv2.resize(rgb[:h, :w], (w // f, h // f), interpolation=cv2.INTER_AREA)
    dsm_s = dsm[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3), dtype=np.float64)
    centre = slice(f // 2, h, f), slice(f // 2, w, f)
    return rgb_s, dsm_s.astype(np.float32), labels[centre].copy(), ok[centre].copy()
