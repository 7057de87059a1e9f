#!/usr/bin/env bash
# Generate a liquids dataset on a Slurm cluster: an array job for the simulations, then a
# dependent array job for the renders. Every task takes the slice SLURM_ARRAY_TASK_ID of
# SLURM_ARRAY_TASK_COUNT (liquids reads both); all write into one shared directory.
#
#   docs/slurm-generate.sh /shared/datasets/paper paper 100
#
# Arguments: dataset directory on a shared file system, preset (quick, paper or FILE.toml),
# number of tasks. A task that is pre-empted or killed can simply be resubmitted: finished
# simulations and sequences are skipped, partial ones redone. Check the result with
# `liquids dataset verify DATASET` (and `--repair`).
set -euo pipefail
dataset="$1"; preset="${2:-paper}"; tasks="${3:-100}"
bin="${LIQUIDS:-liquids}"
mkdir -p "$dataset/logs"

# 81 simulations: no more tasks than simulations are useful in this phase.
sim_tasks=$(( tasks < 81 ? tasks : 81 ))
sims=$(sbatch --parsable \
  --job-name=liquids-sims --array=0-$((sim_tasks - 1)) \
  --cpus-per-task=2 --mem=4G --time=04:00:00 \
  --output="$dataset/logs/sims-%a.log" \
  --wrap="$bin --quiet generate --preset $preset --phase sims --out $dataset")

# Renders start when every simulation is done.
sbatch --dependency=afterok:"$sims" \
  --job-name=liquids-renders --array=0-$((tasks - 1)) \
  --cpus-per-task=2 --mem=4G --time=12:00:00 \
  --output="$dataset/logs/renders-%a.log" \
  --wrap="$bin --quiet generate --preset $preset --phase renders --out $dataset"
