"""The figures of the GPU device check, measured in one run on the GPU and on the CPU.

Imports only semial.model, semial.training and semial.metrics (torch, numpy, opencv,
rich; of sim3d only its stdlib-only file helpers), so it runs with any python3 that has
those, without installing semial: the repo root is put on sys.path.
``scripts/device_check.sh`` finds a CUDA torch and calls it.

    python3 scripts/device_check.py OUTDIR [--device cuda] [--size 400] [--width 1.0]
        [--samples 50] [--steps 10] [--learn-steps 200]

Writes OUTDIR/model_figures.json (every number) and OUTDIR/model_figures.txt (the table
it prints). Figures, all with the ``paper`` preset's settings unless the options shrink
them (for a dry run on the CPU):
  - one training step (batch 8, collate onto the device, forward, loss, backward, AdamW):
    on the device in float32 with deterministic algorithms (what ``train`` does), the same
    without them (their cost), in bfloat16 autocast, and on the CPU;
  - MC-dropout inference of one image with T samples: on the device with the preset's
    batch_limit, with all T in one pass, in bfloat16, and on the CPU;
  - peak GPU memory of the training step and of inference;
  - reproducibility on the device: two trainings and two predictions from one seed, bit
    for bit or not, a training cut off and resumed from its progress file against the
    uninterrupted one, and the warnings ``torch.use_deterministic_algorithms`` raised;
  - CPU vs device agreement of one deterministic forward pass (same weights);
  - what bfloat16 does to mIoU: the network trained briefly on a synthetic task in
    float32 and in bfloat16, each scored in float32 and in bfloat16.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from semial.metrics import mean_iou  # noqa: E402
from semial.model import ERFNet, device_info, resolve_device  # noqa: E402
from semial.model.device import reproducible  # noqa: E402
from semial.model.erfnet import network_inputs  # noqa: E402
from semial.training import MODEL_PRESETS, LabelledSet, Sample, evaluate, train  # noqa: E402
from semial.training.dataset import collate  # noqa: E402
from semial.training.trainer import TrainConfig, train_step  # noqa: E402

NUM_CLASSES = 6
NOISE = 12.0
"""Std of the Gaussian noise on the synthetic images, grey levels."""
COLOURS = np.array(
    [[200, 60, 60], [60, 180, 60], [60, 60, 200], [200, 200, 70], [120, 120, 120], [40, 40, 40]]
)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timings(fn, device: torch.device, warmup: int, repeats: int) -> list[float]:
    """Seconds of ``repeats`` calls after ``warmup`` untimed ones, each waited for."""
    for _ in range(warmup):
        fn()
    _sync(device)
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        out.append(time.perf_counter() - t0)
    return out


def _median(times: list[float]) -> float:
    return statistics.median(times)


def synthetic_samples(n: int, size: int, rng: np.random.Generator) -> list[Sample]:
    """Images of random rectangles, one colour per class plus noise; dense labels."""
    out = []
    for _ in range(n):
        labels = np.full((size, size), 4, np.uint8)
        for _ in range(8):
            k = int(rng.integers(NUM_CLASSES))
            y0, x0 = rng.integers(0, size - size // 8, 2)
            h, w = rng.integers(size // 8, size // 2, 2)
            labels[y0 : y0 + h, x0 : x0 + w] = k
        noise = rng.normal(0, NOISE, (size, size, 3))
        rgb = np.clip(COLOURS[labels] + noise, 0, 255).astype(np.uint8)
        out.append(Sample.from_labels(rgb, labels))
    return out


def _peak_mib(device: torch.device) -> float:
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else 0.0


def _reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def train_step_figures(args, device: torch.device, cpu: torch.device) -> dict:
    preset = MODEL_PRESETS["paper"]
    network = replace(preset.network, width=args.width)
    rng = np.random.default_rng(0)
    batch = synthetic_samples(8, args.size, rng)
    out: dict = {}

    def time_step(dev, autocast, deterministic, warmup, repeats) -> list[float]:
        model = replace(network, num_classes=NUM_CLASSES).build(seed=0, device=dev).train()
        optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
        config = replace(preset.training, autocast=autocast)

        def step() -> None:
            train_step(model, optimizer, collate(batch, dev), config)

        if deterministic:
            with reproducible(dev):
                return _timings(step, dev, warmup, repeats)
        return _timings(step, dev, warmup, repeats)

    _reset_peak(device)
    out["device_fp32_s"] = time_step(device, None, True, 3, args.steps)
    out["peak_mib_train_fp32"] = _peak_mib(device)
    out["device_fp32_nondeterministic_s"] = time_step(device, None, False, 3, args.steps)
    _reset_peak(device)
    out["device_bf16_s"] = time_step(device, "bfloat16", True, 3, args.steps)
    out["peak_mib_train_bf16"] = _peak_mib(device)
    out["cpu_fp32_s"] = time_step(cpu, None, False, 1, 1)
    return out


def inference_figures(args, device: torch.device, cpu: torch.device) -> dict:
    preset = MODEL_PRESETS["paper"]
    network = replace(preset.network, width=args.width, num_classes=NUM_CLASSES)
    inference = replace(preset.inference, num_samples=args.samples, input_size=None)
    image = synthetic_samples(1, args.size, np.random.default_rng(1))[0].rgb
    out: dict = {"batch_limit": inference.batch_limit}
    model = network.build(seed=0, device=device)
    _reset_peak(device)
    out["device_fp32_s"] = _timings(lambda: inference.build(model)(image), device, 2, 5)
    out["peak_mib_mc_fp32"] = _peak_mib(device)
    one_pass = replace(inference, batch_limit=args.samples)
    _reset_peak(device)
    out["device_one_pass_s"] = _timings(lambda: one_pass.build(model)(image), device, 2, 5)
    out["peak_mib_mc_one_pass"] = _peak_mib(device)
    bf16 = replace(inference, autocast="bfloat16")
    out["device_bf16_s"] = _timings(lambda: bf16.build(model)(image), device, 2, 5)
    cpu_model = network.build(seed=0, device=cpu)
    out["cpu_fp32_s"] = _timings(lambda: inference.build(cpu_model)(image), cpu, 1, 1)
    return out


class _Cut(Exception):
    """Stands for a process killed in the middle of a training."""


def resumed_training_is_bitwise(network, data: LabelledSet, device: torch.device) -> bool:
    """Whether a training cut off after its first epoch and resumed from its progress file
    (``train(progress_file=...)``: weights, optimizer, the device's random generator) ends
    with the uninterrupted training's weights, bit for bit, on ``device``."""
    config = TrainConfig(epochs=2, steps_per_epoch=2, lr=1e-4, max_lr=1e-3, final_lr=1e-5)
    whole = network.build(seed=0, device=device)
    train(whole, data, None, config, progress=False)

    def cut(record, total) -> None:
        if record.epoch == 1:
            raise _Cut

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "progress.pt"
        try:
            train(
                network.build(seed=0, device=device),
                data,
                None,
                config,
                progress=False,
                on_epoch=cut,
                progress_file=path,
                save_every_s=0,
            )
        except _Cut:
            pass
        resumed = network.build(seed=0, device=device)
        result = train(resumed, data, None, config, progress=False, progress_file=path)
    a, b = whole.state_dict(), resumed.state_dict()
    return result.resumed_steps == 2 and all(torch.equal(a[k], b[k]) for k in a)


def reproducibility_figures(args, device: torch.device, cpu: torch.device) -> dict:
    """Same seed twice on the device; CPU vs device on the same weights (no dropout)."""
    preset = MODEL_PRESETS["paper"]
    network = replace(preset.network, width=args.width, num_classes=NUM_CLASSES)
    data = LabelledSet(synthetic_samples(8, args.size, np.random.default_rng(2)))
    config = TrainConfig(epochs=1, steps_per_epoch=3, lr=1e-4, max_lr=1e-3, final_lr=1e-5)
    image = data[0].rgb
    out: dict = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        states = []
        for _ in range(2):
            model = network.build(seed=0, device=device)
            train(model, data, None, config, progress=False)
            states.append(model.state_dict())
        out["train_same_seed_bitwise"] = all(
            torch.equal(states[0][k], states[1][k]) for k in states[0]
        )
        out["train_same_seed_max_abs_diff"] = max(
            float((states[0][k].double() - states[1][k].double()).abs().max())
            for k in states[0]
            if states[0][k].is_floating_point()
        )
        predictor = replace(preset.inference, num_samples=args.samples, input_size=None)
        a = predictor.build(model)(image, seed=5)
        b = predictor.build(model)(image, seed=5)
        out["mc_same_seed_bitwise"] = bool(np.array_equal(a.probs, b.probs))
        out["train_resumed_bitwise"] = resumed_training_is_bitwise(network, data, device)
    messages = {str(w.message).split("\n")[0] for w in caught}
    out["determinism_warnings"] = sorted(m for m in messages if "determinis" in m)

    model = network.build(seed=0, device=device).eval()
    cpu_model = network.build(seed=0, device=cpu).eval()
    with torch.inference_mode():
        p_dev = torch.softmax(model(network_inputs(image, device=device)), 1).cpu()
        p_cpu = torch.softmax(cpu_model(network_inputs(image, device=cpu)), 1)
    out["cpu_vs_device_max_abs_prob_diff"] = float((p_dev - p_cpu).abs().max())
    agree = p_dev.argmax(1) == p_cpu.argmax(1)
    out["cpu_vs_device_label_agreement"] = float(agree.double().mean())
    return out


def autocast_miou_figures(args, device: torch.device) -> dict:
    """mIoU on held-out synthetic images after a short training, float32 vs bfloat16."""
    preset = MODEL_PRESETS["paper"]
    network = replace(preset.network, width=args.width, num_classes=NUM_CLASSES)
    rng = np.random.default_rng(3)
    train_set = LabelledSet(synthetic_samples(16, args.size, rng))
    test_set = LabelledSet(synthetic_samples(8, args.size, rng))
    out: dict = {"learn_steps": args.learn_steps}
    for train_precision in (None, "bfloat16"):
        # a high peak rate: the task is easy and the steps few (3e-3 barely moved it)
        config = TrainConfig(
            epochs=1,
            steps_per_epoch=args.learn_steps,
            lr=1e-4,
            max_lr=3e-2,
            final_lr=1e-5,
            autocast=train_precision,
        )
        model: ERFNet = network.build(seed=0, device=device)
        t0 = time.perf_counter()
        train(model, train_set, None, config, progress=False)
        _sync(device)
        name = train_precision or "fp32"
        out[f"train_{name}_s"] = time.perf_counter() - t0
        for eval_precision in (None, "bfloat16"):
            conf = evaluate(model, test_set, autocast=eval_precision)
            out[f"miou_train_{name}_eval_{eval_precision or 'fp32'}"] = mean_iou(conf)
    return out


def table(figures: dict) -> str:
    t, m, r, a = (figures[k] for k in ("train_step", "mc_inference", "reproducibility", "miou"))
    dev = figures["device"]["device"]
    size, width, samples = (figures["settings"][k] for k in ("size", "width", "samples"))

    def row(name: str, seconds: float, unit: str = "s") -> str:
        value = seconds if unit == "s" else 1e3 * seconds
        return f"  {name:<44} {value:10.3f} {unit}"

    lines = [
        f"device {dev}: {figures['device']['name']}; torch {figures['device']['torch']}, "
        f"CUDA {figures['device']['cuda'] or '-'}, CPU threads {figures['cpu']['threads']}",
        f"training step, batch 8, {size} px, width {width} (median):",
        row(f"{dev} float32, deterministic", _median(t["device_fp32_s"])),
        row(f"{dev} float32, torch default", _median(t["device_fp32_nondeterministic_s"])),
        row(f"{dev} bfloat16 autocast", _median(t["device_bf16_s"])),
        row("cpu float32", _median(t["cpu_fp32_s"])),
        f"  cpu / {dev} (float32): {_median(t['cpu_fp32_s']) / _median(t['device_fp32_s']):.1f}x",
        f"MC dropout, T={samples}, one {size} px image (median):",
        row(f"{dev} batch_limit {m['batch_limit']}", _median(m["device_fp32_s"]), "ms"),
        row(f"{dev} all T in one pass", _median(m["device_one_pass_s"]), "ms"),
        row(f"{dev} bfloat16, batch_limit {m['batch_limit']}", _median(m["device_bf16_s"]), "ms"),
        row(f"cpu batch_limit {m['batch_limit']}", _median(m["cpu_fp32_s"]), "ms"),
        f"  cpu / {dev}: {_median(m['cpu_fp32_s']) / _median(m['device_fp32_s']):.1f}x",
        "peak GPU memory (allocated):",
        f"  training step float32 {t['peak_mib_train_fp32']:.0f} MiB, bfloat16 "
        f"{t['peak_mib_train_bf16']:.0f} MiB; MC batch_limit {m['batch_limit']} "
        f"{m['peak_mib_mc_fp32']:.0f} MiB, one pass {m['peak_mib_mc_one_pass']:.0f} MiB",
        "reproducibility:",
        f"  same seed twice on {dev}: training bit for bit {r['train_same_seed_bitwise']} "
        f"(max diff {r['train_same_seed_max_abs_diff']:.3g}), MC bit for bit "
        f"{r['mc_same_seed_bitwise']}; a training cut off and resumed from its progress "
        f"file ends bit for bit as the uninterrupted one: {r['train_resumed_bitwise']}",
        f"  determinism warnings: {r['determinism_warnings'] or 'none'}",
        f"  cpu vs {dev}, one deterministic pass: max |dp| "
        f"{r['cpu_vs_device_max_abs_prob_diff']:.2e}, labels agree "
        f"{100 * r['cpu_vs_device_label_agreement']:.3f} %",
        f"bfloat16 and mIoU (synthetic task, {a['learn_steps']} steps on {dev}):",
    ]
    for tr in ("fp32", "bfloat16"):
        lines.append(
            f"  trained {tr:<8} ({a[f'train_{tr}_s']:.1f} s): mIoU scored fp32 "
            f"{a[f'miou_train_{tr}_eval_fp32']:.4f}, scored bfloat16 "
            f"{a[f'miou_train_{tr}_eval_bfloat16']:.4f}"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for model_figures.json / .txt")
    parser.add_argument("--device", default="cuda", help="device under test (default cuda)")
    parser.add_argument("--size", type=int, default=400, help="image side, px")
    parser.add_argument("--width", type=float, default=1.0, help="network width multiplier")
    parser.add_argument("--samples", type=int, default=50, help="MC samples T")
    parser.add_argument("--steps", type=int, default=10, help="timed training steps")
    parser.add_argument("--learn-steps", type=int, default=200, help="steps of the mIoU task")
    args = parser.parse_args()
    device = resolve_device(args.device)  # fails here, before any work, without a GPU
    cpu = torch.device("cpu")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    figures = {
        "settings": {k: getattr(args, k) for k in ("size", "width", "samples", "steps")},
        "device": device_info(device),
        "cpu": device_info(cpu),
        "cudnn": torch.backends.cudnn.version() if device.type == "cuda" else None,
    }
    for key, fn in (
        ("train_step", lambda: train_step_figures(args, device, cpu)),
        ("mc_inference", lambda: inference_figures(args, device, cpu)),
        ("reproducibility", lambda: reproducibility_figures(args, device, cpu)),
        ("miou", lambda: autocast_miou_figures(args, device)),
    ):
        print(f"[{time.perf_counter() - t0:6.1f} s] {key}...", flush=True)
        figures[key] = fn()
    figures["wall_s"] = time.perf_counter() - t0
    text = table(figures)
    (args.out / "model_figures.json").write_text(json.dumps(figures, indent=1))
    (args.out / "model_figures.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {args.out / 'model_figures.json'} in {figures['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
