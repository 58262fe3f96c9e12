"""The continual-learning study (issue 31), pre-registered: what does a robot that flies
one world after another keep, and what does keeping cost?

Protocol. The sequence of ``sequences/target-winter-town.toml``: the default target-style
town, the same town in winter, then a target-style town of another layout (300 m each),
each deployment a ``quick``-preset campaign (4 missions of 300 s) with the frontier planner
and semi-supervised labels, starting from the model the deployment before ended with. Three
memories, each at seeds 0, 1, 2 (the seed sets the start corners and every random draw):

- ``none``: fine-tuning on the new world only;
- ``full``: every earlier training image is replayed in every later re-training;
- ``reservoir``, ``buffer_size = 48``: a uniform sample of 48 earlier images. 48 is about
  one deployment's human-labelled images at this preset (47 after 4 missions of
  frontier/semi, docs/results/clicks), so the buffer at most doubles a re-training's
  human-labelled set, where full replay triples it by the third world.

Every re-training has the preset's budget (200 steps), so replay spends the same compute
on more images. Measures per sequence: the accuracy matrix (test mIoU of the pre-trained
model and of the model after each deployment on every world), ACC, BWT, FWT and forgetting
(``semial.continual.transfer``); storage (the buffer's bytes) and human labels per
deployment. Verdicts, set before the first run, on means over the three seeds, with
``RETRAINING_NOISE`` = 0.02 mIoU (``semial.analysis.findings``):

1. forgetting is measured when ``none``'s BWT < -2 x noise (else "no forgetting to cure");
2. full replay reduces forgetting when BWT(full) - BWT(none) >= 2 x noise and exceeds the
   sample spread of that difference over the seeds;
3. the reservoir keeps full replay's benefit when verdict 2 holds and
   BWT(reservoir) - BWT(none) >= half of BWT(full) - BWT(none);
4. replay costs the new world when the mean diagonal R[i + 1, i] of a memory is below
   ``none``'s by more than 2 x noise.

Resumable: each sequence is a sequence folder ``OUT/<memory>-seed<N>`` that resumes where
it stopped, and ``OUT/report`` is rewritten after each finished sequence. One torch thread
per sequence; on two cores run two parts side by side, each pinned to its core:

    OPENBLAS_NUM_THREADS=1 taskset -c 0 .venv/bin/python scripts/continual_study.py \\
        --out runs/continual --part 0/2 &
    OPENBLAS_NUM_THREADS=1 taskset -c 1 .venv/bin/python scripts/continual_study.py \\
        --out runs/continual --part 1/2
    .venv/bin/semial report runs/continual/*-seed? --out docs/results/continual --force
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from semial.campaign.config import with_overrides
from semial.cli.common import parse_sets
from semial.config_io import load_toml
from semial.continual.sequence import parse_sequence, run_sequence
from semial.continual.sequence_report import load_sequence, write_sequence_report

ROOT = Path(__file__).resolve().parents[1]
SEQUENCE = ROOT / "sequences" / "target-winter-town.toml"
MEMORIES = ("none", "full", "reservoir")
BUFFER_SIZE = 48
SEEDS = (0, 1, 2)
NOISE_MULTIPLE = 2.0
"""Verdict thresholds in units of the re-training noise (set before the first run)."""


def plan(memories=MEMORIES, seeds=SEEDS) -> list[tuple[str, int]]:
    """The sequences in the order they run: every memory at a seed before the next seed."""
    return [(memory, seed) for seed in seeds for memory in memories]


def verdicts(folders: list[Path]) -> list[str]:
    """The four pre-registered verdicts (see the module docstring) over finished sequence
    folders of one planner and strategy; a verdict whose memories are missing says so."""
    from semial.analysis.findings import RETRAINING_NOISE, sample_std
    from semial.continual.transfer import transfer_measures

    threshold = NOISE_MULTIPLE * RETRAINING_NOISE
    by_memory: dict[str, dict[int, tuple[float, float]]] = {}
    for folder in folders:
        record = load_sequence(folder)
        if not record.finished:
            continue
        scores = np.array([r["miou"] for r in record.rows])
        diagonal = float(np.mean([scores[j + 1, j] for j in range(scores.shape[1])]))
        bwt = transfer_measures(scores).backward_transfer
        by_memory.setdefault(record.config.memory, {})[record.config.campaign.seed] = (
            bwt,
            diagonal,
        )

    def paired(memory: str) -> np.ndarray | None:
        """Per seed both have, (memory - none) of (BWT, diagonal)."""
        if memory not in by_memory or "none" not in by_memory:
            return None
        seeds = sorted(set(by_memory[memory]) & set(by_memory["none"]))
        if not seeds:
            return None
        return np.array([np.subtract(by_memory[memory][s], by_memory["none"][s]) for s in seeds])

    lines = [f"Verdict thresholds: {NOISE_MULTIPLE:g} x re-training noise = {threshold:.2f} mIoU"]
    if "none" not in by_memory:
        return [*lines, "No finished `none` sequence: no verdict yet."]
    none_bwt = np.array([v[0] for v in by_memory["none"].values()])
    forgets = none_bwt.mean() < -threshold
    lines.append(
        f"1. forgetting measured: {'yes' if forgets else 'no forgetting to cure'} "
        f"(BWT of none {none_bwt.mean():+.3f} ± {sample_std(none_bwt):.3f}, "
        f"{len(none_bwt)} seeds)"
    )
    full, reservoir = paired("full"), paired("reservoir")
    helps = False
    if full is None:
        lines.append("2. full replay: not run yet")
    else:
        gain, spread = full[:, 0].mean(), sample_std(full[:, 0])
        helps = bool(gain >= threshold and gain > spread)
        lines.append(
            f"2. full replay reduces forgetting: {'yes' if helps else 'no'} "
            f"(BWT gain {gain:+.3f} ± {spread:.3f}, {len(full)} seeds)"
        )
    if reservoir is None or full is None:
        lines.append("3. reservoir: not run yet")
    else:
        keeps = helps and reservoir[:, 0].mean() >= 0.5 * full[:, 0].mean()
        lines.append(
            f"3. the reservoir keeps full replay's benefit: {'yes' if keeps else 'no'} "
            f"(BWT gain {reservoir[:, 0].mean():+.3f} against full's {full[:, 0].mean():+.3f})"
        )
    for memory, diff in (("full", full), ("reservoir", reservoir)):
        if diff is not None:
            costs = diff[:, 1].mean() < -threshold
            lines.append(
                f"4. {memory} costs the new world: {'yes' if costs else 'no'} "
                f"(diagonal {diff[:, 1].mean():+.3f} ± {sample_std(diff[:, 1]):.3f} against none)"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of the sequences")
    parser.add_argument("--sequence", type=Path, default=SEQUENCE, help="sequence file")
    parser.add_argument("--set", action="append", default=[], help="campaign KEY=VALUE")
    parser.add_argument("--memories", nargs="+", default=list(MEMORIES))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    parser.add_argument("--part", default="0/1", help="run every n-th sequence from i: i/n")
    args = parser.parse_args()
    i, n = (int(v) for v in args.part.split("/"))
    if not 0 <= i < n:
        parser.error(f"--part: need 0 <= i < n, got {args.part}")
    base = parse_sequence(load_toml(args.sequence), f"sequence file {args.sequence}")
    campaign = with_overrides(base.campaign, {"threads": 1, **parse_sets(args.set)})
    todo = plan(args.memories, args.seeds)[i::n]
    for memory, seed in todo:
        folder = args.out / f"{memory}-seed{seed}"
        seq = replace(
            base,
            campaign=with_overrides(campaign, {"seed": seed}),
            memory=memory,
            buffer_size=BUFFER_SIZE,
        )
        resume = (folder / "sequence.toml").is_file()
        result = run_sequence(seq, folder, resume=resume, progress=False)
        m = result.measures
        print(
            f"{folder.name}: ACC {m.average_accuracy:.3f}, BWT {m.backward_transfer:+.3f}, "
            f"FWT {m.forward_transfer:+.3f}",
            flush=True,
        )
        finished = [p for p in sorted(args.out.glob("*-seed*")) if load_sequence(p).finished]
        report = write_sequence_report(finished, args.out / "report", force=True)
        (report.parent / "verdicts.md").write_text("\n\n".join(verdicts(finished)) + "\n")


if __name__ == "__main__":
    main()
