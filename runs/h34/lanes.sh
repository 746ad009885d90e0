#!/usr/bin/env bash
# runs/h34/lanes.sh W : the H34 candidate arm on the 96 indoor + 7 outdoor val traces, 2 lanes
cd /work/main
W=$1
( for s in h v2 v3; do
    if [ $s = h ]; then T=$(ls -d data/heldout/{indoor-forward,indoor-lateral,indoor-dynamic,outdoor-fast}/val/*-val-*)
    else T=$(ls -d data/val${s#v}/*/*/val/*-val-*); fi
    WEIGHTS=$W bash experiments/ab/e2e.sh runs/h34/c-$s "" unrio-velocity $T
  done; echo lane1 done $(date) ) > runs/h34/lane1.log 2>&1 &
( for s in v4 v5 v6; do
    T=$(ls -d data/val${s#v}/*/*/val/*-val-*)
    WEIGHTS=$W bash experiments/ab/e2e.sh runs/h34/c-$s "" unrio-velocity $T
  done; echo lane2 done $(date) ) > runs/h34/lane2.log 2>&1 &
wait
