#!/usr/bin/env bash
# H17 (issue #12): the ColoRadar UNRIO-velocity model trained on the ColoRadar stream for the first time. The shipped
# src/unrio/weights/unrio-velocity-coloradar.safetensors was transferred from the 2026-12-15 IQ1M model on six
# fixed ColoRadar suite traces (configs/train/transfer-coloradar.yaml) and never saw the randomised stream.
# This continues it on a pool of configs/train/stream-coloradar.yaml (ColoRadar preset only, 128 Doppler bins):
#   1. the pool: POOL frames = POOL/4 distinct train-split scenes, and the 256-frame val pool (val split, no OOD),
#      built in ONE process (stream_pool workers=1) with the model config of the --init file, so that
#      `unrio train` finds both in cache/spectra and does not rebuild them (same cache key);
#   2. stage 2 of the velocity branch from the shipped file, peak LR LR2 (it continues an annealed file), capped
#      at M2 minutes (the cosine schedule anneals to the cap), a weights snapshot after every held-out evaluation
#      (--keep-every 1, for benchmarks/select_checkpoint.py);
#   3. stage 3 (log-variance head + calibration) from stage 2's best held-out checkpoint, capped at M3 minutes.
# Everything runs at nice 5 with one torch thread (the lead's jobs share the 2 cores). Every run resumes exactly:
# `unrio train --resume runs-train/1220f-cr/<run>`; rerunning this script skips finished steps (a pool is reused
# from its cache, a run folder with model.safetensors is not retrained).
#   R=runs-train/1220f-cr POOL=4000 M2=35 M3=8 setsid nohup bash experiments/train_coloradar_2026-12-20.sh \
#       > runs-train/1220f-cr.log 2>&1 &
#   (this session: the log went to runs/h17/train.log; the stage-3b lines were added while stage 2 ran and ran by
#   hand with the same command.)
# Judged afterwards on the suites' val split by the shipped read-out (select_checkpoint.py, see runs/h17/).
cd "$(dirname "$0")/.." || exit 1
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
U=".venv/bin/unrio"; PY=.venv/bin/python; W=src/unrio/weights; R=${R:-runs-train/1220f-cr}
POOL=${POOL:-4000}; M2=${M2:-35}; M3=${M3:-8}; LR2=${LR2:-1e-4}; N="nice -n 5"
SC=configs/train/stream-coloradar.yaml; INIT=$W/unrio-velocity-coloradar.safetensors
mkdir -p "$R"
echo "pool start $(date)"
$N "$PY" - "$POOL" "$SC" "$INIT" <<'PYEOF'
import sys, time
import torch
torch.set_num_threads(1)
from unrio.cli.train import load_stream_config
from unrio.model.checkpoint import load_checkpoint
from unrio.model.data import stream_pool
n, sc_path, init = int(sys.argv[1]), sys.argv[2], sys.argv[3]
sc = load_stream_config(sc_path)
mc = load_checkpoint(init)[0].cfg   # the model config training will use (the cache key depends on it)
for cfg, k in ((sc, n), (sc.for_split("val").model_copy(update={"ood_fraction": 0.0}), 256)):
    t0 = time.time()
    e = stream_pool(cfg, mc, k, "cache/spectra", workers=1, progress=False)
    print(cfg.split, [(x.meta["radar_preset"], x.n) for x in e], f"{time.time() - t0:.0f} s", flush=True)
PYEOF
echo "pool done $(date)"
S=(--stream "$SC" --batch 16 --val-frames 256 --pool "$POOL" --threads 1)
if [ ! -f "$R/s2-velocity/model.safetensors" ]; then
  if [ -f "$R/s2-velocity/config.json" ]; then
    $N $U train --resume "$R/s2-velocity" --max-minutes "$M2" --threads 1 > "$R/s2-velocity.resume.log" 2>&1
  else
    $N $U train --out "$R/s2-velocity" --stage 2 --branch velocity --init "$INIT" "${S[@]}" --lr "$LR2" \
      --keep-every 1 --epochs 200 --max-minutes "$M2" > "$R/s2-velocity.log" 2>&1
  fi
fi
echo "stage 2 done $(date)"
if [ ! -f "$R/s3-velocity/model.safetensors" ]; then
  $N $U train --out "$R/s3-velocity" --stage 3 --branch velocity --init "$R/s2-velocity/best.safetensors" "${S[@]}" \
    --epochs 8 --max-minutes "$M3" > "$R/s3-velocity.log" 2>&1
fi
# 3b. a second stage 3 from stage 2's FINAL (annealed) weights: the stream val metric stage 2 selects on swings
#     ±0.3 m/s from epoch to epoch (aliased frames up to 3.5 × v_max dominate it), so its best epoch may be an early,
#     high-LR one; both stage-3 files go to select_checkpoint.py (skipped when best is the final epoch).
if [ ! -f "$R/s3-velocity-final/model.safetensors" ] && ! cmp -s "$R/s2-velocity/best.safetensors" "$R/s2-velocity/model.safetensors"; then
  $N $U train --out "$R/s3-velocity-final" --stage 3 --branch velocity --init "$R/s2-velocity/model.safetensors" "${S[@]}" \
    --epochs 8 --max-minutes "$M3" > "$R/s3-velocity-final.log" 2>&1
fi
echo "finished $(date)"
