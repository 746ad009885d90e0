"""Scoring what the runner returned, and the one run → score → write sequence every application uses.

:func:`method_metrics` adds to a method's run: velocity metrics against ground truth (RMSE, coverage, NLL),
the ground-truth path length, and evo APE/RPE in 2-D and 3-D (``eval_mode`` = the run's mode). A method
whose trajectory cannot be evaluated in its mode becomes ``failed`` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from unrio.datasets.registry import open_trace
from unrio.datasets.trace import Trace
from unrio.errors import EstimationError
from unrio.eval.metrics import evaluate_trajectory, evaluate_velocity, path_length_m
from unrio.runner.config import RunConfig
from unrio.runner.frontends import EstimatorCache
from unrio.runner.loop import MethodRun, TraceRun, run_trace
from unrio.runner.rundir import RunStream, write_trace_run


def method_metrics(run: TraceRun, mr: MethodRun) -> dict:
    """Evaluation of one method's run (merged into its ``metrics.json``)."""
    ms = mr.measurements
    out: dict = {"velocity": evaluate_velocity(ms.v_radar, run.v_gt, ms.cov).to_dict(),
                 "distance_m": None if run.groundtruth is None else path_length_m(run.groundtruth.p)}
    if mr.status == "failed" or run.groundtruth is None or mr.trajectory is None:
        if run.groundtruth is None and mr.status != "failed":
            out["trajectory_error"] = "not scored: the trace has no ground truth"
        return out
    mode = run.config.mode
    out["eval_mode"] = mode
    for md in ("2d", "3d"):
        try:
            out[md] = evaluate_trajectory(mr.trajectory, run.groundtruth, mode=md).to_dict()
        except EstimationError as exc:
            out[md] = None
            if md == mode:
                out["trajectory_error"] = f"evaluation: {exc}"
                if mr.status != "interrupted":
                    out["status"], out["error"] = "failed", out["trajectory_error"]
    return out


def evaluate_trace_run(run: TraceRun) -> dict[str, dict]:
    """:func:`method_metrics` of every method, by name."""
    return {name: method_metrics(run, mr) for name, mr in run.methods.items()}


@dataclass
class EvaluatedRun:
    """A trace run with its metrics per method (``status`` after evaluation) and run directories (if written)."""

    run: TraceRun
    metrics: dict[str, dict]
    run_dirs: dict[str, Path] = field(default_factory=dict)

    def status(self, method: str) -> str:
        return self.metrics[method].get("status", self.run.methods[method].status)

    def error(self, method: str) -> str | None:
        return self.metrics[method].get("error", self.run.methods[method].error)


def run_and_evaluate(trace: Trace | str | Path, config: RunConfig, out_dir: str | Path | None = None, *,
                     progress: bool = True, estimators: EstimatorCache | None = None) -> EvaluatedRun:
    """Run ``config`` on ``trace``, score every method, write run directories under ``out_dir`` (if given;
    states and measurements stream there during the pass, :class:`~unrio.runner.rundir.RunStream`)."""
    if out_dir is None:
        run = run_trace(trace, config, progress=progress, estimators=estimators)
        return EvaluatedRun(run, evaluate_trace_run(run), {})
    if not isinstance(trace, Trace):
        trace = open_trace(trace)
    stream = RunStream(out_dir, trace, config)
    try:
        run = run_trace(trace, config, progress=progress, estimators=estimators, sink=stream)
    finally:
        stream.close()
    metrics = evaluate_trace_run(run)
    return EvaluatedRun(run, metrics, write_trace_run(out_dir, run, metrics, stream.dirs))
