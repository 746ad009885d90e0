#!/usr/bin/env bash
# the 32 indoor test traces (test2 + test3) with the H35z default (σ_z factors), one lane: per-frame coverage on test
cd "$(dirname "$0")/../.." || exit 1
for s in 2 3; do bash experiments/ab/e2e.sh runs/h35/zt-t$s "" unrio-velocity $(ls -d data/test$s/*/*/test/*); done
echo done $(date)
