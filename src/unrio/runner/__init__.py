"""The runner: methods table, run config, front-end factory, the loop over frames, run directories.

``run_trace(trace, RunConfig(...)) -> TraceRun`` runs every configured method in one pass;
``write_trace_run(out, run, metrics)`` writes self-describing run directories; ``discover_runs`` reads them
back. Scoring lives in :mod:`unrio.eval` (which imports this package, never the reverse).
"""
