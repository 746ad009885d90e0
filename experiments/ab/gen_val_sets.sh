#!/usr/bin/env bash
# The decision sets of experiments/README.md: data/heldout's 23 val traces (16 indoor + 7 outdoor-fast; the recipe
# reconstructed from RESULTS history in the tenth 2026-12-21 session, close to but not byte-identical with the traces
# before it), val2 / val3 (16 indoor each). About 15 GB; ~25 min on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
.venv/bin/python - <<'P'
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
sys.path.insert(0, "benchmarks")
from eval_velocity import generate_missing
# 000 at 8 s (--generate 1 --duration 8), indoor 001-003 and dynamic 004-007 at 15 s, outdoor-fast 001/002 at 20 s,
# 003-006 at 15 s; every 2nd radar frame
for s, n, d in (("indoor-forward", 1, 8.0), ("indoor-lateral", 1, 8.0), ("indoor-dynamic", 1, 8.0), ("outdoor-fast", 1, 8.0)):
    generate_missing(Path("data/heldout"), [s], n, d, 2, "val")
def one(a):
    generate_missing(Path("data/heldout"), [a[0]], a[1], a[2], 2, "val")
with ProcessPoolExecutor(2) as ex:
    list(ex.map(one, [("indoor-forward", 4, 15.0), ("indoor-lateral", 4, 15.0), ("indoor-dynamic", 8, 15.0),
                      ("outdoor-fast", 3, 20.0)]))
generate_missing(Path("data/heldout"), ["outdoor-fast"], 7, 15.0, 2, "val")
P
for S in 1 2; do
  for s in indoor-forward indoor-lateral; do
    [ -d data/val$((S+1))/$s ] || .venv/bin/unrio simulate $s --split val --seed $S --traces 4 --out data/val$((S+1))/$s --workers 2
  done
  [ -d data/val$((S+1))/indoor-dynamic ] || .venv/bin/unrio simulate indoor-dynamic --split val --seed $S --traces 8 \
     --out data/val$((S+1))/indoor-dynamic --workers 2
done
