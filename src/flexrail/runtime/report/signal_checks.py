"""The checks of what the comfort indices take: frequency grids, one-sided PSDs and
uniformly sampled records.  Each returns the input as a float array or raises one
:class:`~flexrail.errors.ParameterError` naming the argument, what it holds and what is
allowed."""

from __future__ import annotations

import numpy as np

from flexrail.errors import ParameterError

__all__ = ["describe", "as_real_array", "check_frequencies", "as_1d", "check_psd",
           "check_signal"]


def describe(x: np.ndarray) -> str:
    bad = ~np.isfinite(x)
    if x.size == 0 or bad.any():
        return f"array of shape {x.shape} with {int(bad.sum())} non-finite entries"
    return f"array of shape {x.shape}, min {x.min():.6g}, max {x.max():.6g}"


def as_real_array(name: str, x: object) -> np.ndarray:
    try:
        if not np.iscomplexobj(x):
            return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        pass
    raise ParameterError(name, type(x).__name__, "must be an array of real numbers")


def check_frequencies(name: str, f_hz: object) -> np.ndarray:
    f = as_real_array(name, f_hz)
    if not np.all(np.isfinite(f)) or np.any(f < 0.0):
        raise ParameterError(name, describe(f), "frequencies must be finite and >= 0 Hz")
    return f


def as_1d(name: str, x: object, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = as_real_array(name, x)
    if arr.ndim != 1 or arr.size < 2 or (shape is not None and arr.shape != shape):
        need = f"shape {shape}" if shape is not None else "at least 2 points"
        raise ParameterError(name, f"shape {arr.shape}", f"must be a 1-D array with {need}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, describe(arr), "all entries must be finite")
    return arr


def check_psd(f_hz: object, psd: object,
               psd_name: str = "psd_one_sided") -> tuple[np.ndarray, np.ndarray]:
    f = as_1d("f_hz", f_hz)
    if f[0] < 0.0 or np.any(np.diff(f) <= 0.0):
        raise ParameterError("f_hz", describe(f), "must be >= 0 Hz and strictly increasing")
    g = as_1d(psd_name, psd, f.shape)
    if np.any(g < 0.0):
        raise ParameterError(psd_name, describe(g), "a PSD must be >= 0 everywhere")
    return f, g


def check_signal(t: object, a: object) -> tuple[np.ndarray, np.ndarray, float]:
    t = as_1d("t", t)
    a = as_1d("a", a, t.shape)
    dt = np.diff(t)
    if np.any(dt <= 0.0) or np.ptp(dt) > 1e-3 * dt.mean():
        raise ParameterError("t", describe(t), "must be strictly increasing and uniformly "
                             "spaced (spread of steps <= 0.1 %)")
    return t, a, 1.0 / float(dt.mean())
