#!/usr/bin/env bash
# CI's check of deploy/slurm/: starts a single-node Slurm (local-cluster.sh), runs the whole
# pipeline on a tiny scenario as job arrays with dependencies, and checks that it gives what
# one process gives: the same datasets (the synth shards' union), the same map bytes, the same
# predictions and the same metrics as `koala synth` + `koala run --data`. Then a map straight
# from the floor model as a job array of chunk shards and its assembly (floor-map.sh): the bytes
# of one `koala map --from-floor`.
#
#   bash deploy/slurm/ci-check.sh [KOALA_BINARY]     # default target/debug/koala
set -euo pipefail
cd "$(dirname "$0")/../.."
koala=$(realpath "${1:-target/debug/koala}")
scenario=tests/data/tiny-resume.toml
method=sift-sift
status=0
bash deploy/slurm/local-cluster.sh || status=$?
if [ "$status" = 3 ]; then
  echo "ci-check.sh: SKIPPED: a single-node Slurm cannot be started on this machine (see above)" >&2
  exit 0
fi
[ "$status" = 0 ] || exit "$status"
export SLURM_CONF=/tmp/koala-slurm/slurm.conf
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

echo "== the pipeline on Slurm: synth and map as 2-task arrays, merge, localize and eval (afterok)"
if ! timeout 900 bash deploy/slurm/pipeline.sh --scenario "$scenario" --out "$out/slurm" --shards 2 \
    --method "$method" --koala "$koala" --wait; then
  echo "ci-check.sh: the Slurm pipeline failed; its logs:" >&2
  tail -n 20 "$out"/slurm/logs/*.log >&2 || true
  squeue >&2 || true
  exit 1
fi
[ "$(squeue -h | wc -l)" = 0 ] || { echo "ci-check.sh: jobs left in the queue" >&2; squeue >&2; exit 1; }

echo "== the same in one process"
"$koala" synth --scenario "$scenario" --out "$out/single/data" --jobs 2 2>/dev/null
"$koala" run --scenario "$scenario" --data "$out/single/data" --method "$method" --out "$out/single/run" 2>/dev/null >/dev/null

echo "== compare"
for f in "$out"/single/data/*.mcap; do
  name=$(basename "$f")
  shard=$(ls "$out"/slurm/data/shard-*/"$name")
  cmp "$f" "$shard"
done
cmp "$out/single/run/map.koalamap" "$out/slurm/map.koalamap"
# The predictions without their timing columns (extract_ms, knn_ms, ransac_ms: the last three).
diff <(cut -d, -f1-11 "$out/single/run/predictions.csv") <(cut -d, -f1-11 "$out/slurm/predictions.csv")
python3 - "$out/single/run/report.json" "$out/slurm/report.json" <<'PY'
import json, sys
def metrics(path):
    r = json.load(open(path))
    rows = r["runs"] + r["groups"] + [r["overall"]]
    return [(row["name"], row["metrics"]) for row in rows]
def close(x, y):
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(close(x[k], y[k]) for k in x)
    if isinstance(x, float) or isinstance(y, float):
        return abs(x - y) <= 1e-6
    return x == y
a, b = (metrics(p) for p in sys.argv[1:3])
# Counts exactly; errors to 1e-6 (koala eval reads the CSV's 9-decimal poses, koala run has
# the exact ones in memory).
assert len(a) == len(b) and all(n == m and close(x, y) for (n, x), (m, y) in zip(a, b)), \
    f"the metrics differ:\n{a}\n{b}"
assert any(m["tsr"] for _, m in a), "nothing localized: the comparison is vacuous"
PY
echo "ci-check.sh: the Slurm pipeline equals the single-process run (datasets, map bytes, predictions, metrics)"

echo "== the floor map on Slurm: 3 shards of 2-view chunks, then the assembly (afterok)"
if ! timeout 900 bash deploy/slurm/floor-map.sh --scenario "$scenario" --out "$out/slurm-floor" --shards 3 \
    --views-per-chunk 2 --koala "$koala" --wait; then
  echo "ci-check.sh: the Slurm floor map failed; its logs:" >&2
  tail -n 20 "$out"/slurm-floor/logs/*.log >&2 || true
  exit 1
fi
[ "$(ls "$out"/slurm-floor/chunks/*.koalachunk 2>/dev/null | wc -l)" -gt 3 ] \
  || { echo "ci-check.sh: the floor shards wrote too few chunks" >&2; ls -la "$out"/slurm-floor/chunks >&2; exit 1; }
"$koala" map --from-floor --scenario "$scenario" --out "$out/single/floor.koalamap" 2>/dev/null
cmp "$out/single/floor.koalamap" "$out/slurm-floor/floor.koalamap"
echo "ci-check.sh: the Slurm floor map equals the single-process floor map (map bytes)"
