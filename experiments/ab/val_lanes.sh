#!/usr/bin/env bash
# experiments/ab/val_lanes.sh PREFIX METHODS: the decision sets of experiments/README.md — the 96 indoor val traces
# (heldout val + val2…val6) and the 7 outdoor-fast — run by experiments/ab/e2e.sh into PREFIX + SET (e.g. runs/h34/c-h,
# runs/h34/c-v2 …) in 2 lanes (heldout/val2/val3 | val4/val5/val6), logs PREFIX + lane1.log / lane2.log. WEIGHTS and
# CONFIG (env) go to e2e.sh. About 16 min for UNRIO velocity on 2 free cores.
cd "$(dirname "$0")/../.." || exit 1
P=$1; M=${2:-unrio-velocity}
traces() { if [ "$1" = h ]; then ls -d data/heldout/{indoor-forward,indoor-lateral,indoor-dynamic,outdoor-fast}/val/*-val-*
           else ls -d data/val${1#v}/*/*/val/*-val-*; fi; }
( for s in h v2 v3; do bash experiments/ab/e2e.sh "$P$s" "" "$M" $(traces $s); done; echo lane1 done $(date) ) \
  > "${P}lane1.log" 2>&1 &
( for s in v4 v5 v6; do bash experiments/ab/e2e.sh "$P$s" "" "$M" $(traces $s); done; echo lane2 done $(date) ) \
  > "${P}lane2.log" 2>&1 &
wait
