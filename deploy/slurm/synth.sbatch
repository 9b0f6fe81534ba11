#!/usr/bin/env bash
# One task of the synth job array: the scenario's runs dealt to shard SLURM_ARRAY_TASK_ID of
# SLURM_ARRAY_TASK_COUNT, written to $OUT/data/shard-$SLURM_ARRAY_TASK_ID (koala synth resumes a
# rerun task, skipping its finished runs). Submitted by pipeline.sh, which sets KOALA, SCENARIO
# and OUT.
#SBATCH --job-name=koala-synth
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${SCENARIO:?} ${OUT:?} ${SLURM_ARRAY_TASK_ID:?} ${SLURM_ARRAY_TASK_COUNT:?}"
"$KOALA" synth --scenario "$SCENARIO" --out "$OUT/data/shard-$SLURM_ARRAY_TASK_ID" \
  --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --jobs "${SLURM_CPUS_PER_TASK:-1}"
