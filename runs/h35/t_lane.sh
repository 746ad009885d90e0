#!/usr/bin/env bash
# the 32 indoor test traces (test2 + test3) with H35 shipped (and the H35z default), one lane
cd "$(dirname "$0")/../.." || exit 1
for s in 2 3; do bash experiments/ab/e2e.sh runs/h35/t-t$s "" unrio-velocity $(ls -d data/test$s/*/*/test/*); done
echo done $(date)
