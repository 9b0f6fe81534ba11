#!/bin/bash
# The hall at 1 024 m² (issue 16), resumable: run it again, after a kill or in a later session
# on a machine that kept out/, and it goes on where it stopped. Each step is skipped when its
# output is already there; the map keeps its finished chunks (15 rows of 901 views each) in
# out/hall1024/chunks and renders only those that are missing, then assembles the compact map.
#
#   bash docs/experiments/hall-1024m2/run.sh
#
# KOALA names the koala command (default: `cargo run -q --`), for example a copied binary, so
# that rebuilding the tree does not stop the build: KOALA=out/koala-bin bash …/run.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
KOALA=${KOALA:-cargo run -q --}
OUT=out/hall1024
mkdir -p "$OUT/eval"
RUNS=eval-4m2-a,eval-4m2-b,eval-144m2-a,eval-144m2-b,eval-1024m2-a,eval-1024m2-b,eval-1024m2-worn
DATASETS=$(for r in ${RUNS//,/ }; do printf '%s/eval/%s.mcap ' "$OUT" "$r"; done)

# The 7 evaluation runs (6 307 frames): those missing.
datasets() {
  local need=""
  for r in ${RUNS//,/ }; do [ -f "$OUT/eval/$r.mcap" ] || need="$need,$r"; done
  if [ -n "$need" ]; then
    $KOALA synth --scenario docs/experiments/hall-1024m2.toml --jobs 2 --out "$OUT/eval" --runs "${need#,}"
  fi
}

# SEG-SIM-3's compact map of the first 32 × 32 m, straight from the floor model. The chunk
# size is part of the chunks' key: it must not change until the map is finished.
map() {
  [ -f "$OUT/floor-compact.koalamap" ] ||
    /usr/bin/time -v $KOALA map --from-floor --scenario hall-10000m2 --region 0,0,32,32 --method seg-sim-3 \
      --checkpoints "$OUT/chunks" --views-per-chunk 13515 --compact --out "$OUT/floor-compact.koalamap" \
      >> "$OUT/map.log" 2>&1
}

localize_eval() {
  if [ ! -f "$OUT/pred.csv" ]; then
    /usr/bin/time -v $KOALA localize --map "$OUT/floor-compact.koalamap" --dataset $DATASETS \
      --out "$OUT/pred.csv.part" > "$OUT/localize.log" 2>&1
    mv "$OUT/pred.csv.part" "$OUT/pred.csv"
  fi
  [ -f "$OUT/eval.json" ] ||
    $KOALA eval --method seg-sim-3 --predictions "$OUT/pred.csv" --dataset $DATASETS --out "$OUT/eval.json"
}

# Parsed whole before it runs, so that editing this file cannot change a build under way.
main() { datasets; map; localize_eval; }
main "$@"; exit $?
