"""Time the network's hot paths for every model preset on one device, in one run, in each
precision and memory format beside float32 eager (NCHW).

For each preset and each variant (float32 / bfloat16 autocast, NCHW / channels-last):
MC-dropout inference of a batch of 8 images (``--batch``) at the preset's resolution
with the T samples batched (chunks of the preset's batch_limit), in ms per image, and
one training step of the same batch (collate onto the device, forward, weighted cross
entropy, backward, AdamW step: the trainer's own ``train_step``) in ms. Each figure
comes with its arithmetic (GFLOP, counted by ``torch.utils.flop_counter``, which counts
a transposed or dilated convolution as a dense one), the rate it reached (GFLOP/s), that
rate as a share of this device's practical peak in that precision (the faster of a
1024^2 and a 2048^2 matmul timed in the same run; a convolution can beat it slightly;
where the device has no bfloat16 instructions, bfloat16 shares are of the float32 peak)
and the ratio to float32 eager NCHW. The T sequential passes of one input (the
reference's way) are timed once per preset, in float32 eager.
On CUDA every timing waits for the GPU to finish; channels-last is a CPU
setting (``semial.model.device.memory_format``), so on CUDA the two layouts coincide.

    python benchmarks/bench_model.py [--device cpu|cuda|auto] [--quick] [--presets cpu paper]
        [--threads 1] [--batch 8] [--precisions float32 bfloat16]

A smoke run (the full test tier's): ``--quick --presets cpu --batch 1 --precisions float32``.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from semial.model import DeviceError, device_info, resolve_device  # noqa: E402
from semial.model.device import memory_format, native_bfloat16  # noqa: E402
from semial.training.dataset import Sample, collate  # noqa: E402
from semial.training.presets import MODEL_PRESETS, ModelPreset  # noqa: E402
from semial.training.trainer import train_step  # noqa: E402

NUM_CLASSES = 6
VARIANTS = (  # (name, autocast, channels_last); the first is the baseline of every ratio
    ("fp32 eager", None, False),
    ("fp32 channels_last", None, True),
    ("bf16 autocast", "bfloat16", False),
    ("bf16 channels_last", "bfloat16", True),
)


def _best_of(fn, repeats: int, device: torch.device) -> float:
    """Fastest of ``repeats`` timed calls after one warm-up call, seconds (on CUDA the clock
    is read only after the GPU has finished)."""

    def timed() -> float:
        t0 = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - t0

    timed()
    return min(timed() for _ in range(repeats))


def _flops(fn) -> float:
    """Floating-point operations of one call of ``fn`` (matmuls and convolutions)."""
    with FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())


def peak_gflops(device: torch.device, dtype: torch.dtype, repeats: int) -> float:
    """GFLOP/s of the faster of a 1024^2 and a 2048^2 matmul in ``dtype``: this device's
    practical peak."""
    rates = []
    for n in (1024, 2048):
        a = torch.randn(n, n, device=device).to(dtype)
        b = torch.randn(n, n, device=device).to(dtype)
        rates.append(2 * n**3 / _best_of(lambda a=a, b=b: a @ b, repeats, device) / 1e9)
    return max(rates)


def bench_preset(
    preset: ModelPreset,
    repeats: int,
    rng: np.random.Generator,
    device: torch.device,
    peaks: dict[str | None, float],
    batch: int = 8,
    variants: tuple = VARIANTS,
) -> None:
    size = preset.image_size
    tag = f"{preset.name:6s} {size} px width {preset.network.width}"
    images = rng.integers(0, 256, (batch, size, size, 3), dtype=np.uint8)
    samples = [
        Sample.from_labels(img, rng.integers(0, NUM_CLASSES, (size, size)).astype(np.uint8))
        for img in images
    ]
    t, limit = preset.inference.num_samples, preset.inference.batch_limit
    base: dict[str, float] = {}
    for name, autocast, channels_last in variants:
        model = preset.build(NUM_CLASSES, seed=0, device=device)
        inference = replace(preset.inference, autocast=autocast, channels_last=channels_last)
        predictor = inference.build(model)
        mc_flops = _flops(lambda p=predictor: p(images[:1])) * batch
        mc_s = _best_of(lambda p=predictor: p(images), repeats, device)
        training = replace(preset.training, autocast=autocast, channels_last=channels_last)
        fmt = memory_format(model, channels_last)
        optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
        model.train()

        def step(model=model, optimizer=optimizer, training=training, fmt=fmt):
            train_step(model, optimizer, collate(samples, device, fmt), training)

        step_flops = _flops(step)
        step_s = _best_of(step, repeats, device)
        for what, seconds, flops, unit in (
            ("mc batched", mc_s / batch, mc_flops / batch, "ms/image"),
            ("train step", step_s, step_flops, "ms/step "),
        ):
            base.setdefault(what, seconds)
            rate = flops / seconds / 1e9
            share = rate / peaks[autocast]
            print(
                f"{tag}  {what:10s} {name:18s}: {1e3 * seconds:9.1f} {unit} "
                f"{flops / 1e9:7.2f} GFLOP {rate:7.1f} GFLOP/s ({100 * share:4.1f} % of peak)  "
                f"{base[what] / seconds:5.2f} x fp32 eager"
            )
    model = preset.build(NUM_CLASSES, seed=0, device=device)
    seq = replace(preset.inference, batch_limit=1, channels_last=False).build(model)
    sequential = _best_of(lambda: seq(images[0]), repeats, device)
    print(
        f"{tag}  mc sequential T={t} (T passes of 1) fp32 eager: {1e3 * sequential:9.1f} "
        f"ms/image, {sequential / base['mc batched']:5.2f} x batched (batch_limit={limit})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="auto, cpu, cuda or cuda:N")
    parser.add_argument("--quick", action="store_true", help="one timed repeat instead of 3")
    parser.add_argument("--presets", nargs="+", default=list(MODEL_PRESETS))
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--batch", type=int, default=8, help="images per timed batch")
    parser.add_argument(
        "--precisions", nargs="+", choices=("float32", "bfloat16"), default=["float32", "bfloat16"]
    )
    args = parser.parse_args()
    if args.batch < 1:
        parser.error(f"--batch: at least 1 image, got {args.batch}")
    try:
        device = resolve_device(args.device)
    except DeviceError as err:
        parser.error(str(err))
    torch.set_num_threads(args.threads)
    repeats = 1 if args.quick else 3
    info = device_info(device)
    # float32 eager stays: it is the baseline of every ratio
    variants = tuple(v for v in VARIANTS if v[1] is None or "bfloat16" in args.precisions)
    peaks = {None: peak_gflops(device, torch.float32, repeats), "bfloat16": float("nan")}
    native = native_bfloat16(device)
    if "bfloat16" in args.precisions:
        # Without bf16 instructions torch emulates a bf16 matmul (~1 GFLOP/s on a CPU
        # without AVX-512, where oneDNN's convolutions reach ~5 by computing in float32):
        # no peak of the hardware, so bf16 shares are of the float32 peak there.
        peaks["bfloat16"] = peak_gflops(device, torch.bfloat16, repeats) if native else peaks[None]
    if np.isnan(peaks["bfloat16"]):
        bf16_peak = "not timed"
    elif native:
        bf16_peak = f"{peaks['bfloat16']:.0f} GFLOP/s"
    else:
        bf16_peak = "emulated (its shares are of the fp32 peak)"
    print(
        f"torch {info['torch']} on {info['device']} ({info['name']}), {args.threads} threads, "
        f"native bfloat16: {native}, best of {repeats} after warm-up; "
        f"peak (matmul): fp32 {peaks[None]:.0f} GFLOP/s, bf16 {bf16_peak}"
    )
    rng = np.random.default_rng(0)
    for name in args.presets:
        bench_preset(MODEL_PRESETS[name], repeats, rng, device, peaks, args.batch, variants)


if __name__ == "__main__":
    main()
