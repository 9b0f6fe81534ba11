#!/bin/bash
# The long experiments still under way, in order, each resumable (it skips what is done):
# the 144 m² column of Table 1, then the hall at 1 024 m². One command continues both, on a
# machine that kept out/ (the state of each is in its page under docs/experiments/):
#
#   (KOALA=out/koala-bin setsid nohup bash docs/experiments/continue.sh > out/continue.out 2>&1 &)
#
# KOALA as in each script (default `cargo run -q --`).
set -euo pipefail
cd "$(dirname "$0")/../.."
bash docs/experiments/paper-144m2-table1/run.sh all
bash docs/experiments/hall-1024m2/run.sh
