#!/usr/bin/env bash
# one lane (the other core trains H35): the KEPTCONFLICT arm over the 96 indoor + 7 outdoor-fast val traces
cd "$(dirname "$0")/../.." || exit 1
traces() { if [ "$1" = h ]; then ls -d data/heldout/{indoor-forward,indoor-lateral,indoor-dynamic,outdoor-fast}/val/*-val-*
           else ls -d data/val${1#v}/*/*/val/*-val-*; fi; }
for s in v5 h v2 v3 v4 v6; do KEPTCONFLICT=on bash experiments/ab/e2e.sh runs/h35/k-$s "" unrio-velocity $(traces $s); done
echo done $(date)
