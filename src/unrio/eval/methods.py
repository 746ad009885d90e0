"""Method names, display labels, table order and plot colours — one place for every table and figure."""

from __future__ import annotations

#: all methods in the paper's column order (baselines first), then the ground-truth reference
METHOD_ORDER: tuple[str, ...] = ("pc", "ekf-rio", "grt", "unrio-doppler", "unrio-doppler-unc", "unrio-velocity",
                                 "gt-velocity")

METHOD_LABELS: dict[str, str] = {
    "pc": "PC",
    "ekf-rio": "EKF-RIO",
    "grt": "GRT",
    "unrio-doppler": "UNRIO Doppler",
    "unrio-doppler-unc": "UNRIO Doppler-unc",
    "unrio-velocity": "UNRIO velocity",
    "gt-velocity": "GT velocity",
}

#: one colour per method, used by every figure (matplotlib tab10 hues)
METHOD_COLORS: dict[str, str] = {
    "pc": "#1f77b4",
    "ekf-rio": "#ff7f0e",
    "grt": "#2ca02c",
    "unrio-doppler": "#9467bd",
    "unrio-doppler-unc": "#8c564b",
    "unrio-velocity": "#d62728",
    "gt-velocity": "#7f7f7f",
}

#: methods shown in tables but never ranked (an upper bound, not a competitor)
REFERENCE_METHODS: frozenset[str] = frozenset({"gt-velocity"})

_EXTRA = ("#e377c2", "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173")


def label(method: str) -> str:
    """Display label; ablation arms ``base@arm`` read ``Label (arm)``."""
    base, _, arm = method.partition("@")
    lab = METHOD_LABELS.get(base, base)
    return f"{lab} ({arm})" if arm else lab


def color(method: str) -> str:
    """Stable colour of ``method`` (unknown names get a stable colour from a spare palette)."""
    if method in METHOD_COLORS:
        return METHOD_COLORS[method]
    import zlib

    return _EXTRA[zlib.crc32(method.encode()) % len(_EXTRA)]


def sort_methods(methods) -> list[str]:
    """``methods`` in table order (known ones by :data:`METHOD_ORDER`, the rest alphabetically after)."""
    def key(m: str):
        base = m.partition("@")[0]
        return (METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER), base, m)

    return sorted(set(methods), key=key)
