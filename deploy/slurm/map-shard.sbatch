#!/usr/bin/env bash
# One task of the map job array: the placed keypoints of the mapping datasets dealt to shard
# SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT, one part file per dataset in $OUT/parts (a rerun
# task keeps its finished parts). Runs after every synth task succeeded (afterok).
#SBATCH --job-name=koala-map
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${SCENARIO:?} ${OUT:?} ${METHOD:?} ${SLURM_ARRAY_TASK_ID:?} ${SLURM_ARRAY_TASK_COUNT:?}"
mapfile -t datasets < <("$KOALA" scenario runs "$SCENARIO" --kind mapping $(printf -- '--data %s ' "$OUT"/data/shard-*))
RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}" "$KOALA" map --method "$METHOD" \
  --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --out "$OUT/parts" --dataset "${datasets[@]}"
