#!/usr/bin/env bash
# One task of the floor-map job array: the chunks of views c with c % SLURM_ARRAY_TASK_COUNT =
# SLURM_ARRAY_TASK_ID of `koala map --from-floor`, rendered and described into $OUT/chunks (a
# rerun task keeps its finished chunks, each written atomically with its checksum). Submitted by
# floor-map.sh, which sets KOALA, SCENARIO, OUT, METHOD and FLOOR_ARGS (--region, --views-per-chunk).
#SBATCH --job-name=koala-floor
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${SCENARIO:?} ${OUT:?} ${METHOD:?} ${SLURM_ARRAY_TASK_ID:?} ${SLURM_ARRAY_TASK_COUNT:?}"
read -r -a extra <<< "${FLOOR_ARGS:-}"
RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}" "$KOALA" map --from-floor --scenario "$SCENARIO" \
  --method "$METHOD" "${extra[@]}" --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" --out "$OUT/chunks"
