#!/usr/bin/env bash
# runs/h34/yaw_lane.sh: the H34b arm (array yaw in the pose graph) — UNRIO velocity, then PC, on the 96 indoor + 7
# outdoor-fast val traces, one lane (the other core trains)
cd /work/main
sets="h v2 v3 v4 v5 v6"
for m in unrio-velocity pc; do
  for s in $sets; do
    if [ $s = h ]; then T=$(ls -d data/heldout/{indoor-forward,indoor-lateral,indoor-dynamic,outdoor-fast}/val/*-val-*)
    else T=$(ls -d data/val${s#v}/*/*/val/*-val-*); fi
    O=runs/h34/y-$s; [ $m = pc ] && O=runs/h34/ypc-$s
    CONFIG=runs/h34/yaw.yaml nice -n 2 bash experiments/ab/e2e.sh $O "" $m $T
  done
done
echo yaw lane done $(date)
