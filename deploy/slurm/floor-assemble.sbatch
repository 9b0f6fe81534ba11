#!/usr/bin/env bash
# Assembles every shard's chunks into $OUT/floor.koalamap: the bytes of one unsharded `koala map
# --from-floor` (it reads the chunks as its checkpoints and renders none, unless a chunk is
# missing). Runs after every floor-shard task succeeded (afterok).
#SBATCH --job-name=koala-floor-assemble
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${SCENARIO:?} ${OUT:?} ${METHOD:?}"
read -r -a extra <<< "${FLOOR_ARGS:-}"
RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}" "$KOALA" map --from-floor --scenario "$SCENARIO" \
  --method "$METHOD" "${extra[@]}" --checkpoints "$OUT/chunks" --out "$OUT/floor.koalamap"
