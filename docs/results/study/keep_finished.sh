#!/bin/bash
# Copy the small files of every finished trial of the places sweep (state.json lists all
# its missions) into trials/, to be committed: config.toml, state.json, metrics.csv,
# timings.csv, history/ and paths/. The sweep takes them back as finished trials:
#   mkdir -p runs/places && cp -rn docs/results/study/trials/. runs/places/
# Usage: docs/results/study/keep_finished.sh [SWEEP_FOLDER]   (default runs/places)
set -euo pipefail
src=${1:-runs/places}
dst=$(dirname "$0")/trials
mkdir -p "$dst"
cp -n "$src/sweep.toml" "$dst/" 2>/dev/null || true
for trial in "$src"/*/; do
    name=$(basename "$trial")
    [ -f "$trial/state.json" ] || continue
    missions=$(python3 -c "import json,sys,tomllib; s=json.load(open(sys.argv[1])); c=tomllib.load(open(sys.argv[2],'rb')); print(int(len(s['missions'])==c['missions']))" "$trial/state.json" "$trial/config.toml")
    [ "$missions" = 1 ] || continue
    mkdir -p "$dst/$name"
    cp "$trial"/{config.toml,state.json,metrics.csv,timings.csv} "$dst/$name/"
    cp -r "$trial/history" "$trial/paths" "$dst/$name/"
    echo "kept $name"
done
