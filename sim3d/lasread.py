"""Read one LAS/LAZ file into arrays, importing only numpy and laspy, so that it can run in
a process of its own (:func:`sim3d.importers.pointcloud.read_clouds` decodes LAZ there: a
decompressor abort then ends that process, not the import).

    python -m sim3d.lasread IN.laz OUT.npz

Exit 0: OUT.npz holds ``xyz``, ``codes``, ``rgb`` and ``has_rgb``; exit 2: the file is not
readable, the reason on the last line of stderr.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

__all__ = ["UnreadableCloud", "read_las_file"]


class UnreadableCloud(ValueError):
    """A file that is not valid LAS/LAZ (the message names it)."""


def _import_laspy():
    """The laspy module, or an ImportError that names the extra to install."""
    try:
        import laspy
    except ImportError as err:
        raise ImportError(f"LAS/LAZ clouds need laspy ({err}); pip install 'semial[las]'") from err
    return laspy


def _unreadable() -> tuple[type[BaseException], ...]:
    """The errors laspy and lazrs raise on a file that is not valid LAS/LAZ."""
    laspy = _import_laspy()

    errors: tuple[type[BaseException], ...] = (
        laspy.errors.LaspyException,
        OSError,
        ValueError,
        EOFError,
    )
    try:  # a truncated or corrupt LAZ fails inside the decompressor
        import lazrs

        errors += (lazrs.LazrsError,)
    except ImportError:
        pass
    return errors


def read_las_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """xyz (N, 3) float64 source CRS metres, codes (N,) uint8 ASPRS classes and rgb (N, 3)
    uint8 scaled to 8 bits (None: the points have no colours) of one LAS/LAZ file;
    UnreadableCloud naming it where it cannot be read."""
    laspy = _import_laspy()

    try:
        las = laspy.read(path)
    except _unreadable() as err:
        raise UnreadableCloud(
            f"cannot read {path} as LAS/LAZ ({err}); check the file (LAZ needs lazrs)"
        ) from None
    n = len(las.points)
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    codes = np.asarray(las.classification, np.uint8)
    rgb = None
    if {"red", "green", "blue"} <= set(las.point_format.dimension_names) and n:
        c = np.column_stack([np.asarray(las.red), np.asarray(las.green), np.asarray(las.blue)])
        scale = 255.0 / 65535.0 if int(c.max()) > 255 else 1.0
        rgb = np.clip(c * scale, 0, 255).round().astype(np.uint8)
    return xyz, codes, rgb


def main(argv: list[str]) -> int:
    source, out = Path(argv[0]), Path(argv[1])
    try:
        xyz, codes, rgb = read_las_file(source)
    except UnreadableCloud as err:
        print(err, file=sys.stderr)
        return 2
    has_rgb = rgb is not None
    empty = np.zeros((0, 3), np.uint8)
    np.savez(out, xyz=xyz, codes=codes, rgb=rgb if has_rgb else empty, has_rgb=has_rgb)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
