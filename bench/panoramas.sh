#!/usr/bin/env bash
# Render speed with real panoramas against a procedural one: the same simulation, frames and
# view, rendered one after the other, alternating, each setting `RUNS` times (default 3).
#
#   bench/panoramas.sh SIM_DIR [FRAMES] [VIEW]
#
# Settings: procedural background 0 + procedural panorama 0 (the baseline); background 0 +
# the real panorama courtyard; the photographic background courtyard (with its panorama);
# background 0 + the real panorama sunset. Prints ms/frame (timing.json's total) per run and
# the best run of each setting against the baseline's best.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sim="$1"; frames="${2:-100..140}"; view="${3:-s-level-mid}"; runs="${RUNS:-3}"
bin="${LIQUIDS:-$here/../target/release/liquids}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
settings=("--background 0 --env 0" "--background 0 --env courtyard" "--background courtyard" "--background 0 --env sunset")
declare -A best
for r in $(seq "$runs"); do
  for i in "${!settings[@]}"; do
    out="$work/s$i-r$r"
    # shellcheck disable=SC2086
    "$bin" --quiet render --sim "$sim" --view "$view" --frames "$frames" ${settings[$i]} --out "$out" >/dev/null 2>&1
    ms=$(python3 -c "import json; t=json.load(open('$out/timing.json')); print(f\"{1e3*t['total_s']/t['frames']:.1f}\")")
    echo "run $r | ${settings[$i]} | $ms ms/frame"
    b="${best[$i]:-}"
    if [ -z "$b" ] || python3 -c "import sys; sys.exit(0 if $ms < $b else 1)"; then best[$i]=$ms; fi
    rm -rf "$out"
  done
done
echo "| setting | best ms/frame | ratio to procedural |"
echo "|---|---|---|"
for i in "${!settings[@]}"; do
  echo "| \`${settings[$i]}\` | ${best[$i]} | $(python3 -c "print(f'{${best[$i]} / ${best[0]}:.3f}')") |"
done
