#!/bin/bash
# Every row of the paper's Table 1 and both ablations at 144 m² (issue 15), resumable: run it
# again, after a kill or in a later session, and it goes on where it stopped. Each step is
# skipped when its output is already there; the map passes keep their finished chunks of views
# under out/f144/ and render only the chunks that are missing.
#
#   bash docs/experiments/paper-144m2-table1/run.sh            # everything
#   bash docs/experiments/paper-144m2-table1/run.sh seg        # SEG-SIM-1/2/3, SEG-SIFT, ablations
#   bash docs/experiments/paper-144m2-table1/run.sh sift       # SIFT-SIFT, SIFT-SIM-3, CenSure-SIFT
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

seg() {
  # One pass: each view rendered once, SEG run once for all six (436 chunks of 507 views).
  local all=1
  for m in $SEG; do [ -f "$OUT/maps/$m.koalamap" ] || all=0; done
  if [ $all = 0 ]; then
    /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 \
      --method "${SEG// /,}" --views-per-chunk 507 --checkpoints "$OUT/chunks" --out "$OUT/maps" \
      >> "$OUT/map-seg.log" 2>&1
  fi
  for m in $SEG; do localize_eval "$m" "$OUT/maps/$m.koalamap"; done
}

sift() {
  # One pass fills the chunks of all three (SIFT detected once for SIFT-SIFT and SIFT-SIM-3);
  # each map is then assembled alone from its own chunks, so that the three are never in memory
  # together. CenSure-SIFT's map (about 20 M 128-d points, over 30 GB to localize as a full
  # map) is written compact (i8 codes, memory-mapped); the other two are full maps.
  local c="$OUT/chunks-sift"
  if [ ! -f "$OUT/maps-sift/sift-sift.koalamap" ] || [ ! -f "$OUT/maps-sift/sift-sim-3.koalamap" ] ||
     [ ! -f "$OUT/maps-sift/censure-sift.koalamap" ]; then
    /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 \
      --method "${SIFT// /,}" --views-per-chunk 507 --shard 0/1 --out "$c" >> "$OUT/map-sift.log" 2>&1
  fi
  mkdir -p "$OUT/maps-sift"
  for m in sift-sift sift-sim-3; do
    [ -f "$OUT/maps-sift/$m.koalamap" ] ||
      /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 --method "$m" \
        --views-per-chunk 507 --checkpoints "$c/$m" --out "$OUT/maps-sift/$m.koalamap" >> "$OUT/map-sift.log" 2>&1
  done
  [ -f "$OUT/maps-sift/censure-sift.koalamap" ] ||
    /usr/bin/time -v $KOALA map --from-floor --scenario paper-144m2 --region 0,0,12,12 --method censure-sift \
      --views-per-chunk 507 --checkpoints "$c/censure-sift" --compact --out "$OUT/maps-sift/censure-sift.koalamap" \
      >> "$OUT/map-sift.log" 2>&1
  for m in $SIFT; do localize_eval "$m" "$OUT/maps-sift/$m.koalamap"; done
}

# Parsed whole before it runs, so that editing this file cannot change a pass under way.
main() {
  case "${1:-all}" in
    seg) datasets; seg ;;
    sift) datasets; sift ;;
    all) datasets; seg; sift ;;
    *) echo "usage: $0 [seg|sift|all]" >&2; exit 2 ;;
  esac
}
main "$@"; exit $?
