#!/usr/bin/env bash
# Outputs whose bytes a refactor must not change: renders of every view kind, a real-rig import,
# a quick dataset. Usage: make.sh BIN OUTDIR
set -euo pipefail
L="$1"; O="$2"; rm -rf "$O"; mkdir -p "$O"
for v in s-level-mid n-level-near sw-down-far e-down-mid; do
  "$L" --quiet render --sim /tmp/simq --frames 100..104 --view $v --background 3 --env 5 --size 160x120 --out "$O/r-$v" >/dev/null 2>&1
done
"$L" --quiet render --sim /tmp/simq --frames 100..103 --view s-level-mid --background sunset --size 160x120 --out "$O/r-photo" >/dev/null 2>&1
"$L" --quiet render --sim /tmp/simq --frames 100..102 --view s-down-mid --thermal --size 160x120 --out "$O/r-thermal" >/dev/null 2>&1
"$L" --quiet real rig --sim /tmp/simq --frames 100..106 --size 200x150 --thermal-size 160x120 --out "$O/rig" >/dev/null 2>&1
(cd "$O" && find . -type f ! -name timing.json ! -name '*.mp4' ! -name '*.log' | sort | xargs md5sum) > "$O.md5"
wc -l "$O.md5"
