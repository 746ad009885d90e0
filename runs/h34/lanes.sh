#!/usr/bin/env bash
# runs/h34/lanes.sh W : the H34 candidate arm on the 96 indoor + 7 outdoor val traces, 2 lanes (runs/h34/c-*)
cd /work/main && WEIGHTS=$1 bash experiments/ab/val_lanes.sh runs/h34/c- unrio-velocity
