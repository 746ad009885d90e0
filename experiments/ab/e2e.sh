#!/usr/bin/env bash
# experiments/ab/e2e.sh OUT STILL METHODS TRACE... — `unrio run --mode ${MODE:-2d}` on each trace, one process per trace,
# resumable (a finished trace leaves OUT/<trace>/done). STILL: off | a share | '' (shipped) for
# network.IMU_STILL_REST_CELL_SHARE; every refined frame's (t, imu_still, refiner reason) goes to OUT/<trace>.cue.json.
# METHODS: comma-separated, e.g. unrio-velocity,pc. MODE (env): the back end, 2d (default) / 3d / auto (ColoRadar rides
# are not planar). WEIGHTS (env): a velocity checkpoint to run instead of the shipped file (`--weights velocity=PATH`).
# CONFIG (env): a run config YAML (`--config`, e.g. runs/h34/yaw.yaml).
# Pair two OUTs with experiments/ab/judge.py.
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT=$1; STILL=$2; METHODS=$3; shift 3
MARGS=""; [ -n "${WEIGHTS:-}" ] && MARGS="--weights velocity=$WEIGHTS"; [ -n "${CONFIG:-}" ] && MARGS="$MARGS --config $CONFIG"; for m in ${METHODS//,/ }; do MARGS="$MARGS -m $m"; done
mkdir -p "$OUT"
for t in "$@"; do
  n=$(basename "$t")
  [ -f "$OUT/$n/done" ] && continue
  STILL=$STILL CUELOG=$OUT/$n.cue.json OMP_NUM_THREADS=1 .venv/bin/python experiments/ab/run.py run "$t" --mode ${MODE:-2d} \
     $MARGS --threads 1 --no-progress --out "$OUT" > "$OUT/$n.log" 2>&1 && touch "$OUT/$n/done"
done
