#!/usr/bin/env bash
# Localizes every evaluation dataset against the merged map with the scenario's [estimate]
# (stored in the datasets), then evaluates: $OUT/predictions.csv and $OUT/report.json (+ .md).
# Runs after the merge succeeded (afterok).
#SBATCH --job-name=koala-localize
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${KOALA:?} ${SCENARIO:?} ${OUT:?}"
mapfile -t datasets < <("$KOALA" scenario runs "$SCENARIO" --kind evaluation $(printf -- '--data %s ' "$OUT"/data/shard-*))
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
"$KOALA" localize --map "$OUT/map.koalamap" --dataset "${datasets[@]}" --out "$OUT/predictions.csv"
"$KOALA" eval --predictions "$OUT/predictions.csv" --dataset "${datasets[@]}" --out "$OUT/report.json"
