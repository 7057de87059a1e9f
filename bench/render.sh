#!/usr/bin/env bash
# Renderer benchmark: liquids render vs Blender Cycles on the same scenes, same session.
#
#   bench/render.sh SIM_DIR [FRAMES] [VIEWS...]
#
# For each view: `liquids render` of FRAMES (default 150..180) at 400x300, 4 spp, with labels
# and depth (per-frame stage split from timing.json), then `liquids render --export-scene` of
# the middle frame and Blender Cycles on that scene at 16 samples, 2 threads, twice.
# Needs Debian's `blender` (apt-get install blender). Prints one table row per view.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sim="$1"; frames="${2:-150..180}"; shift $(( $# >= 2 ? 2 : 1 ))
views=("$@"); [ ${#views[@]} -gt 0 ] || views=(s-level-mid sw-down-near e-level-far)
bin="${LIQUIDS:-$here/../target/release/liquids}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
a="${frames%..*}"; b="${frames#*..}"; mid=$(( (a + b) / 2 ))
echo "| view | liquids ms/frame (mesh / bvh / trace / labels / png, overlapping) | liquid triangles | Cycles 16 spp render s (runs) | ratio |"
echo "|---|---|---|---|---|"
for v in "${views[@]}"; do
  "$bin" --quiet render --sim "$sim" --view "$v" --frames "$frames" --out "$work/seq-$v" >/dev/null
  ours=$(python3 -c "
import json,sys; t=json.load(open('$work/seq-$v/timing.json')); n=t['frames']
f=lambda k: 1e3*t[k]/n
print(f\"{f('total_s'):.0f} ({f('mesh_s'):.0f} / {f('bvh_s'):.0f} / {f('trace_s'):.0f} / {f('labels_s'):.0f} / {f('png_s'):.1f})|{t['liquid_triangles']:.0f}|{f('total_s')}\")")
  "$bin" --quiet render --sim "$sim" --view "$v" --frames "$mid" --export-scene "$work/scene-$v" >/dev/null
  runs=()
  for k in 1 2; do
    runs+=("$(LOG="$work/blender.log" "$here/peer/blender/run_bench.sh" "$work/scene-$v" --samples 16 --threads 2 --out "$work/cycles-$v.png" | python3 -c 'import json,sys; print(json.load(sys.stdin)["render_s"])')")
  done
  IFS='|' read -r split tris per <<<"$ours"
  best=$(printf '%s\n' "${runs[@]}" | sort -g | head -1)
  ratio=$(python3 -c "print(f'{$best * 1000 / $per:.1f}x')")
  echo "| $v | $split | $tris | ${runs[*]} | $ratio |"
done
