"""Long run: memory and per-frame time over a long simulated trace, first minute vs last minute (issue 15).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_longrun.py --minutes 20 --trace-dir /tmp/unrio-longrun \
        [--method pc --method unrio-velocity] [--weights random]
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_longrun.py --trace data/longrun/indoor-forward/test/indoor-forward-test-000

The trace is simulated once into ``--trace-dir`` (reused when complete), or ``--trace`` names one already
written (e.g. by ``nice -n 10 unrio simulate indoor-forward --traces 1 --duration 1200 --split test --out
data/longrun``). One method per pass (so each
method's own growth is seen), through the runner with its results streamed to run directories in a temporary
folder, as ``unrio run`` does. Memory is the anonymous RSS (``RssAnon`` in ``/proc/self/status``: the heap, excluding the
memory-mapped trace and shared libraries), sampled every frame through the runner's :class:`RunSink`;
per-frame time is the wall time between consecutive frames of the pass. Prints a Markdown table: anonymous
RSS at the end of the first and of the last minute, growth per frame over the pass after the first minute
(least-squares slope), median and p90 per-frame time in the first and the last minute, and their ratio.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from unrio.datasets.registry import open_trace
from unrio.datasets.roverd.writer import is_complete
from unrio.runner.config import RunConfig
from unrio.runner.loop import run_trace
from unrio.runner.rundir import RunStream
from unrio.sim.suites import simulate_trace, trace_name


def rss_anon_kib() -> int:
    """Anonymous resident memory of this process (KiB): heap and stacks, not mapped files."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    raise RuntimeError("/proc/self/status has no RssAnon (not Linux?)")


class Probe(RunStream):
    """The run directory stream plus, per frame of the first method, a time stamp and the anonymous RSS."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.first = next(iter(self.dirs))
        self.t: list[float] = []
        self.rss: list[int] = []

    def measurement(self, method, m):
        super().measurement(method, m)
        if method == self.first:
            self.t.append(time.perf_counter())
            self.rss.append(rss_anon_kib())


def trace_for(minutes: float, root: Path, suite: str) -> Path:
    p = root / suite / "test" / trace_name(suite, "test", 0)
    if not is_complete(p):
        t0 = time.perf_counter()
        print(f"simulating {minutes:g} min of {suite} into {root} …", flush=True)
        p = Path(simulate_trace(root, suite, split="test", index=0, duration_s=60.0 * minutes, force=True))
        print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
    return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--trace-dir", type=Path, default=Path("/tmp/unrio-longrun"))
    ap.add_argument("--trace", type=Path, default=None, help="an existing trace (overrides --minutes/--trace-dir)")
    ap.add_argument("--suite", default="indoor-forward")
    ap.add_argument("--method", action="append", default=None)
    ap.add_argument("--weights", default=None, help="network weights (default: shipped; 'random' for plumbing)")
    ap.add_argument("--max-frames", type=int, default=None, help="stop each pass after N frames")
    a = ap.parse_args()
    path = a.trace if a.trace is not None else trace_for(a.minutes, a.trace_dir, a.suite)
    rows = []
    for name in a.method or ["pc", "unrio-velocity"]:
        tr = open_trace(path)
        over: dict = {"methods": [name], "runner": {"max_frames": a.max_frames}}
        if a.weights:
            over["frontends"] = {"network": {"weights": a.weights}}
        cfg = RunConfig.model_validate(over)
        with tempfile.TemporaryDirectory() as out:
            p = Probe(out, tr, cfg)
            try:
                run = run_trace(tr, cfg, progress=False, sink=p)
            finally:
                p.close()
        status = run.methods[name].status
        t, rss = np.asarray(p.t), np.asarray(p.rss, float)
        dt_ms = np.diff(t) * 1e3
        fpm = int(round(60.0 / tr.radar.frame_period_s))
        n = len(dt_ms)
        first, last = dt_ms[: min(fpm, n)], dt_ms[max(n - fpm, 0):]
        k = np.arange(len(rss))
        sel = k >= min(fpm, len(rss) - 2)
        slope = float(np.polyfit(k[sel], rss[sel], 1)[0]) if sel.sum() > 2 else float("nan")
        rows.append((name, status, len(t), rss[min(fpm, len(rss)) - 1] / 1024, rss[-1] / 1024,
                     slope * 1024, np.median(first), np.percentile(first, 90), np.median(last),
                     np.percentile(last, 90), np.median(last) / np.median(first)))
    minutes = tr.n_frames * tr.radar.frame_period_s / 60.0
    print(f"\ntrace: {path} ({minutes:.1f} min, {tr.n_frames} frames)\n")
    print("| method | status | frames | RssAnon end of min 1 (MiB) | RssAnon end (MiB) | growth after min 1 "
          "(B/frame) | median ms first min | p90 first | median ms last min | p90 last | last / first |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.0f} | {r[6]:.1f} | {r[7]:.1f} | "
              f"{r[8]:.1f} | {r[9]:.1f} | {r[10]:.2f} |")


if __name__ == "__main__":
    main()
