"""Evaluation: evo metrics, paper-style tables, figures, ablations, runtime, the demo.

Public API (the CLI uses exactly these):

* :mod:`unrio.eval.metrics` — ``evaluate_trajectory(est, ref, mode='2d'|'3d') -> TrajectoryMetrics`` (evo APE
  with Umeyama alignment, RPE at 10 m on reference-cut segments, matched pose count, alignment),
  ``evaluate_velocity(v, v_gt, cov) -> VelocityMetrics`` (RMSE per axis, 1σ/2σ coverage, NLL);
* :mod:`unrio.eval.tables` — ``ResultTable`` (per-trace APE/RPE, best/second marks, wins, medians;
  Markdown/CSV/JSON), ``Cell.failure`` for failed runs;
* :mod:`unrio.eval.plots` — trajectories, velocity error with ±σ bands, calibration (one colour per method);
* :mod:`unrio.eval.report` — ``evaluate_runs(run_dirs, out)`` and ``write_report``;
* :mod:`unrio.eval.ablation` — ``run_ablation`` (paper Table III), :mod:`unrio.eval.runtime` —
  ``bench_runtime`` (paper runtime table), :mod:`unrio.eval.demo` — ``run_demo``.

The runner that produces run directories is :func:`unrio.runner.loop.run_trace`; :mod:`unrio.eval.runs`
scores what it returns (``run_and_evaluate``: run → score → write).
"""
