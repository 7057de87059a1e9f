#!/usr/bin/env bash
# A/B diagnosis of E1 detection on the quick dataset (issue 15, item 1): which training
# factors move held-out F1. One factor changed at a time against the quick preset's CNN
# (batch 4, lr 1e-3, 120 iterations, loss weights 1.0/0.1, full frames). Each run is scored
# on the whole E1 test split (liquids eval) and, while it trains, on the fixed held-out
# subset every 60 iterations (curves.png).
# Usage: run.sh BIN DATASET OUT      (DATASET: out/quick/dataset of `experiment all --preset quick`)
set -euo pipefail
L="$1"; D="$2"; O="$3"; mkdir -p "$O"
base=(--task detection --dataset "$D" --eval-every 60 --checkpoint-every 120)
split=e1   # the experiment a run trains and is scored on (changed below for E2)
q=(--batch 4 --lr 1e-3)   # the quick preset's
run() {
  local name="$1" model="$2"; shift 2
  local t0=$(date +%s.%N)
  if [ ! -f "$O/$name/run/config.json" ]; then
    "$L" --quiet train --model "$model" --split "$split" "${base[@]}" "$@" --out "$O/$name/run" > "$O/$name.train.log" 2>&1
  fi
  "$L" --quiet eval --run "$O/$name/run" --dataset "$D" --split "$split" --task detection --videos 0 --bootstrap 1000 --out "$O/$name/eval" > "$O/$name.eval.log" 2>&1
  local t1=$(date +%s.%N)
  python3 - "$O/$name" "$(echo "$t1 - $t0" | bc)" <<'PY'
import json, sys
d, secs = sys.argv[1], float(sys.argv[2])
s = json.load(open(f"{d}/eval/summary.json"))
b = json.load(open(f"{d}/eval/bootstrap.json"))
f1 = {x["slack"]: x["best_f1"] for x in s["slacks"]}
ci = {x["slack"]: x["best_f1"] for x in b}
half = {x["slack"]: (x["precision_at_half"], x["recall_at_half"]) for x in s["slacks"]}
seqs = json.load(open(f"{d}/eval/sequences.json"))
print(json.dumps({"run": d.split("/")[-1], "f1_slack2": f1[2.0], "ci95": ci[2.0],
                  "p_r_at_half": half[2.0], "test_sequences": len(seqs), "seconds": round(secs, 1)}))
PY
}
run baseline cnn    --iterations 120 "${q[@]}"
run iters480 cnn    --iterations 480 "${q[@]}"
run lr1e-4 cnn      --iterations 120 --batch 4 --lr 1e-4
run lr3e-3 cnn      --iterations 120 --batch 4 --lr 3e-3
run loss1to1 cnn    --iterations 120 "${q[@]}" --loss-weights 1.0,1.0
run loss1to03 cnn   --iterations 120 "${q[@]}" --loss-weights 1.0,0.3
run batch16 cnn     --iterations 120 --batch 16 --lr 1e-3
# The paper's recipe: crop pre-training (160x160 crops around liquid; at 160x120 a crop is
# the frame padded), then full frames from the crop weights.
run crops120 cnn    --iterations 120 "${q[@]}" --crops
run crops-then-full cnn --iterations 120 "${q[@]}" --init "$O/crops120/run"
# The LSTM-CNN (the quick preset's: unroll 6, batch 1, lr 1e-3), which stays at "all liquid".
lq=(--unroll 6 --bptt 6 --batch 1)
run lstm-baseline lstm --iterations 120 "${lq[@]}" --lr 1e-3
run lstm-lr1e-4   lstm --iterations 120 "${lq[@]}" --lr 1e-4
run lstm-iters480 lstm --iterations 480 "${lq[@]}" --lr 1e-3
# The paper's init chain: the LSTM-CNN's trunk from a trained CNN (here the 480-iteration one).
run lstm-from-cnn lstm --iterations 120 "${lq[@]}" --lr 1e-3 --init "$O/iters480/run"
run lstm-unroll12-batch2 lstm --iterations 120 --unroll 12 --bptt 12 --batch 2 --lr 1e-3
# The init chain for the other networks (fourth pass): the MF-CNN (the quick preset's window 4,
# batch 1) from scratch and from the 480-iteration CNN; the LSTM-CNN from that CNN for longer;
# and E2's multi-view LSTM-CNN from scratch and from E1's CNN.
run mfcnn-baseline mfcnn --iterations 120 --window 4 --batch 1 --lr 1e-3
run mfcnn-from-cnn mfcnn --iterations 120 --window 4 --batch 1 --lr 1e-3 --init "$O/iters480/run"
run lstm-from-cnn-240 lstm --iterations 240 "${lq[@]}" --lr 1e-3 --init "$O/iters480/run"
split=e2
run e2-lstm-baseline lstm --iterations 120 "${lq[@]}" --lr 1e-3
run e2-lstm-from-e1-cnn lstm --iterations 120 "${lq[@]}" --lr 1e-3 --init "$O/iters480/run"
