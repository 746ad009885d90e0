#!/usr/bin/env bash
# runs/h37/t_lane.sh W : the 32 indoor test traces (test2 | test3, one lane each) with the H37 candidate W (runs/h37/t-*)
cd "$(dirname "$0")/../.." || exit 1
for s in 2 3; do WEIGHTS=$1 bash experiments/ab/e2e.sh runs/h37/t-t$s "" unrio-velocity $(ls -d data/test$s/*/*/test/*) & done
wait; echo done $(date)
