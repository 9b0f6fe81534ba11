#!/bin/bash
# Copies the 144 m² column's finished reports from out/f144 into this folder: each method's
# eval-METHOD.json and .md, its predictions gzipped, and, once all nine are there, the paper's
# Figure 8 over them (fig8.svg and its table fig8.md, `koala chart`). A method whose report is
# not finished is named and skipped, so it can run at any point of run.sh; run it again later.
# It writes files only: commit them after reading them.
#
#   KOALA=out/koala-bin bash docs/experiments/paper-144m2-table1/publish.sh
# (OUT and T override the folders read and written.)
set -euo pipefail
cd "$(dirname "$0")/../../.."
KOALA=${KOALA:-cargo run -q --}
OUT=${OUT:-out/f144}
T=${T:-docs/experiments/paper-144m2-table1}
# Table 1's rows and the two ablations, in the 36 m² chart's order, as NAME=method.
ROWS=(SIFT-SIFT=sift-sift CenSure-SIFT=censure-sift SIFT-SIM-3=sift-sim-3 SEG-SIM-1=seg-sim-1
  SEG-SIM-2=seg-sim-2 SEG-SIM-3=seg-sim-3 "SEG-SIM-3 learned rotation=seg-sim-3-learned-rotation"
  "SEG-SIM-3 learned rotation + RGB=seg-sim-3-rgb-learned-rotation" SEG-SIFT=seg-sift)
chart=()
missing=0
for row in "${ROWS[@]}"; do
  m=${row#*=}
  if [ ! -f "$OUT/eval-$m.json" ]; then
    echo "not finished: $m (no $OUT/eval-$m.json)"
    missing=$((missing + 1))
    continue
  fi
  cp "$OUT/eval-$m.json" "$OUT/eval-$m.md" "$T/"
  gzip -9 -n -c "$OUT/pred-$m.csv" > "$T/pred-$m.csv.gz"
  echo "copied: $m"
  chart+=("${row%%=*}=$T/eval-$m.json")
done
if [ "$missing" = 0 ]; then
  $KOALA chart --out "$T/fig8.svg" \
    --title "Table 1's methods on the nested 4, 36 and 144 m² runs, 144 m² floor maps: TSR" "${chart[@]}"
  echo "drawn: $T/fig8.svg and $T/fig8.md"
else
  echo "$missing of ${#ROWS[@]} reports not finished: no chart yet"
fi
