"""The periodic covariance of a sampled-data loop's wheel copies: where each copy samples,
and the Stein equations over one period solved for the cross-covariances.

Part of :mod:`flexrail.runtime.plant.sampled` (its docstring states the equations):
:func:`sample_timing` splits each delay into whole periods and a phase,
:class:`PeriodicCovariance` gives :math:`\\Sigma_{kl}` just after each sample phase (a
Cayley transform to a Sylvester equation, :class:`Stein`, then one step of iterative
refinement whose size is the error estimate), :func:`unit_variance_scale` the coordinates
in which those equations lose nothing to the states' spread of ~13 decades.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import ModelError
from flexrail.runtime.plant.sampled_loop import Flows

__all__ = ["SNAP", "Stein", "Timing", "sample_timing", "PeriodicCovariance",
           "unit_variance_scale"]

SNAP = 1e-9             # a delay within this fraction of dt of a sample multiple is one


# ---------------------------------------------------------------- periodic solution
class Stein:
    """X = M_k X M_l^T + R for the copies' monodromies: Cayley transform
    :math:`\\tilde M = (M + I)^{-1}(M - I)` turns it into
    :math:`\\tilde M_k X + X\\tilde M_l^T = -2(M_k + I)^{-1} R (M_l + I)^{-T}`, solved on
    the real Schur forms (LAPACK trsyl)."""

    def __init__(self, monodromies) -> None:
        self.forms = []
        for M in monodromies:
            I = np.eye(M.shape[0])
            inv = np.linalg.inv(M + I)
            T, U = scipy.linalg.schur(inv @ (M - I), output="real")
            self.forms.append((T, U, inv))

    def solve(self, k: int, l: int, R: np.ndarray) -> np.ndarray:
        Tk, Uk, Pk = self.forms[k]
        Tl, Ul, Pl = self.forms[l]
        rhs = Uk.T @ (-2.0 * Pk @ R @ Pl.T) @ Ul
        X, scale, info = scipy.linalg.lapack.dtrsyl(Tk, Tl, rhs, trana="N", tranb="T", isgn=1)
        if info < 0:  # pragma: no cover - an argument error of ours
            raise ModelError(f"LAPACK dtrsyl: argument {-info} is wrong")
        return Uk @ (X / scale) @ Ul.T


@dataclass(frozen=True)
class Timing:
    """Where the samples fall: ζ_k = m_k h + d_k; copy k samples at phase φ_k ≡ -d_k."""

    m: np.ndarray
    d: np.ndarray
    phases: np.ndarray          # the copies' distinct sample phases, sorted, in [0, h)
    phase_of: tuple[int, ...]   # index into phases of each copy's phase


def sample_timing(delays: np.ndarray, h: float) -> Timing:
    q = np.asarray(delays, dtype=float) / h
    near = np.abs(q - np.round(q)) <= SNAP
    m = np.where(near, np.round(q), np.floor(q)).astype(int)
    d = np.where(near, 0.0, delays - m * h)
    phi = np.where(d > 0.0, h - d, 0.0)
    phases: list[float] = []
    for p in sorted(phi):
        if not phases or p - phases[-1] > SNAP * h:
            phases.append(float(p))
    index = tuple(int(np.argmin(np.abs(np.array(phases) - p))) for p in phi)
    return Timing(m, d, np.array(phases), index)


class PeriodicCovariance:
    """Σ_kl (k <= l) just after each sample phase, from the Stein equations over a period.

    ``after[i][(k, l)]`` is the refined solution, ``correction[i][(k, l)]`` the
    refinement step it took (its size is the error estimate of the solve).
    """

    def __init__(self, flows: Flows, timing: Timing) -> None:
        self.flows, self.timing, self.J = flows, timing, flows.loop.J
        h, ph = flows.loop.h, timing.phases
        lengths = np.diff(np.r_[ph, ph[0] + h])
        Phis, Qs = flows.noisy(tuple(range(4)), lengths)
        self.segments = [([P[i] for P in Phis], {p: Q[i] for p, Q in Qs.items()})
                         for i in range(len(ph))]
        self.pairs = [(k, l) for k in range(4) for l in range(k, 4)]
        mono = []
        for k in range(4):
            M = np.eye(flows.na)
            for i in range(len(ph)):
                M = self._jump(self.segments[i][0][k] @ M, k, (i + 1) % len(ph))
            mono.append(M)
        self.monodromies = mono
        self.stein = Stein(mono)
        zero = {p: np.zeros((flows.na, flows.na)) for p in self.pairs}
        R = self.period(zero, noise=True)[0]
        X = {p: self.stein.solve(*p, R[p]) for p in self.pairs}
        res = self.period(X, noise=True)[0]        # one period from X should give X back
        dX = {p: self.stein.solve(*p, res[p] - X[p]) for p in self.pairs}
        self.after = self.period({p: X[p] + dX[p] for p in self.pairs}, noise=True)[1]
        self.correction = self.period(dX, noise=False)[1]

    def _jump(self, M: np.ndarray, k: int, i: int, right: bool = False) -> np.ndarray:
        if self.timing.phase_of[k] != i:
            return M
        return M @ self.J.T if right else self.J @ M

    def period(self, X: dict, noise: bool):
        """One period from the first phase: (Σ at its end, [Σ just after each phase])."""
        n_ph = len(self.timing.phases)
        S, out = dict(X), [dict(X)]
        for i in range(n_ph):
            Phis, Qs = self.segments[i]
            nxt = (i + 1) % n_ph
            for k, l in self.pairs:
                Y = Phis[k] @ S[(k, l)] @ Phis[l].T
                if noise:
                    Y = Y + Qs[(k, l)]
                S[(k, l)] = self._jump(self._jump(Y, k, nxt), l, nxt, right=True)
            if nxt:
                out.append(dict(S))
        return S, out

    def at(self, k: int, l: int, which: int, corrected: bool) -> np.ndarray:
        """Σ_kl (any order) just after the samples at the phase of copy ``which``."""
        src = (self.correction if corrected else self.after)[self.timing.phase_of[which]]
        return src[(k, l)] if k <= l else src[(l, k)].T


def unit_variance_scale(flows: Flows) -> np.ndarray:
    """RMS of each state of a copy under the track, from each wheel's loop alone (phase 0)."""
    L = flows.loop
    var = np.zeros(flows.na)
    for k in range(4):
        (Phi,), Qs = flows.noisy((k,), [L.h])
        M = L.J @ Phi[0]
        P = scipy.linalg.solve_discrete_lyapunov(M, L.J @ Qs[(k, k)][0] @ L.J.T,
                                                 method="bilinear")
        var += np.abs(np.diag(P))
    return np.sqrt(np.maximum(var / 4.0, 1e-24 * max(float(var.max()), 1e-300)))
