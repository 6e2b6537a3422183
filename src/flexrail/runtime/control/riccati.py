"""Riccati equations solved to the accuracy their conditioning allows.

scipy's Schur-vector solvers (``solve_continuous_are``, ``solve_discrete_are``) are
backward stable only up to the conditioning of the invariant-subspace basis they form; on
the 52-state design model their solutions carry errors of 1e-9 to 1e-8 of their scale,
which change with the BLAS kernel. A few Newton steps on the residual (Kleinman's
iteration for the continuous equation, Hewer's for the discrete one), each a Lyapunov or
Stein equation of the closed loop, bring the error down to the conditioning of the
equation itself, so the gains no longer depend on how the BLAS sums.

.. math::

    \\text{CARE: } A^TX + XA - (XB + N)R^{-1}(B^TX + N^T) + Q = 0, \\qquad
    A_K^T\\,\\Delta + \\Delta A_K = -\\mathcal R(X),

    \\text{DARE: } A^TXA - X - (A^TXB + N)(R + B^TXB)^{-1}(B^TXA + N^T) + Q = 0, \\qquad
    A_K^T\\,\\Delta A_K - \\Delta = -\\mathcal R(X),

with :math:`A_K = A - BK` the closed loop of the current iterate.

.. [1] D. L. Kleinman, "On an iterative technique for Riccati equation computations",
   IEEE Trans. Automatic Control 13(1), 1968.
.. [2] G. A. Hewer, "An iterative technique for the computation of the steady state
   gains for the discrete optimal regulator", IEEE Trans. Automatic Control 16(4), 1971.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError

__all__ = ["RiccatiSolution", "care", "dare"]

NEWTON_STEPS = 3         # at most; each step squares the error until rounding is reached


@dataclass(frozen=True, eq=False)
class RiccatiSolution:
    """A stabilising solution X, its gain K (u = -K x) and its relative residual."""

    X: np.ndarray
    K: np.ndarray
    residual: float       # ||R(X)|| / (||Q|| + ||A^T X|| ...): the backward error
    steps: int            # Newton steps taken


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _care_parts(A, B, Q, R, N, X):
    K = np.linalg.solve(R, B.T @ X + N.T)
    AX = A.T @ X
    res = AX + AX.T - (X @ B + N) @ K + Q
    scale = np.linalg.norm(Q, 1) + 2 * np.linalg.norm(AX, 1) + np.linalg.norm((X @ B + N) @ K, 1)
    return K, _sym(res), scale


def _dare_parts(A, B, Q, R, N, X):
    BX = B.T @ X
    G = R + BX @ B
    F = BX @ A + N.T
    K = np.linalg.solve(G, F)
    AXA = A.T @ X @ A
    res = AXA - X - F.T @ K + Q
    scale = np.linalg.norm(Q, 1) + np.linalg.norm(AXA, 1) + np.linalg.norm(X, 1) + \
        np.linalg.norm(F.T @ K, 1)
    return K, _sym(res), scale


def _refine(which: str, parts, correction, A, B, Q, R, N, X) -> RiccatiSolution:
    K, res, scale = parts(A, B, Q, R, N, X)
    rel = float(np.linalg.norm(res, 1) / max(scale, np.finfo(float).tiny))
    steps = 0
    while steps < NEWTON_STEPS and rel > 4 * np.finfo(float).eps:
        dX = _sym(correction(A - B @ K, res))
        if not np.all(np.isfinite(dX)):
            break
        K1, res1, scale1 = parts(A, B, Q, R, N, X + dX)
        rel1 = float(np.linalg.norm(res1, 1) / max(scale1, np.finfo(float).tiny))
        if not rel1 < rel:           # rounding reached: keep the better iterate
            break
        X, K, res, rel = X + dX, K1, res1, rel1
        steps += 1
    if not np.all(np.isfinite(X)):
        raise DesignError(f"no stabilising solution of the {which} Riccati equation "
                          f"(non-finite solution)")
    return RiccatiSolution(X, K, rel, steps)


def _solve(kind: str, A, B, Q, R, N, which: str) -> RiccatiSolution:
    """scipy's Schur-vector solution of the ``kind`` ("continuous" or "discrete") equation,
    then Newton steps (:func:`_refine`).  Where scipy's balancing of the Hamiltonian
    pencil makes its eigenvalue reordering fail, the unbalanced pencil: the Newton steps
    restore the accuracy."""
    solver, parts, correction, name = _KINDS[kind]
    N = np.zeros(B.shape) if N is None else np.asarray(N, dtype=float)
    failure = f"no stabilising solution of the {name}{which} Riccati equation"
    try:
        try:
            X = solver(A, B, Q, R, s=N)
        except (np.linalg.LinAlgError, ValueError):
            X = solver(A, B, Q, R, s=N, balanced=False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{failure} ({exc})") from None
    if not np.all(np.isfinite(X)):
        raise DesignError(f"{failure} (non-finite solution)")
    return _refine(which, parts, correction, A, B, Q, R, N, _sym(X))


# solver, residual, Newton correction of the closed loop A_K, and the name in errors:
# continuous A_K^T dX + dX A_K = -res (scipy solves a X + X a^H = q); discrete
# A_K^T dX A_K - dX + res = 0 (scipy solves a X a^H - X + q = 0)
_KINDS = {
    "continuous": (scipy.linalg.solve_continuous_are, _care_parts,
                   lambda Acl, res: scipy.linalg.solve_continuous_lyapunov(Acl.T, -res), ""),
    "discrete": (scipy.linalg.solve_discrete_are, _dare_parts,
                 lambda Acl, res: scipy.linalg.solve_discrete_lyapunov(Acl.T, res,
                                                                       method="bilinear"),
                 "discrete "),
}


def care(A, B, Q, R, N=None, which: str = "regulator") -> RiccatiSolution:
    """Stabilising solution of the continuous algebraic Riccati equation, refined by
    Newton's method (module docstring); ``which`` names it in errors."""
    return _solve("continuous", A, B, Q, R, N, which)


def dare(A, B, Q, R, N=None, which: str = "regulator") -> RiccatiSolution:
    """Stabilising solution of the discrete algebraic Riccati equation, refined by
    Newton's method (module docstring); ``which`` names it in errors."""
    return _solve("discrete", A, B, Q, R, N, which)
