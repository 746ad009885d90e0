#!/usr/bin/env bash
# The 2026-12-20 training campaign: continues the shipped IQ1M weights (2026-12-18) on a larger stream pool
# (POOL frames = POOL/4 distinct train-split scenes of configs/train/stream.yaml; the held-out val pool as before).
# Stage 2 of UNRIO-velocity at normal priority and of UNRIO-Doppler at nice 19 (it takes the cycles the rest of the
# machine leaves), each capped at M2 minutes (the cosine LR schedule anneals to the cap), then stage 3 of both from
# their best held-out stage-2 checkpoints (M3 minutes). Every run resumes exactly with `unrio train --resume RUN`.
# Run from anywhere: setsid nohup bash experiments/campaign_2026-12-20.sh > runs-train/campaign.log 2>&1 &
# (R=DIR puts the runs in DIR instead of runs-train; a second campaign continues from the files it shipped.
# KEEP=K keeps a snapshot every K evaluations in <run>/checkpoints/ for benchmarks/select_checkpoint.py; S3=0 stops
# after stage 2, so stage 3 starts from the snapshot that selection picks rather than from the stream-val best.)
cd "$(dirname "$0")/.." || exit 1
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
U=.venv/bin/unrio; PY=.venv/bin/python; W=src/unrio/weights; R=${R:-runs-train}
POOL=${POOL:-12000}; M2=${M2:-95}; M3=${M3:-12}; S3=${S3:-1}
mkdir -p $R
echo "pool start $(date)"
"$PY" - "$POOL" <<'PYEOF'
import sys
from unrio.cli.train import load_stream_config
from unrio.model.config import load_model_config
from unrio.model.data import stream_pool
sc, mc = load_stream_config("configs/train/stream.yaml"), load_model_config("cpu")
for cfg, n in ((sc, int(sys.argv[1])), (sc.for_split("val").model_copy(update={"ood_fraction": 0.0}), 256)):
    e = stream_pool(cfg, mc, n, "cache/spectra", workers=2, progress=False)
    print(cfg.split, [(x.meta["radar_preset"], x.n) for x in e], flush=True)
PYEOF
echo "pool done $(date)"
S=(--stream configs/train/stream.yaml --batch 16 --val-frames 256 --pool "$POOL" --threads 1)
K=(); [ -n "$KEEP" ] && K=(--keep-every "$KEEP")
$U train --out $R/s2-velocity --stage 2 --branch velocity --init $W/unrio-velocity-iq1m.safetensors "${S[@]}" "${K[@]}" --epochs 200 --max-minutes "$M2" > $R/s2-velocity.log 2>&1 &
nice -n 19 $U train --out $R/s2-doppler --stage 2 --branch doppler --init $W/unrio-doppler-iq1m.safetensors "${S[@]}" "${K[@]}" --epochs 200 --max-minutes "$M2" > $R/s2-doppler.log 2>&1 &
wait
echo "stage 2 done $(date)"
[ "$S3" = 0 ] && exit 0
$U train --out $R/s3-velocity --stage 3 --branch velocity --init $R/s2-velocity/best.safetensors "${S[@]}" --epochs 8 --max-minutes "$M3" > $R/s3-velocity.log 2>&1 &
nice -n 10 $U train --out $R/s3-doppler --stage 3 --branch doppler --init $R/s2-doppler/best.safetensors "${S[@]}" --epochs 8 --max-minutes "$M3" > $R/s3-doppler.log 2>&1 &
wait
echo "campaign finished $(date)"
