#!/usr/bin/env bash
# A map straight from the floor model (`koala map --from-floor`) as Slurm jobs: a job array of
# chunk shards, then the assembly (afterok).
#
#   deploy/slurm/floor-map.sh --scenario SCENARIO --out DIR [--shards N] [--method M]
#       [--region x0,y0,x1,y1] [--views-per-chunk V] [--koala BIN] [--wait]
#
# Each task renders its chunks into OUT/chunks and keeps what it finished, so a failed task is
# rerun alone (`scontrol requeue JOBID_INDEX`) and resumes. OUT must be on a file system every
# node sees. The job ids are printed, one a line: shards, assembly. --wait blocks until the
# assembly ends and fails unless it completed.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
shards=2 method=seg-sim-3 koala=$(command -v koala || true) wait=0 scenario="" out="" floor_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --shards) shards=$2; shift 2 ;;
    --method) method=$2; shift 2 ;;
    --region) floor_args+=(--region "$2"); shift 2 ;;
    --views-per-chunk) floor_args+=(--views-per-chunk "$2"); shift 2 ;;
    --koala) koala=$2; shift 2 ;;
    --wait) wait=1; shift ;;
    *) echo "floor-map.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -n "$scenario" ] && [ -n "$out" ] || { echo "floor-map.sh: --scenario and --out are required" >&2; exit 2; }
[ -x "$koala" ] || { echo "floor-map.sh: no koala binary (--koala BIN, or koala on PATH)" >&2; exit 2; }
[[ "$shards" =~ ^[1-9][0-9]*$ ]] || { echo "floor-map.sh: --shards must be a positive integer" >&2; exit 2; }
[ -f "$scenario" ] && scenario=$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")
mkdir -p "$out/logs"
out=$(cd "$out" && pwd)
export KOALA="$koala" SCENARIO="$scenario" OUT="$out" METHOD="$method" FLOOR_ARGS="${floor_args[*]}"
submit() { sbatch --parsable --export=ALL --chdir="$out" "$@"; }
shard=$(submit --array="0-$((shards - 1))" --output="$out/logs/floor-%a.log" "$here/floor-shard.sbatch")
assemble=$(submit --kill-on-invalid-dep=yes --dependency="afterok:$shard" --output="$out/logs/floor-assemble.log" "$here/floor-assemble.sbatch")
echo "$shard"; echo "$assemble"
[ "$wait" = 1 ] || exit 0
while [ -n "$(squeue -h -j "$assemble" 2>/dev/null)" ]; do sleep 2; done
state=$(scontrol show job "$assemble" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -1 | cut -d= -f2)
if [ "$state" != COMPLETED ]; then
  echo "floor-map.sh: the assembly job $assemble ended ${state:-unknown}; the jobs:" >&2
  for id in "$shard" "$assemble"; do
    scontrol show job "$id" 2>/dev/null | grep -o 'JobId=[0-9_]* \|JobState=[A-Z_]*\|Reason=[^ ]*' | paste -sd' ' >&2 || true
  done
  echo "logs: $out/logs" >&2
  exit 1
fi
