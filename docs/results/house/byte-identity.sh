#!/usr/bin/env bash
# The outputs a refactor must not change, made by one binary: a re-simulation, renders of every
# view kind and a real-rig import (../seams/byte-identity.sh), and the quick experiment.
# Usage: byte-identity.sh BIN TAG  (writes /var/tmp/{resim,bi,qx}-TAG and their .md5 lists)
set -euo pipefail
L="$1"; TAG="$2"; HERE="$(cd "$(dirname "$0")" && pwd)"
if [ ! -d /tmp/simq ]; then
  "$L" --quiet simulate --cup cup --bowl bowl --fill 0.6 --trajectory fast --seconds 7 --preset quick --out /tmp/simq >/dev/null
fi
rm -rf "/var/tmp/resim-$TAG" "/var/tmp/qx-$TAG"
"$L" --quiet simulate --cup cup --bowl bowl --fill 0.6 --trajectory fast --seconds 3 --preset quick --out "/var/tmp/resim-$TAG" >/dev/null
(cd "/var/tmp/resim-$TAG" && find . -type f ! -name timing.json | sort | xargs md5sum) > "/var/tmp/resim-$TAG.md5"
bash "$HERE/../seams/byte-identity.sh" "$L" "/var/tmp/bi-$TAG"
start=$(date +%s)
"$L" --quiet experiment all --preset quick --out "/var/tmp/qx-$TAG" >"/var/tmp/qx-$TAG.log" 2>&1
echo "quick experiment $(( $(date +%s) - start )) s" >> "/var/tmp/qx-$TAG.log"
(cd "/var/tmp/qx-$TAG" && find . -type f ! -name timing.json ! -name '*.mp4' | sort | xargs md5sum) > "/var/tmp/qx-$TAG.md5"
