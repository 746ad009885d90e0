#!/usr/bin/env bash
# runs/h36/lanes.sh W : the H36 candidate arm on the 96 indoor + 7 outdoor val traces, 2 lanes (runs/h36/c-*)
cd /work/main && WEIGHTS=$1 bash experiments/ab/val_lanes.sh runs/h36/c- unrio-velocity
