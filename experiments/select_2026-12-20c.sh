#!/usr/bin/env bash
# Third 2026-12-20 campaign: selection of the stage-2 snapshots by the shipped read-out (issue #12).
# A stage-2 snapshot still carries the init's log-variance head, which reads the new backbone features: the refined
# read-out fuses with and gates on that σ, so a snapshot is judged after a short stage 3 of its own (S3MIN minutes;
# only the log-variance head trains), then by benchmarks/select_checkpoint.py on the suites' val split against the
# shipped file (results cached per file digest, so a rerun only evaluates new candidates).
#   bash experiments/select_2026-12-20c.sh velocity runs-train/1220c/s2-velocity/checkpoints/step0012000.safetensors
cd "$(dirname "$0")/.." || exit 1
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
BR=$1; SNAP=$2; R=${R:-runs-train/1220c}; S3MIN=${S3MIN:-3}
name=$(basename "$SNAP" .safetensors)
mkdir -p "$R/s3sel-$BR"
run=$R/s3sel-$BR/$name
S=(--stream configs/train/stream.yaml --batch 16 --val-frames 256 --pool "${POOL:-24000}" --threads 1)
[ -f "$run/model.safetensors" ] || .venv/bin/unrio train --out "$run" --stage 3 --branch "$BR" --init "$SNAP" "${S[@]}" \
    --epochs 8 --max-minutes "$S3MIN" > "$run.log" 2>&1
if [ "$BR" = velocity ]; then ROLE=unrio-velocity-iq1m.safetensors; M=unrio-velocity:refined
else ROLE=unrio-doppler-iq1m.safetensors; M=unrio-doppler:refined; fi
mapfile -t C < <(ls "$R"/s3sel-"$BR"/*/model.safetensors)
.venv/bin/python benchmarks/select_checkpoint.py "${C[@]}" --role $ROLE --method $M --out runs/select-1220c-$BR-imu
