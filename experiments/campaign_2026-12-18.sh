#!/usr/bin/env bash
# The 2026-12-18 training campaign (what produced the shipped IQ1M weights of that date): stage 2 of both branches and GRT on
# the 8,000-frame stream pool (2,000 train-split scenes; pool built as in train_stream.sh), time-capped (M2 minutes, the LR schedule
# anneals to the cap), then stage 3 of both branches from the best held-out stage-2 checkpoints. Resume: `unrio train --resume RUN`.
cd "$(dirname "$0")/.." || exit 1
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
U=.venv/bin/unrio; W=src/unrio/weights; R=runs-train
S=(--stream configs/train/stream.yaml --batch 16 --val-frames 256 --pool 8000 --threads 1)
M2=${M2:-80}; M3=${M3:-12}
$U train --out $R/s2-velocity --stage 2 --branch velocity --init $W/unrio-velocity-iq1m.safetensors "${S[@]}" --epochs 60 --max-minutes $M2 > $R/s2-velocity.log 2>&1 &
$U train --out $R/s2-doppler --stage 2 --branch doppler --init $W/unrio-doppler-iq1m.safetensors "${S[@]}" --epochs 60 --max-minutes $M2 > $R/s2-doppler.log 2>&1 &
nice -n 10 $U train --out $R/s2-grt --stage 2 --branch grt --init $W/grt-iq1m.safetensors "${S[@]}" --epochs 60 --max-minutes $M2 > $R/s2-grt.log 2>&1 &
wait
$U train --out $R/s3-velocity --stage 3 --branch velocity --init $R/s2-velocity/best.safetensors "${S[@]}" --epochs 8 --max-minutes $M3 > $R/s3-velocity.log 2>&1 &
$U train --out $R/s3-doppler --stage 3 --branch doppler --init $R/s2-doppler/best.safetensors "${S[@]}" --epochs 8 --max-minutes $M3 > $R/s3-doppler.log 2>&1 &
wait
echo "campaign finished $(date)"
