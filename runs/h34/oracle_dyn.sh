#!/usr/bin/env bash
# runs/h34/oracle_dyn.sh: the phase-error-free oracle of the val2/val3 dynamic traces, UNRIO velocity and PC; each
# oracle trace is deleted after its runs (0.45 GB each)
cd /work/main
for S in 1 2; do
  O=data/oracle-v$((S+1))
  OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python runs/h34/oracle_gen.py $S $O indoor-dynamic 8
  nice -n 5 bash experiments/ab/e2e.sh runs/h34/oracle-v$((S+1)) "" unrio-velocity,pc $O/indoor-dynamic/val/*-val-*
  rm -rf $O/indoor-dynamic
done
echo dynamic done $(date)
