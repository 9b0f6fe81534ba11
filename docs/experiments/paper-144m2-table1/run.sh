#!/bin/bash
# Every row of the paper's Table 1 and both ablations at 144 m² (issue 15), resumable: run it
# again, after a kill or in a later session, and it goes on where it stopped. Each step is
# skipped when its output is already there; the one pass over the views keeps its finished
# chunks under out/f144/chunks/METHOD/ and renders only the chunks that are missing.
#
#   bash docs/experiments/paper-144m2-table1/run.sh          # everything
#   bash docs/experiments/paper-144m2-table1/run.sh views    # only the views' chunks (the long part)
#
# KOALA names the koala command (default: `cargo run -q --`), for example a copied binary, so
# that rebuilding the tree does not stop a pass: KOALA=out/koala-bin bash …/run.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
KOALA=${KOALA:-cargo run -q --}
OUT=out/f144
mkdir -p "$OUT"
RUNS=""
for area in 4m2 36m2 144m2; do for r in a b c d; do RUNS="$RUNS,eval-$area-$r"; done; done
RUNS=${RUNS#,}
DATASETS=$(for r in ${RUNS//,/ }; do printf 'out/e144/%s.mcap ' "$r"; done)
SEG="seg-sim-1 seg-sim-2 seg-sim-3 seg-sift seg-sim-3-learned-rotation seg-sim-3-rgb-learned-rotation"
SIFT="sift-sift sift-sim-3 censure-sift"

# The 12 evaluation runs of paper-144m2-s4 (10 812 frames): those missing.
datasets() {
  local need=""
  for r in ${RUNS//,/ }; do [ -f "out/e144/$r.mcap" ] || need="$need,$r"; done
  if [ -n "$need" ]; then
    $KOALA synth --scenario docs/experiments/paper-144m2-s4.toml --jobs 2 --out out/e144 --runs "${need#,}"
  fi
}

# Localizes the 12 runs against $1's map ($2) and writes its report.
localize_eval() {
  local m=$1 map=$2
  if [ ! -f "$OUT/pred-$m.csv" ]; then
    /usr/bin/time -v $KOALA localize --map "$map" --dataset $DATASETS --out "$OUT/pred-$m.csv.part" \
      > "$OUT/localize-$m.log" 2>&1
    mv "$OUT/pred-$m.csv.part" "$OUT/pred-$m.csv"
  fi
  [ -f "$OUT/eval-$m.json" ] ||
    $KOALA eval --method "$m" --predictions "$OUT/pred-$m.csv" --dataset $DATASETS --out "$OUT/eval-$m.json"
}

# One pass fills the chunks of all nine maps (`--shard 0/1`: no map is assembled): each view is
# rendered once, SEG runs once for the seven methods that use it and SIFT detection once for
# SIFT-SIFT and SIFT-SIM-3. 436 chunks of 507 views; a chunk kept for some methods is rendered
# again only for the others.
views() {
  local all=1
  for m in $SEG $SIFT; do [ -f "$OUT/maps/$m.koalamap" ] || all=0; done
  if [ $all = 0 ]; then
    /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 \
      --method "$(echo $SEG $SIFT | tr ' ' ,)" --views-per-chunk 507 --shard 0/1 --out "$OUT/chunks" \
      >> "$OUT/map-views.log" 2>&1
  fi
}

# Assembles method $1's map alone from its own chunks (no view is rendered: they are all kept),
# so that the nine maps are never in memory together. CenSure-SIFT's (about 20 M 128-d points:
# at the 36 m² localization's 1.56 kB a point, over 30 GB to localize as a full map, more than
# this machine's 23 GB) is written compact (IVF-SQ8 codes, memory-mapped); the others are full.
assemble() {
  local m=$1 compact=""
  [ "$m" = censure-sift ] && compact=--compact
  mkdir -p "$OUT/maps"
  [ -f "$OUT/maps/$m.koalamap" ] ||
    /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 --method "$m" \
      --views-per-chunk 507 --checkpoints "$OUT/chunks/$m" $compact --out "$OUT/maps/$m.koalamap" \
      >> "$OUT/map-assemble.log" 2>&1
}

finish() {
  for m in "$@"; do assemble "$m"; localize_eval "$m" "$OUT/maps/$m.koalamap"; done
}

# Parsed whole before it runs, so that editing this file cannot change a pass under way.
main() {
  case "${1:-all}" in
    all) datasets; views; finish $SEG $SIFT ;;
    views) datasets; views ;;
    *) echo "usage: $0 [all|views]" >&2; exit 2 ;;
  esac
}
main "$@"; exit $?
