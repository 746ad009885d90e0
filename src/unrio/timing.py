"""Wall-clock timing of repeated calls: the one helper every benchmark and `unrio bench` use."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_calls_ms(fn: Callable[[], object], n: int, warmup: int = 3) -> np.ndarray:
    """Call ``fn`` ``warmup`` times untimed, then ``n`` times; returns each call's wall time in ms ``(n,)``."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        out[i] = (time.perf_counter() - t0) * 1e3
    return out
