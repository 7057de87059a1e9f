#!/usr/bin/env bash
# Usage: run_bench.sh SCENE_DIR [--samples N] [--threads N] [--out out.png]
# Runs Blender Cycles on SCENE_DIR, measures the whole blender process wall
# time from outside, and prints one JSON line with total_s filled in.
# Blender's own log goes to ${LOG:-blender_run.log}.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
SCENE_DIR="$1"; shift
LOG="${LOG:-$HERE/blender_run.log}"
t0=$(date +%s.%N)
blender -b --factory-startup -noaudio -P "$HERE/cycles_bench.py" -- "$SCENE_DIR" "$@" >"$LOG" 2>&1
t1=$(date +%s.%N)
line=$(grep '^{"blender_version"' "$LOG" | tail -1)
if [ -z "$line" ]; then echo "no result line; see $LOG" >&2; tail -20 "$LOG" >&2; exit 1; fi
python3 - "$line" "$t0" "$t1" <<'PY'
import json, sys
d = json.loads(sys.argv[1]); d["total_s"] = round(float(sys.argv[3]) - float(sys.argv[2]), 3)
print(json.dumps(d))
PY
