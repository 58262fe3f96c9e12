"""The retrain-speed page's table and verdicts from retrain_probe.jsonl (the page's rule:
a variant may become a default if its mean test mIoU >= the baseline's mean minus the
baseline's sample standard deviation over the seeds, and it is faster in wall time).

    .venv/bin/python docs/results/retrain-speed/table.py
"""

import json
import statistics as st
from pathlib import Path

HERE = Path(__file__).parent
ORDER = ["fp32", "bf16", "bf16-frozen7", "bf16-warm", "bf16-batch16"]


def main() -> None:
    rows = [json.loads(line) for line in (HERE / "retrain_probe.jsonl").read_text().splitlines()]
    by = {k: [r for r in rows if r["label"] == k] for k in ORDER}

    def ms(values):
        sd = st.stdev(values) if len(values) > 1 else float("nan")
        return st.mean(values), sd

    base_mean, base_sd = ms([r["miou"] for r in by["fp32"]])
    base_s = st.mean(r["train_s"] for r in by["fp32"])
    print("| variant | seeds | steps | re-training s | s per step | test mIoU | verdict |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for k in ORDER:
        rs = by[k]
        if not rs:
            continue
        steps, secs, miou = (ms([r[f] for r in rs]) for f in ("steps", "train_s", "miou"))
        per_step = st.mean(r["train_s"] / r["steps"] for r in rs)
        if k == "fp32":
            verdict = "baseline"
        else:
            within = miou[0] >= base_mean - base_sd
            faster = secs[0] < base_s
            verdict = ("passes" if within and faster else "fails") + (
                f" (mIoU {'within' if within else 'below'} the noise, "
                f"{base_s / secs[0]:.2f}x the baseline's speed)"
            )
        seeds = ",".join(str(r["train_seed"]) for r in rs)
        print(
            f"| {k} | {seeds} | {steps[0]:.0f} ± {steps[1]:.0f} | {secs[0]:.0f} ± {secs[1]:.0f} "
            f"| {per_step:.3f} | {miou[0]:.3f} ± {miou[1]:.3f} | {verdict} |"
        )
    print(f"\nbaseline noise band: mIoU >= {base_mean - base_sd:.3f}")


if __name__ == "__main__":
    main()
