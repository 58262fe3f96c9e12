"""Scenes: an orthomosaic, a digital surface model (DSM) and labels on one raster grid.

Frame convention (used everywhere in sim3d and semial): the scene frame has x east and
y north in metres from the scene's south-west corner, z up in metres above the scene's
height datum. Rasters are stored north-up like an orthophoto: row 0 is the northern edge,
so pixel (row, col) has its centre at ``x = (col + 0.5) * gsd``,
``y = (H - row - 0.5) * gsd``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from sim3d.classes import IGNORE, POTSDAM, ClassTable
from sim3d.errors import UserError
from sim3d.files import check_output_folder, new_folder, replace_folder, write_atomic

__all__ = ["Scene", "SceneError"]


class SceneError(UserError, ValueError):
    """A scene's data or files are not usable; the message says what to change."""


@dataclass(frozen=True, eq=False)
class Scene:
    """A georeferenced raster scene.

    rgb (H, W, 3) uint8 orthomosaic, dsm (H, W) float32 surface height in metres,
    labels (H, W) uint8 class ids (255 = ignore), gsd in metres per pixel.
    """

    rgb: np.ndarray
    dsm: np.ndarray
    labels: np.ndarray
    gsd: float
    classes: ClassTable = POTSDAM
    name: str = "scene"
    meta: dict = field(default_factory=dict)
    """Free-form provenance (generator, seed, style, source CRS origin...), saved as TOML."""

    def __post_init__(self) -> None:
        rgb, dsm, labels = self.rgb, self.dsm, self.labels
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise SceneError(f"rgb must be an (H, W, 3) array, got shape {np.shape(rgb)}")
        if rgb.dtype != np.uint8:
            raise SceneError(f"rgb must be uint8, got {rgb.dtype}; scale it to 0..255 first")
        if np.shape(dsm) != rgb.shape[:2] or np.shape(labels) != rgb.shape[:2]:
            raise SceneError(
                f"rasters differ in shape: rgb {rgb.shape[:2]}, dsm {np.shape(dsm)}, "
                f"labels {np.shape(labels)}; resample them to one grid (labels by nearest)"
            )
        if min(rgb.shape[:2]) < 2:
            raise SceneError(f"a scene needs at least 2 x 2 pixels, got {rgb.shape[:2]}")
        if not np.issubdtype(dsm.dtype, np.floating):
            raise SceneError(f"dsm must be a float array in metres, got {dsm.dtype}")
        bad = int(np.count_nonzero(~np.isfinite(dsm)))
        if bad:
            raise SceneError(
                f"DSM has {bad} non-finite (NaN/inf) pixels; fill them (e.g. from neighbours) "
                "or mark them as no-data in the importer"
            )
        if labels.dtype != np.uint8:
            raise SceneError(f"labels must be uint8 class ids, got {labels.dtype}")
        present = np.unique(labels)
        unknown = present[(present >= self.classes.num_classes) & (present != IGNORE)]
        if unknown.size:
            raise SceneError(
                f"labels hold ids {unknown.tolist()} that are not in the class table of "
                f"{self.classes.num_classes} classes (and not the ignore id {IGNORE})"
            )
        if not (np.isfinite(self.gsd) and self.gsd > 0):
            raise SceneError(f"gsd must be a positive number of metres per pixel, got {self.gsd}")
        object.__setattr__(self, "dsm", np.ascontiguousarray(dsm, np.float32))

    # --- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in pixels."""
        return self.rgb.shape[:2]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width along x, height along y) in metres."""
        h, w = self.shape
        return w * self.gsd, h * self.gsd

    @property
    def height_range(self) -> tuple[float, float]:
        return float(self.dsm.min()), float(self.dsm.max())

    def contains(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Whether points (metres) lie inside the scene's extent."""
        sx, sy = self.size_m
        return (
            (np.asarray(x) >= 0)
            & (np.asarray(x) <= sx)
            & (np.asarray(y) >= 0)
            & (np.asarray(y) <= sy)
        )

    def to_pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scene metres -> continuous (col, row) pixel coordinates (pixel centres integer)."""
        col = np.asarray(x) / self.gsd - 0.5
        row = self.shape[0] - np.asarray(y) / self.gsd - 0.5
        return col, row

    def to_xy(self, col: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (col, row) pixel coordinates -> scene metres."""
        x = (np.asarray(col) + 0.5) * self.gsd
        y = (self.shape[0] - np.asarray(row) - 0.5) * self.gsd
        return x, y

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Surface height (metres) of the DSM pixel under each point, clamped to the extent."""
        col, row = self.to_pixel(x, y)
        h, w = self.shape
        c = np.clip(np.rint(col).astype(np.int64), 0, w - 1)
        r = np.clip(np.rint(row).astype(np.int64), 0, h - 1)
        return self.dsm[r, c]

    # --- statistics -----------------------------------------------------------------------
    def class_fractions(self) -> dict[str, float]:
        """Share of labelled pixels per class name (ignore excluded)."""
        counts = np.bincount(self.labels.ravel(), minlength=256)
        labelled = counts[: self.classes.num_classes]
        total = max(int(labelled.sum()), 1)
        return {n: float(c) / total for n, c in zip(self.classes.names, labelled, strict=True)}

    def ignore_fraction(self) -> float:
        return float(np.mean(self.labels == IGNORE))

    def content_hash(self) -> str:
        """Hex digest of everything that decides what the scene renders: the rasters, the
        ground sample distance and the class table (not its name or meta)."""
        h = hashlib.sha256()
        for array in (self.rgb, self.dsm, self.labels):
            h.update(str((array.shape, array.dtype.str)).encode())
            h.update(np.ascontiguousarray(array).data)
        h.update(repr((float(self.gsd), self.classes.to_dict())).encode())
        return h.hexdigest()[:16]

    # --- sub-scenes -----------------------------------------------------------------------
    def crop(self, x0: float, y0: float, x1: float, y1: float, name: str | None = None) -> Scene:
        """The sub-scene over [x0, x1] x [y0, y1] metres, in a frame of its own.

        Its corner's offset in this scene's frame is kept in ``meta["offset_m"]``.
        """
        h, w = self.shape
        c0, c1 = round(x0 / self.gsd), round(x1 / self.gsd)
        r0, r1 = h - round(y1 / self.gsd), h - round(y0 / self.gsd)
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, w), min(r1, h)
        if c1 - c0 < 2 or r1 - r0 < 2:
            raise SceneError(
                f"crop [{x0}, {x1}] x [{y0}, {y1}] m lies outside or too thin for the scene of "
                f"{self.size_m[0]:.1f} x {self.size_m[1]:.1f} m"
            )
        offset = self.meta.get("offset_m", [0.0, 0.0])
        meta = dict(
            self.meta, offset_m=[offset[0] + c0 * self.gsd, offset[1] + (h - r1) * self.gsd]
        )
        return Scene(
            rgb=self.rgb[r0:r1, c0:c1].copy(),
            dsm=self.dsm[r0:r1, c0:c1].copy(),
            labels=self.labels[r0:r1, c0:c1].copy(),
            gsd=self.gsd,
            classes=self.classes,
            name=name or f"{self.name}-crop",
            meta=meta,
        )

    def split(self, test_fraction: float = 0.25, side: str = "east") -> tuple[Scene, Scene]:
        """Disjoint (train, test) sub-scenes: the test area is the strip of ``test_fraction``
        of the scene's width (``side`` "east" or "west") or height ("north", "south") along
        that side, the train area the rest."""
        if not 0 < test_fraction < 1:
            raise SceneError(f"test_fraction must lie in (0, 1), got {test_fraction}")
        sx, sy = self.size_m
        train, test = f"{self.name}-train", f"{self.name}-test"
        if side == "east":
            cut = sx * (1 - test_fraction)
            return self.crop(0, 0, cut, sy, name=train), self.crop(cut, 0, sx, sy, name=test)
        if side == "west":
            cut = sx * test_fraction
            return self.crop(cut, 0, sx, sy, name=train), self.crop(0, 0, cut, sy, name=test)
        if side == "north":
            cut = sy * (1 - test_fraction)
            return self.crop(0, 0, sx, cut, name=train), self.crop(0, cut, sx, sy, name=test)
        if side == "south":
            cut = sy * test_fraction
            return self.crop(0, cut, sx, sy, name=train), self.crop(0, 0, sx, cut, name=test)
        raise SceneError(f"side must be east, west, north or south, got {side!r}")

    def hold_out(self, x0: float, y0: float, x1: float, y1: float) -> tuple[Scene, Scene]:
        """Disjoint (train, test) sub-scenes for a test rectangle [x0, x1] x [y0, y1] metres
        inside the scene: the test area is the rectangle, the train area the largest of the
        four strips of the scene beside it (west, east, south or north of it, the first of
        equal ones in that order), which does not overlap it."""
        sx, sy = self.size_m
        if not (0 <= x0 < x1 <= sx and 0 <= y0 < y1 <= sy):
            raise SceneError(
                f"the test rectangle x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m does not lie inside "
                f"the scene {self.name!r} of {sx:g} x {sy:g} m (x 0..{sx:g}, y 0..{sy:g})"
            )
        strips = {
            "west": ((0, 0, x0, sy), x0 * sy),
            "east": ((x1, 0, sx, sy), (sx - x1) * sy),
            "south": ((0, 0, sx, y0), y0 * sx),
            "north": ((0, y1, sx, sy), (sy - y1) * sx),
        }
        side = max(strips, key=lambda k: strips[k][1])
        (a0, b0, a1, b1), _ = strips[side]
        if min(a1 - a0, b1 - b0) < 2 * self.gsd:
            raise SceneError(
                f"the test rectangle x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m leaves no strip of "
                f"the scene {self.name!r} ({sx:g} x {sy:g} m) to fly beside it; make it smaller"
            )
        test = self.crop(x0, y0, x1, y1, name=f"{self.name}-test")
        return self.crop(a0, b0, a1, b1, name=f"{self.name}-train"), test

    # --- files ----------------------------------------------------------------------------
    def save(self, folder: str | os.PathLike, force: bool = False) -> Path:
        """Write the scene as a folder (scene.toml, rgb.png, dsm.npy, labels.png), atomically.

        ``folder`` must be missing, empty, or (with ``force``) an existing scene folder,
        which is then replaced as a whole; any other folder is refused untouched."""
        folder = Path(folder).absolute()
        check_output_folder(folder, marker="scene.toml", kind="scene folder", force=force)
        tmp = new_folder(folder)
        try:
            for name, image in (
                ("rgb.png", cv2.cvtColor(self.rgb, cv2.COLOR_RGB2BGR)),
                ("labels.png", self.labels),
            ):
                ok, png = cv2.imencode(".png", image)
                if not ok:
                    raise SceneError(f"could not encode {name} of scene {self.name!r}")
                write_atomic(tmp / name, png.tobytes())
            write_atomic(tmp / "dsm.npy", lambda f: np.save(f, self.dsm))
            info = {
                "name": self.name,
                "gsd": float(self.gsd),
                "shape": list(self.shape),
                "classes": self.classes.to_dict(),
                "meta": self.meta,
            }
            write_atomic(tmp / "scene.toml", tomli_w.dumps(info))
            replace_folder(tmp, folder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Scene:
        """Read a scene folder written by :meth:`save`."""
        folder = Path(folder)
        toml_path = folder / "scene.toml"
        if not toml_path.is_file():
            raise SceneError(
                f"{folder} is not a scene folder (no scene.toml); build one with "
                "`semial scene build town --out DIR` or an importer"
            )
        for part in ("rgb.png", "labels.png", "dsm.npy"):
            if not (folder / part).is_file():
                raise SceneError(f"scene folder {folder} lacks {part}; rebuild or re-import it")
        try:
            info = tomllib.loads(toml_path.read_text())
            gsd = float(info["gsd"])
            classes = ClassTable.from_dict(info["classes"])
            name, meta = str(info.get("name", folder.name)), dict(info.get("meta", {}))
        except (tomllib.TOMLDecodeError, UnicodeError, LookupError, TypeError, ValueError) as err:
            raise SceneError(
                f"{toml_path} is damaged ({type(err).__name__}: {err}); rebuild or re-import "
                "the scene (a cached recipe scene is rebuilt once its folder is deleted)"
            ) from None
        bgr = cv2.imread(str(folder / "rgb.png"), cv2.IMREAD_COLOR)
        labels = cv2.imread(str(folder / "labels.png"), cv2.IMREAD_UNCHANGED)
        if bgr is None or labels is None:
            raise SceneError(
                f"cannot read rgb.png or labels.png in {folder}; the files are damaged: "
                "rebuild or re-import the scene"
            )
        try:
            dsm = np.load(folder / "dsm.npy", allow_pickle=False)
        except Exception as err:  # a damaged header fails in numpy's parser, any type
            raise SceneError(
                f"{folder / 'dsm.npy'} is damaged ({err}); rebuild or re-import the scene"
            ) from None
        try:
            return cls(
                rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
                dsm=dsm,
                labels=labels,
                gsd=gsd,
                classes=classes,
                name=name,
                meta=meta,
            )
        except SceneError as err:
            raise SceneError(f"scene folder {folder} is damaged: {err}") from None
