#!/usr/bin/env bash
# The contact sheet docs/environments.png: frame 110 of the same pour (cup into bowl, 60 %,
# fast, quick preset) from s-level-mid under each real built-in panorama, with its
# photographic background. Needs ImageMagick (montage).
#
#   docs/results/environments/make.sh [LIQUIDS_BINARY]
set -euo pipefail
root="$(cd "$(dirname "$0")/../../.." && pwd)"
bin="${1:-$root/target/release/liquids}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
"$bin" --quiet simulate --preset quick --cup cup --bowl bowl --fill 0.6 --trajectory fast \
  --seconds 4 --out "$work/sim"
tiles=()
for p in city courtyard forest interior night studio sunrise sunset; do
  "$bin" --quiet render --sim "$work/sim" --view s-level-mid --background "$p" \
    --frames 110..111 --size 320x240 --out "$work/$p" 2>/dev/null
  tiles+=(-label "$p" "$work/$p/rgb/000110.png")
done
montage "${tiles[@]}" -tile 4x2 -geometry +3+3 -pointsize 16 "$root/docs/environments.png"
echo "wrote $root/docs/environments.png"
