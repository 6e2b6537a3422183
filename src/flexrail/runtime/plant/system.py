"""The design model as numbers and names: :class:`Plant`, the complete system (19) with
sensor noise, and the checks of its matrices (shape, finite, symmetric (semi)definite) that
the LQG synthesis (:mod:`flexrail.runtime.control.lqg`) applies to its weights too."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexrail.errors import DesignError, ParameterError

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["Plant"]

_SYM_RTOL = 1e-9      # relative asymmetry tolerated in a weight or intensity matrix


class _Shape(tuple):
    """A shape that prints as 'array of shape (m, n)' inside a ParameterError."""
    def __repr__(self) -> str:
        return f"array of shape {tuple(self)}"


def _matrix(name: str, value: object, rows: int | None, cols: int | None,
            what: str = "") -> np.ndarray:
    """``value`` as a finite float array of shape (rows, cols; None: any) or raise naming it."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and rows in (1, None) and cols in (1, None):
        arr = arr.reshape(1, 1)
    if arr.ndim != 2 or any(want is not None and got != want
                            for got, want in zip(arr.shape, (rows, cols))):
        expected = tuple("any" if k is None else k for k in (rows, cols))
        raise ParameterError(name, _Shape(arr.shape),
                             f"expected shape ({expected[0]}, {expected[1]}){what}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, "a matrix with NaN or inf entries", "all entries finite")
    return arr


def _square(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    n = arr.shape[0] if arr.ndim == 2 else None
    return _matrix(name, arr, n, n, " (square)")


def _symmetric(name: str, M: np.ndarray, definite: bool) -> np.ndarray:
    """Check that M is symmetric positive (semi)definite; return its symmetric part."""
    scale = max(1.0, float(np.max(np.abs(M), initial=0.0)))
    if not np.allclose(M, M.T, rtol=0.0, atol=_SYM_RTOL * scale):
        raise DesignError(f"{name} is not symmetric")
    M = 0.5 * (M + M.T)
    low = float(np.linalg.eigvalsh(M)[0]) if M.size else 0.0
    if low <= 1e-14 * scale if definite else low < -1e-12 * scale:
        kind = "definite" if definite else "semidefinite"
        raise DesignError(f"{name} is not positive {kind}: smallest eigenvalue {low:.6g}")
    return M


def _names(field: str, names: Sequence[str], count: int) -> tuple[str, ...]:
    names = tuple(str(s) for s in names)
    if len(names) != count:
        raise ParameterError(field, names, f"expected {count} names, one per row/column")
    if len(set(names)) != len(names):
        raise ParameterError(field, names, "names must be unique")
    return names


@dataclass(frozen=True, eq=False)
class Plant:
    """The complete system of eq. (19) with sensor noise, as numbers and names.

    ``x' = A x + Bw gamma + Bu u``, ``y = C1 x + D1 u + theta``, ``z = C2 x + D u``;
    ``W`` is the intensity of the white noise ``gamma`` (a float is taken as a
    multiple of the identity). Arrays are stored read-only.
    """

    A: np.ndarray
    Bw: np.ndarray
    Bu: np.ndarray
    C1: np.ndarray
    D1: np.ndarray
    C2: np.ndarray
    D: np.ndarray
    W: np.ndarray
    states: tuple[str, ...]
    noise_inputs: tuple[str, ...]
    control_inputs: tuple[str, ...]
    measurements: tuple[str, ...]
    performance: tuple[str, ...]

    def __post_init__(self) -> None:
        n, q, m = len(self.states), len(self.noise_inputs), len(self.control_inputs)
        r, p = len(self.measurements), len(self.performance)
        W = np.asarray(self.W, dtype=float)
        if W.ndim == 0:
            W = W * np.eye(q)
        rows = {"states": n, "noise inputs": q, "control inputs": m, "measurements": r,
                "performance outputs": p}
        for field, (rs, cs) in {"A": ("states", "states"), "Bw": ("states", "noise inputs"),
                                "Bu": ("states", "control inputs"),
                                "C1": ("measurements", "states"),
                                "D1": ("measurements", "control inputs"),
                                "C2": ("performance outputs", "states"),
                                "D": ("performance outputs", "control inputs"),
                                "W": ("noise inputs", "noise inputs")}.items():
            arr = _matrix(field, W if field == "W" else getattr(self, field), rows[rs],
                          rows[cs], f" ({rs} x {cs})").copy()
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)
        _symmetric("W", self.W, definite=False)
        for field, count in (("states", n), ("noise_inputs", q), ("control_inputs", m),
                             ("measurements", r), ("performance", p)):
            object.__setattr__(self, field, _names(field, getattr(self, field), count))

    def passive_system(self) -> "control.StateSpace":
        """Passive vehicle (u = 0): inputs gamma, outputs [z..., u...] with u rows zero.

        The outputs match those of :func:`closed_loop`, so passive and active
        results can be compared name by name.
        """
        import control
        m, n, q = len(self.control_inputs), len(self.states), len(self.noise_inputs)
        return control.StateSpace(
            self.A, self.Bw, np.vstack([self.C2, np.zeros((m, n))]),
            np.zeros((len(self.performance) + m, q)),
            inputs=list(self.noise_inputs), outputs=list(self.performance + self.control_inputs),
            states=list(self.states), name="passive")
