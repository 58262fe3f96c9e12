#!/usr/bin/env bash
# The quick-preset comparison of issue 7: coverage vs frontier (strategy full) and semi vs
# full (planner frontier), at seeds 0..2, two runs at a time with one torch thread each,
# then one report over all of them.
#
#   bash scripts/compare_quick.sh [OUT_DIR]      (about 20 minutes per run on 2 shared cores)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/compare}
mkdir -p "$out"
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
jobs=""
for seed in 0 1 2; do
  for pair in "frontier full" "coverage full" "frontier semi"; do
    jobs+="$pair $seed"$'\n'
  done
done
run_one() {
  set -- $1
  dir="$OUT/$1-$2-s$3"
  if [ -f "$dir/config.toml" ]; then flag=--resume; else flag=; fi
  .venv/bin/semial campaign --preset quick --planner "$1" --strategy "$2" --seed "$3" \
    --out "$dir" --quiet $flag > "$dir.log" 2>&1
}
export -f run_one
export OUT="$out"
printf '%s' "$jobs" | xargs -P 2 -I{} bash -c 'run_one "{}"'
.venv/bin/semial report "$out"/*-s[0-9] --out "$out/report"
