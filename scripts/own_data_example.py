"""Write a small own-data example: the files a survey of your own gives, made from a
procedural town so that it runs from the repository alone.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/own_data_example.py own-data

writes into ``OUT`` (a new or empty folder):

* ``ortho.tif``: the orthophoto, 300 x 300 px at 0.4 m (120 x 120 m), RGB, JPEG-compressed
  (YCbCr, tiled, as OpenDroneMap writes it), EPSG:32632 (WGS 84 / UTM 32N), its north-west
  corner at (500000, 5200120);
* ``dsm.tif``: the surface heights in metres at half the resolution (150 x 150 px at
  0.8 m, float32, DEFLATE) over the same area, no-data -9999 in a 4 x 4 m hole (the import
  resamples it onto the orthophoto's grid and fills the hole);
* ``labels.tif``: the label raster on the orthophoto's grid (uint8, LZW) in the classes of
  ``classes.toml``;
* ``classes.toml``: four own classes with label ids 10, 20, 30, 40 and 0 for unlabelled
  pixels: ground (the town's impervious), building, vegetation (low vegetation and trees),
  other (cars and clutter);
* ``source.toml``: a scene recipe of a source-style town labelled in the same classes, to
  pre-train a model of those classes on (``--set pretrain.scene=OUT/source.toml``).

The commands that import it and run a campaign on it are in docs/how-to/own-data.md.
Everything is written with rasterio, the library the importer reads with.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

OWN_CLASSES = """\
# Own classes of the example: label ids as labels.tif holds them, 0 = unlabelled.
ignore = 0

[[classes]]
name = "ground"
id = 10
colour = [170, 170, 170]
town = ["impervious"]

[[classes]]
name = "building"
id = 20
colour = [220, 60, 40]
town = ["building"]

[[classes]]
name = "vegetation"
id = 30
colour = [40, 170, 60]
town = ["low_vegetation", "tree"]

[[classes]]
name = "other"
id = 40
colour = [250, 210, 0]
town = ["car", "clutter"]
"""

SOURCE_RECIPE = """\
# A source-style town labelled in the example's classes: pre-training data for them.
description = "120 m source-style town at 0.4 m/px in the own-data example's classes"
classes = "classes.toml"

[town]
size_m = 120
gsd = 0.4
seed = 4
style = "source"
"""

CRS = "EPSG:32632"
X0, Y_TOP = 500_000.0, 5_200_120.0
"""North-west corner of the rasters, metres in ``CRS``."""


def write_example(out: Path, seed: int = 11) -> dict[str, Path]:
    """Write the example's files into ``out`` (created; it must be new or empty) from a
    target-style town of ``seed``; returns the paths by name."""
    import rasterio
    from rasterio.transform import Affine

    from sim3d.classes import class_file_from_dict
    from sim3d.town import TownConfig

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"{out} is not empty; give a new folder")
    out.mkdir(parents=True, exist_ok=True)
    import tomllib

    classes = class_file_from_dict(tomllib.loads(OWN_CLASSES), "classes.toml")
    town = TownConfig(size_m=120, gsd=0.4, seed=seed, style="target").build()
    gsd = town.gsd
    ids = np.asarray(classes.ids, np.uint8)
    own = classes.from_town(town.labels)
    labels = np.where(own == 255, classes.ignore, ids[np.minimum(own, len(ids) - 1)])
    labels = labels.astype(np.uint8)
    h, w = town.dsm.shape
    # The DSM at half the resolution: block means of 2 x 2 cells, absolute heights.
    dsm = town.dsm[: h // 2 * 2, : w // 2 * 2].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
    dsm = (dsm + 212.0).astype(np.float32)
    dsm[40:45, 60:65] = -9999.0

    def write(name: str, data: np.ndarray, cell: float, **profile) -> Path:
        bands = data[None] if data.ndim == 2 else np.moveaxis(data, -1, 0)
        path = out / name
        with rasterio.open(
            path,
            "w",
            driver="GTiff",
            width=bands.shape[2],
            height=bands.shape[1],
            count=bands.shape[0],
            dtype=bands.dtype,
            crs=CRS,
            transform=Affine(cell, 0.0, X0, 0.0, -cell, Y_TOP),
            **profile,
        ) as dst:
            dst.write(bands)
        return path

    paths = {
        "ortho": write(
            "ortho.tif", town.rgb, gsd, compress="jpeg", photometric="ycbcr", tiled=True
        ),
        "dsm": write("dsm.tif", dsm, 2 * gsd, compress="deflate", nodata=-9999.0),
        "labels": write("labels.tif", labels, gsd, compress="lzw"),
    }
    for name, text in (("classes", OWN_CLASSES), ("source", SOURCE_RECIPE)):
        paths[name] = out / f"{name}.toml"
        paths[name].write_text(text)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder to write (new or empty)")
    parser.add_argument("--seed", type=int, default=11, help="seed of the town")
    args = parser.parse_args()
    for name, path in write_example(args.out, args.seed).items():
        print(f"{name:8s} {path}")


if __name__ == "__main__":
    main()
