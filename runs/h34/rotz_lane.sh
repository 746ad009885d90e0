#!/usr/bin/env bash
# runs/h34/rotz_lane.sh: per-trace array yaw from `unrio calibrate` (PC source, lever arm off), applied to the answers
# in the radar frame (experiments/ab/run.py ROTZ_DEG) — val2/val3 indoor-lateral and indoor-forward, UNRIO + PC
cd /work/main
for S in 2 3; do
  for T in data/val$S/indoor-lateral/indoor-lateral/val/*-val-* data/val$S/indoor-forward/indoor-forward/val/*-val-*; do
    n=$(basename $T); O=runs/h34/rotz-v$S; mkdir -p $O
    [ -f $O/$n/done ] && continue
    OMP_NUM_THREADS=1 nice -n 5 .venv/bin/unrio calibrate $T --out $O/$n.calib.yaml --lever-arm off --no-progress > $O/$n.calib.log 2>&1
    A=$(.venv/bin/python -c "
import numpy as np, yaml
from scipy.spatial.transform import Rotation
from unrio.datasets.registry import open_trace
c = np.asarray(yaml.safe_load(open('$O/$n.calib.yaml'))['T_body_radar'], float)[:3, :3]
n = np.asarray(open_trace('$T').T_body_radar, float)[:3, :3]
print(Rotation.from_matrix(n.T @ c).as_euler('zyx', degrees=True)[0])")
    echo "$n $A" >> $O/yaw.txt
    ROTZ_DEG=$A OMP_NUM_THREADS=1 nice -n 5 .venv/bin/python experiments/ab/run.py run $T --mode 2d -m unrio-velocity -m pc \
      --threads 1 --no-progress --out $O > $O/$n.log 2>&1 && touch $O/$n/done
  done
done
echo rotz done $(date)
