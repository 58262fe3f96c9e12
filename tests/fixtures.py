"""Small hand-made scenes shared by tests (import as ``tests.fixtures``)."""

import base64
import re
import warnings
from pathlib import Path

import numpy as np
import umsgpack

from sim3d.classes import IGNORE
from sim3d.scene import Scene


def make_scene(h=20, w=30, gsd=0.5) -> Scene:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = np.arange(w, dtype=np.uint8)[None]
    dsm = np.zeros((h, w), np.float32)
    dsm[5:10, 5:10] = 12.0
    labels = np.zeros((h, w), np.uint8)
    labels[5:10, 5:10] = 1
    labels[0, 0] = IGNORE
    return Scene(rgb, dsm, labels, gsd, name="tiny")


def decode_commands(html: str) -> dict[str, dict]:
    """The meshcat commands inlined in an exported page, by (command type, path)."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
    return {(c["type"], c["path"]): c for c in cmds}


def collect_frames(scene: Scene, resolution_m: float, visits, k: int, intrinsics, folder):
    """Fly ``visits`` ((x, y) in metres, "waypoint" or "stream") over ``scene`` at 14 m,
    fuse each frame into a ``resolution_m`` map of ``k`` classes with the ground truth as
    the prediction (uncertainty 0.1), and store it in a FrameStore under ``folder``.
    Returns (store, map, frame keys in visit order)."""
    from semial.mapping import VoxelMapConfig
    from semial.metrics import IGNORE_INDEX
    from semial.storage.frames import FrameStore
    from sim3d.camera import camera_pose
    from sim3d.render import Renderer

    renderer = Renderer(scene)
    vmap = VoxelMapConfig(resolution_xy=resolution_m, resolution_z=resolution_m).build(
        np.array([0.0, 0.0, -2.0]), np.array([40.0, 40.0, 40.0]), k
    )
    store = FrameStore(folder)
    keys = []
    for (x, y), kind in visits:
        f = renderer.render(camera_pose(x, y, 14.0), intrinsics)
        probs = np.full((*f.labels.shape, k), 1.0 / k, np.float32)
        valid = f.labels != IGNORE_INDEX
        probs[valid] = 0.0
        probs[valid, f.labels[valid]] = 1.0
        vmap.fuse(f.depth, f.pose, intrinsics, probs, np.full(f.labels.shape, 0.1, np.float32))
        pred = np.where(f.valid, f.labels, IGNORE_INDEX).astype(np.uint8)
        keys.append(store.add(0, kind, f.rgb, f.depth, f.labels, pred, f.pose))
    return store, vmap, keys


def halves(n, seed, source=None, size=16):
    """n training samples split at a random column: red left (class 0), green right
    (class 1), with noise; ``source``: their label source (default human)."""
    from semial.training.dataset import SOURCE_HUMAN, Sample

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        cut = int(rng.integers(4, size - 4))
        labels = np.zeros((size, size), np.uint8)
        labels[:, cut:] = 1
        rgb = np.where(labels[..., None] == 0, [200, 40, 40], [40, 200, 40])
        rgb = (rgb + rng.integers(-30, 30, (size, size, 3))).clip(0, 255).astype(np.uint8)
        out.append(Sample.from_labels(rgb, labels, SOURCE_HUMAN if source is None else source))
    return out


X0, Y0 = 1000.0, 2005.0
"""North-west corner of :func:`write_tif`'s rasters, CRS metres."""


def write_tif(path, data, *, crs="EPSG:32632", transform=None, gsd=0.25, **profile) -> Path:
    """Write ``data`` (H, W) or (H, W, C) as a GeoTIFF with rasterio, its north-west corner
    at (X0, Y0) with ``gsd`` m pixels unless ``transform``; ``crs=None`` and
    ``transform=False`` leave the georeference out; ``profile`` takes rasterio's creation
    options (``compress="lzw"``, ``nodata=-9999.0``, ``photometric="ycbcr"``...)."""
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning
    from rasterio.transform import Affine

    data = np.asarray(data)
    bands = data[None] if data.ndim == 2 else np.moveaxis(data, -1, 0)
    if transform is None:
        transform = Affine(gsd, 0.0, X0, 0.0, -gsd, Y0)
    kw = {} if transform is False else {"transform": transform}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(
            path,
            "w",
            driver="GTiff",
            width=bands.shape[2],
            height=bands.shape[1],
            count=bands.shape[0],
            dtype=bands.dtype,
            crs=crs,
            **kw,
            **profile,
        ) as dst:
            dst.write(bands)
    return Path(path)
