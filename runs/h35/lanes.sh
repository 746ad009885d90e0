#!/usr/bin/env bash
# runs/h35/lanes.sh W : the H35 candidate arm on the 96 indoor + 7 outdoor val traces, 2 lanes (runs/h35/c-*)
cd /work/main && WEIGHTS=$1 bash experiments/ab/val_lanes.sh runs/h35/c- unrio-velocity
