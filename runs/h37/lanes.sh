#!/usr/bin/env bash
# runs/h37/lanes.sh W : the H37 candidate arm on the 96 indoor + 7 outdoor val traces, 2 lanes (runs/h37/c-*)
cd /work/main && WEIGHTS=$1 bash experiments/ab/val_lanes.sh runs/h37/c- unrio-velocity
