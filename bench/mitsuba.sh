#!/usr/bin/env bash
# Renderer benchmark against Mitsuba 3 (issue 14, item 4), same session, one after the other.
#
#   bench/mitsuba.sh SIM_DIR VIEW FRAME...      (e.g. SIM_DIR sw-down-near 110 130 150)
#
# For each frame: `liquids render` of that frame alone at 400x300, 4 spp, with labels and depth
# (stage times from timing.json; twice, the faster kept); the same frame in a sequence, the
# 21 frames FRAME-10 .. FRAME+10 rendered as one `liquids render` (the seconds per frame, set-up
# included, as a dataset renders them: each frame's surface and BVH made while the one before
# is traced); then `liquids render --export-scene` of the frame and Mitsuba 3's scalar_rgb path
# tracer (max depth 8) at 4 spp on that scene, twice (`mitsuba_exported_scene.py`: the render
# call alone, after a 1-spp warm-up, so without its scene load and BVH build). Needs
# `pip install mitsuba` in the python3 on PATH (or PYTHON=...). Prints one table row per frame.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sim="$1"; view="$2"; shift 2
bin="${LIQUIDS:-$here/../target/release/liquids}"
py="${PYTHON:-python3}"
peer="${MITSUBA_SCRIPT:-$here/../../shared/peers/mitsuba_exported_scene.py}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
echo "| frame | liquids, that frame alone, s, best of 2 (mesh / BVH / trace / labels+depth / PNG) | liquid triangles | liquids in a sequence, s/frame (mesh / BVH / trace / labels+depth) | Mitsuba 3 scalar_rgb 4 spp, render s (2 runs) | Mitsuba best / frame alone | Mitsuba best / frame in a sequence |"
echo "|---|---|---|---|---|---|---|"
for f in "$@"; do
  best=""
  for k in 1 2; do
    rm -rf "$work/seq"
    "$bin" --quiet render --sim "$sim" --view "$view" --frames "$f" --out "$work/seq" >/dev/null
    row=$(python3 -c "
import json; t=json.load(open('$work/seq/timing.json')); n=t['frames']
g=lambda k: t[k]/n
print(f\"{g('total_s'):.3f}|{g('total_s'):.3f} ({g('mesh_s'):.3f} / {g('bvh_s'):.3f} / {g('trace_s'):.3f} / {g('labels_s'):.3f} / {g('png_s'):.3f})|{t['liquid_triangles']:.0f}\")")
    if [ -z "$best" ] || python3 -c "import sys; sys.exit(0 if ${row%%|*} < ${best%%|*} else 1)"; then best="$row"; fi
  done
  rm -rf "$work/seq"
  "$bin" --quiet render --sim "$sim" --view "$view" --frames "$((f - 10))..$((f + 11))" --out "$work/seq" >/dev/null
  seqrow=$(python3 -c "
import json; t=json.load(open('$work/seq/timing.json')); n=t['frames']
g=lambda k: t[k]/n
print(f\"{g('total_s'):.3f}|{g('total_s'):.3f} ({g('mesh_s'):.3f} / {g('bvh_s'):.3f} / {g('trace_s'):.3f} / {g('labels_s'):.3f})\")")
  "$bin" --quiet render --sim "$sim" --view "$view" --frames "$f" --export-scene "$work/scene" >/dev/null
  runs=()
  for k in 1 2; do
    runs+=("$("$py" "$peer" "$work/scene" 4 | sed -n 's/.*: \([0-9.]*\) s$/\1/p')")
  done
  IFS='|' read -r ours split tris <<<"$best"
  IFS='|' read -r inseq seqsplit <<<"$seqrow"
  m=$(printf '%s\n' "${runs[@]}" | sort -g | head -1)
  ratio=$(python3 -c "print(f'{$m / $ours:.2f}x')")
  seqratio=$(python3 -c "print(f'{$m / $inseq:.2f}x')")
  echo "| $f | $split | $tris | $seqsplit | ${runs[*]} | $ratio | $seqratio |"
  rm -rf "$work/scene"
done
