"""Simulated data for the shipped model weights (see src/unrio/weights/README.md).

Usage (from anywhere): ``python experiments/gen_model_data.py [--out DIR] [--reverse] [--first SUITE:SPLIT]``;
``--out`` defaults to ``data/sim`` under the repository root. Runs the plan trace by trace; several copies may
run at once: a trace is claimed by creating ``<out>/.claims/<suite>-<split>-<index>`` atomically and skipped
when its ``_sim/sim.json`` exists.
"""
import os
import sys
import time
from pathlib import Path

from unrio.sim.suites import simulate_trace, trace_name

REPO = Path(__file__).resolve().parents[1]
OUT = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else REPO / "data" / "sim"
PLAN = [
    # (suite, split, n_traces, duration_s, radar_rate_divider)
    *[(s, "train", 8, 24.0, 4) for s in ("indoor-forward", "indoor-lateral", "indoor-mixed", "indoor-dynamic",
                                         "outdoor-forward", "outdoor-fast")],
    *[(s, "test", 3, 20.0, 2) for s in ("indoor-forward", "indoor-lateral", "outdoor-fast")],
    *[(s, "val", 2, 12.0, 4) for s in ("indoor-forward", "indoor-lateral", "indoor-mixed", "indoor-dynamic",
                                       "outdoor-forward", "outdoor-fast")],
    *[(s, "train", 6, 30.0, 2) for s in ("coloradar-handheld", "coloradar-longboard")],
    *[(s, "test", 2, 20.0, 1) for s in ("coloradar-handheld", "coloradar-longboard")],
    *[(s, "test", 2, 20.0, 2) for s in ("outdoor-forward", "indoor-dynamic")],
]
jobs = [(s, sp, i, d, k) for s, sp, n, d, k in PLAN for i in range(n)]
if "--reverse" in sys.argv:
    jobs = jobs[::-1]
if "--first" in sys.argv:  # e.g. --first outdoor-fast:train : those traces first (reverse order), then the rest
    suite0, split0 = sys.argv[sys.argv.index("--first") + 1].split(":")
    first = [j for j in jobs if j[0] == suite0 and j[1] == split0][::-1]
    jobs = first + [j for j in jobs if j not in first]
(OUT / ".claims").mkdir(parents=True, exist_ok=True)
for suite, split, i, dur, div in jobs:
    name = trace_name(suite, split, i)
    if (OUT / suite / split / name / "_sim" / "sim.json").is_file():
        continue
    try:
        os.mkdir(OUT / ".claims" / name)
    except FileExistsError:
        continue
    t = time.time()
    simulate_trace(OUT, suite, split=split, index=i, seed=0, duration_s=dur, radar_rate_divider=div)
    print(f"{name} dur={dur} div={div}: {time.time() - t:.1f} s", flush=True)
