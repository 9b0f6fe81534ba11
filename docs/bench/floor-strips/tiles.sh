#!/bin/bash
# koala bench (camera rows) and the hall floor map, 03d3a80 (OLD) against this session's (NEW), ABBA.
# Usage: OLD=path/to/previous/koala NEW=path/to/new/koala bash docs/bench/floor-strips/tiles.sh
mkdir -p /tmp/kb && cd /tmp/kb
P=$(pgrep -f "koala-bin map" | tr "\n" " ")
if [ -n "$P" ]; then kill -STOP $P; trap "kill -CONT $P" EXIT; fi
bench() { $2 bench --no-opencv --out /tmp/kb/$1 > /tmp/kb/$1.log 2>&1; echo "== $1"; grep -E "^\| (camera model, full|  floor tiles|  exposure|koala synth end to end)" /tmp/kb/$1/bench.md | head -5; }
floor() {
  rm -f out-$1.koalamap
  /usr/bin/time -f "$1 chunk=$3 wall=%e s user=%U s maxrss=%M KB" $2 map --from-floor --scenario hall-10000m2 \
    --region 0,0,2,0.6 --method seg-sim-3 --views-per-chunk $3 --out out-$1.koalamap 2>&1 | grep -E "floor tiles|wall="
  sha256sum out-$1.koalamap
}
bench old-a "$OLD"; bench new-a "$NEW"; bench new-b "$NEW"; bench old-b "$OLD"
floor old-171-a "$OLD" 171; floor new-855-a "$NEW" 855; floor new-855-b "$NEW" 855; floor old-171-b "$OLD" 171
