#!/bin/bash
# Floor-map render order, old against new in ABBA order on a 2 x 0.6 m region of the hall
# (1 881 SEG-SIM-3 views, 57 columns x 33 rows), 2 threads, chunks of 3 rows (171 views, the
# hall's 2 703 before) and 15 rows (855). Session 29: OLD was 03d3a80's binary (tasks of 24
# views in band order, per-thread caches of one view's tiles), NEW the strips. Output: bench.txt.
# Usage: OLD=path/to/previous/koala NEW=path/to/new/koala bash docs/bench/floor-strips/bench.sh (pauses a running
# `koala-bin map` pass while it runs, and resumes it at the end).
mkdir -p /tmp/floor-strips && cd /tmp/floor-strips
P=$(pgrep -f "koala-bin map" | tr "\n" " ")
if [ -n "$P" ]; then kill -STOP $P; trap "kill -CONT $P" EXIT; fi
run() { # name binary chunk
  rm -rf out-$1
  /usr/bin/time -f "$1 chunk=$3 wall=%e s user=%U s sys=%S s maxrss=%M KB" $2 map --from-floor --scenario hall-10000m2 \
    --region 0,0,2,0.6 --method seg-sim-3 --views-per-chunk $3 --out out-$1.koalamap 2>&1 | grep -E "floor tiles|wall=|^map" 
  sha256sum out-$1.koalamap
}
run old-171-a "$OLD" 171
run new-171-a "$NEW" 171
run new-855-a "$NEW" 855
run old-855-a "$OLD" 855
run new-855-b "$NEW" 855
run new-171-b "$NEW" 171
run old-171-b "$OLD" 171
