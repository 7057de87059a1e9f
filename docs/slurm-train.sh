#!/usr/bin/env bash
#SBATCH --job-name=liquids-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --output=%x-%j.log
# Train one network of a liquids dataset on a Slurm cluster with PyTorch DDP: one srun task per
# node, each starting torchrun with one process per GPU, all meeting at the first node
# (c10d rendezvous); `python -m liquids.torch.train` writes the run directory from rank 0.
#
#   sbatch docs/slurm-train.sh RUN_DIR TRAINER_FLAGS...
#   sbatch --nodes 4 docs/slurm-train.sh /shared/runs/e1-cnn --model cnn --task detection \
#       --dataset /shared/datasets/paper --split e1 --iterations 61000 --batch 32 --lr 1e-4
#   sbatch docs/slurm-train.sh /shared/runs/e1-lstm --model lstm --task detection \
#       --dataset /shared/datasets/paper --split e1 --iterations 61000 --batch 5 --init /shared/runs/e1-cnn
#
# RUN_DIR on a shared file system. --batch is the global batch: nodes x GPUs must divide it
# (the trainer says so before it starts). Submitting the same line again after a pre-emption or
# a time limit resumes the run from its latest checkpoint (`--resume RUN_DIR`; only --iterations
# is read then). Chain the networks that start from another's weights with
# `sbatch --dependency=afterok:JOBID`. Then score with `liquids eval --run RUN_DIR --dataset
# DATASET --split e1`, or copy the runs into an experiment directory's runs/.
#
# Environment: PYTHON (the interpreter with `liquids` and torch installed; python3),
# DEVICE (cuda; cpu for gloo on CPU nodes), NPROC (processes per node; the node's GPUs),
# PORT (the rendezvous port, 29500).
set -euo pipefail
run="$1"; shift
python="${PYTHON:-python3}"
head=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
if [ -f "$run/latest.json" ]; then
  mode=(--resume "$run")
  for ((i = 1; i <= $#; i++)); do
    if [ "${!i}" = "--iterations" ]; then j=$((i + 1)); mode+=(--iterations "${!j}"); fi
  done
else
  mode=("$@" --out "$run")
fi
export PYTHON_BIN="$python" RDZV="$head:${PORT:-29500}" DEVICE="${DEVICE:-cuda}"
srun --kill-on-bad-exit=1 bash -c '
  nproc="${NPROC:-${SLURM_GPUS_ON_NODE:-$(nvidia-smi -L 2>/dev/null | wc -l)}}"
  exec "$PYTHON_BIN" -m torch.distributed.run --nnodes "$SLURM_JOB_NUM_NODES" --nproc-per-node "$nproc" \
    --rdzv-backend c10d --rdzv-endpoint "$RDZV" --rdzv-id "$SLURM_JOB_ID" \
    -m liquids.torch.train --quiet --device "$DEVICE" "$@"' liquids-train "${mode[@]}"
