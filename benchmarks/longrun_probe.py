"""Revision-neutral long-run probe (issue 15): anonymous RSS and per-frame time of one method, measured around
the runner's synchroniser, so the same probe runs on an older checkout:

    PYTHONPATH=<that revision>/src OMP_NUM_THREADS=1 .venv/bin/python benchmarks/longrun_probe.py TRACE METHOD [N]

Prints one Markdown row: method, status, frames, RssAnon at the end of the first minute and at the end (MiB),
growth after the first minute (B/frame, least squares), median / p90 per-frame ms of the first and last minute,
last / first.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import unrio.runner.loop as loop
from unrio.datasets.registry import open_trace
from unrio.runner.config import RunConfig

T: list[float] = []
R: list[int] = []


def rss_anon_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    raise RuntimeError("no RssAnon in /proc/self/status")


class ProbedSynchronizer(loop.Synchronizer):
    def __iter__(self):
        for b in super().__iter__():
            T.append(time.perf_counter())
            R.append(rss_anon_kib())
            yield b


def main() -> None:
    path, name = sys.argv[1], sys.argv[2]
    n_frames = int(sys.argv[3]) if len(sys.argv) > 3 else None
    loop.Synchronizer = ProbedSynchronizer
    tr = open_trace(path)
    cfg = RunConfig.model_validate({"methods": [name], "runner": {"max_frames": n_frames}})
    run = loop.run_trace(tr, cfg, progress=False)
    t, r = np.asarray(T), np.asarray(R, float)
    dt = np.diff(t) * 1e3
    fpm = int(round(60.0 / tr.radar.frame_period_s))
    k = np.arange(len(r))
    sel = k >= fpm
    slope = np.polyfit(k[sel], r[sel], 1)[0] * 1024 if sel.sum() > 2 else float("nan")
    first, last = dt[:fpm], dt[-fpm:]
    print(f"| {name} | {run.methods[name].status} | {len(t)} | {r[min(fpm, len(r)) - 1] / 1024:.1f} | "
          f"{r[-1] / 1024:.1f} | {slope:.0f} | {np.median(first):.1f} | {np.percentile(first, 90):.1f} | "
          f"{np.median(last):.1f} | {np.percentile(last, 90):.1f} | {np.median(last) / np.median(first):.2f} |")


if __name__ == "__main__":
    main()
