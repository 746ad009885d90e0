#!/usr/bin/env bash
# runs/h34/oracle_lane.sh: the phase-error-free oracle of the val2/val3 forward traces (after the lateral ones, run
# the same way by hand), shipped UNRIO velocity and PC on each (experiments/ab/e2e.sh)
cd /work/main
for S in 1 2; do
  O=data/oracle-v$((S+1))
  OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python runs/h34/oracle_gen.py $S $O indoor-forward 4
  nice -n 5 bash experiments/ab/e2e.sh runs/h34/oracle-v$((S+1)) "" unrio-velocity,pc $O/indoor-forward/val/*-val-*
done
echo forward done $(date)
