"""Build the front ends a set of methods needs on one trace (construction only; the maths lives in
:mod:`unrio.velocity`).

Methods with the same ``frontend_id`` share one instance (``pc`` and ``ekf-rio`` share the CFAR/RANSAC
front end); network front ends of one branch share one :class:`NetworkVelocityEstimator` and therefore one
network pass per frame; a constant-covariance arm wraps the front end it overrides. IQ front ends (CFAR,
network) sit behind the input-sanity gate (:class:`unrio.velocity.sanity.SanityGate`) unless
``runner.input_gate`` is off.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from unrio.datasets.trace import Trace
from unrio.errors import ConfigError
from unrio.runner.config import RunConfig
from unrio.runner.methods import Method
from unrio.velocity.groundtruth import GroundTruthFrontEnd
from unrio.velocity.measurement import ConstantCovariance, FrontEnd
from unrio.velocity.pointcloud import CfarFrontEnd
from unrio.velocity.sanity import SanityGate

if TYPE_CHECKING:
    from unrio.velocity.network import NetworkVelocityEstimator

log = logging.getLogger(__name__)

#: front ends beyond the built-in ``cfar``, ``gt`` and ``net:<branch>``: key → ``factory(trace, cfg)``
FRONTENDS: dict[str, Callable[[Trace, RunConfig], FrontEnd]] = {}

#: network estimators already built, keyed by (branch, radar preset, weights): reuse one across traces
EstimatorCache = dict[tuple[str, str, str], "NetworkVelocityEstimator"]


def default_imu_preset(trace: Trace) -> str:
    """The estimator IMU preset for a trace: the simulator's, else by dataset kind (the back ends' and the refined
    read-outs' IMU track's)."""
    extra = trace.meta.extra or {}
    sim = extra.get("sim") or {}
    for name in (sim.get("imu_preset"), extra.get("imu_preset")):
        if name:
            return str(name)
    return {"coloradar": "gx5", "rosbag": "rio-handheld"}.get(trace.meta.kind, "mti3")


def network_estimator(branch: str, trace: Trace, cfg: RunConfig,
                      cache: EstimatorCache | None = None) -> NetworkVelocityEstimator:
    """The estimator of ``branch`` for ``trace``'s radar with the configured weights (built once per cache)."""
    from unrio.velocity.network import NetworkVelocityEstimator, random_checkpoint  # torch boundary

    net = cfg.frontends.network
    if trace.radar is None:
        raise ConfigError(f"{trace.path}: field 'radar': network branch '{branch}' needs raw IQ, the trace has "
                          f"only point clouds")
    weights: str | Path | None = net.weights.get(branch) if isinstance(net.weights, dict) else net.weights
    if weights == "random":
        weights = random_checkpoint(branch, trace.radar, model=net.random_model, seed=net.random_seed)
    key = (branch, trace.radar.name, str(weights))
    if cache is not None and key in cache:
        return cache[key]
    est = NetworkVelocityEstimator(branch=branch, weights=weights, radar_cfg=trace.radar, device=net.device,
                                   dtype=net.dtype, wls_ridge=net.wls_ridge)
    if cache is not None:
        cache[key] = est
    return est


def build_frontend(m: Method, trace: Trace, cfg: RunConfig, built: dict[tuple, FrontEnd],
                   cache: EstimatorCache | None = None) -> FrontEnd:
    """The front end of method ``m`` (reusing ``built`` instances, which it extends)."""
    fid = m.frontend_id
    if fid in built:
        return built[fid]
    fe: FrontEnd
    if m.cov_override is not None:
        inner = build_frontend(replace(m, cov_override=None), trace, cfg, built, cache)
        fe = ConstantCovariance(inner, m.cov_override, f"{inner.name}@const")
    elif m.frontend == "gt":
        fe = GroundTruthFrontEnd(cfg.frontends.gt.sigma_mps, seed=cfg.frontends.gt.seed)
    elif m.frontend == "cfar":
        c = cfg.frontends.cfar
        fe = CfarFrontEnd(trace.radar if trace.has_iq else None, c.cfar, c.ransac)
        if trace.has_iq and cfg.runner.input_gate:
            fe = SanityGate(fe)
    elif m.frontend.startswith("net:"):
        from unrio.velocity.network import ImuFirst, NetworkFrontEnd  # torch boundary

        # the refined read-outs' IMU track is fed the trace's IMU with the back ends' noise preset
        net_fe = NetworkFrontEnd(network_estimator(m.frontend.split(":", 1)[1], trace, cfg, cache), m.readout,
                                 imu_preset=cfg.backends.imu_preset or default_imu_preset(trace),
                                 pitch_calib=cfg.frontends.network.pitch_calib)
        fe = net_fe
        if cfg.runner.input_gate:
            # the IMU track is fed before the gate, so a refused frame's IMU interval is not lost (H11 finding 2)
            fe = ImuFirst(SanityGate(net_fe), net_fe) if net_fe.imu_track is not None else SanityGate(net_fe)
    elif m.frontend in FRONTENDS:
        fe = FRONTENDS[m.frontend](trace, cfg)
    else:
        raise ConfigError(f"method '{m.name}': field 'frontend': expected cfar, gt, net:<branch> or one of "
                          f"{sorted(FRONTENDS)}, found {m.frontend!r}")
    built[fid] = fe
    return fe


def build_frontends(methods: list[Method], trace: Trace, cfg: RunConfig,
                    cache: EstimatorCache | None = None) -> tuple[dict[str, FrontEnd], dict[str, str]]:
    """``({method: front end}, {method: why it could not be built})``. A front end that cannot be built (no
    weights, no IQ) fails only the methods that need it."""
    built: dict[tuple, FrontEnd] = {}
    cache = {} if cache is None else cache  # read-outs of one branch share one estimator (one pass per frame)
    out: dict[str, FrontEnd] = {}
    errs: dict[str, str] = {}
    for m in methods:
        try:
            out[m.name] = build_frontend(m, trace, cfg, built, cache)
        except Exception as exc:  # noqa: BLE001 - recorded per method, not fatal for the others
            errs[m.name] = f"{type(exc).__name__}: {exc}"
            log.warning("front end of %s unavailable: %s", m.name, errs[m.name])
    return out, errs
