#!/usr/bin/env bash
# Make a headless Chromium available for the browser test of sim3d.viz (tests/sim3d/test_viz.py).
# Prints the path of the browser and exits 0 when one is (now) installed; otherwise exits
# non-zero and says why (not root, no apt-get, or the install failed) and what to run instead.
set -euo pipefail

for name in chromium chromium-browser google-chrome; do
  if path=$(command -v "$name"); then
    echo "$path"
    exit 0
  fi
done

if ! command -v apt-get >/dev/null; then
  echo "install_chromium: no chromium and no apt-get here; install a Chromium build by hand" \
       "and put it on PATH as 'chromium'" >&2
  exit 2
fi
if [ "$(id -u)" != "0" ]; then
  echo "install_chromium: chromium is missing and installing it needs root; run:" \
       "sudo apt-get update && sudo apt-get install -y chromium" >&2
  exit 3
fi

echo "install_chromium: installing Debian's chromium (takes a few minutes)..." >&2
export DEBIAN_FRONTEND=noninteractive
if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core; } >&2
then
  echo "install_chromium: 'apt-get install chromium' failed (no package mirror reachable?);" \
       "see the apt output above" >&2
  exit 4
fi
command -v chromium
