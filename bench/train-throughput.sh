#!/usr/bin/env bash
# Training throughput: `liquids train` (burn, flex CPU backend) against `python -m
# liquids.torch.train` (PyTorch) on the same recipe, one after the other, and the PyTorch
# trainer on 1 and 2 DDP processes (gloo) with the same global batch. Iterations per second
# are each run's own (metrics.jsonl's its_per_s at its last iteration: the loop's rate,
# without start-up).
#
#   bench/train-throughput.sh DATASET_160x120 DATASET_400x300 [ITERATIONS]
#
# Recipes: CNN batch 4; MF-CNN window 4, batch 2; LSTM-CNN unroll 12, batch 2 (E1, detection,
# lr 1e-3, 2 decoding workers; even batches so that two processes split them). The second dataset at 400x300 (the
# paper's size) can be made with `liquids generate --preset FILE.toml` from `liquids generate
# --print-preset quick` with width 400, height 300 and a few sequences. Needs the package and
# torch in the python3 on PATH (or PYTHON=...). Prints one table row per network and size.
# Threads: the Rust trainer uses every core; the PyTorch trainer torch's default (every core)
# on one process, OMP_NUM_THREADS=1 per process on two.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
d160="$1"; d400="$2"; its="${3:-40}"
bin="${LIQUIDS:-$here/../target/release/liquids}"
py="${PYTHON:-python3}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
rate() { python3 -c "import json,sys; print('%.3f' % json.loads(open(sys.argv[1]).read().splitlines()[-1])['its_per_s'])" "$1/metrics.jsonl"; }
echo "| network | size | liquids train, it/s | PyTorch trainer, 1 process, it/s | ratio (ours / PyTorch) | PyTorch, 2 DDP processes, it/s | 2 / 1 process |"
echo "|---|---|---|---|---|---|---|"
for size in 160 400; do
  ds="$d160"; [ "$size" = 400 ] && ds="$d400"
  for net in cnn mfcnn lstm; do
    case "$net" in
      cnn) r=(--model cnn --batch 4) ;;
      mfcnn) r=(--model mfcnn --window 4 --batch 2) ;;
      lstm) r=(--model lstm --unroll 12 --bptt 12 --batch 2) ;;
    esac
    common=(--task detection --dataset "$ds" --split e1 --iterations "$its" --lr 1e-3 --checkpoint-every 100000 --seed 0 "${r[@]}")
    rm -rf "$work"/r "$work"/p1 "$work"/p2
    "$bin" --quiet train "${common[@]}" --out "$work/r" >/dev/null
    "$py" -m liquids.torch.train --quiet "${common[@]}" --workers 2 --out "$work/p1" >/dev/null
    OMP_NUM_THREADS=1 "$py" -m torch.distributed.run --standalone --nproc-per-node 2 -m liquids.torch.train --quiet \
      "${common[@]}" --workers 1 --out "$work/p2" >/dev/null 2>&1
    a=$(rate "$work/r"); b=$(rate "$work/p1"); c=$(rate "$work/p2")
    echo "| $net | $( [ "$size" = 160 ] && echo 160x120 || echo 400x300 ) | $a | $b | $(python3 -c "print('%.2f' % ($a/$b))") | $c | $(python3 -c "print('%.2f' % ($c/$b))") |"
  done
done
