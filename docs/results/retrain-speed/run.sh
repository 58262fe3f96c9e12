#!/bin/bash
# The runs of this page, from the repository root: the probe data (the study's coverage /
# full campaign, 2 missions), the 15 re-trainings (5 variants x training seeds 1-3) and
# the "after" campaign. One torch thread each, pinned to core 1; rerunning continues (a
# finished (label, seed) line in the JSONL is skipped, a campaign resumes).
set -euo pipefail
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
PY=.venv/bin/python
OUT=docs/results/retrain-speed/retrain_probe.jsonl
RUN=runs/probe-coverage-full
pin() { taskset -c 1 "$@"; }
study=(campaign --preset study --planner coverage --strategy full --threads 1)
[ -f "$RUN/metrics.csv" ] && [ "$(wc -l < "$RUN/metrics.csv")" -ge 3 ] ||
  pin .venv/bin/semial "${study[@]}" --missions 2 --out "$RUN" $([ -d "$RUN" ] && echo --resume)
declare -A ARGS=(
  [fp32]="--set precision=float32"
  [bf16]="--set precision=bfloat16"
  [bf16-frozen7]="--set precision=bfloat16 --set retrain_frozen_blocks=7"
  [bf16-warm]="--set precision=bfloat16 --warm-start"
  [bf16-batch16]="--set precision=bfloat16 --batch-size 16"
)
for seed in 1 2 3; do
  for label in fp32 bf16 bf16-frozen7 bf16-warm bf16-batch16; do
    if [ -f "$OUT" ] && grep -q "\"label\": \"$label\".*\"train_seed\": $seed\b" "$OUT"; then
      continue
    fi
    # shellcheck disable=SC2086  # the variant's arguments are words
    pin $PY scripts/retrain_probe.py "$RUN" 1 2000 --train-seed "$seed" --label "$label" \
      ${ARGS[$label]} --out "$OUT"
  done
done
AFTER=runs/after-coverage-full-bf16
[ -f "$AFTER/metrics.csv" ] && [ "$(wc -l < "$AFTER/metrics.csv")" -ge 7 ] ||
  pin .venv/bin/semial "${study[@]}" --seed 0 --set precision=bfloat16 --out "$AFTER" \
    $([ -d "$AFTER" ] && echo --resume)
