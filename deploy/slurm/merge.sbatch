#!/usr/bin/env bash
# Joins every map shard's parts and clusters them across shard borders: $OUT/map.koalamap, the
# bytes of an unsharded `koala map`. Runs after every map task succeeded (afterok).
#SBATCH --job-name=koala-merge
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${OUT:?}"
"$KOALA" map merge --parts "$OUT/parts" --out "$OUT/map.koalamap"
