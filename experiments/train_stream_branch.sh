#!/usr/bin/env bash
# Continue a shipped UNRIO file (velocity or Doppler branch) on a stream pool, then fit its uncertainty (issue #12).
# Parameters (env):  BRANCH  velocity (default) | doppler,
#   SC    the stream YAML (configs/train/*.yaml),   INIT  the file to continue,   R  the run folder,
#   POOL  train-pool frames (POOL/4 distinct train-split scenes),   M2 / M3  stage-2 / stage-3 minutes,   LR2  peak LR,
#   S3    both (default: stage 3 from stage 2's best and from its final weights) | final (only the latter),
#   NPROC DDP ranks (default 1; > 1 runs `torchrun --standalone`, one torch thread per rank, --batch per rank),
#   POOLW processes that simulate the pool (default 1; same content), NICE (default 5).
# Steps:
#   1. the pool: POOL frames and the 256-frame val pool (val split, no OOD), built in ONE process (stream_pool
#      workers=1) with the model config of the --init file, so that `unrio train` finds both in cache/spectra and
#      does not rebuild them (same cache key);
#   2. stage 2 of the branch from INIT, peak LR LR2 (it continues an annealed file), capped at M2 minutes
#      (the cosine schedule anneals to the cap), a weights snapshot after every held-out evaluation (--keep-every 1,
#      for benchmarks/select_checkpoint.py);
#   3. stage 3 (log-variance head + calibration) from stage 2's best held-out checkpoint, capped at M3 minutes, and
#      3b. from stage 2's final weights.
# Everything runs at nice 5 with one torch thread (the lead's jobs share the 2 cores). Every run resumes exactly:
# `unrio train --resume R/<run>`; rerunning this script skips finished steps (a pool is reused from its cache, a run
# folder with model.safetensors is not retrained). Judged afterwards on the suites' val split by the shipped read-out
# (benchmarks/select_checkpoint.py).
# Runs made with it:
#   * 2026-12-20 (H17, the ColoRadar velocity file shipped 2026-12-21; the defaults below):
#       R=runs-train/1220f-cr POOL=4000 M2=35 M3=8 setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#     (its INIT then was the 2026-12-15 transfer file, `git show b4cc337:src/unrio/weights/unrio-velocity-coloradar.safetensors`;
#     its log went to runs/h17/train.log; the stage-3b lines were added while stage 2 ran and ran by hand.)
#   * 2026-12-21 (H18, IQ1M velocity on a walker-heavy, faster stream):
#       SC=configs/train/stream-walkers.yaml INIT=src/unrio/weights/unrio-velocity-iq1m.safetensors \
#       R=runs-train/1221-walkers POOL=10000 M2=60 M3=8 setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#     (run as experiments/train_velocity_stream.sh, this script before BRANCH was added; that copy is gone)
#   * 2026-12-21 (H20, the ColoRadar Doppler file on the ColoRadar stream, the H17 pool):
#       BRANCH=doppler INIT=src/unrio/weights/unrio-doppler-coloradar.safetensors R=runs-train/1221-cr-doppler \
#       POOL=4000 M2=35 M3=8 setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-21 (H25, eighth session, the sixth IQ1M velocity continuation, a new pool of seed 8):
#       SC=configs/train/stream-s8.yaml INIT=runs-train/1221-s7/s2-velocity/model.safetensors R=runs-train/1221-s8 \
#       POOL=16000 M2=66 M3=8 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-21 (H32, thirteenth session, the shipped IQ1M velocity file continued with 2 DDP ranks, pool seed 9):
#       SC=configs/train/stream-s9.yaml INIT=src/unrio/weights/unrio-velocity-iq1m.safetensors R=runs-train/1221-s9 \
#       POOL=16000 POOLW=2 NPROC=2 NICE=0 M2=92 M3=10 LR2=8e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#     stopped at step 2,500 (DDP was slower than one process here) and continued in one process:
#       SC=configs/train/stream-s9.yaml INIT=runs-train/1221-s9/s2-velocity/last.safetensors R=runs-train/1221-s9b \
#       POOL=16000 NICE=0 M2=78 M3=10 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-21 (H33, the IQ1M Doppler file on the same pool, on the other core):
#       BRANCH=doppler SC=configs/train/stream-s9.yaml INIT=src/unrio/weights/unrio-doppler-iq1m.safetensors \
#       R=runs-train/1221-s9-doppler POOL=16000 NICE=0 M2=70 M3=8 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-21 (H34, fourteenth session, H32's stage-2 final weights continued on a new pool, seed 10):
#       SC=configs/train/stream-s10.yaml INIT=runs-train/1221-s9b/s2-velocity/last.safetensors R=runs-train/1221-s10 \
#       POOL=16000 POOLW=2 NICE=0 M2=95 M3=10 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-21 (H35, fifteenth session, H34's stage-2 final weights continued on a new pool, seed 11):
#       SC=configs/train/stream-s11.yaml INIT=runs-train/1221-s10/s2-velocity/last.safetensors R=runs-train/1221-s11 \
#       POOL=16000 POOLW=2 NICE=0 M2=105 M3=10 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-22 (H36, sixteenth session, H35's stage-2 final weights continued on a new pool, seed 12):
#       SC=configs/train/stream-s12.yaml INIT=runs-train/1221-s11/s2-velocity/last.safetensors R=runs-train/1222-s12 \
#       POOL=16000 POOLW=2 NICE=0 M2=40 M3=10 LR2=4e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
#   * 2026-12-22 (H37, sixteenth session, the same parent lightly: peak LR 1e-5 for 14 min, on H36's cached seed-12 pool):
#       SC=configs/train/stream-s12.yaml INIT=runs-train/1221-s11/s2-velocity/last.safetensors R=runs-train/1222-s12b \
#       POOL=16000 POOLW=2 NICE=0 M2=14 M3=10 LR2=1e-5 S3=final setsid nohup bash experiments/train_stream_branch.sh > LOG 2>&1 &
cd "$(dirname "$0")/.." || exit 1
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
U=".venv/bin/unrio"; PY=.venv/bin/python; W=src/unrio/weights; R=${R:-runs-train/1220f-cr}
POOL=${POOL:-4000}; M2=${M2:-35}; M3=${M3:-8}; LR2=${LR2:-1e-4}; N="nice -n ${NICE:-5}"
T="$U train"; if [ "${NPROC:-1}" -gt 1 ]; then T=".venv/bin/torchrun --standalone --nproc_per_node $NPROC -m unrio.cli.train"; fi
SC=${SC:-configs/train/stream-coloradar.yaml}; INIT=${INIT:-$W/unrio-velocity-coloradar.safetensors}; B=${BRANCH:-velocity}
mkdir -p "$R"
echo "pool start $(date)"
$N "$PY" - "$POOL" "$SC" "$INIT" "${POOLW:-1}" <<'PYEOF'
import sys, time
import torch
torch.set_num_threads(1)
from unrio.cli.train import load_stream_config
from unrio.model.checkpoint import load_checkpoint
from unrio.model.data import stream_pool
n, sc_path, init, workers = int(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
sc = load_stream_config(sc_path)
mc = load_checkpoint(init)[0].cfg   # the model config training will use (the cache key depends on it)
for cfg, k in ((sc, n), (sc.for_split("val").model_copy(update={"ood_fraction": 0.0}), 256)):
    t0 = time.time()
    e = stream_pool(cfg, mc, k, "cache/spectra", workers=workers, progress=False)
    print(cfg.split, [(x.meta["radar_preset"], x.n) for x in e], f"{time.time() - t0:.0f} s", flush=True)
PYEOF
echo "pool done $(date)"
S=(--stream "$SC" --batch 16 --val-frames 256 --pool "$POOL" --threads 1)
if [ ! -f "$R/s2-$B/model.safetensors" ]; then
  if [ -f "$R/s2-$B/config.json" ]; then
    $N $T --resume "$R/s2-$B" --max-minutes "$M2" --threads 1 > "$R/s2-$B.resume.log" 2>&1
  else
    $N $T --out "$R/s2-$B" --stage 2 --branch "$B" --init "$INIT" "${S[@]}" --lr "$LR2" \
      --keep-every 1 --epochs 200 --max-minutes "$M2" > "$R/s2-$B.log" 2>&1
  fi
fi
echo "stage 2 done $(date)"
if [ "${S3:-both}" != final ] && [ ! -f "$R/s3-$B/model.safetensors" ]; then
  $N $T --out "$R/s3-$B" --stage 3 --branch "$B" --init "$R/s2-$B/best.safetensors" "${S[@]}" \
    --epochs 8 --max-minutes "$M3" > "$R/s3-$B.log" 2>&1
fi
# 3b. a second stage 3 from stage 2's FINAL (annealed) weights: the stream val metric stage 2 selects on swings
#     ±0.3 m/s from epoch to epoch (aliased frames up to 3.5 × v_max dominate it), so its best epoch may be an early,
#     high-LR one; both stage-3 files go to select_checkpoint.py (skipped when best is the final epoch).
if [ ! -f "$R/s3-$B-final/model.safetensors" ] \
   && { [ "${S3:-both}" = final ] || ! cmp -s "$R/s2-$B/best.safetensors" "$R/s2-$B/model.safetensors"; }; then
  $N $T --out "$R/s3-$B-final" --stage 3 --branch "$B" --init "$R/s2-$B/model.safetensors" "${S[@]}" \
    --epochs 8 --max-minutes "$M3" > "$R/s3-$B-final.log" 2>&1
fi
echo "finished $(date)"
