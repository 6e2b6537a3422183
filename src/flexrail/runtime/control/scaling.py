"""Units in which a controller design is well conditioned.

The design model mixes metres, m/s and m/s², forces of kilonewtons and Padé states of
micrometres: its weights run from 2e-3 to 7e4, R is near 1e-10, and A's entries span
eleven decades. Posed in those units, the Riccati equations and the Van Loan matrix
exponentials lose up to eight digits, and which eight depends on the BLAS kernel.

:class:`Scaling` holds diagonal changes of variable

.. math::

    x = T_x\\tilde x,\\quad u = T_u\\tilde u,\\quad y = T_y\\tilde y,\\quad
    z = T_z\\tilde z,\\quad \\gamma = T_w\\tilde\\gamma,

chosen so that every scaled signal is of order one: each state by its passive RMS (the
Lyapunov solution of the open loop), each force by :math:`R_{ii}^{-1/2}`, each output by
:math:`Q_{ii}^{-1/2}`, each sensor by its noise :math:`V_{ii}^{1/2}`, each noise input by
:math:`W_{ii}^{1/2}`. Every factor is rounded to a power of two, so that scaling and
unscaling are exact in floating point: the scaled problem is the same problem, not an
approximation of it, and the design it gives is the design of the physical units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["Scaling", "power_of_two"]


def power_of_two(values) -> np.ndarray:
    """Each positive finite value rounded to the nearest power of two (others: 1)."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v) & (v > 0.0)
    out = np.ones_like(v)
    out[ok] = np.exp2(np.round(np.log2(v[ok])))
    return out


def _state_scale(A: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Passive RMS of each state of x' = A x + w (intensity G), as powers of two; for an
    open loop that is not stable, or states the noise leaves untouched, LAPACK's
    balancing of A (gebal, itself in powers of two)."""
    _, (balance, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    t = np.asarray(balance, dtype=float)
    if np.all(np.linalg.eigvals(A).real < 0.0):
        try:
            P = scipy.linalg.solve_continuous_lyapunov(A, -G)
        except (np.linalg.LinAlgError, ValueError):
            return t
        d = np.diag(P)
        ok = np.isfinite(d) & (d > 1e-30 * max(float(np.max(np.abs(d), initial=0.0)), 1e-300))
        t = np.where(ok, power_of_two(np.sqrt(np.where(ok, d, 1.0))), t)
    return t


@dataclass(frozen=True, eq=False)
class Scaling:
    """Diagonal power-of-two factors: physical = factor * scaled (module docstring)."""

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray
    w: np.ndarray

    @classmethod
    def identity(cls, n: int, m: int, r: int, p: int, q: int) -> "Scaling":
        return cls(*(np.ones(k) for k in (n, m, r, p, q)))

    @classmethod
    def for_design(cls, A, Bw, W, Q, R, V, D=None) -> "Scaling":
        """The factors for a design of weights Q (outputs), R (forces) and sensor noise
        intensities V on the plant (A, Bw) driven by noise of intensity W; with the
        outputs' feedthrough D of the forces, each force is scaled by its whole weight
        :math:`(R + D^TQD)_{ii}^{-1/2}`."""
        A, Bw, W = (np.asarray(M, dtype=float) for M in (A, Bw, W))
        W = W.reshape(Bw.shape[1], Bw.shape[1])
        diag = (lambda M: np.diag(np.asarray(M, dtype=float))
                if np.ndim(M) == 2 else np.asarray(M, dtype=float))
        Ru = diag(R) if D is None else diag(np.asarray(R, dtype=float) + np.asarray(D).T @
                                            np.asarray(Q, dtype=float) @ np.asarray(D))
        return cls(x=_state_scale(A, Bw @ W @ Bw.T),
                   u=power_of_two(Ru ** -0.5),
                   y=power_of_two(diag(V) ** 0.5),
                   z=power_of_two(np.where(diag(Q) > 0, diag(Q), 1.0) ** -0.5),
                   w=power_of_two(np.diag(W) ** 0.5))

    # physical -> scaled: M~ = T_left^-1 M T_right, weights W~ = T W T
    @staticmethod
    def _map(M, left, right):
        return np.asarray(M, dtype=float) / left[:, None] * right[None, :]

    def matrices(self, A, Bw, Bu, C1, D1, C2, D):
        """The plant's matrices in scaled variables."""
        x, u, y, z, w = self.x, self.u, self.y, self.z, self.w
        return (self._map(A, x, x), self._map(Bw, x, w), self._map(Bu, x, u),
                self._map(C1, y, x), self._map(D1, y, u), self._map(C2, z, x),
                self._map(D, z, u))

    def weights(self, Q, R, V, W):
        """Q, R (cost of outputs, forces), V, W (intensities) in scaled variables."""
        u, y, z, w = self.u, self.y, self.z, self.w
        V = np.diag(V) if np.ndim(V) == 1 else np.asarray(V, dtype=float)
        return (np.asarray(Q, float) * z[:, None] * z[None, :],
                np.asarray(R, float) * u[:, None] * u[None, :],
                V / y[:, None] / y[None, :],
                np.asarray(W, float).reshape(len(w), len(w)) / w[:, None] / w[None, :])

    def regulator(self, K_scaled: np.ndarray) -> np.ndarray:
        """u = -K x from u~ = -K~ x~."""
        return self._map(K_scaled, 1.0 / self.u, self.x ** -1.0)

    def estimator(self, L_scaled: np.ndarray) -> np.ndarray:
        """x^ gain on y from the scaled one."""
        return self._map(L_scaled, 1.0 / self.x, self.y ** -1.0)

    def cost(self, P_scaled: np.ndarray) -> np.ndarray:
        """x' P x from x~' P~ x~."""
        return self._map(P_scaled, self.x, 1.0 / self.x)

    def covariance(self, S_scaled: np.ndarray) -> np.ndarray:
        """E[x x'] from E[x~ x~']."""
        return self._map(S_scaled, 1.0 / self.x, self.x)
