"""The one methods table: every method's name, display label, colour, table order, front end and back end.

A method is a front end (``frontend`` key and its ``readout``) feeding a back end (``pgo`` | ``ekf``), and
optionally a constant covariance replacing the front end's own (``cov_override``, the ablations' Σ̄ arms).
Table order (the paper's columns, baselines first, then the ground-truth reference) is the order of
:data:`METHODS`; tables, figures and ``'all'`` use it.

==================== ============================================ ======================================
method               front end                                    back end
==================== ============================================ ======================================
``pc``               CFAR point cloud → RANSAC/LSQ                pose graph
``ekf-rio``          CFAR point cloud → RANSAC/LSQ                EKF-RIO
``grt``              GRT velocity, fixed Σ = 0.01·I               pose graph
``unrio-doppler``    network Doppler image + depth-log-var WLS,   pose graph
                     spectrally refined (read-out ``refined``)
``unrio-doppler-unc`` network Doppler image + Doppler-log-var WLS pose graph (same network pass)
                     spectrally refined (``unc-refined``)
``unrio-velocity``   network velocity head + per-frame Σ,         pose graph
                     spectrally refined (``refined``)
``gt-velocity``      ground-truth v_radar + N(0, σ²) noise        pose graph (upper bound, not ranked)
==================== ============================================ ======================================

The three UNRIO methods read their network pass out through :mod:`unrio.velocity.refine` (the network's v, Σ
as the prior of a dense-spectrum refinement); the raw network read-outs (``default``, ``unc``) stay reachable
as the ablation arms ``<method>@raw`` (:mod:`unrio.eval.ablation`) or a ``MethodOverride`` with that read-out.
Held-out numbers: benchmarks/RESULTS_refine.md.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from unrio.errors import ConfigError

#: built-in front-end keys: ``cfar``, ``gt``, ``net:<branch>``; more via :data:`unrio.runner.frontends.FRONTENDS`
FrontEndKey = str
#: built-in back ends ``pgo`` and ``ekf``; more via :data:`unrio.odometry.backend.BACKENDS`
BackendKind = str
Readout = Literal["default", "uniform", "unc", "refined", "unc-refined"]


@dataclass(frozen=True)
class Method:
    """One row of the methods table (``cov_override`` 3×3 (m/s)² as nested tuples, or None)."""

    name: str
    label: str
    color: str
    frontend: FrontEndKey
    backend: BackendKind = "pgo"
    readout: Readout = "default"
    description: str = ""
    reference: bool = False
    cov_override: tuple[tuple[float, ...], ...] | None = None

    @property
    def frontend_id(self) -> tuple:
        """Identity of the front-end instance this method needs (methods with equal ids share one)."""
        return (self.frontend, self.readout, self.cov_override)

    def with_cov(self, name: str, cov, description: str = "") -> Method:
        """The same front end and back end with the constant covariance ``cov (3, 3)`` (m/s)²."""
        c = np.asarray(cov, dtype=float).reshape(3, 3)
        return replace(self, name=name, label=label(name), color=color(name), description=description or
                       self.description, cov_override=tuple(map(tuple, c.tolist())))

    def with_readout(self, name: str, readout: Readout, description: str = "") -> Method:
        return replace(self, name=name, label=label(name), color=color(name), readout=readout,
                       description=description or self.description)

    def to_dict(self) -> dict:
        return {"name": self.name, "frontend": self.frontend, "readout": self.readout, "backend": self.backend,
                "cov_override": None if self.cov_override is None else [list(r) for r in self.cov_override],
                "description": self.description}


#: every method, in table order (matplotlib tab10 hues)
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("pc", "PC", "#1f77b4", "cfar", "pgo",
           description="CFAR point cloud → RANSAC/LSQ velocity → pose graph"),
    Method("ekf-rio", "EKF-RIO", "#ff7f0e", "cfar", "ekf", description="CFAR point cloud → RANSAC/LSQ → EKF-RIO"),
    Method("grt", "GRT", "#2ca02c", "net:grt", description="GRT velocity, fixed Σ = 0.01·I → pose graph"),
    Method("unrio-doppler", "UNRIO Doppler", "#9467bd", "net:doppler", readout="refined",
           description="network Doppler image + depth-log-variance WLS, spectrally refined → pose graph"),
    Method("unrio-doppler-unc", "UNRIO Doppler-unc", "#8c564b", "net:doppler", readout="unc-refined",
           description="network Doppler image + Doppler-log-variance WLS, spectrally refined → pose graph (same "
                       "network pass as unrio-doppler)"),
    Method("unrio-velocity", "UNRIO velocity", "#d62728", "net:velocity", readout="refined",
           description="network velocity + per-frame Σ, spectrally refined → pose graph"),
    Method("gt-velocity", "GT velocity", "#7f7f7f", "gt", reference=True,
           description="ground-truth v_radar + N(0, σ²I) noise → pose graph (upper bound)"),
)}

#: colours of methods outside the table (ablation arms), picked by a stable hash of the name
_EXTRA_COLORS = ("#e377c2", "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173")


def label(method: str) -> str:
    """Display label; ablation arms ``base@arm`` read ``Label (arm)``."""
    base, _, arm = method.partition("@")
    lab = METHODS[base].label if base in METHODS else base
    return f"{lab} ({arm})" if arm else lab


def color(method: str) -> str:
    """Stable colour of ``method`` (names outside the table get one from a spare palette)."""
    if method in METHODS:
        return METHODS[method].color
    return _EXTRA_COLORS[zlib.crc32(method.encode()) % len(_EXTRA_COLORS)]


def is_reference(method: str) -> bool:
    """True for methods shown in tables but never ranked (the ground-truth upper bound and its arms)."""
    base = method.partition("@")[0]
    return base in METHODS and METHODS[base].reference


def sort_methods(methods: Iterable[str]) -> list[str]:
    """``methods`` in table order (known ones by :data:`METHODS`, the rest alphabetically after)."""
    order = list(METHODS)

    def key(m: str):
        base = m.partition("@")[0]
        return (order.index(base) if base in order else len(order), base, m)

    return sorted(set(methods), key=key)


def method(name: str) -> Method:
    """The table entry ``name``; :class:`ConfigError` naming the field otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(f"method: expected one of {list(METHODS)} or 'all', found {name!r}") from None
