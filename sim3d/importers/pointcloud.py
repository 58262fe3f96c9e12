"""Scenes from classified LAS/LAZ point clouds, rasterised on a regular grid.

One or several files (read with laspy; LAZ through the lazrs backend) are rasterised
together over the union of their extents (or ``bounds``), snapped to multiples of the GSD
in the source CRS:

* **DSM**: the highest point per cell. Points whose class maps to ``"drop"`` (noise,
  wires) are removed first.
* **Labels**: the class of that highest point through the ASPRS -> scene class table
  (:data:`DEFAULT_ASPRS`, overridable). An entry is a class name, ``"ignore"`` (keep the
  geometry, no label), ``"drop"`` (discard the points) or a pair ``(near, above)``: the
  class for points less / more than ``above_ground_m`` above the ground, which is the
  lowest ground-class point per cell (``ground_codes``), filled from the nearest such cell.
  Where the cell's colour is real (point colours or orthophoto) and green, ground becomes
  low vegetation (``green_ground``).
* **Orthophoto**: the highest point's colour where the points have colour; an optional
  georeferenced orthophoto raster (``rgb``) replaces it where the two overlap; everything
  else is painted per class by :func:`sim3d.textures.synthesize_rgb` with ``style`` and
  ``seed`` (real geometry and real class layout, synthetic look; water as water).
* **Empty cells**: within ``fill_radius_px`` of an occupied cell they take its height,
  label and colour (nearest); beyond, the height is the ground estimate and the label is
  ignore (no data, e.g. a lake that returns no lidar, or a cloud's empty corners).

The default table (ASPRS LAS 1.4 codes, plus AHN's 26):

=====  ============================  =============================================
code   ASPRS meaning                 scene class
=====  ============================  =============================================
0, 1   never classified/unclassified clutter near the ground, tree above 2 m
2      ground                        impervious (low_vegetation where green)
3      low vegetation                low_vegetation
4, 5   medium / high vegetation      tree
6      building                      building
7, 18  low / high noise              dropped
8      model key-point (LAS <= 1.3)  impervious
9      water                         clutter (ISPRS clutter includes water bodies)
10, 11 rail, road surface            impervious
12     overlap                       ignore (geometry kept)
13, 14, 16  wires, connectors        dropped
15, 19 tower, overhead structure     clutter
17     bridge deck                   impervious
20     ignored ground                impervious
21     snow                          clutter
22     temporal exclusion            ignore
26     AHN civil structure (bridge)  impervious
other  any other code                ``other`` (clutter)
=====  ============================  =============================================

Metadata as in :mod:`sim3d.importers.rasters` (``height_shift_m``, ``origin_crs_m``,
``crs`` where the orthophoto names one), plus ``points`` (used), ``asprs_counts``,
``asprs_table`` (the entries used) and ``rgb_sources`` (share of cells coloured from the
points, the orthophoto and by synthesis).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np
from scipy import ndimage

from sim3d.classes import IGNORE, POTSDAM
from sim3d.importers.geotiff import GeoGrid, SceneImportError, read_raster
from sim3d.importers.rasters import finish_scene, grid_maps, to_rgb8
from sim3d.scene import Scene

__all__ = ["DEFAULT_ASPRS", "PointCloud", "PointCloudConfig", "auto_gsd", "read_clouds"]

AsprsEntry = str | tuple[str, str]

DEFAULT_ASPRS: Mapping[int, AsprsEntry] = MappingProxyType(
    {
        0: ("clutter", "tree"),
        1: ("clutter", "tree"),
        2: "impervious",
        3: "low_vegetation",
        4: "tree",
        5: "tree",
        6: "building",
        7: "drop",
        8: "impervious",
        9: "clutter",
        10: "impervious",
        11: "impervious",
        12: "ignore",
        13: "drop",
        14: "drop",
        15: "clutter",
        16: "drop",
        17: "impervious",
        18: "drop",
        19: "clutter",
        20: "impervious",
        21: "clutter",
        22: "ignore",
        26: "impervious",
    }
)
"""ASPRS classification code -> scene class name, ``"ignore"``, ``"drop"`` or a
(near ground, above ground) pair; see the module docstring."""

WATER_CODE = 9
"""ASPRS water; synthesised colours paint these cells as water."""
_NICE_GSD = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0)


MAX_CELLS = 100_000_000
"""Cells a built scene may have at most (10 000 x 10 000: 3 km at 0.3 m); larger grids
come from damaged headers or a mistaken gsd and would exhaust memory."""


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Points of one or several files: xyz (N, 3) float64 source CRS metres, codes (N,)
    uint8 ASPRS classes, rgb (N, 3) uint8 or None, has_rgb (N,) bool."""

    xyz: np.ndarray
    codes: np.ndarray
    rgb: np.ndarray | None
    has_rgb: np.ndarray


def _read_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One LAS/LAZ file in this process (:func:`sim3d.lasread.read_las_file`)."""
    from sim3d.lasread import UnreadableCloud, read_las_file

    try:
        return read_las_file(path)
    except UnreadableCloud as err:
        raise SceneImportError(str(err)) from None


def _read_guarded(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`_read_file`, for a LAZ file in a child Python process: lazrs aborts the whole
    process on some damaged chunk tables (a failed allocation of tens of GB in Rust,
    before Python can catch anything), so the abort ends the child and is reported as the
    file's. A fresh interpreter that imports only numpy and laspy (``python -m
    sim3d.lasread``), not a fork (a fork after lazrs's thread pool has started hangs) nor
    multiprocessing (which would import the caller's main script again)."""
    if path.suffix.lower() != ".laz":
        return _read_file(path)
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="semial-laz-") as tmp:
        out = Path(tmp) / "points.npz"
        done = subprocess.run(
            [sys.executable, "-m", "sim3d.lasread", str(path), str(out)],
            capture_output=True,
            text=True,
            errors="backslashreplace",
        )
        if done.returncode == 0:
            with np.load(out) as data:
                rgb = data["rgb"] if bool(data["has_rgb"]) else None
                return data["xyz"], data["codes"], rgb
        if done.returncode == 2 and done.stderr.strip():  # the child's UnreadableCloud
            raise SceneImportError(done.stderr.strip().splitlines()[-1])
        if done.returncode < 0:
            raise SceneImportError(
                f"cannot read {path} as LAZ: the decompressor aborted (signal "
                f"{-done.returncode}) on damaged compressed data; check the file or copy it "
                "again"
            )
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise SceneImportError(f"cannot read {path} as LAZ: the reader failed ({last})")


def read_clouds(paths: Sequence[str | os.PathLike]) -> PointCloud:
    """Read LAS/LAZ files into one :class:`PointCloud` (colours scaled to 8 bits per file;
    LAZ decompressed in a child process, see :func:`_read_guarded`)."""
    xyz, codes, rgb, has = [], [], [], []
    for p in paths:
        p = Path(p)
        if not p.is_file():
            raise SceneImportError(f"point cloud {p} does not exist; check the path")
        points, classes, colours = _read_guarded(p)
        n = len(points)
        xyz.append(points)
        codes.append(classes)
        rgb.append(np.zeros((n, 3), np.uint8) if colours is None else colours)
        has.append(np.full(n, colours is not None))
    if not xyz:
        raise SceneImportError("no point cloud files given")
    has_all = np.concatenate(has)
    return PointCloud(
        xyz=np.concatenate(xyz),
        codes=np.concatenate(codes),
        rgb=np.concatenate(rgb) if has_all.any() else None,
        has_rgb=has_all,
    )


def auto_gsd(num_points: int, area_m2: float, points_per_cell: float = 2.0) -> float:
    """The smallest of a few round cell sizes (m) holding about ``points_per_cell``
    points at the cloud's mean density."""
    raw = math.sqrt(points_per_cell * area_m2 / max(num_points, 1))
    return next((g for g in _NICE_GSD if g >= raw * 0.95), _NICE_GSD[-1])


@dataclass(frozen=True)
class PointCloudConfig:
    """A point cloud import; ``build()`` returns the rasterised Scene."""

    paths: tuple[Path, ...]
    """LAS/LAZ files, rasterised together over the union of their extents."""
    gsd: float | None = None
    """Cell size in metres; None: the orthophoto's GSD, else :func:`auto_gsd`."""
    rgb: Path | None = None
    """Optional orthophoto (GeoTIFF with georeference, same CRS) replacing point colours."""
    bounds: tuple[float, float, float, float] | None = None
    """(xmin, ymin, xmax, ymax) source CRS metres to import; None: the clouds' extent."""
    asprs: Mapping[int, AsprsEntry] = field(default_factory=lambda: dict(DEFAULT_ASPRS))
    """ASPRS code -> class name, "ignore", "drop" or (near, above) pair."""
    other: str = "clutter"
    """Class of codes missing from ``asprs``."""
    above_ground_m: float = 2.0
    """Height above ground splitting the (near, above) pairs, metres."""
    ground_codes: tuple[int, ...] = (2,)
    """ASPRS codes of ground points (the ground estimate)."""
    green_ground: bool = True
    """Ground cells whose real colour is green become low_vegetation."""
    green_threshold: float = 20.0
    """Excess green 2G - R - B (0..255 units) above which a colour (with G > R, B) counts
    as green."""
    fill_radius_px: int = 2
    """Empty cells within this many cells of an occupied one take its values."""
    style: str = "source"
    """Texture style (sim3d.textures.STYLES) for cells without real colour."""
    seed: int = 0
    """Seed of the texture synthesis."""
    shift_ground: bool = True
    """Shift heights so the ground level is near z = 0 (meta height_shift_m)."""
    ground_percentile: float = 1.0
    """Percentile of the measured DSM taken as the ground level for the shift."""
    name: str = "pointcloud"
    """Scene name."""

    def __post_init__(self) -> None:
        if not self.paths:
            raise SceneImportError("no point cloud files given; pass one or more .las/.laz")
        if self.gsd is not None and not (math.isfinite(self.gsd) and self.gsd > 0):
            raise SceneImportError(f"gsd must be positive metres per cell, got {self.gsd}")
        if not 0 <= self.fill_radius_px <= 1000:  # a kernel of the radius is built
            raise SceneImportError(
                f"fill_radius_px must be 0..1000 cells, got {self.fill_radius_px}"
            )
        if not 0 <= self.seed < 2**63:
            raise SceneImportError(f"seed must be 0 .. 2**63 - 1, got {self.seed}")

    def build(self) -> Scene:
        low, high, drop = self._lookup()
        cloud = read_clouds(self.paths)
        if not np.isfinite(cloud.xyz).all():
            raise SceneImportError(
                f"{', '.join(map(str, self.paths))} hold coordinates that are not finite; a "
                "header's scale or offset may be damaged"
            )
        keep = ~drop[cloud.codes]
        xyz, codes = cloud.xyz[keep], cloud.codes[keep]
        pts_rgb = None if cloud.rgb is None else cloud.rgb[keep]
        pts_has = cloud.has_rgb[keep]
        if not len(xyz):
            raise SceneImportError(
                f"{', '.join(map(str, self.paths))} hold no points that are not dropped by "
                "the ASPRS table; check the files or the table"
            )
        ortho = read_raster(self.rgb, "orthophoto") if self.rgb is not None else None
        if ortho is not None and ortho.geo is None:
            raise SceneImportError(
                f"orthophoto {ortho.path} has no GeoTIFF georeference (tags 33550/33922), "
                "so it cannot be placed over the point cloud; georeference it first"
            )

        # --- the grid: the union of the files' extents (dropped points included) ----------
        lo, hi = cloud.xyz[:, :2].min(axis=0), cloud.xyz[:, :2].max(axis=0)
        gsd = self.gsd
        if gsd is None:
            area = max(float(np.prod(hi - lo)), 1e-6)
            gsd = ortho.geo.gsd_x if ortho is not None else auto_gsd(len(xyz), area)
        gsd = float(gsd)
        if self.bounds is not None:
            bx0, by0, bx1, by1 = (float(v) for v in self.bounds)
            if not (bx1 > bx0 and by1 > by0):
                raise SceneImportError(f"bounds {self.bounds} must be (xmin, ymin, xmax, ymax)")
            extent = (bx1 - bx0, by1 - by0)
        else:
            extent = (float(hi[0] - lo[0]), float(hi[1] - lo[1]))
        # In floats first: a gsd of 1e-300 m makes the cell counts too large for integers.
        cols, rows = extent[0] / gsd, extent[1] / gsd  # at most the counts below
        if not cols * rows <= MAX_CELLS:
            raise SceneImportError(
                f"the scene would be {cols:,.0f} x {rows:,.0f} cells of {gsd:g} m (at most "
                f"{MAX_CELLS:,}); pass a coarser gsd or bounds, or check the files' headers"
            )
        if self.bounds is not None:
            x0, y_top = bx0, by1
            w, h = max(round((bx1 - bx0) / gsd), 2), max(round((by1 - by0) / gsd), 2)
        else:
            x0 = math.floor(lo[0] / gsd) * gsd
            y_top = math.ceil(hi[1] / gsd) * gsd
            w = max(math.ceil((hi[0] - x0) / gsd), 2)
            h = max(math.ceil((y_top - lo[1]) / gsd), 2)
        if w * h > MAX_CELLS:  # a damaged header's extent, or a gsd far too fine
            raise SceneImportError(
                f"the scene would be {w:,} x {h:,} cells of {gsd:g} m (at most {MAX_CELLS:,}); "
                "pass a coarser gsd or bounds, or check the files' headers"
            )
        col = np.floor((xyz[:, 0] - x0) / gsd).astype(np.int64)
        row = np.floor((y_top - xyz[:, 1]) / gsd).astype(np.int64)
        if self.bounds is None:  # points on the far edges belong to the last cell
            col, row = np.minimum(col, w - 1), np.minimum(row, h - 1)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        if not inside.any():
            raise SceneImportError(
                f"no points lie in the extent x {x0:.2f}..{x0 + w * gsd:.2f}, "
                f"y {y_top - h * gsd:.2f}..{y_top:.2f}; the clouds cover x {lo[0]:.2f}.."
                f"{hi[0]:.2f}, y {lo[1]:.2f}..{hi[1]:.2f} (CRS metres)"
            )
        cell = (row * w + col)[inside]
        z, codes = xyz[inside, 2], codes[inside]
        if pts_rgb is not None:
            pts_rgb, pts_has = pts_rgb[inside], pts_has[inside]
        n_cells = h * w

        # --- highest point per cell -------------------------------------------------------
        order = np.lexsort((z, cell))
        s_cell = cell[order]
        last = np.ones(len(order), bool)
        last[:-1] = s_cell[1:] != s_cell[:-1]
        top, occ = order[last], s_cell[last]
        occupied = np.zeros(n_cells, bool)
        occupied[occ] = True
        dsm = np.zeros(n_cells, np.float64)
        dsm[occ] = z[top]
        top_code = np.zeros(n_cells, np.uint8)
        top_code[occ] = codes[top]

        # --- ground estimate: lowest ground point per cell, filled by nearest -------------
        dtm = self._ground(cell, z, codes, n_cells, (h, w), dsm[occ])
        hag = dsm[occ] - dtm.ravel()[occ]
        c = codes[top]
        labels = np.full(n_cells, IGNORE, np.uint8)
        labels[occ] = np.where(hag >= self.above_ground_m, high[c], low[c])
        rgb = np.full((n_cells, 3), 128, np.uint8)
        real = np.zeros(n_cells, bool)
        if pts_rgb is not None:
            rgb[occ] = pts_rgb[top]
            real[occ] = pts_has[top]

        # --- empty cells: nearest within the radius, else no-data -------------------------
        occupied = occupied.reshape(h, w)
        dist, (rr, cc) = ndimage.distance_transform_edt(
            ~occupied, return_distances=True, return_indices=True
        )
        src = (rr * w + cc).ravel()
        near = (dist <= self.fill_radius_px).ravel()
        src = np.where(near, src, np.arange(n_cells))
        dsm, labels, rgb, real, top_code = dsm[src], labels[src], rgb[src], real[src], top_code[src]
        far = ~near
        dsm[far] = dtm.ravel()[far]
        labels[far] = IGNORE
        real[far] = False
        top_code[far] = 0
        dsm, labels = dsm.reshape(h, w), labels.reshape(h, w)
        rgb, real, top_code = rgb.reshape(h, w, 3), real.reshape(h, w), top_code.reshape(h, w)
        from_points = real.copy()

        # --- colours: orthophoto, green ground, synthesis ---------------------------------
        geo = GeoGrid(x0, y_top, gsd, gsd, ortho.geo.crs if ortho is not None else "")
        from_ortho = np.zeros((h, w), bool)
        if ortho is not None:
            o_rgb, o_ok = to_rgb8(ortho)
            o_img, from_ortho = _sample_rgb(o_rgb, o_ok, ortho.geo, geo, (h, w))
            rgb[from_ortho] = o_img[from_ortho]
            real |= from_ortho
            from_points &= ~from_ortho
        if self.green_ground:
            r, g, b = (rgb[..., i].astype(np.int16) for i in range(3))
            green = (2 * g - r - b > self.green_threshold) & (g > r) & (g > b)
            ground = np.isin(top_code, np.asarray(self.ground_codes, np.uint8))
            imp = POTSDAM.index("impervious")
            sel = real & green & ground & (labels == imp)
            labels[sel] = POTSDAM.index("low_vegetation")
        synth = ~real
        if (synth & (labels != IGNORE)).any():
            from sim3d.textures import STYLES, Material, synthesize_rgb

            if self.style not in STYLES:
                raise SceneImportError(
                    f"unknown texture style {self.style!r}; choose from {', '.join(STYLES)}"
                )
            mat = np.where(top_code == WATER_CODE, Material.WATER, Material.AUTO)
            painted = synthesize_rgb(
                labels,
                dsm.astype(np.float32),
                gsd,
                STYLES[self.style],
                np.random.default_rng(self.seed),
                materials=mat.astype(np.uint8),
            )
            rgb[synth] = painted[synth]
        else:
            rgb[synth] = 128

        used, counts = np.unique(cloud.codes, return_counts=True)
        meta = {
            "importer": "pointcloud",
            "sources": [str(p) for p in self.paths] + ([str(self.rgb)] if self.rgb else []),
            "points": int(len(z)),
            "asprs_counts": {str(k): int(n) for k, n in zip(used, counts, strict=True)},
            "asprs_table": {str(k): _entry_text(self._entry(int(k))) for k in used},
            "rgb_sources": {
                "points": float(from_points.mean()),
                "orthophoto": float(from_ortho.mean()),
                "synthetic": float((synth & (labels != IGNORE)).mean()),
            },
            "nodata_fraction": float(far.mean()),
        }
        if synth.any():
            meta.update(texture_style=self.style, texture_seed=int(self.seed))
        return finish_scene(
            rgb,
            dsm,
            labels,
            gsd,
            geo,
            name=self.name,
            meta=meta,
            valid=near.reshape(h, w),
            shift_ground=self.shift_ground,
            ground_percentile=self.ground_percentile,
        )

    # --- helpers --------------------------------------------------------------------------
    def _entry(self, code: int) -> AsprsEntry:
        return self.asprs.get(code, self.other)

    def _lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(near (256,) uint8, above (256,) uint8 class ids, drop (256,) bool) per code."""
        low = np.zeros(256, np.uint8)
        high = np.zeros(256, np.uint8)
        drop = np.zeros(256, bool)
        for code in range(256):
            entry = self._entry(code)
            pair = (entry, entry) if isinstance(entry, str) else tuple(entry)
            if len(pair) != 2:
                raise SceneImportError(f"ASPRS entry {code}: {entry!r} is not a name or a pair")
            if "drop" in pair:
                if pair != ("drop", "drop"):
                    raise SceneImportError(f"ASPRS entry {code}: 'drop' cannot be half a pair")
                drop[code] = True
                continue
            low[code], high[code] = (_class_id(n, code) for n in pair)
        return low, high, drop

    def _ground(
        self,
        cell: np.ndarray,
        z: np.ndarray,
        codes: np.ndarray,
        n_cells: int,
        shape: tuple[int, int],
        top_z: np.ndarray,
    ) -> np.ndarray:
        """Ground height (H, W) float64 metres: lowest ground point per cell, nearest fill."""
        is_ground = np.isin(codes, np.asarray(self.ground_codes, np.uint8))
        if not is_ground.any():
            return np.full(shape, np.percentile(top_z, 1.0))
        gz = np.full(n_cells, np.inf)
        np.minimum.at(gz, cell[is_ground], z[is_ground])
        has = np.isfinite(gz).reshape(shape)
        _, (rr, cc) = ndimage.distance_transform_edt(~has, return_indices=True)
        return gz.reshape(shape)[rr, cc]


def _class_id(name: str, code: int) -> int:
    if name == "ignore":
        return IGNORE
    try:
        return POTSDAM.index(name)
    except KeyError as err:
        raise SceneImportError(f"ASPRS entry {code}: {err.args[0]} (or ignore, drop)") from None


def _entry_text(entry: AsprsEntry) -> str:
    return entry if isinstance(entry, str) else f"{entry[0]} below, {entry[1]} above ground"


def _sample_rgb(
    img: np.ndarray, ok: np.ndarray, src: GeoGrid, dst: GeoGrid, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of an (h, w, 3) uint8 image on grid ``src`` at the cell centres of
    grid ``dst`` -> (rgb (H, W, 3) uint8, overlap (H, W) bool: inside and valid)."""
    map_x, map_y = grid_maps(src, dst, shape)
    out = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    sh, sw = img.shape[:2]
    inside = (map_x > -0.5) & (map_x < sw - 0.5) & (map_y > -0.5) & (map_y < sh - 0.5)
    nc = np.clip(np.rint(map_x).astype(np.int64), 0, sw - 1)
    nr = np.clip(np.rint(map_y).astype(np.int64), 0, sh - 1)
    return out, inside & ok[nr, nc]
