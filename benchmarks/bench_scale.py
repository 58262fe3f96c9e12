"""Scale benchmark: a mission step on a 300 m town and on a 900 m world, side by side.

Both worlds are procedural towns (``TownConfig(size_m, gsd=0.3, seed=0, style="target")``)
mapped at 0.3 m by the coverage planner's lawnmower at 30 m, each frame fused with one-hot
ground-truth probabilities and a made-up uncertainty. Each world runs in its own process
(so that memory figures are its own). Measured per world, after the same number of mapped
frames (the 300 m town's whole pass) and after the world's whole pass:

* fusion of a frame of new ground; the surface update that follows it (the map's changed
  tiles re-meshed and rebuilt: ``Surface.update(build=True)`` plus the extra time of the
  first render after it); the render of pseudo labels at the frame's pose (400 x 400);
  visibility of 64 seeded candidates over the whole map (100 x 100 rays each); renders at
  8 stored poses and how often their rays were cast against a scene ("casts per ray": 1
  where each ray goes to the scene it hits first; a ray whose first scene it misses is
  cast again against the next);
* one replan (``next_leg``) of each map-based planner from the vehicle's position: the
  first of a fresh planner and the median of the next two (a mission's steady state);
* memory: the process's resident memory grown since the start (scene rasters, renderer,
  map, surface, planning context), the map's arrays, triangles and scenes held;
* checks: the tiled surface's hits on the benchmark's poses against one scene of all its
  tiles (the single-scene answer), and the world renderer's depths against one scene of
  the whole terrain mesh (also timed: the cost before the split).

Then it prints each figure for both worlds, the ratio 900 m / 300 m and whether each
target holds. Targets: surface update <= 30 ms median on both, ratio <= 1.5; render <= 30
ms and visibility >= 250 candidates/s on both; frontier replan on the fully mapped 900 m
world within 1.5 x the 300 m town's; memory of the 900 m world <= 3 GiB.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_scale.py [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import multiprocessing as mp  # noqa: E402
import queue as queue_module  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import psutil  # noqa: E402

from semial.mapping import VoxelMapConfig  # noqa: E402
from semial.planning import PLANNERS, CoverageConfig, PlanningContext  # noqa: E402
from semial.planning.coverage import coverage_waypoints  # noqa: E402
from sim3d.camera import Intrinsics, camera_pose  # noqa: E402
from sim3d.mesh import terrain_mesh  # noqa: E402
from sim3d.raycast import quad_triangles  # noqa: E402
from sim3d.render import Renderer, pinhole_rays  # noqa: E402
from sim3d.town import TownConfig  # noqa: E402

K = 6
STEPS = 8  # frames measured per state
CLASS_UNCERTAINTY = np.array([0.15, 0.1, 0.3, 0.35, 0.8, 0.7], np.float32)
MAP_PLANNERS = sorted(name for name, cfg in PLANNERS.items() if cfg.uses_map)


def predictions(frame, rng):
    """One-hot ground-truth probabilities (H, W, K) and a class-wise noisy uncertainty."""
    labels = np.minimum(np.where(frame.valid, frame.labels, 0), K - 1)
    probs = np.eye(K, dtype=np.float32)[labels]
    unc = CLASS_UNCERTAINTY[labels] + rng.uniform(0, 0.1, labels.shape).astype(np.float32)
    return probs, unc


def ms(fn, repeats: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


class _OneScene:
    """Stands in for a surface's block caster: one Open3D scene of everything."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.rays_cast = self.scene_casts = 0  # each ray cast once, as BlockCaster counts

    def cast(self, rays: np.ndarray, frame: tuple[int, int] | None = None) -> np.ndarray:
        self.rays_cast += len(rays)
        self.scene_casts += len(rays)
        return self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()


def one_scene(vertices, triangles):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
    return scene


class World:
    """One world: scene, renderer, map, planning context, its lawnmower pass."""

    def __init__(self, size: float) -> None:
        self.proc = psutil.Process()
        gc.collect()
        self.rss0 = self.proc.memory_info().rss
        t = time.perf_counter()
        self.scene = TownConfig(size_m=size, gsd=0.3, seed=0, style="target").build()
        self.town_s = time.perf_counter() - t
        self.renderer = Renderer(self.scene)
        self.camera = Intrinsics.from_fov(400, 400, 90.0)
        dsm = self.scene.dsm
        lo = np.array([0.0, 0.0, float(dsm.min()) - 2.0])
        hi = np.array([*self.scene.size_m, float(dsm.max()) + 5.0])
        self.map = VoxelMapConfig(initial_capacity=1 << 20).build(lo, hi, K)
        self.ctx = PlanningContext.from_scene(self.scene, map=self.map)
        self.waypoints = coverage_waypoints(CoverageConfig(), self.ctx)
        self.rng = np.random.default_rng(0)
        self.fused = 0
        self.first_frame_ms = None

    def fly(self, upto: int) -> None:
        """Fuse lawnmower frames until ``upto`` frames are mapped (not timed)."""
        while self.fused < upto:
            self.step()

    def step(self) -> dict[str, float]:
        """Fuse the next frame and time fusion, the surface update and a render there."""
        pose = camera_pose(*self.waypoints[self.fused])
        t = time.perf_counter()
        frame = self.renderer.render(pose, self.camera)
        if self.first_frame_ms is None:
            self.first_frame_ms = 1e3 * (time.perf_counter() - t)
        probs, unc = predictions(frame, self.rng)
        vmap, surface = self.map, self.map.surface
        fuse = ms(lambda: vmap.fuse(frame.depth, frame.pose, self.camera, probs, unc))
        update = ms(lambda: surface.update(build=True))
        first = ms(lambda: vmap.render(pose, self.camera))
        again = ms(lambda: vmap.render(pose, self.camera), 3)
        self.fused += 1
        return {
            "fuse": fuse,
            "update": update + max(first - again, 0.0),
            "render new frame": again,
        }

    def queries(self) -> dict[str, float]:
        """Visibility of 64 candidates and renders at 8 stored poses (pseudo labels)."""
        small = self.camera.scaled(0.25)
        self.map.visible(self.candidates, small)
        out = {"visibility": 64e3 / ms(lambda: self.map.visible(self.candidates, small), 3)}
        for pose in self.stored:  # the first render builds what it reaches
            self.map.render(pose, self.camera)
        caster = self.map.surface.caster
        rays0, casts0 = caster.rays_cast, caster.scene_casts
        out["render"] = float(
            np.median([ms(lambda p=p: self.map.render(p, self.camera), 3) for p in self.stored])
        )
        out["casts per ray"] = (caster.scene_casts - casts0) / (caster.rays_cast - rays0)
        return out

    def measure(self, prefix: str) -> dict[str, float]:
        """Steps over the next STEPS frames, queries, one replan of each planner, and the
        same queries with one scene of all tiles (the answers before the split)."""
        steps = [self.step() for _ in range(STEPS)]
        out = {f"{prefix}{k}": float(np.median([s[k] for s in steps])) for k in steps[0]}
        out[f"{prefix}update max"] = float(max(s["update"] for s in steps))
        rng = np.random.default_rng(1)
        w, h = self.scene.size_m
        self.candidates = np.stack(
            [
                camera_pose(
                    *rng.uniform(20, [w - 20, h - 20]),
                    31.0,
                    rng.uniform(0, 360),
                    rng.uniform(0, 30),
                )
                for _ in range(64)
            ]
        )
        done = self.fused - STEPS  # stored images, taken before the measured steps
        self.stored = [camera_pose(*p) for p in self.waypoints[: done : max(done // 8, 1)][:8]]
        out.update({f"{prefix}{k}": v for k, v in self.queries().items()})
        position = np.array(self.waypoints[self.fused - 1], np.float64)
        for name in MAP_PLANNERS:
            planner = PLANNERS.get(name)().build(self.ctx)
            times = [
                ms(
                    lambda p=planner, k=k: p.next_leg(
                        self.ctx, position, 600.0, np.random.default_rng(k)
                    )
                )
                for k in range(3)
            ]
            out[f"{prefix}replan {name} first"] = times[0]
            out[f"{prefix}replan {name}"] = float(np.median(times[1:]))
        if prefix == "whole pass: ":  # before the one-scene figures (which add memory)
            out.update(self.memory())
        out.update({f"{prefix}{k}": v for k, v in self.one_scene().items()})
        return out

    def one_scene(self) -> dict[str, float]:
        """The surface as one scene of all its tiles, as before the split: its build time
        (what every step paid), the same queries, and the tiled answers checked against it
        (hits on the candidates' and stored poses' rays, and the voxel ids of those)."""
        surface = self.map.surface
        n = surface.tiles_shape[0] * surface.tiles_shape[1]
        vertices = np.concatenate([surface.mesh_tile(b)[0] for b in range(n)])
        t = time.perf_counter()
        ref = one_scene(vertices, quad_triangles(len(vertices) // 4))
        ref.cast_rays(o3d.core.Tensor(np.zeros((1, 6), np.float32)))
        out = {"one scene build": 1e3 * (time.perf_counter() - t)}
        del vertices
        rays = np.concatenate(
            [
                pinhole_rays(self.candidates, self.camera.scaled(0.25)).reshape(-1, 6),
                pinhole_rays(np.stack(self.stored), self.camera).reshape(-1, 6),
            ]
        )
        want = ref.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        got = surface.caster.cast(rays)
        same = (got == want) | (np.isinf(got) & np.isinf(want))
        out["hits differing from one scene"] = float(np.sum(~same))
        out["voxel ids differing"] = float(
            np.sum(surface._hits_to_ids(rays, want) != surface._hits_to_ids(rays, got))
        )
        tiled, surface.caster = surface.caster, _OneScene(ref)
        try:
            out.update({f"one scene {k}": v for k, v in self.queries().items()})
        finally:
            surface.caster = tiled
        return out

    def world_check(self) -> dict[str, float]:
        """The world renderer against one scene of the whole terrain mesh, as before."""
        mesh = terrain_mesh(self.scene)
        t = time.perf_counter()
        ref = one_scene(mesh.vertices, mesh.triangles)
        del mesh
        poses = np.stack([camera_pose(*p) for p in self.waypoints[-4:]])
        rays = pinhole_rays(poses, self.camera).reshape(-1, 6)
        want = ref.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        out = {"world one scene build+frame ms": 1e3 * (time.perf_counter() - t)}
        got = self.renderer.caster.cast(rays)
        out["world depths differing"] = float(
            np.sum(~((got == want) | (np.isinf(got) & np.isinf(want))))
        )
        return out

    def memory(self) -> dict[str, float]:
        gc.collect()
        return {
            "memory GiB": (self.proc.memory_info().rss - self.rss0) / 2**30,
            "map arrays GiB": self.map.nbytes / 2**30,
            "surface triangles M": self.map.surface.num_triangles / 1e6,
            "surface scenes": float(self.map.surface.caster.num_scenes),
            "world triangles M": self.renderer.caster.num_triangles / 1e6,
            "world scenes": float(self.renderer.caster.num_scenes),
        }


def run_world(size: float, same_frames: int | None, queue) -> None:
    world = World(size)
    out = {"town build s": world.town_s, "frames in pass": float(len(world.waypoints))}
    n_same = same_frames or len(world.waypoints)
    world.fly(n_same - STEPS)
    prefix = "same frames: " if n_same < len(world.waypoints) else "whole pass: "
    out.update({k.replace(prefix, "same frames: "): v for k, v in world.measure(prefix).items()})
    out["world first frame ms"] = world.first_frame_ms
    if world.fused < len(world.waypoints):
        world.fly(len(world.waypoints) - STEPS)
        out.update(world.measure("whole pass: "))
    else:  # the same frames are the whole pass
        same = [k for k in out if k.startswith("same frames: ")]
        out.update({k.replace("same frames: ", "whole pass: "): out[k] for k in same})
    out.update(world.world_check())
    out["load"] = os.getloadavg()[0]
    queue.put(out)


def in_process(size: float, same_frames: int | None) -> dict[str, float]:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=run_world, args=(size, same_frames, queue))
    proc.start()
    # A child that dies (an exception, the OOM killer) puts nothing: stop, do not wait.
    while True:
        try:
            out = queue.get(timeout=5.0)
            break
        except queue_module.Empty:
            if not proc.is_alive():
                raise SystemExit(
                    f"the {size:.0f} m world's process died (exit {proc.exitcode})"
                ) from None
    proc.join()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="150 m vs 450 m (a smoke run)")
    args = parser.parse_args()
    small, large = (150.0, 450.0) if args.quick else (300.0, 900.0)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    a = in_process(small, None)
    b = in_process(large, int(a["frames in pass"]))
    targets = {
        "same frames: update": ("<=", 30.0, 1.5),
        "whole pass: update": ("<=", 30.0, 1.5),
        "same frames: render": ("<=", 30.0, None),
        "whole pass: render": ("<=", 30.0, None),
        "same frames: visibility": (">=", 250.0, None),
        "whole pass: visibility": (">=", 250.0, None),
        "whole pass: replan frontier": (None, None, 1.5),
        "memory GiB": ("<=900", 3.0, None),
    }
    print(f"{'figure':<38}{small:>9.0f} m{large:>9.0f} m{'ratio':>8}  target")
    for key in a:
        va, vb = a[key], b[key]
        ratio = vb / va if va else float("nan")
        note = ""
        if key in targets:
            op, limit, max_ratio = targets[key]
            holds = []
            if op == "<=":
                holds.append(va <= limit and vb <= limit)
                note = f"<= {limit:g} both"
            elif op == ">=":
                holds.append(va >= limit and vb >= limit)
                note = f">= {limit:g} both"
            elif op == "<=900":
                holds.append(vb <= limit)
                note = f"<= {limit:g} ({large:.0f} m)"
            if max_ratio is not None:
                holds.append(ratio <= max_ratio)
                note += f"{', ' if note else ''}ratio <= {max_ratio:g}"
            note += ": " + ("holds" if all(holds) else "MISSED")
        digits = 2 if key.endswith("per ray") else 1
        print(f"{key:<38}{va:>11.{digits}f}{vb:>11.{digits}f}{ratio:>8.2f}  {note}")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
