"""Uncertainty ablation (paper Table III) on our data: sequences won on RPE (10 m).

Arms (each a pose-graph run differing only in the velocity measurement it is fed):

* velocity branch — per-frame Σ (``unrio-velocity``) vs a constant Σ̄_net (mean predicted covariance) and vs
  Σ̄_emp (empirical covariance of the velocity residual, E[e eᵀ] with e = v̂ − v*);
* Doppler branch — the same with the Doppler branch's WLS covariance (``unrio-doppler``);
* Doppler least-squares weighting — depth-log-variance weights vs uniform weights (raw network read-outs),
  both with Σ̄_emp (only v̂_d differs), and per-frame Σ vs uniform weights with Σ = (DᵀD)⁻¹ (no learned
  uncertainty at all);
* read-out — the methods' spectrally refined read-out (:mod:`unrio.velocity.refine`) vs the raw network
  read-out of the same pass (``@raw``: the paper's raw-network numbers).

Both constants are fitted on the TRAINING split, one trace per scene
(:func:`fit_constants`), by running the network front ends only (:func:`unrio.runner.loop.run_frontends`).
On the test traces every arm runs in the same single pass (:func:`unrio.eval.runs.run_and_evaluate` with
:func:`ablation_methods` in the config), so the network runs once per branch.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.errors import ModelError
from unrio.eval.runs import run_and_evaluate
from unrio.eval.tables import markdown_table
from unrio.runner.config import MethodOverride, RunConfig
from unrio.runner.frontends import EstimatorCache
from unrio.runner.loop import run_frontends
from unrio.runner.methods import METHODS, Method
from unrio.runner.rundir import json_clean

#: the raw network read-outs of the (spectrally refined) UNRIO methods: the paper's raw-network numbers
RAW_ARMS: tuple[Method, ...] = (
    METHODS["unrio-velocity"].with_readout("unrio-velocity@raw", "default", "velocity head + per-frame Σ, raw"),
    METHODS["unrio-doppler"].with_readout("unrio-doppler@raw", "default", "Doppler, depth-w WLS, raw"),
    METHODS["unrio-doppler-unc"].with_readout("unrio-doppler-unc@raw", "unc", "Doppler, Doppler-unc WLS, raw"),
)
_RAW = {m.name: m for m in RAW_ARMS}

#: (group, method with learned uncertainty, its description, ablated method, its description). The covariance
#: arms ablate the methods as shipped (spectrally refined); the least-squares-weighting arms compare raw
#: network read-outs (only the WLS weights differ); the read-out arms the refinement itself
ARMS: tuple[tuple[str, str, str, str, str], ...] = (
    ("Covariance, velocity branch", "unrio-velocity", "per-frame Σ", "unrio-velocity@sigma-net", "Σ̄_net"),
    ("Covariance, velocity branch", "unrio-velocity", "per-frame Σ", "unrio-velocity@sigma-emp", "Σ̄_emp"),
    ("Covariance, Doppler branch", "unrio-doppler", "per-frame Σ", "unrio-doppler@sigma-net", "Σ̄_net"),
    ("Covariance, Doppler branch", "unrio-doppler", "per-frame Σ", "unrio-doppler@sigma-emp", "Σ̄_emp"),
    ("Least-squares weighting, Doppler branch", "unrio-doppler@raw-emp", "depth w, Σ̄_emp (raw)",
     "unrio-doppler@uniform-emp", "uniform w, Σ̄_emp"),
    ("Least-squares weighting, Doppler branch", "unrio-doppler@raw", "depth w, per-frame Σ (raw)",
     "unrio-doppler@uniform", "uniform w, (DᵀD)⁻¹"),
    ("Read-out, velocity branch", "unrio-velocity", "spectrally refined", "unrio-velocity@raw", "raw network"),
    ("Read-out, Doppler branch", "unrio-doppler", "spectrally refined", "unrio-doppler@raw", "raw network"),
    ("Read-out, Doppler branch", "unrio-doppler-unc", "spectrally refined (Doppler-unc)", "unrio-doppler-unc@raw",
     "raw network (Doppler-unc)"),
)

#: the front ends the constants are fitted on: constant name → method
FIT_METHODS: dict[str, Method] = {
    "velocity": METHODS["unrio-velocity"],
    "doppler": METHODS["unrio-doppler"],
    "doppler-uniform": METHODS["unrio-doppler"].with_readout("unrio-doppler@uniform", "uniform",
                                                             "Doppler, uniform WLS weights, Σ = (DᵀD)⁻¹"),
}


@dataclass
class Constants:
    """Constant covariances (m/s)² fitted on training traces, per branch: ``net`` (mean predicted) and ``emp``
    (residual second moment); ``n`` frames used; ``traces`` their names."""

    net: dict[str, list] = field(default_factory=dict)
    emp: dict[str, list] = field(default_factory=dict)
    n: dict[str, int] = field(default_factory=dict)
    traces: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"net": self.net, "emp": self.emp, "n": self.n, "traces": self.traces}


def fit_constants(train_traces, cfg: RunConfig, *, estimators: EstimatorCache | None = None,
                  progress: bool = True, max_frames: int | None = None) -> Constants:
    """Σ̄_net and Σ̄_emp per branch (``velocity``, ``doppler``, ``doppler-uniform``) on the training traces."""
    fit_cfg = cfg.model_copy(update={
        "methods": [MethodOverride.of(m) for m in FIT_METHODS.values()],
        "runner": cfg.runner.model_copy(update={"max_frames": max_frames, "skip_invalid": True})})
    pools: dict[str, tuple[list, list]] = {}
    names = []
    for tr in train_traces:
        fr = run_frontends(tr, fit_cfg, progress=progress, estimators=estimators)
        if fr.errors:
            raise ModelError(f"ablation: front end(s) unavailable: {fr.errors}")
        names.append(fr.name)
        for branch, m in FIT_METHODS.items():
            lg = fr.logs.get(m.name)
            if lg is None:
                continue
            es, cs = pools.setdefault(branch, ([], []))
            es.append(lg.v_radar - fr.v_gt)
            cs.append(lg.cov)
    k = Constants(traces=names)
    for branch, (es, cs) in pools.items():
        e, c = np.concatenate(es), np.concatenate(cs)
        ok = np.isfinite(e).all(1) & np.isfinite(c).all((1, 2))
        if ok.sum() < 10:
            continue
        k.net[branch] = c[ok].mean(0).tolist()
        k.emp[branch] = (e[ok].T @ e[ok] / ok.sum()).tolist()
        k.n[branch] = int(ok.sum())
    return k


def ablation_methods(const: Constants, *, include_base: bool = True) -> list[Method]:
    """Every arm as a :class:`~unrio.runner.methods.Method` (the constants replace the front end's covariance)."""
    v, d = METHODS["unrio-velocity"], METHODS["unrio-doppler"]
    out = [v, d, METHODS["unrio-doppler-unc"]] if include_base else []
    out += list(RAW_ARMS)
    if "velocity" in const.net:
        out += [v.with_cov("unrio-velocity@sigma-net", const.net["velocity"], "velocity, constant Σ̄_net"),
                v.with_cov("unrio-velocity@sigma-emp", const.emp["velocity"], "velocity, constant Σ̄_emp")]
    if "doppler" in const.net:
        out += [d.with_cov("unrio-doppler@sigma-net", const.net["doppler"], "Doppler, constant Σ̄_net"),
                d.with_cov("unrio-doppler@sigma-emp", const.emp["doppler"], "Doppler, constant Σ̄_emp")]
        uni = FIT_METHODS["doppler-uniform"]
        out += [_RAW["unrio-doppler@raw"].with_cov("unrio-doppler@raw-emp", const.emp["doppler"],
                                                   "Doppler, depth-w WLS raw, constant Σ̄_emp")]
        out += [uni, uni.with_cov("unrio-doppler@uniform-emp", const.emp["doppler"],
                                  "Doppler, uniform WLS weights, constant Σ̄_emp (the depth-w arm's)")]
    return out


def wins(rpe: dict[str, dict[str, float | None]], a: str, b: str) -> tuple[int, int, int]:
    """``(a wins, b wins, traces compared)`` on RPE; a failed/undefined arm loses to a finished one."""
    wa = wb = n = 0
    for row in rpe.values():
        if a not in row or b not in row:
            continue
        x, y = row[a], row[b]
        fx, fy = x is not None and math.isfinite(x), y is not None and math.isfinite(y)
        if not fx and not fy:
            continue
        n += 1
        if fx and (not fy or x < y):
            wa += 1
        elif fy and (not fx or y < x):
            wb += 1
    return wa, wb, n


def rpe_by_trace(results) -> dict[str, dict[str, float | None]]:
    """``{trace: {method: RPE or None}}`` from run records (:func:`unrio.runner.rundir.discover_runs`) or from
    ``{trace: EvaluatedRun}``."""
    items = []
    if isinstance(results, dict):
        for tr, ev in results.items():
            for m, met in ev.metrics.items():
                items.append((tr, m, met, ev.status(m)))
    else:
        for r in results:
            items.append((r.trace, r.method, r.metrics, r.metrics.get("status")))
    out: dict[str, dict[str, float | None]] = {}
    for tr, m, met, status in items:
        mode = met.get("eval_mode", "2d")
        v = (met.get(mode) or {}).get("rpe_rmse_m") if status == "ok" else None
        out.setdefault(tr, {})[m] = v
    return out


def ablation_rows(rpe: dict, arms=ARMS) -> list[dict]:
    rows = []
    for group, a, da, b, db in arms:
        wa, wb, n = wins(rpe, a, b)
        if any(a in row and b in row for row in rpe.values()):  # both arms were run
            rows.append({"group": group, "unrio": da, "ablated": db, "method": a, "ablated_method": b,
                         "wins": wa, "losses": wb, "n": n})
    return rows


def ablation_markdown(columns: dict[str, list[dict]]) -> str:
    """Paper Table III layout: one column per dataset (``columns``: name → :func:`ablation_rows`)."""
    names = list(columns)
    keyed = {}
    order = []
    for name in names:
        for r in columns[name]:
            k = (r["group"], r["unrio"], r["ablated"])
            if k not in keyed:
                keyed[k] = {}
                order.append(k)
            keyed[k][name] = r
    lines = []
    last = None
    body = []
    for k in order:
        if k[0] != last:
            body.append([f"*{k[0]}*", "", *[""] * len(names)])
            last = k[0]
        cells = []
        for n in names:
            r = keyed[k].get(n)
            if r is None or r["n"] == 0:
                cells.append("—")
            else:
                s = f"{r['wins']} / {r['losses']}"
                cells.append(f"**{s}**" if r["wins"] > r["losses"] else s)
        body.append([k[1], k[2], *cells])
    lines.append(markdown_table(["UNRIO", "Ablated", *names], body, align="ll" + "c" * len(names)))
    lines.append("\nSequences won on RPE (10 m): *UNRIO arm wins / ablated arm wins* (bold where the UNRIO arm "
                 "wins more); a failed arm loses to one that finished; — = no trace with a defined RPE.")
    return "\n".join(lines)


def constants_markdown(const: Constants) -> str:
    rows = []
    for branch in const.net:
        dn = np.diag(np.asarray(const.net[branch]))
        de = np.diag(np.asarray(const.emp[branch]))
        rows.append([branch, const.n[branch], ", ".join(f"{x:.2e}" for x in dn), ", ".join(f"{x:.2e}" for x in de)])
    return markdown_table(["branch", "frames", "diag Σ̄_net (m/s)²", "diag Σ̄_emp (m/s)²"], rows) + (
        f"\n\nFitted on the training split, one trace per scene: {', '.join(const.traces)}.")


@dataclass
class AblationResult:
    constants: Constants
    rows: list[dict]
    rpe: dict
    run_root: object = None

    def markdown(self, column: str = "simulated") -> str:
        return ablation_markdown({column: self.rows})


def run_ablation(test_traces, train_traces, out_dir, *, config: RunConfig | None = None,
                 progress: bool = True, extra_methods=(), max_fit_frames: int | None = None) -> AblationResult:
    """Fit the constants on ``train_traces``, run every arm (and ``extra_methods``, table names) on
    ``test_traces`` in one pass per trace, and count sequences won on RPE (10 m)."""
    cfg = config or RunConfig()
    estimators: EstimatorCache = {}
    const = fit_constants(train_traces, cfg, estimators=estimators, progress=progress, max_frames=max_fit_frames)
    arms = ablation_methods(const)
    names = {m.name for m in arms}
    run_cfg = cfg.model_copy(update={"methods": [MethodOverride.of(m) for m in arms]
                                     + [m for m in extra_methods if m not in names]})
    run_cfg = RunConfig.model_validate(run_cfg.model_dump())
    out = Path(out_dir) if out_dir is not None else None
    results = {}
    for tr in test_traces:
        ev = run_and_evaluate(tr, run_cfg, None if out is None else out / "runs", progress=progress,
                              estimators=estimators)
        if ev.metrics:
            results[ev.run.name] = ev
    rpe = rpe_by_trace(results)
    rows = ablation_rows(rpe)
    ab = AblationResult(const, rows, rpe, out)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "ablation.json").write_text(json.dumps(json_clean({"constants": const.to_dict(), "rows": rows,
                                                                  "rpe": rpe}), indent=2))
        (out / "ablation.md").write_text(ab.markdown() + "\n\n" + constants_markdown(const) + "\n")
    return ab
