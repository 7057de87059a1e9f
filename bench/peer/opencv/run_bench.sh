#!/usr/bin/env bash
# OpenCV peer of `liquids real calibrate` / `liquids real import` on the synthetic rig render.
# Usage: bench/peer/opencv/run_bench.sh [RIG=/tmp/rig640] [RUNS=3]
# Needs the release binary (target/release/liquids) already built; builds nothing.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(cd "$HERE/../../.." && pwd)"
RIG="${1:-/tmp/rig640}"
RUNS="${2:-3}"
R="$RIG/render"
LIQ="$ROOT/target/release/liquids"
PY=/tmp/cv/bin/python
BENCH="$HERE/real_bench.py"

if [ ! -x "$PY" ] || ! "$PY" -c "import cv2, numpy" 2>/dev/null; then
  python3 -m venv /tmp/cv && /tmp/cv/bin/pip install opencv-python-headless numpy
fi
"$PY" -c "import cv2, numpy; print('opencv', cv2.__version__, 'numpy', numpy.__version__)"
echo "cores: $(nproc); load: $(uptime)"

# seconds of wall time of a command, its output to $LOG
LOG=/tmp/opencv_bench.log; : > "$LOG"
# (CPU seconds, user + sys, appended to $CPU)
CPU=/tmp/opencv_bench.cpu; : > "$CPU"
wall() {
  local t0=$EPOCHREALTIME
  /usr/bin/time -a -o "$CPU" -f "$(basename "$1")/$3 %U %S" "$@" >>"$LOG" 2>&1
  echo "$EPOCHREALTIME - $t0" | bc -l
}
median() { "$PY" -c "import sys,statistics as s; v=[float(x) for x in sys.argv[1:]]; print(f'{s.median(v):.4f}', ' '.join(f'{x:.4f}' for x in v))" "$@"; }

cal_cv=(); cal_ours=(); imp_cv=(); imp_ours=()
for i in $(seq "$RUNS"); do
  cal_cv+=("$(wall "$PY" "$BENCH" calibrate --rgb "$R/calibration/rgb.png" --thermal "$R/calibration/thermal.png" --out /tmp/calib_cv.json)")
  cal_ours+=("$(wall "$LIQ" real calibrate --rgb "$R/calibration/rgb.png" --thermal "$R/calibration/thermal.png" --out /tmp/calib_ours.json)")
done
for i in $(seq "$RUNS"); do
  rm -rf /tmp/cvbench
  imp_cv+=("$(wall "$PY" "$BENCH" import --rgb "$R/rgb" --thermal "$R/thermal" --calibration /tmp/calib_cv.json --out /tmp/cvbench --threads 2)")
  imp_ours+=("$(wall "$LIQ" real import --rgb "$R/rgb" --thermal "$R/thermal" --calibration "$RIG/calibration.json" --id bench --replace --out /tmp/realbench)")
done
# OpenCV pipeline with our homography (separates calibration from the rest of the pipeline)
rm -rf /tmp/cvbench_ourH
"$PY" "$BENCH" import --rgb "$R/rgb" --thermal "$R/thermal" --calibration "$RIG/calibration.json" --out /tmp/cvbench_ourH >>"$LOG" 2>&1

echo "load after: $(uptime)"
echo "--- log (last run of each) ---"; grep -E "calibrated|detector|frames" "$LOG" | tail -8
echo "--- wall seconds: median, then runs ---"
echo "calibrate opencv : $(median "${cal_cv[@]}")"
echo "calibrate ours   : $(median "${cal_ours[@]}")"
echo "import opencv    : $(median "${imp_cv[@]}")"
echo "import ours      : $(median "${imp_ours[@]}")"
"$PY" -c "import sys,statistics as s; a=s.median(map(float,sys.argv[1].split())); b=s.median(map(float,sys.argv[2].split())); print(f'import frames/s: opencv {90/a:.1f}, ours {90/b:.1f}; ours/opencv time {b/a:.2f}')" "${imp_cv[*]}" "${imp_ours[*]}"
echo "--- CPU seconds (user+sys) of each run ---"
awk '{k=$1; c[k]=c[k]" "($2+$3)} END {for (k in c) print k ":" c[k]}' "$CPU"
echo "--- accuracy ---"
"$PY" "$BENCH" eval --exact "$R/thermal.json" --opencv-calib /tmp/calib_cv.json --ours-calib /tmp/calib_ours.json \
  --opencv-labels /tmp/cvbench/labels --ours-labels /tmp/realbench/sequences/bench/labels --truth "$R/labels"
echo "--- opencv pipeline, our homography ---"
"$PY" "$BENCH" eval --exact "$R/thermal.json" --opencv-labels /tmp/cvbench_ourH/labels --truth "$R/labels"
