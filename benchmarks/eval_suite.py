"""End-to-end evaluation on simulated TEST suites → ``benchmarks/RESULTS_eval.md``.

    .venv/bin/python benchmarks/eval_suite.py --out /tmp/unrio-eval [--workers 2] [--duration 24]

Phases (each resumable; ``--phase all`` runs them in order):

1. ``simulate``  — IQ1M-preset test suite (forward, lateral, fast/aliased, dynamic; ``--n`` traces each, test
   split: scenes never used in training), one TRAINING trace per scene for the ablation constants, and a
   ColoRadar-preset test suite (handheld + longboard rides far above v_max).
2. ``classical`` — gt-velocity, pc, ekf-rio (no weights needed).
3. ``network``   — unrio-velocity, unrio-doppler, unrio-doppler-unc, grt and every ablation arm, in one pass
   per trace (the network runs once per branch and frame); constants fitted first on the training traces.
4. ``report``    — evo tables, wins, medians, velocity metrics, ablation, runtime bench, figures; writes
   RESULTS_eval.md (and ``docs/trajectories.png`` with ``--docs``).

Run directories of phases 2 and 3 live side by side (``<out>/runs/<trace>/<method>/latest``), so the table
compares every method on the same frames and the same 10 m segments.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

IQ1M_SUITES = ("indoor-forward", "indoor-lateral", "outdoor-fast", "indoor-dynamic")
COLO_SUITES = ("coloradar-handheld", "coloradar-longboard")
CLASSICAL = ("gt-velocity", "pc", "ekf-rio")
NETWORK = ("unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt")
#: the ColoRadar-preset suites move in 3-D (handheld tilt, longboard on slopes): 3-D back end and evaluation
COLO_MODE = "3d"
ROOT = Path(__file__).resolve().parents[1]


def _jobs(suites, n):
    return [(s, i) for s in suites for i in range(n)]


def phase_simulate(a):
    from unrio.eval.demo import simulate_traces

    t0 = time.perf_counter()
    tr = a.out / "traces"
    test = simulate_traces(_jobs(IQ1M_SUITES, a.n), tr, duration_s=a.duration, workers=a.workers, split="test")
    train = simulate_traces(_jobs(IQ1M_SUITES, 1), tr, duration_s=a.duration, workers=a.workers, split="train")
    colo = simulate_traces(_jobs(COLO_SUITES, a.n_colo), tr, duration_s=a.duration, workers=a.workers, split="test")
    colo_train = simulate_traces(_jobs(COLO_SUITES, 1), tr, duration_s=a.duration, workers=a.workers,
                                 split="train")
    man = {"test": list(map(str, test)), "train": list(map(str, train)), "colo_test": list(map(str, colo)),
           "colo_train": list(map(str, colo_train)), "duration_s": a.duration, "n": a.n, "n_colo": a.n_colo}
    (a.out / "manifest.json").write_text(json.dumps(man, indent=2))
    print(f"simulated {len(test) + len(train) + len(colo) + len(colo_train)} traces in "
          f"{time.perf_counter() - t0:.0f} s")


def _manifest(a):
    return json.loads((a.out / "manifest.json").read_text())


def _run_one(args):
    trace, runs, cfg_json = args
    from unrio.eval.runs import run_and_evaluate
    from unrio.runner.config import RunConfig

    cfg = RunConfig.model_validate_json(cfg_json)
    t0 = time.perf_counter()
    ev = run_and_evaluate(trace, cfg, runs, progress=False)
    bad = {m: ev.error(m) for m in ev.metrics if ev.status(m) != "ok"}
    return trace, time.perf_counter() - t0, bad


def _with_methods(cfg, methods):
    """``cfg`` running ``methods`` (table names or :class:`~unrio.runner.methods.Method` s)."""
    from unrio.runner.config import MethodOverride, RunConfig

    ms = [m if isinstance(m, str) else MethodOverride.of(m) for m in methods]
    return RunConfig.model_validate({**cfg.model_dump(mode="json"), "methods": [
        m if isinstance(m, str) else m.model_dump(mode="json") for m in ms]})


def _run_all(traces, methods, runs, cfg, workers):
    c = _with_methods(cfg, methods).model_dump_json()
    _run_jobs([(t, runs, c) for t in traces], workers, f"run {len(methods)} methods")


def _run_jobs(jobs, workers, desc="run"):
    from tqdm.auto import tqdm

    with tqdm(total=len(jobs), desc=desc, unit="trace") as bar:
        if workers <= 1:
            for j in jobs:
                tr, dt, bad = _run_one(j)
                bar.update(1)
                bar.write(f"  {Path(tr).name}: {dt:.0f} s" + (f"  failed: {bad}" if bad else ""))
        else:
            with ProcessPoolExecutor(max_workers=workers) as ex:
                for tr, dt, bad in ex.map(_run_one, jobs):
                    bar.update(1)
                    bar.write(f"  {Path(tr).name}: {dt:.0f} s" + (f"  failed: {bad}" if bad else ""))


def _fit_one(args):
    traces, cfg_json, max_frames = args
    from unrio.eval.ablation import fit_constants
    from unrio.runner.config import RunConfig

    try:
        return fit_constants(traces, RunConfig.model_validate_json(cfg_json), max_frames=max_frames,
                             progress=False), None
    except Exception as exc:  # noqa: BLE001 - e.g. no weights for this radar: reported, arms skipped
        return None, f"{type(exc).__name__}: {exc}"


def _cfg(a, mode="2d"):
    from unrio.cli.run import cli_overrides
    from unrio.runner.config import load_run_config

    return load_run_config(None, cli_overrides(mode=mode, weights=a.weights, seed=0,
                                               max_frames=a.max_frames, threads=1))


def phase_classical(a):
    m = _manifest(a)
    t0 = time.perf_counter()
    _run_all(m["test"], list(CLASSICAL), a.out / "runs", _cfg(a), a.workers)
    _run_all(m["colo_test"], list(CLASSICAL), a.out / "runs-coloradar", _cfg(a, COLO_MODE), a.workers)
    print(f"classical methods in {time.perf_counter() - t0:.0f} s")


def phase_network(a):
    from unrio.eval.ablation import ablation_methods
    from unrio.runner.rundir import json_clean

    m = _manifest(a)
    cfg, ccfg = _cfg(a), _cfg(a, COLO_MODE)
    t0 = time.perf_counter()
    sets = []
    if not a.only_colo:
        sets.append((m["train"], m["test"], cfg, "runs", "constants.json"))
    if not a.skip_colo:
        sets.append((m["colo_train"], m["colo_test"], ccfg, "runs-coloradar", "constants-coloradar.json"))
    fits = [(tr, c.model_dump_json(), a.fit_frames) for tr, _, c, _, _ in sets]
    with ProcessPoolExecutor(max_workers=max(1, min(a.workers, len(fits)))) as ex:
        consts = list(ex.map(_fit_one, fits))
    print(f"fitted ablation constants in {time.perf_counter() - t0:.0f} s")
    jobs = []
    for (const, err), (_, traces, c, runs, fname) in zip(consts, sets, strict=True):
        methods = list(NETWORK)
        if const is not None:
            (a.out / fname).write_text(json.dumps(json_clean(const.to_dict()), indent=2))
            methods += [m for m in ablation_methods(const, include_base=False) if m.name not in NETWORK]
        else:
            print(f"{fname}: constants not fitted ({err}); ablation arms skipped")
        cj = _with_methods(c, methods).model_dump_json()
        jobs += [(t, a.out / runs, cj) for t in traces]
    _run_jobs(jobs, a.workers, "network methods + ablation arms")
    print(f"network methods + ablation arms in {time.perf_counter() - t0:.0f} s")


def _claims(table, group_of) -> list[str]:
    """Automatic check of the mission's claims on this table (RPE)."""
    out = []
    for um in ("unrio-velocity", "unrio-doppler"):
        for base in ("pc", "ekf-rio"):
            rows = [r for r in table.rows if um in r.cells and base in r.cells]
            if not rows:
                continue
            by = {}
            for r in rows:
                u, b = r.cells[um].value("rpe"), r.cells[base].value("rpe")
                if u is None and b is None:
                    continue
                win = u is not None and (b is None or u < b)
                g = group_of(r)
                w, n = by.get(g, (0, 0))
                by[g] = (w + int(win), n + 1)
            tot_w = sum(w for w, _ in by.values())
            tot_n = sum(n for _, n in by.values())
            per = ", ".join(f"{g}: {w}/{n}" for g, (w, n) in sorted(by.items()))
            out.append(f"- {um} beats {base} on RPE on **{tot_w} of {tot_n}** traces ({per}).")
    return out


def phase_report(a):
    from unrio.eval.ablation import (
        Constants,
        ablation_markdown,
        ablation_rows,
        constants_markdown,
        rpe_by_trace,
    )
    from unrio.eval.report import runtime_markdown, velocity_markdown
    from unrio.eval.runtime import bench_runtime
    from unrio.eval.runtime import runtime_markdown as bench_markdown

    m = _manifest(a)
    out = a.out / "eval"
    t0 = time.perf_counter()
    main_methods = set(CLASSICAL) | set(NETWORK)

    def split(records):
        return [r for r in records if r.method in main_methods], [r for r in records if "@" in r.method or
                                                                    r.method in ("unrio-velocity", "unrio-doppler")]

    from unrio.runner.rundir import discover_runs

    recs = discover_runs([a.out / "runs"])
    main, arms = split(recs)
    from unrio.eval.report import (
        build_table,
        calibration_figure,
        pooled_velocity,
        trajectory_figure,
        velocity_figure,
    )
    from unrio.runner.rundir import json_clean

    table = build_table(main, mode="2d", title="Simulated IQ1M-preset test suite (2-D)")
    table3 = build_table(main, mode="3d", title="same, 3-D evaluation")
    vel = pooled_velocity(main)
    traj_png = trajectory_figure(main, out / "iq1m" / "trajectories.png", mode="2d")
    calibration_figure(main, out / "iq1m" / "calibration.png")
    seen = set()
    for row in table.rows:
        if row.group not in seen:
            seen.add(row.group)
            velocity_figure(main, row.trace, out / "iq1m" / f"velocity_{row.trace}.png")
    (out / "iq1m" / "results.csv").write_text(table.to_csv())
    (out / "iq1m" / "results.json").write_text(json.dumps(json_clean({"table": table.to_dict(), "velocity": vel}),
                                                          indent=2))
    ab_cols = {"IQ1M (sim)": ablation_rows(rpe_by_trace(arms))}
    colo_md = "(not run)"
    colo_recs = discover_runs([a.out / "runs-coloradar"]) if (a.out / "runs-coloradar").is_dir() else []
    if colo_recs:
        cmain, carms = split(colo_recs)
        ctable = build_table(cmain, mode=COLO_MODE, title=f"Simulated ColoRadar-preset test suite ({COLO_MODE})")
        colo_md = ctable.to_markdown() + "\n\n" + velocity_markdown(pooled_velocity(cmain))
        trajectory_figure(cmain, out / "coloradar" / "trajectories.png", mode=COLO_MODE)
        if carms:
            ab_cols = {"ColoRadar (sim)": ablation_rows(rpe_by_trace(carms)), **ab_cols}
    rt = None
    bench_json = a.out / "bench.json"
    if bench_json.is_file() and not a.rebench:
        from unrio.eval.runtime import RuntimeReport, StageTimes

        d = json.loads(bench_json.read_text())
        rt = RuntimeReport([StageTimes(**{k: v for k, v in r.items() if k != "total_ms"}) for r in d["rows"]],
                           d["threads"], d["device"], d["cpu"])
    elif not a.skip_bench:
        rt = bench_runtime(("iq1m-indoor", "coloradar"), weights=_bench_weights(a), n=a.bench_n, threads=1,
                           progress=False)
        bench_json.write_text(json.dumps(rt.to_dict(), indent=2))
    consts = []
    for f, name in (("constants.json", "IQ1M"), ("constants-coloradar.json", "ColoRadar")):
        if (a.out / f).is_file():
            c = Constants(**json.loads((a.out / f).read_text()))
            consts.append(f"*{name}*\n\n" + constants_markdown(c))

    def group_of(row):
        return row.group.replace("indoor-", "").replace("outdoor-", "")

    claims = _claims(table, group_of)
    weights_note = _weights_note(a)
    cmd = (f"`.venv/bin/python benchmarks/eval_suite.py --out {a.out} --n {a.n} --n-colo {a.n_colo} "
           f"--duration {a.duration:g} --workers {a.workers}"
           + (f" --fit-frames {a.fit_frames}" if a.fit_frames else "")
           + (f" --weights {' '.join(a.weights)}" if a.weights else "") + "`")
    lines = [
        "# unrio end-to-end evaluation (simulated test suites)", "",
        f"Produced by {cmd} on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} (2 shared CPU cores).", "",
        f"Test traces: {len(m['test'])} IQ1M-preset traces ({', '.join(IQ1M_SUITES)}; {a.n} each, test split — "
        f"scenes disjoint from training), {a.duration:g} s each (2 s static start), evaluated in 2-D as the paper "
        f"(evo: Umeyama SE(3)/planar alignment without scale; RPE at 10 m, segments cut on the ground truth). "
        f"Network weights: {weights_note}", "",
        "## Per-trace APE / RPE", "", table.to_markdown(), "",
        "## Claims checked on this table", "", *claims, "",
        *(["## Reading the results", "", a.notes.read_text().strip(), ""] if a.notes else []),
        "## Velocity-level metrics", "", velocity_markdown(vel), "",
        "## Uncertainty ablation (paper Table III)", "", ablation_markdown(ab_cols), "", *consts, "",
        "## Runtime", "", bench_markdown(rt) if rt else "(skipped)", "",
        "Per-method time measured inside the evaluation pass (shared machine, workers in parallel):", "",
        runtime_markdown(main), "",
        "## ColoRadar-preset suite (handheld + longboard)", "", colo_md, "",
        "## 3-D evaluation (same runs)", "", table3.to_markdown(summary=True), "",
        f"Figures: `{traj_png}`; per-trace velocity errors and calibration under `{out}`.",
    ]
    res = ROOT / "benchmarks" / "RESULTS_eval.md" if a.results is None else a.results
    res.write_text("\n".join(lines) + "\n")
    if a.docs:
        shutil.copy(traj_png, ROOT / "docs" / "trajectories.png")
    print(f"report in {time.perf_counter() - t0:.0f} s → {res}")


def _bench_weights(a):
    from unrio.cli.run import parse_weights

    w = parse_weights(a.weights)
    if w is not None:
        return w
    try:
        from unrio.velocity.network import default_weights

        default_weights("velocity", "iq1m-indoor")
        default_weights("doppler", "iq1m-indoor")
        return None
    except Exception:  # noqa: BLE001 - no shipped weights: the cost is the same with random weights
        return "random"


def _weights_note(a) -> str:
    if a.weights:
        return f"`{' '.join(a.weights)}`" + (" (untrained: plumbing only)" if "random" in a.weights else "")
    try:
        from unrio.resources import weights_dir

        files = sorted(p.name for p in weights_dir().glob("*.safetensors"))
        return "shipped (" + ", ".join(files) + "; see src/unrio/weights/README.md)" if files else "none shipped"
    except Exception:  # noqa: BLE001
        return "unknown"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("/tmp/unrio-eval"))
    p.add_argument("--phase", default="all", choices=["all", "simulate", "classical", "network", "report"])
    p.add_argument("--n", type=int, default=3, help="test traces per IQ1M suite (4 suites)")
    p.add_argument("--n-colo", type=int, default=2, help="test traces per ColoRadar suite (2 suites)")
    p.add_argument("--duration", type=float, default=24.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--weights", nargs="*", default=None)
    p.add_argument("--fit-frames", type=int, default=None, help="cap frames per training trace when fitting")
    p.add_argument("--max-frames", type=int, default=None, help="cap frames per test trace")
    p.add_argument("--bench-n", type=int, default=20)
    p.add_argument("--skip-bench", action="store_true")
    p.add_argument("--rebench", action="store_true", help="time again even if <out>/bench.json exists")
    p.add_argument("--skip-colo", action="store_true")
    p.add_argument("--only-colo", action="store_true", help="network phase: only the ColoRadar-preset suite")
    p.add_argument("--docs", action="store_true", help="copy the trajectory figure to docs/trajectories.png")
    p.add_argument("--results", type=Path, default=None)
    p.add_argument("--notes", type=Path, default=None, help="Markdown commentary to include in the report")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    phases = ["simulate", "classical", "network", "report"] if a.phase == "all" else [a.phase]
    for ph in phases:
        print(f"== {ph}", flush=True)
        globals()[f"phase_{ph}"](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
