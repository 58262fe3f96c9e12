"""Benchmark of semial.mapping: fusion, visibility, pseudo-label rendering, memory.

Each figure is printed beside a plain numpy baseline measured in the same run:
fusion vs. ``np.add.at`` into a dense (K, X, Y, Z) grid; visibility and rendering vs. a
numpy z-buffer splat of the map's column tops; memory vs. the size of a dense grid.
Targets (2-core machine): fusion <= 15 ms per 400x400 frame, visibility >= 250
candidates/s at 100x100 rays, rendering <= 30 ms per 400x400 image.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_mapping.py [--quick]``
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402

from semial.mapping import VoxelMapConfig, backproject  # noqa: E402
from sim3d.camera import Intrinsics, camera_pose  # noqa: E402
from sim3d.render import Renderer  # noqa: E402
from sim3d.scene import Scene  # noqa: E402

K = 6
ALT = 30.0


def town(size_m: float, gsd: float, seed: int, relief: float) -> Scene:
    """A seeded stand-in town: rolling terrain, box buildings, tree blocks, cars, fields."""
    rng = np.random.default_rng(seed)
    n = round(size_m / gsd)
    y, x = np.mgrid[0:n, 0:n] * gsd
    ground = relief * 0.5 * (1 + np.sin(x / size_m * 2.1 + 0.3) * np.cos(y / size_m * 1.7))
    dsm = ground.astype(np.float32)
    labels = np.zeros((n, n), np.uint8)
    area = size_m**2
    for _ in range(int(area / 900)):  # fields of low vegetation
        r, c = rng.integers(0, n, 2)
        h, w = rng.integers(int(8 / gsd), int(30 / gsd), 2)
        labels[r : r + h, c : c + w] = 2
    for kind, count, size, height in (
        (1, area / 400, (6, 25), (4, 20)),  # buildings
        (3, area / 900, (3, 10), (3, 12)),  # tree blocks
        (4, area / 300, (1.8, 4.5), (1.4, 1.6)),  # cars
    ):
        for _ in range(int(count)):
            r, c = rng.integers(0, n, 2)
            h, w = (rng.uniform(*size, 2) / gsd).astype(int) + 1
            top = dsm[r : r + h, c : c + w].max() + rng.uniform(*height)
            dsm[r : r + h, c : c + w] = top
            labels[r : r + h, c : c + w] = kind
    rgb = np.zeros((n, n, 3), np.uint8)
    return Scene(rgb=rgb, dsm=dsm, labels=labels, gsd=gsd, name=f"bench-{size_m:.0f}")


def lawnmower(size_m: float, spacing: float) -> np.ndarray:
    """Nadir poses (N, 4, 4) on a boustrophedon grid (heights set by the caller)."""
    ticks = np.arange(spacing / 2, size_m, spacing)
    poses = []
    for i, x in enumerate(ticks):
        for y in ticks if i % 2 == 0 else ticks[::-1]:
            poses.append(camera_pose(x, y, ALT))
    return np.stack(poses)


def fake_predictions(labels: np.ndarray, rng: np.random.Generator):
    """Soft probabilities (H, W, K) float32 around the true labels and an uncertainty."""
    probs = np.full((*labels.shape, K), 0.3 / K, np.float32)
    valid = labels < K
    probs[valid, labels[valid]] += 0.7
    probs[~valid] = 1.0 / K
    unc = rng.random(labels.shape, dtype=np.float32)
    return probs, unc


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def median_cpu_ms(fn, repeats: int) -> float:
    """Median process CPU time (less sensitive to other processes on a busy machine)."""
    times = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return float(np.median(times) * 1e3)


class DenseBaseline:
    """The reference-style dense grid: log-probs (K, X, Y, Z), counts and uncertainty sums
    (X, Y, Z) float32, updated with np.add.at (no normalisation)."""

    def __init__(self, lo, hi, res):
        self.lo, self.res = np.asarray(lo, float), np.asarray(res, float)
        self.shape = tuple(np.ceil((np.asarray(hi) - self.lo) / self.res).astype(int))
        # np.full touches every page now, so page faults do not land in the timed fusion.
        self.logp = np.full((K, *self.shape), 0, np.float32)
        self.count = np.full(self.shape, 0, np.float32)
        self.unc = np.full(self.shape, 0, np.float32)

    def fuse(self, depth, pose, cam, probs, unc):
        points, pix = backproject(depth, pose, cam)
        q = np.floor((points - self.lo) / self.res).astype(np.int64)
        ok = np.all((q >= 0) & (q < self.shape), axis=1)
        q, pix = q[ok], pix[ok]
        lin = np.ravel_multi_index(q.T, self.shape)
        ll = np.log(np.clip(probs.reshape(-1, K)[pix], 0.05, 0.95))
        vol = int(np.prod(self.shape))
        flat = self.logp.reshape(-1)
        for k in range(K):
            np.add.at(flat, lin + k * vol, ll[:, k])
        np.add.at(self.count.reshape(-1), lin, np.float32(1))
        np.add.at(self.unc.reshape(-1), lin, unc.reshape(-1)[pix])


def splat_topdown(centres, labels, pose, cam):
    """Numpy baseline for visibility/rendering: project column-top voxel centres (n, 3)
    into the camera and keep the nearest per pixel -> labels (H, W) uint8 (255 empty)."""
    rot, t = pose[:3, :3], pose[:3, 3]
    pc = (centres - t) @ rot
    z = pc[:, 2]
    front = z > 0.1
    u = np.floor(pc[front, 0] / z[front] * cam.fx + cam.cx).astype(np.int64)
    v = np.floor(pc[front, 1] / z[front] * cam.fy + cam.cy).astype(np.int64)
    inside = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    pix = v[inside] * cam.width + u[inside]
    order = np.lexsort((z[front][inside], pix))
    first = np.r_[True, pix[order][1:] != pix[order][:-1]]
    out = np.full(cam.width * cam.height, 255, np.uint8)
    out[pix[order][first]] = labels[front][inside][order][first]
    return out.reshape(cam.height, cam.width)


def bench_300(quick: bool) -> None:
    size = 150.0 if quick else 300.0
    print(f"== {size:.0f} m x {size:.0f} m town, 0.3 m voxels, 400x400 px frames at {ALT} m ==")
    scene = town(size, 0.3, seed=1, relief=10.0)
    renderer = Renderer(scene)
    cam = Intrinsics.from_fov(400, 400, 90.0)
    rng = np.random.default_rng(0)
    poses = lawnmower(size, 50.0)
    for p in poses:
        p[2, 3] = ALT + float(scene.height_at(p[0, 3], p[1, 3]))
    zmax = float(scene.dsm.max()) + 1
    vmap = VoxelMapConfig().build([0, 0, -1], [size, size, zmax], K)
    centre = size / 2
    base = DenseBaseline([centre - 60, centre - 60, -1], [centre + 60, centre + 60, zmax], 0.3)
    fuse_ms, base_ms, frames, held_out, new_frac = [], [], [], [], []
    for i in range(0, len(poses), 6):
        for f in renderer.render_many(poses[i : i + 6], cam):
            probs, unc = fake_predictions(f.labels, rng)
            x, y = f.pose[:2, 3]
            near = abs(x - centre) < 30 and abs(y - centre) < 30  # footprint inside the crop
            if len(held_out) < 5 and len(frames) % 7 == 3 and not near:
                held_out.append((f.depth, f.pose, probs, unc))  # fused later, incrementally
                continue
            t = time.perf_counter()
            stats = vmap.fuse(f.depth, f.pose, cam, probs, unc)
            fuse_ms.append((time.perf_counter() - t) * 1e3)
            new_frac.append(stats.new_voxels / stats.voxels)
            frames.append((f.depth, f.pose, probs, unc, f.labels))
            if near and len(base_ms) < 8:
                t = time.perf_counter()
                base.fuse(f.depth, f.pose, cam, probs, unc)
                base_ms.append((time.perf_counter() - t) * 1e3)
                in_crop = len(frames) - 1
    print(f"frames fused: {len(frames)}, voxels: {vmap.num_voxels:,}")
    print(
        f"fusion of new ground, median ms/frame:  {np.median(fuse_ms):7.1f}   "
        f"(numpy np.add.at dense grid: {np.median(base_ms):7.1f}); first pass, median "
        f"{np.median(new_frac) * 100:.0f} % of a frame's voxels new"
    )
    # Re-fuse a frame (inside the baseline's crop) many times for a steadier median.
    d, p, pr, u, _ = frames[in_crop]
    ours = median_ms(lambda: vmap.fuse(d, p, cam, pr, u), 15)
    cpu = median_cpu_ms(lambda: vmap.fuse(d, p, cam, pr, u), 15)
    base_fuse = base.fuse
    theirs = median_ms(lambda: base_fuse(d, p, cam, pr, u), 5)
    print(
        f"fusion of an observed frame, median ms: {ours:7.1f}   (baseline: {theirs:7.1f}); "
        f"CPU time {cpu:.1f} ms; target <= 15"
    )
    del base
    gc.collect()

    # Surface: full build, and the update after one fuse (changed tiles rebuilt).
    surface = vmap.surface
    small = cam.scaled(0.25)
    t = time.perf_counter()
    surface.update(build=True)
    full = time.perf_counter() - t
    print(
        f"surface full build ({size:.0f} m map): {full * 1e3:7.0f} ms, "
        f"{surface.num_triangles:,} triangles (a 2-triangles-per-column grid: "
        f"{2 * vmap.shape[0] * vmap.shape[1]:,})"
    )
    inc, tiles = [], []
    for d, p, pr, u in held_out:
        vmap.fuse(d, p, cam, pr, u)
        t = time.perf_counter()
        tiles.append(surface.update(build=True))
        vmap.visible(p[None], small)
        inc.append((time.perf_counter() - t) * 1e3)
    steady = median_ms(lambda: vmap.visible(poses[:1], small), 5)
    print(
        f"surface update after fusing a new frame: median {np.median(inc):6.0f} ms incl. one "
        f"visibility query ({steady:.1f} ms alone); {np.median(tiles):.0f} of "
        f"{surface.caster.nb} tiles re-meshed"
    )

    # Visibility of candidates.
    cand = []
    for _ in range(64):
        x, y = rng.uniform(20, size - 20, 2)
        zc = ALT + float(scene.height_at(x, y))
        cand.append(camera_pose(x, y, zc, rng.uniform(0, 360), rng.uniform(0, 30)))
    cand = np.stack(cand)
    ms = median_ms(lambda: vmap.visible(cand, small), 5)
    top = vmap.top_ids()
    known = top >= 0
    ids = top[known]
    centres = vmap.voxel_centres(ids)
    labels = np.argmax(vmap.probs_of(ids), 1).astype(np.uint8)
    near = [np.linalg.norm(centres[:, :2] - c[:2, 3], axis=1) < 60 for c in cand[:8]]
    bms = median_ms(
        lambda: [
            splat_topdown(centres[m], labels[m], c, small)
            for m, c in zip(near, cand[:8], strict=True)
        ],
        3,
    )
    print(
        f"visibility, candidates/s at 100x100:    {64 / ms * 1e3:7.0f}   "
        f"(numpy z-buffer splat, 60 m crop: {8 / bms * 1e3:7.0f}; target >= 250)"
    )

    # Pseudo labels at stored poses.
    agree = []
    ms_list = []
    caster = vmap.surface.caster
    rays0, casts0 = caster.rays_cast, caster.scene_casts
    for _, p, _, _, lab in frames[::4][:10]:
        t = time.perf_counter()
        out = vmap.render(p, cam)
        ms_list.append((time.perf_counter() - t) * 1e3)
        ok = out.observed & (lab < K)
        agree.append(np.mean(out.labels[ok] == lab[ok]))
    p = frames[0][1]
    m = np.linalg.norm(centres[:, :2] - p[:2, 3], axis=1) < 60
    bms = median_ms(lambda: splat_topdown(centres[m], labels[m], p, cam), 5)
    print(
        f"render 400x400 pseudo labels, ms:       {np.median(ms_list):7.1f}   "
        f"(numpy z-buffer splat, 60 m crop: {bms:7.1f}; target <= 30)"
    )
    print(f"  pseudo labels agreeing with ground truth: {np.mean(agree) * 100:.1f} %")
    print(
        "  scene casts per ray in those renders: "
        f"{(caster.scene_casts - casts0) / (caster.rays_cast - rays0):.2f} "
        "(1: each ray cast once, against the scene it hits)"
    )


def bench_900(quick: bool) -> None:
    size = 300.0 if quick else 900.0
    print(f"== memory: {size:.0f} m x {size:.0f} m world, 40 m relief, lawnmower at {ALT} m ==")
    proc = psutil.Process()
    scene = town(size, 0.6, seed=2, relief=40.0)
    renderer = Renderer(scene)
    cam = Intrinsics.from_fov(400, 400, 90.0)
    rng = np.random.default_rng(0)
    poses = lawnmower(size, 42.0)  # 30 m over 40 m relief: footprints shrink on high ground
    for p in poses:
        p[2, 3] = ALT + float(scene.height_at(p[0, 3], p[1, 3]))
    zmax = float(scene.dsm.max()) + 1
    gc.collect()
    rss0 = proc.memory_info().rss
    vmap = VoxelMapConfig().build([0, 0, -1], [size, size, zmax], K)
    t0 = time.perf_counter()
    for i in range(0, len(poses), 8):
        for f in renderer.render_many(poses[i : i + 8], cam):
            probs, unc = fake_predictions(f.labels, rng)
            vmap.fuse(f.depth, f.pose, cam, probs, unc)
        del f, probs, unc
    gc.collect()
    rss1 = proc.memory_info().rss
    nx, ny, nz = vmap.shape
    dense = nx * ny * nz * (K + 3) * 4
    print(
        f"{len(poses)} frames in {time.perf_counter() - t0:.0f} s; voxels {vmap.num_voxels:,}; "
        f"columns observed {vmap.known_columns().mean() * 100:.1f} %"
    )
    print(
        f"map arrays: {vmap.nbytes / 2**20:7.0f} MiB; process RSS growth: "
        f"{(rss1 - rss0) / 2**20:7.0f} MiB   (dense numpy grid {nx}x{ny}x{nz}, K+3 float32 "
        f"layers: {dense / 2**30:.1f} GiB; target <= 2 GiB)"
    )
    t = time.perf_counter()
    vmap.surface.update(build=True)
    vmap.visible(poses[:1], cam.scaled(0.25))
    rss2 = proc.memory_info().rss
    print(
        f"surface build: {time.perf_counter() - t:.1f} s, {vmap.surface.num_triangles:,} "
        f"triangles; RSS with surface: {(rss2 - rss0) / 2**20:.0f} MiB over the start"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller worlds (smoke run)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    bench_300(args.quick)
    bench_900(args.quick)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
