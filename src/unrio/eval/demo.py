"""``unrio demo``: simulate a small held-out suite, run every method, print the table, write a report.

Fresh-machine friendly: needs no data of the user's own. The suite (test split, scenes never used in
training) covers forward motion, lateral motion, a fast ride whose Doppler aliases (v > v_max), and a scene
with moving people. Sized to finish in under 10 minutes on 2 CPU cores.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from unrio.datasets.roverd.writer import is_complete
from unrio.eval.report import Evaluation, evaluate_runs, write_report
from unrio.eval.runs import run_and_evaluate
from unrio.radar.config import preset
from unrio.runner.config import RunConfig
from unrio.runner.frontends import EstimatorCache
from unrio.sim.suites import load_suite, simulate_trace, trace_name

#: (suite, test-split index) of the demo traces
DEMO_TRACES: tuple[tuple[str, int], ...] = (
    ("indoor-forward", 0),
    ("indoor-lateral", 0),
    ("outdoor-fast", 0),
    ("indoor-dynamic", 0),
)


@dataclass
class DemoResult:
    out_dir: Path
    report: Path
    evaluation: Evaluation
    traces: list[Path] = field(default_factory=list)
    wall_s: dict[str, float] = field(default_factory=dict)


def child_threads(n_workers: int) -> int:
    """Threads per worker process so that the pool's total never exceeds the CPU cores."""
    return max(1, (os.cpu_count() or 1) // max(n_workers, 1))


def limit_threads(n: int) -> None:
    """Pool initializer: cap BLAS/OpenMP (and torch, if loaded) threads of this worker at ``n``."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)


def simulate_traces(jobs, out_dir: Path, *, duration_s: float, seed: int = 0, workers: int = 1,
                    progress: bool = True, split: str = "test") -> list[Path]:
    """Simulate ``jobs`` = [(suite, index)] into ``out_dir``; reuses traces already there (same arguments give
    identical traces). One progress bar over all frames (sequential) or traces (``workers > 1``)."""
    paths, todo = {}, []
    for suite, idx in jobs:
        p = out_dir / suite / split / trace_name(suite, split, idx)
        if is_complete(p):
            paths[(suite, idx)] = p
        else:
            todo.append((suite, idx))
    if todo and workers > 1:
        with tqdm(total=len(todo), desc="simulate", unit="trace", disable=not progress) as bar, \
                ProcessPoolExecutor(max_workers=min(workers, len(todo)), initializer=limit_threads,
                                    initargs=(child_threads(min(workers, len(todo))),)) as ex:
            futs = {(s, i): ex.submit(simulate_trace, out_dir, s, split=split, index=i, seed=seed,
                                      duration_s=duration_s, force=True) for s, i in todo}
            for k, f in futs.items():
                paths[k] = Path(f.result())
                bar.update(1)
    elif todo:
        frames = {}
        for s, _ in todo:
            cfg = load_suite(s)
            frames[s] = int(duration_s / preset(cfg.radar_preset).frame_period_s)
        with tqdm(total=sum(frames[s] for s, _ in todo), desc="simulate", unit="frame",
                  disable=not progress) as bar:
            for s, i in todo:
                base = bar.n

                def cb(done, total, base=base):
                    bar.n = base + done
                    bar.refresh()

                paths[(s, i)] = Path(simulate_trace(out_dir, s, split=split, index=i, seed=seed,
                                                    duration_s=duration_s, progress=cb, force=True))
                bar.n = base + frames[s]
                bar.refresh()
    return [paths[j] for j in jobs]


def run_demo(out_dir: str | Path = "unrio-demo", *, config: RunConfig | None = None, duration_s: float = 20.0,
             workers: int = 2, progress: bool = True, seed: int = 0, jobs=DEMO_TRACES, echo=print) -> DemoResult:
    """Simulate, run ``config`` (default: every method, 2-D) in one pass per trace, evaluate, plot, and write
    ``report.md``."""
    cfg = config or RunConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wall = {}
    t0 = time.perf_counter()
    echo(f"[1/3] simulating {len(jobs)} held-out test traces ({duration_s:g} s each) into {out / 'traces'}")
    traces = simulate_traces(list(jobs), out / "traces", duration_s=duration_s, seed=seed, workers=workers,
                             progress=progress)
    wall["simulate_s"] = time.perf_counter() - t0
    methods = cfg.resolved_methods()
    echo(f"[2/3] running {len(methods)} methods ({', '.join(m.name for m in methods)}) on each trace")
    t1 = time.perf_counter()
    estimators: EstimatorCache = {}
    for tr in traces:
        run_and_evaluate(tr, cfg, out / "runs", progress=progress, estimators=estimators)
    wall["run_s"] = time.perf_counter() - t1
    echo(f"[3/3] evaluating (evo APE / RPE at 10 m, {cfg.mode.upper()}: per trace) and plotting")
    t2 = time.perf_counter()
    ev = evaluate_runs([out / "runs"], out, mode=cfg.mode, title="unrio demo — simulated held-out traces")
    wall["evaluate_s"] = time.perf_counter() - t2
    wall["total_s"] = time.perf_counter() - t0
    weights = cfg.frontends.network.weights
    cmd = f"unrio demo --out {out}" + (f" --duration {duration_s:g}" if duration_s != 20.0 else "")
    if weights is not None:
        w = [weights] if isinstance(weights, str) else [f"{k}={v}" for k, v in weights.items()]
        cmd += "".join(f" --weights {x}" for x in w)
    intro = (f"Simulated held-out test traces ({', '.join(s for s, _ in jobs)}; {duration_s:g} s each), every "
             f"method run with {'the shipped' if weights is None else weights} weights. Generated by "
             f"`{cmd}` in {wall['total_s'] / 60:.1f} min "
             f"(simulate {wall['simulate_s']:.0f} s, run {wall['run_s']:.0f} s, evaluate {wall['evaluate_s']:.0f} s).")
    report = write_report(ev, out / "report.md", title="unrio demo", intro=intro)
    return DemoResult(out, report, ev, traces, wall)
