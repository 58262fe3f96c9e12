"""Rendering benchmark: a full 400x400 RGB-D + label frame vs the raw ray cast, vs the
reference simulator's method (an axis-aligned crop of the orthomosaic, resized).

The scene is a procedural town whose DSM mesh has about 2M triangles. Prints one line per
figure and the ratios, all measured in this run.

    python benchmarks/bench_render.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from sim3d.camera import Intrinsics, camera_pose, footprint_size  # noqa: E402
from sim3d.render import Renderer  # noqa: E402
from sim3d.town import TownConfig  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up (builds the BVH on the first cast)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def crop_and_resize(scene, x, y, altitude, intrinsics):
    """The reference simulator's view: the footprint at ground level cut out of the
    orthomosaic and label raster and resized to the image size (labels by nearest)."""
    w_m, h_m = footprint_size(intrinsics, altitude)
    c0, r0 = scene.to_pixel(x - w_m / 2, y + h_m / 2)
    c1, r1 = scene.to_pixel(x + w_m / 2, y - h_m / 2)
    c0, r0, c1, r1 = (int(round(v + 0.5)) for v in (c0, r0, c1, r1))
    size = (intrinsics.width, intrinsics.height)
    rgb = cv2.resize(scene.rgb[r0:r1, c0:c1], size, interpolation=cv2.INTER_AREA)
    labels = cv2.resize(scene.labels[r0:r1, c0:c1], size, interpolation=cv2.INTER_NEAREST)
    return rgb, labels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    cv2.setNumThreads(1)

    scene = TownConfig(size_m=300, gsd=0.3, seed=0, style="target").build()
    renderer = Renderer(scene)
    intrinsics = Intrinsics.from_fov(400, 400, 90)
    rng = np.random.default_rng(0)
    altitude = 30.0
    xs = rng.uniform(40, 260, (args.repeats + 1, 2))
    poses = [camera_pose(x, y, altitude) for x, y in xs]
    it = iter(range(10**9))

    print(f"scene: {scene.size_m[0]:.0f} m town, {renderer.num_triangles / 1e6:.2f} M triangles")
    cast = median_ms(
        lambda: renderer.cast(poses[next(it) % len(poses)][None], intrinsics), args.repeats
    )
    full = median_ms(
        lambda: renderer.render(poses[next(it) % len(poses)], intrinsics), args.repeats
    )
    crop = median_ms(
        lambda: crop_and_resize(scene, *xs[next(it) % len(xs)], altitude, intrinsics), args.repeats
    )

    # How often the crop's labels disagree with the rendered truth (relief displacement,
    # occlusions, the footprint taken at ground level rather than at the surface).
    disagree = []
    for (x, y), pose in zip(xs, poses, strict=True):
        frame = renderer.render(pose, intrinsics)
        _, labels = crop_and_resize(scene, x, y, altitude, intrinsics)
        keep = frame.valid & (frame.labels != 255) & (labels != 255)
        disagree.append(np.mean(labels[keep] != frame.labels[keep]))

    print(f"raw ray cast 400x400           median {cast:7.2f} ms")
    print(f"full RGB-D + label frame       median {full:7.2f} ms")
    print(f"reference crop + resize        median {crop:7.2f} ms")
    print(f"ratio full frame / raw cast    {full / cast:7.2f}x   (target <= 1.6x)")
    print(f"ratio full frame / crop        {full / crop:7.2f}x")
    print(f"crop labels disagreeing with rendered truth: {100 * np.mean(disagree):.1f} % of pixels")


if __name__ == "__main__":
    main()
