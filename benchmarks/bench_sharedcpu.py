"""Shared CPU: per-frame latency and demo CPU time, quiet vs while a second process keeps one core busy (issue 15).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sharedcpu.py --trace TRACE [--frames 300] \
        [--demo-duration 5] [--weights random]

1. Latency: ``unrio-velocity`` (spectrum FFT + network + pose graph) over ``--frames`` frames of TRACE, per-frame
   time = front end + back end (the runner's own timings), with the default threading (one torch thread) and
   with torch's own default (``num_threads: null``, what unrio did before), each quiet and under load (a
   child process spinning one core). Target: p99 ≤ 50 ms (the frame period) under load.
2. Demo: a reduced ``unrio demo`` (``--demo-duration`` s traces, every method), CPU time of this process and
   its children (``getrusage``) quiet vs under load. Target: loaded ≤ 1.3× quiet.

"Quiet" is relative on a machine shared with other jobs: the load average is printed with each row.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from unrio.datasets.registry import open_trace
from unrio.eval.demo import run_demo
from unrio.runner.config import RunConfig
from unrio.runner.loop import run_trace


def _spin() -> None:  # pragma: no cover - runs in the load process
    while True:
        pass


@contextmanager
def one_core_busy(on: bool):
    if not on:
        yield
        return
    p = mp.get_context("spawn").Process(target=_spin, daemon=True)
    p.start()
    time.sleep(0.5)
    try:
        yield
    finally:
        p.kill()
        p.join()


def _cpu_s() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def latency(trace: Path, frames: int, threads: int | None, weights: str | None, loaded: bool) -> dict:
    net: dict = {"num_threads": threads}
    if weights:
        net["weights"] = weights
    cfg = RunConfig.model_validate({"methods": ["unrio-velocity"], "frontends": {"network": net},
                                    "runner": {"max_frames": frames}})
    if threads is None:  # torch's own default: as many threads as cores
        import torch

        torch.set_num_threads(os.cpu_count() or 1)
    with one_core_busy(loaded):
        load = os.getloadavg()[0]
        run = run_trace(open_trace(trace), cfg, progress=False)
    t = run.methods["unrio-velocity"].timings["total_per_frame"]
    return {"median": t["median_ms"], "p99": t["p99_ms"], "mean": t["mean_ms"], "load": load}


def demo_cpu(duration_s: float, weights: str | None, loaded: bool) -> dict:
    cfg = RunConfig.model_validate({"frontends": {"network": {"weights": weights}}} if weights else {})
    with tempfile.TemporaryDirectory() as out, one_core_busy(loaded):
        load = os.getloadavg()[0]
        c0, w0 = _cpu_s(), time.perf_counter()
        run_demo(Path(out) / "demo", config=cfg, duration_s=duration_s, workers=2, progress=False,
                 echo=lambda *a: None)
        return {"cpu_s": _cpu_s() - c0, "wall_s": time.perf_counter() - w0, "load": load}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trace", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--demo-duration", type=float, default=5.0)
    ap.add_argument("--no-demo", action="store_true")
    a = ap.parse_args()
    print(f"cores: {os.cpu_count()}")
    print("\n| threading | load process | median ms | mean ms | p99 ms | ≤ 50 ms | load avg |")
    print("|---|---|---:|---:|---:|---|---:|")
    for threads in (1, None):
        for loaded in (False, True):
            r = latency(a.trace, a.frames, threads, a.weights, loaded)
            name = "1 torch thread (default)" if threads == 1 else "torch default (before)"
            print(f"| {name} | {'1 core busy' if loaded else 'none'} | {r['median']:.1f} | {r['mean']:.1f} | "
                  f"{r['p99']:.1f} | {'yes' if r['p99'] <= 50 else 'no'} | {r['load']:.1f} |", flush=True)
    if a.no_demo:
        return
    q = demo_cpu(a.demo_duration, a.weights, False)
    b = demo_cpu(a.demo_duration, a.weights, True)
    print(f"\n| reduced demo ({a.demo_duration:g} s traces) | CPU s | wall s | load avg |\n|---|---:|---:|---:|")
    print(f"| quiet | {q['cpu_s']:.1f} | {q['wall_s']:.1f} | {q['load']:.1f} |")
    print(f"| 1 core busy | {b['cpu_s']:.1f} | {b['wall_s']:.1f} | {b['load']:.1f} |")
    print(f"\nCPU loaded / quiet = {b['cpu_s'] / q['cpu_s']:.2f} (target ≤ 1.3)")


if __name__ == "__main__":
    main()
