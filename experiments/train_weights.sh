#!/usr/bin/env bash
# Reproduces the shipped weights in src/unrio/weights/ (see README.md there for data, times and results).
# Run from the repository root after generating the data with experiments/gen_model_data.py (plan in
# src/unrio/weights/README.md).
set -euo pipefail
PY=${PY:-.venv/bin/python}
UNRIO=${UNRIO:-.venv/bin/unrio}
SIM=${SIM:-data/sim}
RUNS=${RUNS:-runs/weights}
CACHE=${CACHE:-cache/spectra}
export OMP_NUM_THREADS=1
IQ1M=()
for s in indoor-forward indoor-lateral indoor-mixed indoor-dynamic outdoor-forward outdoor-fast; do
  IQ1M+=(--data "$SIM/$s/train")
done
COL=(--data "$SIM/coloradar-handheld/train" --data "$SIM/coloradar-longboard/train")
T=(--preset cpu --threads 1 --cache "$CACHE" --epochs 100)
mkdir -p "$RUNS"

cache() {  # preprocess once (single process: the cache writer is not concurrency-safe)
  "$PY" - "$@" <<'PYEOF'
import sys
from unrio.model.config import load_model_config
from unrio.model.training import prepare_entries
args = sys.argv[1:]
cache, dirs = args[0], args[1:]
e = prepare_entries(dirs, load_model_config("cpu"), cache)
print(f"cached {len(e)} traces, {sum(x.n for x in e)} frames")
PYEOF
}
stage() {  # name, then unrio-train args; logs to $RUNS/<name>.log
  local name=$1; shift
  /usr/bin/time -f "$name wall %e s" "$UNRIO" train --out "$RUNS/$name" "${T[@]}" "$@" > "$RUNS/$name.log" 2>&1
}

if [[ "${1:-all}" == all || "${1:-}" == iq1m ]]; then
  cache "$CACHE" $(printf '%s\n' "${IQ1M[@]}" | grep -v -- --data)
  # stage 1: depth pretraining (UNRIO encoding and GRT encoding), in parallel
  stage s1-unrio --stage 1 --branch velocity "${IQ1M[@]}" --max-minutes 10 &
  stage s1-grt --stage 1 --branch grt "${IQ1M[@]}" --max-minutes 10 &
  wait
  # stage 2: velocity (first 12 min with the softplus speed, which died on lateral frames, then 10 min more
  # with s = |y0| — exactly what produced the shipped model), Doppler, GRT velocity
  stage s2-velocity --stage 2 --branch velocity "${IQ1M[@]}" --init "$RUNS/s1-unrio/model.safetensors" \
    --model-set speed=softplus --config configs/train/stage2-velocity-s2b.yaml --max-minutes 12 &
  stage s2-doppler --stage 2 --branch doppler "${IQ1M[@]}" --init "$RUNS/s1-unrio/model.safetensors" --max-minutes 12 &
  stage s2-grt --stage 2 --branch grt "${IQ1M[@]}" --init "$RUNS/s1-grt/model.safetensors" --model-set speed=abs \
    --max-minutes 12 &
  wait
  # the shipped s2b run was a 10-min-capped run stopped after its 2nd epoch (648 steps; its last.safetensors
  # was used) and without the direction term; --epochs 2 is the closest reproducible equivalent
  stage s2b-velocity --stage 2 --branch velocity "${IQ1M[@]}" --init "$RUNS/s2-velocity/model.safetensors" \
    --model-set speed=abs --epochs 2 --config configs/train/stage2-velocity-s2b.yaml &
  # stage 3: uncertainty calibration
  stage s3-doppler --stage 3 --branch doppler "${IQ1M[@]}" --init "$RUNS/s2-doppler/model.safetensors" --max-minutes 3 &
  wait
  stage s2c-velocity --stage 2 --branch velocity "${IQ1M[@]}" --init "$RUNS/s2b-velocity/model.safetensors" --max-minutes 10
  stage s3c-velocity --stage 3 --branch velocity "${IQ1M[@]}" --init "$RUNS/s2c-velocity/model.safetensors" --max-minutes 3
fi
if [[ "${1:-all}" == all || "${1:-}" == coloradar ]]; then
  cache "$CACHE" $(printf '%s\n' "${COL[@]}" | grep -v -- --data)
  # transfer onto the coloradar preset: stage 2 then stage 3, architecture unchanged
  TC=(--config configs/train/transfer-coloradar.yaml)
  stage col-s2-velocity --stage 2 --branch velocity "${COL[@]}" "${TC[@]}" --init "$RUNS/s3c-velocity/model.safetensors" --max-minutes 6 &
  stage col-s2-doppler --stage 2 --branch doppler "${COL[@]}" "${TC[@]}" --init "$RUNS/s3-doppler/model.safetensors" --max-minutes 6 &
  wait
  stage col-s3-velocity --stage 3 --branch velocity "${COL[@]}" --init "$RUNS/col-s2-velocity/model.safetensors" --max-minutes 2 &
  stage col-s3-doppler --stage 3 --branch doppler "${COL[@]}" --init "$RUNS/col-s2-doppler/model.safetensors" --max-minutes 2 &
  wait
fi
# ship (fp16 weights, metadata kept)
"$PY" - "$RUNS" <<'PYEOF'
import sys
from pathlib import Path
from unrio.model.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from unrio.resources import weights_dir
runs = Path(sys.argv[1])
for run, name in [("s3c-velocity", "unrio-velocity-iq1m"), ("s3-doppler", "unrio-doppler-iq1m"),
                  ("s2-grt", "grt-iq1m"), ("col-s3-velocity", "unrio-velocity-coloradar"),
                  ("col-s3-doppler", "unrio-doppler-coloradar")]:
    src = runs / run / "model.safetensors"
    if not src.is_file():
        print(f"missing {src}")
        continue
    model, meta = load_checkpoint(src)
    meta.pop("model", None)
    out = save_checkpoint(model, weights_dir() / f"{name}.safetensors", meta, half=True)
    print(f"{out} {out.stat().st_size / 1e6:.1f} MB")
PYEOF
