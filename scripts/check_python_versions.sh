#!/usr/bin/env bash
# Install semial into a fresh virtual environment for each Python version named (default:
# 3.11 3.12 3.13) and run a small subset of the tests there (docs/how-to/python-versions.md).
#
#   bash scripts/check_python_versions.sh             # all three
#   bash scripts/check_python_versions.sh 3.13        # one
#   CHECK_DIR=/tmp/pv bash scripts/check_python_versions.sh   # where the venvs go (new folder)
#
# Python 3.11 installs requirements/py311.txt (the lock make uses); the others install the
# ranges of pyproject.toml, torch 2.13.0 first: from the PyTorch CPU index where it can be
# reached, else PyPI's default (CUDA) build. Per version it writes, in its own folder under
# CHECK_DIR, install.log, freeze.txt, tests.log and one summary line (also printed).
set -uo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
versions=("${@:-3.11 3.12 3.13}")
read -r -a versions <<<"${versions[*]}"
export OPENBLAS_NUM_THREADS=1
base=${CHECK_DIR:-$(mktemp -d /tmp/semial-pyversions.XXXXXX)}
if [ -e "$base" ] && [ -n "$(ls -A "$base")" ]; then
  echo "$base is not empty: name a new folder in CHECK_DIR" >&2
  exit 2
fi
mkdir -p "$base"

# The tests that import the compiled dependencies (torch, open3d, ompl, numba, laspy) and run
# in about a minute.
SUBSET=(
  tests/test_extras.py
  tests/semial/training/test_trainer.py
  tests/semial/analysis/test_power.py
  tests/sim3d/test_scene.py
  tests/sim3d/test_render.py
  tests/semial/planning/test_paths.py
  tests/semial/mapping/test_segments.py
  tests/sim3d/importers/test_pointcloud.py
)
IMPORTS="open3d, ompl.base, ray, meshcat, laspy, lazrs, rasterio, numba, torch, tensorboard, semial.cli"

find_python() {  # under pyenv, else python3.X on PATH (a pyenv shim may not run: try it)
  local exe
  for exe in "${PYENV_ROOT:-$HOME/.pyenv}/versions/$1".*/bin/python \
    "$(command -v "python$1" 2>/dev/null)"; do
    [ -x "$exe" ] && "$exe" -c pass 2>/dev/null && { echo "$exe"; return; }
  done
  return 1
}

downloaded_mb() {  # MB downloaded according to a pip log (pip's own size figures)
  grep -oE 'Downloading [^ ]+ \([0-9.]+ [kMG]B\)' "$1" |
    awk '{gsub(/[()]/, ""); f = ($4 == "kB") ? 0.001 : ($4 == "GB") ? 1000 : 1; s += $3 * f}
         END {printf "%.0f", s}'
}

status=0
for v in "${versions[@]}"; do
  dir="$base/py$v" && mkdir -p "$dir"
  if ! py=$(find_python "$v"); then
    echo "py$v: no python$v found (PATH or pyenv)" | tee "$dir/summary.txt"
    status=1 && continue
  fi
  venv="$dir/venv"
  start=$(date +%s)
  {
    "$py" -m venv "$venv" &&
      if [ "$v" = 3.11 ]; then
        "$venv/bin/python" -m pip install -r "$repo/requirements/py311.txt" -e "$repo[dev]"
      else
        "$venv/bin/python" -m pip install --upgrade pip &&
          { timeout 120 "$venv/bin/python" -m pip install torch==2.13.0 \
            --index-url https://download.pytorch.org/whl/cpu ||
            "$venv/bin/python" -m pip install torch==2.13.0; } &&
          "$venv/bin/python" -m pip install -e "$repo[dev]"
      fi
  } >"$dir/install.log" 2>&1
  installed=$?
  install_s=$(($(date +%s) - start))
  "$venv/bin/python" -m pip freeze --all >"$dir/freeze.txt" 2>/dev/null
  size=$(du -sm "$venv" | cut -f1)
  line="py$v: $("$venv/bin/python" -V 2>&1), install rc=$installed in ${install_s}s,"
  line+=" $(downloaded_mb "$dir/install.log") MB downloaded, venv ${size} MB"
  if [ "$installed" = 0 ]; then
    start=$(date +%s)
    (
      cd "$repo" &&
        nice -n 19 "$venv/bin/python" -c "import $IMPORTS; print('imports ok')" &&
        nice -n 19 "$venv/bin/python" -m pytest -q -p no:cacheprovider "${SUBSET[@]}"
    ) >"$dir/tests.log" 2>&1
    tested=$?
    line+=", tests rc=$tested in $(($(date +%s) - start))s: $(tail -n 1 "$dir/tests.log")"
  else
    tested=1
    line+=", not tested: $(grep -m 1 ERROR "$dir/install.log")"
  fi
  [ "$installed" = 0 ] && [ "$tested" = 0 ] || status=1
  echo "$line" | tee "$dir/summary.txt"
done
echo "logs: $base"
exit $status
