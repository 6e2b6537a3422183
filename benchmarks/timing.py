"""The one timing helper of the benchmark scripts (run from the repository root or from
benchmarks/: each script puts its own folder on sys.path)."""

from __future__ import annotations

import time


def best_of(fn, repeat: int = 3):
    """(best wall time in s, the last result) of ``repeat`` calls of ``fn``."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out
