#!/usr/bin/env bash
# The whole koala pipeline as Slurm jobs: a synth job array, a map job array that depends on it
# (afterok), a merge job, then localization and evaluation.
#
#   deploy/slurm/pipeline.sh --scenario SCENARIO --out DIR [--shards N] [--method M] [--koala BIN] [--wait]
#
# Every task is a koala command with files in and out, so a failed task is rerun alone
# (`scontrol requeue`, or submit the same array index again) and resumes its own work. OUT must
# be on a file system every node sees. The job ids are printed, one a line: synth, map, merge,
# localize. --wait blocks until the last job ends and fails unless it completed.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
shards=2 method=seg-sim-3 koala=$(command -v koala || true) wait=() scenario="" out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --shards) shards=$2; shift 2 ;;
    --method) method=$2; shift 2 ;;
    --koala) koala=$2; shift 2 ;;
    --wait) wait=(--wait); shift ;;
    *) echo "pipeline.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -n "$scenario" ] && [ -n "$out" ] || { echo "pipeline.sh: --scenario and --out are required" >&2; exit 2; }
[ -x "$koala" ] || { echo "pipeline.sh: no koala binary (--koala BIN, or koala on PATH)" >&2; exit 2; }
[[ "$shards" =~ ^[1-9][0-9]*$ ]] || { echo "pipeline.sh: --shards must be a positive integer" >&2; exit 2; }
# Scenario files are read by the jobs: give them an absolute path (a built-in name stays as is).
[ -f "$scenario" ] && scenario=$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")
mkdir -p "$out/logs"
out=$(cd "$out" && pwd)
export KOALA="$koala" SCENARIO="$scenario" OUT="$out" METHOD="$method"
submit() { sbatch --parsable --export=ALL --chdir="$out" "$@"; }
synth=$(submit --array="0-$((shards - 1))" --output="$out/logs/synth-%a.log" "$here/synth.sbatch")
map=$(submit --array="0-$((shards - 1))" --kill-on-invalid-dep=yes --dependency="afterok:$synth" --output="$out/logs/map-%a.log" "$here/map-shard.sbatch")
merge=$(submit --kill-on-invalid-dep=yes --dependency="afterok:$map" --output="$out/logs/merge.log" "$here/merge.sbatch")
localize=$(submit --kill-on-invalid-dep=yes --dependency="afterok:$merge" --output="$out/logs/localize.log" "$here/localize.sbatch")
echo "$synth"; echo "$map"; echo "$merge"; echo "$localize"
[ ${#wait[@]} -gt 0 ] || exit 0
# --wait: until the last job leaves the queue, then its state decides (a failed task cancels
# the jobs that depend on it, so a failure anywhere ends here too).
while [ -n "$(squeue -h -j "$localize" 2>/dev/null)" ]; do sleep 2; done
state=$(scontrol show job "$localize" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -1 | cut -d= -f2)
if [ "$state" != COMPLETED ]; then
  echo "pipeline.sh: the localize job $localize ended ${state:-unknown}; the jobs:" >&2
  for id in "$synth" "$map" "$merge" "$localize"; do
    scontrol show job "$id" 2>/dev/null | grep -o 'JobId=[0-9_]* \|JobState=[A-Z_]*\|Reason=[^ ]*' | paste -sd' ' >&2 || true
  done
  echo "logs: $out/logs" >&2
  exit 1
fi
