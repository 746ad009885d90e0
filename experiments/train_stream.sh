#!/usr/bin/env bash
# Long, resumable training of the learned front ends on the simulation stream (fresh scenes every few frames,
# held-out validation scenes), starting from the shipped weights. Run from the repository root:
#
#   nohup bash experiments/train_stream.sh > runs-train/train_stream.log 2>&1 &
#
# Stop it at any time (kill the PID in runs-train/train_stream.pid, or the machine goes away): running it again
# continues every run exactly where its last checkpoint left it (`unrio train --resume RUN`: model, optimiser,
# schedule, stream position, RNG); finished runs are skipped. Each run folder holds last.safetensors (latest),
# best.safetensors (best held-out metric so far), model.safetensors (when finished), log.jsonl (held-out RMSE,
# bias, coverage, NLL per evaluation) and the cumulative compute in every checkpoint's metadata.
#
# Judge a checkpoint on held-out suite traces before shipping it (the command prints the per-axis table):
#   mkdir -p /tmp/w && cp runs-train/stream-s3-velocity/best.safetensors /tmp/w/unrio-velocity-iq1m.safetensors
#   .venv/bin/python benchmarks/eval_velocity.py --data data/heldout --out runs/eval_after --weights-dir /tmp/w \
#       --methods unrio-velocity cfar-ransac --generate 2 --duration 10 --divider 2
set -uo pipefail
UNRIO=${UNRIO:-.venv/bin/unrio}
RUNS=${RUNS:-runs-train}
W=${W:-src/unrio/weights}
STEPS2=${STEPS2:-60000}    # stage-2 run length (the cosine schedule's end), optimiser steps of batch 16
STEPS3=${STEPS3:-4000}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
mkdir -p "$RUNS"
echo $$ > "$RUNS/train_stream.pid"

run() {  # name, then the arguments of a fresh `unrio train`; resumes when the run folder has a state
  local name=$1; shift
  local dir="$RUNS/$name"
  if [[ -f "$dir/model.safetensors" ]]; then echo "$name: finished"; return 0; fi
  if [[ -f "$dir/state.pt" ]]; then
    echo "$name: resuming"; "$UNRIO" train --resume "$dir" --threads 1 >> "$dir.log" 2>&1
  else
    echo "$name: starting"; "$UNRIO" train --out "$dir" --threads 1 "$@" >> "$dir.log" 2>&1
  fi
}
S=(--stream configs/train/stream.yaml --batch 16 --eval-every 500 --val-frames 256 --workers 1)
# stage 2 of both branches and of the GRT baseline on the same stream, in parallel (one core each)
run stream-s2-velocity --stage 2 --branch velocity --init "$W/unrio-velocity-iq1m.safetensors" "${S[@]}" \
  --max-steps "$STEPS2" --lr 1e-4 &
run stream-s2-doppler --stage 2 --branch doppler --init "$W/unrio-doppler-iq1m.safetensors" "${S[@]}" \
  --max-steps "$STEPS2" --lr 1e-4 &
wait
run stream-s2-grt --stage 2 --branch grt --init "$W/grt-iq1m.safetensors" "${S[@]}" --max-steps "$STEPS2" --lr 1e-4 &
# stage 3 (uncertainty with out-of-distribution negatives) from the best held-out stage-2 checkpoints
run stream-s3-velocity --stage 3 --branch velocity --init "$RUNS/stream-s2-velocity/best.safetensors" "${S[@]}" \
  --max-steps "$STEPS3" &
run stream-s3-doppler --stage 3 --branch doppler --init "$RUNS/stream-s2-doppler/best.safetensors" "${S[@]}" \
  --max-steps "$STEPS3" &
wait
echo "all runs finished"
