"""One whole mission step, and its parts: render the frame, predict with MC dropout, fuse
into the voxel map, re-plan (frontier), on the quick preset's settings (200 px, cpu model,
0.3 m map, 300 m default town). Beside it, in the same run, the same step with the T MC
samples run one by one (the reference's way). The network runs on ``--device`` (the same
figures for any device; prediction returns host arrays, so its time includes the wait for
the GPU and the copy back).

    python benchmarks/bench_mission.py [--steps 12] [--device cpu|cuda|auto]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from semial.campaign import campaign_preset  # noqa: E402
from semial.model import DeviceError, device_info, resolve_device  # noqa: E402
from semial.planning import PlanningContext, planner_config  # noqa: E402
from semial.training.presets import MODEL_PRESETS  # noqa: E402
from sim3d.camera import Intrinsics, camera_pose  # noqa: E402
from sim3d.flight import Budget  # noqa: E402
from sim3d.recipes import resolve_scene  # noqa: E402
from sim3d.render import Renderer  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda or cuda:N")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    args = parser.parse_args()
    try:
        device = resolve_device(args.device)
    except DeviceError as err:
        parser.error(str(err))
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    config = campaign_preset("quick")
    area, _ = config.evaluation.areas(resolve_scene(config.scene))  # as it always timed
    size = config.mission.image_size
    intr = Intrinsics.from_fov(size, size, config.mission.fov_deg)
    preset = MODEL_PRESETS[config.model]
    model = preset.build(area.classes.num_classes, seed=0, device=device)
    batched = replace(preset.inference, input_size=None).build(model)
    sequential = replace(preset.inference, input_size=None, batch_limit=1).build(model)
    renderer = Renderer(area)
    sx, sy = area.size_m
    vmap = config.map.build([0, 0, float(area.dsm.min()) - 2], [sx, sy, 60.0], 6)
    ctx = PlanningContext.from_scene(area, intrinsics=intr, map=vmap)
    planner = planner_config("frontier").build(ctx)
    rng = np.random.default_rng(0)
    position = np.array([0.1 * sx, 0.1 * sy, config.mission.altitude_m])
    budget = Budget(1e6)
    parts: dict[str, list[float]] = {k: [] for k in ("render", "predict", "fuse", "plan")}
    seq_predict = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        frame = renderer.render(camera_pose(*position), intr)
        t1 = time.perf_counter()
        pred = batched(frame.rgb)
        t2 = time.perf_counter()
        vmap.fuse(frame.depth, frame.pose, intr, pred.probs, pred.mutual_info)
        t3 = time.perf_counter()
        leg = planner.next_leg(ctx, position, budget.remaining_s, rng)
        t4 = time.perf_counter()
        sequential(frame.rgb)
        seq_predict.append(time.perf_counter() - t4)
        for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            parts[key].append(dt)
        if leg is None:
            break
        budget.charge(leg.time_s)
        position = np.asarray(leg.points[-1])
    med = {k: 1e3 * float(np.median(v)) for k, v in parts.items()}
    total = sum(med.values())
    seq = 1e3 * float(np.median(seq_predict))
    t = preset.inference.num_samples
    info = device_info(device)
    print(
        f"steps: {len(parts['render'])} on the {area.size_m[0]:.0f} x {area.size_m[1]:.0f} m"
        f" flown area, {size} px, T={t}, network on {info['device']} ({info['name']}, torch "
        f"{info['torch']}, {args.threads} threads)"
    )
    for key, value in med.items():
        print(f"{key:<28} median {value:8.1f} ms")
    print(f"{'whole step (batched MC)':<28} median {total:8.1f} ms")
    print(f"{'predict, T sequential':<28} median {seq:8.1f} ms")
    total_seq = total - med["predict"] + seq
    print(f"{'whole step (sequential MC)':<28} median {total_seq:8.1f} ms")
    print(f"ratio sequential / batched step: {total_seq / total:.2f}x")


if __name__ == "__main__":
    main()
