#!/bin/bash
# Issue 28's 30-minute target on this machine (no AVX-512, so precision auto = float32):
# the study's coverage / full / seed 0 campaign as the preset is (core 1) beside the same
# with warm-started re-training (retraining.start = "finetune", core 0), one torch thread
# each, pinned. Rerunning resumes.
cd "$(dirname "$0")/../../.."
mkdir -p runs/r28
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
study=(campaign --preset study --planner coverage --strategy full --threads 1 --seed 0)
run() { # core out args...
  local core=$1 out=$2; shift 2
  taskset -c "$core" .venv/bin/semial "${study[@]}" "$@" --out "$out" $([ -d "$out" ] && echo --resume)
}
run 1 runs/r28/study-fp32 > runs/r28/study-fp32.log 2>&1 &
run 0 runs/r28/study-finetune --set retraining.start=finetune > runs/r28/study-finetune.log 2>&1 &
wait
