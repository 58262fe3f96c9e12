#!/usr/bin/env bash
# Create the virtual environment and install semial with its locked dependencies.
# open3d needs the system library libusb-1.0-0: install it as root, or say how.
set -euo pipefail
venv=${1:-.venv}

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "Installing libusb-1.0-0 (needed by open3d)..."
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0
  else
    echo "open3d needs libusb-1.0-0. Run: sudo apt-get update && sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

python3 -m venv "$venv"
# requirements/py3XX.txt (pip-compile) locks every version for that Python: the same
# install on every machine, torch 2.13.0+cpu from local disk (or the CPU index) included.
lock=requirements/py$("$venv/bin/python" -c 'import sys; print("%d%d" % sys.version_info[:2])').txt
if [ -f "$lock" ]; then
  "$venv/bin/python" -m pip install -q -r "$lock" -e '.[dev]'
else
  # No lock for this Python: the ranges of pyproject.toml. torch first and pinned: the CPU
  # build lies on local disk for Python 3.11 only; an unpinned torch pulls CUDA.
  echo "No $lock: installing from the ranges of pyproject.toml" >&2
  "$venv/bin/python" -m pip install -q torch==2.13.0
  "$venv/bin/python" -m pip install -q -e '.[dev]'
fi
