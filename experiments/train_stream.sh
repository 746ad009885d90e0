#!/usr/bin/env bash
# Long, resumable training of the learned front ends on the simulation stream (fresh scenes every few frames,
# held-out validation scenes), starting from the shipped weights. Run from the repository root:
#
#   setsid nohup bash experiments/train_stream.sh > runs-train/train_stream.log 2>&1 &
#
# Stop it at any time — `kill -- -$(cat runs-train/train_stream.pid)` ends the script and every run it started (its
# process group, when started with setsid), or the machine goes away: running it again
# continues every run exactly where its last checkpoint left it (`unrio train --resume RUN`: model, optimiser,
# schedule, stream position, RNG); finished runs are skipped. Each run folder holds last.safetensors (latest),
# best.safetensors (best held-out metric so far), model.safetensors (when finished), log.jsonl (held-out RMSE,
# bias, coverage, NLL per evaluation) and the cumulative compute in every checkpoint's metadata.
#
# Judge a checkpoint on held-out suite traces before shipping it (the command prints the per-axis table):
#   mkdir -p /tmp/w && cp runs-train/stream-s3-velocity/best.safetensors /tmp/w/unrio-velocity-iq1m.safetensors
#   .venv/bin/python benchmarks/eval_velocity.py --data data/heldout --out runs/eval_after --weights-dir /tmp/w \
#       --methods unrio-velocity cfar-ransac --generate 2 --duration 10 --divider 2
# MODE=pool (default): first simulate POOL frames of the stream's train split once (POOL/4 distinct scenes, cached in
# cache/spectra, ≈ 0.5 MB each), then train epoch-wise on them — on 2 cores this feeds the optimiser ≈ 7× faster
# than simulating on the fly (benchmarks/RESULTS_model.md). MODE=stream: fresh frames every step, never a repeat.
set -uo pipefail
PY=${PY:-.venv/bin/python}
UNRIO=${UNRIO:-.venv/bin/unrio}
MODE=${MODE:-pool}
POOL=${POOL:-8000}
EPOCHS2=${EPOCHS2:-150}
EPOCHS3=${EPOCHS3:-8}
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
pools() {  # stream YAML, frames: both pools (train, held-out val) once, in one process, before parallel runs read them
  "$PY" - "$1" "$2" <<'PYEOF'
import sys
from unrio.cli.train import load_stream_config
from unrio.model.config import load_model_config
from unrio.model.data import stream_pool
sc, mc = load_stream_config(sys.argv[1]), load_model_config("cpu")
for cfg, n in ((sc, int(sys.argv[2])), (sc.for_split("val").model_copy(update={"ood_fraction": 0.0}), 256)):
    e = stream_pool(cfg, mc, n, "cache/spectra", workers=2)
    print(sys.argv[1], cfg.split, [(x.meta["radar_preset"], x.n) for x in e], flush=True)
PYEOF
}
S=(--stream configs/train/stream.yaml --batch 16 --val-frames 256)
if [[ "$MODE" == pool ]]; then
  pools configs/train/stream.yaml "$POOL"
  S+=(--pool "$POOL")
  L2=(--epochs "$EPOCHS2"); L3=(--epochs "$EPOCHS3")
else
  S+=(--eval-every 500 --workers 1)
  L2=(--max-steps "$STEPS2"); L3=(--max-steps "$STEPS3")
fi
# stage 2 of both branches and of the GRT baseline on the same stream, in parallel (one core each)
run stream-s2-velocity --stage 2 --branch velocity --init "$W/unrio-velocity-iq1m.safetensors" "${S[@]}" "${L2[@]}" &
run stream-s2-doppler --stage 2 --branch doppler --init "$W/unrio-doppler-iq1m.safetensors" "${S[@]}" "${L2[@]}" &
wait
run stream-s2-grt --stage 2 --branch grt --init "$W/grt-iq1m.safetensors" "${S[@]}" "${L2[@]}" &
# stage 3 (uncertainty with out-of-distribution negatives) from the best held-out stage-2 checkpoints
run stream-s3-velocity --stage 3 --branch velocity --init "$RUNS/stream-s2-velocity/best.safetensors" "${S[@]}" \
  "${L3[@]}" &
run stream-s3-doppler --stage 3 --branch doppler --init "$RUNS/stream-s2-doppler/best.safetensors" "${S[@]}" \
  "${L3[@]}" &
wait
if [[ "${COLORADAR:-1}" == 1 ]]; then  # the ColoRadar preset (its own input shape, so its own stream and pool)
  C=(--stream configs/train/stream-coloradar.yaml --batch 16 --val-frames 256)
  if [[ "$MODE" == pool ]]; then pools configs/train/stream-coloradar.yaml "$((POOL / 2))"; C+=(--pool "$((POOL / 2))"); else C+=(--eval-every 500 --workers 1); fi
  run stream-col-s2-velocity --stage 2 --branch velocity --init "$W/unrio-velocity-coloradar.safetensors" "${C[@]}" \
    "${L2[@]}" &
  run stream-col-s2-doppler --stage 2 --branch doppler --init "$W/unrio-doppler-coloradar.safetensors" "${C[@]}" \
    "${L2[@]}" &
  wait
  run stream-col-s3-velocity --stage 3 --branch velocity --init "$RUNS/stream-col-s2-velocity/best.safetensors" \
    "${C[@]}" "${L3[@]}" &
  run stream-col-s3-doppler --stage 3 --branch doppler --init "$RUNS/stream-col-s2-doppler/best.safetensors" \
    "${C[@]}" "${L3[@]}" &
  wait
fi
echo "all runs finished"
