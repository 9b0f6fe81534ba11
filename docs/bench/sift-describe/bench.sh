#!/bin/bash
# SIFT description at other detectors' keypoints (session 30): the top octave built only up to
# the layers its keypoints read, and each window row's columns found by binary search.
# OLD against NEW in ABBA order, the 144 m² pass paused while it runs:
#  - the three SIFT-describing methods of the 144 m² pass (SEG-SIFT, CenSure-SIFT, SIFT-SIFT) on
#    a 4 × 0.1 m strip of its floor (678 views), 2 threads: wall time and the maps' bytes;
#  - `koala bench` (one thread a stage): the sift-sift and censure-sift extraction rows and
#    OpenCV's beside them.
# Usage: OLD=path/to/previous/koala NEW=path/to/new/koala bash docs/bench/sift-describe/bench.sh
mkdir -p /tmp/sift-describe && cd /tmp/sift-describe
P=$(pgrep -f "koala-bin map" | tr "\n" " ")
if [ -n "$P" ]; then kill -STOP $P; trap "kill -CONT $P" EXIT; fi
M=seg-sift,censure-sift,sift-sift
floor() {
  rm -rf out-$1
  /usr/bin/time -f "$1 wall=%e s user=%U s sys=%S s maxrss=%M KB" $2 map --from-floor --scenario paper-144m2 \
    --region 0,0,4,0.1 --method $M --views-per-chunk 169 --out out-$1 2>&1 | grep -E "wall="
  for f in out-$1/*.koalamap; do echo "$(sha256sum < $f | cut -c1-16) $(basename $f)"; done
}
bench() {
  KOALA_PYREF=/work/main/.venv/bin/python $2 bench --out /tmp/sift-describe/bench-$1 > /tmp/sift-describe/bench-$1.log 2>&1
  echo "== koala bench $1"
  grep -E "^\| (sift-sift extraction|censure-sift extraction|OpenCV SIFT|OpenCV StarDetector)" /tmp/sift-describe/bench-$1/bench.md
}
floor old-a "$OLD"; floor new-a "$NEW"; floor new-b "$NEW"; floor old-b "$OLD"
bench old-a "$OLD"; bench new-a "$NEW"; bench new-b "$NEW"; bench old-b "$OLD"
