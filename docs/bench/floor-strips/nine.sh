#!/bin/bash
# The 144 m² pass's nine methods on a 4 x 0.1 m strip (678 views, chunks of 1.5 rows), OLD against NEW, ABBA.
# Usage: OLD=path/to/previous/koala NEW=path/to/new/koala bash docs/bench/floor-strips/nine.sh
mkdir -p /tmp/nine && cd /tmp/nine
P=$(pgrep -f "koala-bin map" | tr "\n" " ")
if [ -n "$P" ]; then kill -STOP $P; trap "kill -CONT $P" EXIT; fi
M=seg-sim-1,seg-sim-2,seg-sim-3,seg-sift,seg-sim-3-learned-rotation,seg-sim-3-rgb-learned-rotation,sift-sift,sift-sim-3,censure-sift
run() {
  rm -rf out-$1
  /usr/bin/time -f "$1 wall=%e s user=%U s sys=%S s maxrss=%M KB" $2 map --from-floor --scenario paper-144m2 \
    --region 0,0,4,0.1 --method $M --views-per-chunk 169 --out out-$1 2>&1 | grep -E "floor tiles|wall="
  cat out-$1/*.koalamap | sha256sum
}
run old-a "$OLD"; run new-a "$NEW"; run new-b "$NEW"; run old-b "$OLD"
