#!/bin/bash
# The A/B runs of this folder (issue 28): the map surface's units of 4 x 4 tiles against
# 8 x 8, order A B B A, each benchmark in its own process, nothing else running. Run from
# a worktree of the commit to measure (its UNIT_TILES is edited between runs and restored
# at the end; 822e863 for the files here), with the main checkout's virtualenv:
#   docs/results/scale/units-ab/run.sh WORKTREE VENV_PYTHON OUT_DIR
set -euo pipefail
tree=$1 python=$2 out=$3
mkdir -p "$out"
cd "$tree"
was=$(grep "^UNIT_TILES = " semial/mapping/surface.py)
py="env OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree $python"
for units in 4 8 8 4; do
  sed -i "s/^UNIT_TILES = .*/UNIT_TILES = $units/" semial/mapping/surface.py
  n=$(find "$out" -name "mapping-u$units-*" | wc -l)
  echo "$(date -u +%T) units $units run $n"
  $py benchmarks/bench_mapping.py > "$out/mapping-u$units-$n.txt" 2>&1
  $py benchmarks/bench_scale.py > "$out/scale-u$units-$n.txt" 2>&1
done
sed -i "s/^UNIT_TILES = .*/$was/" semial/mapping/surface.py
