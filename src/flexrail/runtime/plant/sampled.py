"""The exact-delay plant under a sampled-data controller: period-averaged stationary RMS.

The continuous vehicle (16) is driven at wheel k by the profile :math:`z_{w1}(t-\\zeta_k)`
(17) with the delays exact, and closed by a discrete controller (DESIGN.md,
``flexrail-controller/1``) that runs at :math:`t_j = jh`:

.. math::

    (I - D D_1)\\,u_j = C x_{c,j} + D (C_1 x(t_j) + \\theta_j), \\quad
    y_j = C_1 x(t_j) + D_1 u_j + \\theta_j, \\quad x_{c,j+1} = A_c x_{c,j} + B_c y_j,

u_j held over :math:`[t_j, t_j + h)`, θ_j i.i.d. with covariance diag(V)/h.  The loop is
h-periodic, so its outputs :math:`z = C_2 x + D u` and u are cyclostationary; this module
returns :math:`\\sqrt{h^{-1}\\int_0^h \\operatorname{var} z(t_j + t)\\,dt}` (or the
variance at one phase t).  No Padé anywhere.

**Superposition over wheels.**  Write :math:`\\zeta_k = m_k h + d_k`, :math:`0 \\le d_k < h`.
The response of the loop to wheel k's delayed profile is
:math:`x_k(t) = w_k(t - \\zeta_k)`, where :math:`w_k` is the response, to the undelayed
profile, of a copy of the loop that samples at :math:`t \\equiv -d_k` (mod h): a shift by
:math:`m_k h` leaves an h-periodic loop unchanged.  The four copies, all driven by the same
shaping-filter state :math:`x_f`, form one h-periodic system with state
:math:`a_k = [x_f; x; u; x_c]` per copy: between its samples

.. math::

    \\dot a_k = \\begin{bmatrix} A_f & 0 & 0 \\\\ G_k & A & B_3 \\\\ 0 & 0 & 0
    \\end{bmatrix} a_k + \\begin{bmatrix} B_f \\\\ 0 \\\\ 0 \\end{bmatrix}\\gamma,
    \\qquad G_k = B_{1,k} C_f[1] + B_{2,k} C_f[0]

(:math:`x_c` constant), and at its sample :math:`a_k \\leftarrow J a_k` (the update above
without θ).  The cross-covariances :math:`\\Sigma_{kl} = E[a_k a_l^T]` obey, over a stretch
s without samples, :math:`\\Sigma_{kl} \\leftarrow \\Phi_k(s)\\Sigma_{kl}\\Phi_l(s)^T + Q_{kl}(s)`
(:math:`\\Phi_k = e^{F_k s}`, :math:`Q_{kl}` the noise integral of (x_f, x_k, x_l), both
from one Van Loan matrix exponential [2]_), and :math:`\\Sigma_{kl} \\leftarrow J\\Sigma_{kl}`
(:math:`\\Sigma_{kl}J^T`) when copy k (l) samples.  Over a period this gives the Stein
equation :math:`\\Sigma_{kl} = M_k \\Sigma_{kl} M_l^T + R_{kl}` with the copies' monodromies
:math:`M_k`, solved for k <= l by a Cayley transform to a Sylvester equation
(Bartels-Stewart on the Schur forms).

**The variance at phase t** (real time :math:`t_j + t`, :math:`0 \\le t < h`) is

.. math::

    \\operatorname{var} z(t) = \\sum_k C\\Sigma_{kk}(t - \\zeta_k)C^T + 2\\sum_{k \\ne l,\\,
    \\zeta_k \\le \\zeta_l} C\\,\\Psi_k(t, t - \\Delta_{kl})\\,\\Sigma_{kl}(t - \\zeta_l)\\,C^T
    + C P_\\theta(t) C^T,

with :math:`\\Delta_{kl} = \\zeta_l - \\zeta_k`, :math:`\\Psi_k` the transition of copy k
over :math:`\\Delta_{kl}`: :math:`\\Psi_k = \\Phi_k(t)\\,J(\\Phi_k(h) J)^{N-1}\\Phi_k(\\rho)`
with N the samples in :math:`(t - \\Delta_{kl}, t]` and ρ the time to the first one
(noise after :math:`t - \\zeta_l` is independent of :math:`a_l(t - \\zeta_l)`), and
:math:`P_\\theta` the periodic covariance of the loop driven by θ alone (undelayed):
:math:`P_\\theta(0^+) = M_0 P_\\theta(0^+) M_0^T + J_\\theta \\tfrac{V}{h} J_\\theta^T`,
:math:`P_\\theta(t) = \\Phi(t)P_\\theta(0^+)\\Phi(t)^T`.

**The period average** is a Gauss-Legendre quadrature over t on the pieces between the
points where a term changes formula (t = 0 and :math:`t = \\Delta_{kl} \\bmod h`); each
piece is a sum of exponentials with the vehicle's and filter's rates, so a few nodes give
full accuracy.  The result uses 6 nodes per panel; the error estimate adds its difference
from 3 nodes (panels are halved until that is below 1e-10 of the variance),
the first-order correction of the periodic solution (its residual after one period,
iterative refinement as in [3]_) and the rounding of the sums (1e-14 of their absolute
terms).  The spectral radius of the sampled loop's monodromy is in ``details``; a loop
with radius >= 1 raises :class:`~flexrail.errors.DesignError`.

**Numerics.**  The states' variances span ~13 decades (m² to N²), so everything is done
in coordinates of unit variance (from a first solve of each wheel's loop alone); the
Stein residuals then measure what matters.  The matrix exponentials are taken on stacks
(all nodes of a piece in one ``scipy.linalg.expm`` call) of the small continuous part
[x_f; x; u] (18 states for the default vehicle); the controller states only enter through
J and products of (2 + n + m + n_c)-square matrices.  A delay within 1e-9 dt of a
multiple of dt is taken as that multiple.

References
----------
.. [1] Khadanga & Lee, eqs (16)-(19) (``paper.txt``).
.. [2] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE
   Trans. Automat. Control 23 (1978) 395-404.
.. [3] N. J. Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., SIAM
   2002, §16 (Sylvester equation, iterative refinement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ModelError, ParameterError
from flexrail.runtime.plant.blocks import (ExactRMS, LinearController, TrackBlocks, Vehicle,
                                           sensor_intensities)

__all__ = ["sampled_exact_rms"]

_SNAP = 1e-9            # a delay within this fraction of dt of a sample multiple is one
_NODES = (3, 6)         # Gauss-Legendre nodes per panel: error estimate and result
_PANEL_RATE = 0.5       # a panel spans at most this over the fastest continuous rate
_RTOL = 1e-10           # panels are doubled until the quadrature error is below this
_MAX_DOUBLINGS = 4


# ---------------------------------------------------------------- the sampled loop
@dataclass(frozen=True, eq=False)
class _Loop:
    """One copy of the loop, state a = [xf; x; u; xc] (sizes nf, n, m, nc)."""

    Af: np.ndarray
    Bf: np.ndarray
    W: float
    A: np.ndarray
    B3: np.ndarray
    G: tuple[np.ndarray, ...]    # (n, nf) per wheel
    J: np.ndarray                # (na, na): the sample, on a (identity on xf)
    J_noise: np.ndarray          # (na, r): θ into a at a sample
    C: np.ndarray                # (p + m, na): [z; u] from a
    h: float

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        nf, n, m = self.Af.shape[0], self.A.shape[0], self.B3.shape[1]
        return nf, n, m, self.J.shape[0] - nf - n - m

    def scaled(self, scale: np.ndarray) -> _Loop:
        """The same loop in the coordinates a = diag(scale) ã.

        The states' variances span ~13 decades (m² to N²); in coordinates of unit
        variance the Stein equations and their residuals lose nothing to that spread.
        """
        nf, n, m, _ = self.sizes
        f, x, u = scale[:nf], scale[nf:nf + n], scale[nf + n:nf + n + m]
        return _Loop(self.Af * f[None, :] / f[:, None], self.Bf / f[:, None], self.W,
                     self.A * x[None, :] / x[:, None], self.B3 * u[None, :] / x[:, None],
                     tuple(G * f[None, :] / x[:, None] for G in self.G),
                     self.J * scale[None, :] / scale[:, None], self.J_noise / scale[:, None],
                     self.C * scale[None, :], self.h)


def _check(vehicle: Vehicle, controller: LinearController) -> None:
    if not isinstance(controller, LinearController) or not controller.is_discrete:
        raise ParameterError("controller", getattr(controller, "name", controller),
                             "a discrete LinearController (dt set); use exact_rms for a "
                             "continuous one")
    if controller.sensors != vehicle.sensors or controller.actuators != vehicle.actuators:
        raise ParameterError("controller", controller.name,
                             f"sensors {list(controller.sensors)} and actuators "
                             f"{list(controller.actuators)} must be the vehicle's "
                             f"{list(vehicle.sensors)}, {list(vehicle.actuators)}")


def _loop(vehicle: Vehicle, track: TrackBlocks, c: LinearController) -> _Loop:
    """The sample map J (algebraic loop through D D1 solved) and the blocks of a copy."""
    v = vehicle
    n, m, r, nc, nf = v.A.shape[0], len(v.actuators), len(v.sensors), c.n_states, \
        track.Af.shape[0]
    loop_gain = np.eye(m) - c.D @ v.D1
    size = 1.0 + np.linalg.norm(c.D @ v.D1, 2)
    if np.linalg.svd(loop_gain, compute_uv=False)[-1] <= 1e-12 * size:
        raise DesignError(f"controller {c.name}: I - D D1 is singular (the algebraic loop "
                          f"through the sensors' feed-through has no unique force)")
    Mi = np.linalg.inv(loop_gain)
    ix, iu, ic = slice(nf, nf + n), slice(nf + n, nf + n + m), slice(nf + n + m, None)
    na = nf + n + m + nc
    J = np.zeros((na, na))
    J[:nf, :nf] = np.eye(nf)
    J[ix, ix] = np.eye(n)
    J[iu, ix] = Mi @ c.D @ v.C1                       # u = M (C xc + D C1 x + D θ)
    J[iu, ic] = Mi @ c.C
    y_x = v.C1 + v.D1 @ J[iu, ix]                     # y = C1 x + D1 u + θ
    J[ic, ix] = c.B @ y_x
    J[ic, ic] = c.A + c.B @ v.D1 @ J[iu, ic]
    J_noise = np.zeros((na, r))
    J_noise[iu] = Mi @ c.D
    J_noise[ic] = c.B @ (np.eye(r) + v.D1 @ Mi @ c.D)
    C = np.zeros((len(v.performance) + m, na))
    C[:len(v.performance), ix] = v.C2
    C[:len(v.performance), iu] = v.D
    C[len(v.performance):, iu] = np.eye(m)
    G = tuple(np.outer(v.B1[:, k], track.Cf[1]) + np.outer(v.B2[:, k], track.Cf[0])
              for k in range(4))
    return _Loop(track.Af, track.Bf, track.W, v.A, v.B3, G, J, J_noise, C, c.dt)


# ---------------------------------------------------------------- flows between samples
class _Flows:
    """Transitions :math:`\\Phi_k(s)` of the copies and the noise integrals Q_kl(s).

    Every function takes an array of durations and calls ``scipy.linalg.expm`` once on
    the stack (one call per stack is far cheaper than one per matrix).
    """

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        nf, n, m, _ = loop.sizes
        self.nf, self.nq, self.na = nf, n + m, loop.J.shape[0]
        self.ncont = nf + n + m     # [xf; x; u]: the part of a copy that moves between samples

    def _generator(self, ks, held: bool = True) -> np.ndarray:
        """Of [xf; x_k; u_k; ...] for the copies ks (u is held between samples), or of
        [xf; x_k; ...] without the forces (``held=False``: what the noise reaches)."""
        L, nf = self.loop, self.nf
        n = L.A.shape[0]
        width = self.nq if held else n
        size = nf + len(ks) * width
        F = np.zeros((size, size))
        F[:nf, :nf] = L.Af
        for i, k in enumerate(ks):
            o = nf + i * width
            F[o:o + n, :nf] = L.G[k]
            F[o:o + n, o:o + n] = L.A
            if held:
                F[o:o + n, o + n:o + self.nq] = L.B3
        return F

    def transitions(self, k: int, s) -> np.ndarray:
        """:math:`\\Phi_k(s)`, (N, na, na)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        E = scipy.linalg.expm(self._generator((k,))[None] * s[:, None, None])
        out = np.zeros((s.size, self.na, self.na))
        out[:] = np.eye(self.na)
        out[:, :self.ncont, :self.ncont] = E
        return out

    def noisy(self, ks, s):
        """([Φ_k(s) for k in ks], {(k, l): Q_kl(s)}), each (N, na, na); Q by Van Loan [2]_
        on [xf; x_k; ...] alone (the noise does not reach the held forces)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        F = self._generator(ks, held=False)
        size, nf, n = F.shape[0], self.nf, self.loop.A.shape[0]
        big = np.zeros((2 * size, 2 * size))
        big[:size, :size] = -F
        big[:nf, size:size + nf] = self.loop.W * (self.loop.Bf @ self.loop.Bf.T)
        big[size:, size:] = F.T
        E = scipy.linalg.expm(big[None] * s[:, None, None])
        Q = np.swapaxes(E[:, size:, size:], 1, 2) @ E[:, :size, size:]
        Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
        rows = [np.r_[0:nf, nf + i * n:nf + (i + 1) * n] for i in range(len(ks))]
        cont = np.r_[0:nf + n]                       # [xf; x] inside a copy's state
        Qs = {}
        for i, k in enumerate(ks):
            for j, l in enumerate(ks):
                Qa = np.zeros((s.size, self.na, self.na))
                Qa[:, cont[:, None], cont[None, :]] = Q[:, rows[i]][:, :, rows[j]]
                Qs[(k, l)] = Qa
        return [self.transitions(k, s) for k in ks], Qs


# ---------------------------------------------------------------- periodic solution
class _Stein:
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
class _Timing:
    """Where the samples fall: ζ_k = m_k h + d_k; copy k samples at phase φ_k ≡ -d_k."""

    m: np.ndarray
    d: np.ndarray
    phases: np.ndarray          # the copies' distinct sample phases, sorted, in [0, h)
    phase_of: tuple[int, ...]   # index into phases of each copy's phase


def _timing(delays: np.ndarray, h: float) -> _Timing:
    q = np.asarray(delays, dtype=float) / h
    near = np.abs(q - np.round(q)) <= _SNAP
    m = np.where(near, np.round(q), np.floor(q)).astype(int)
    d = np.where(near, 0.0, delays - m * h)
    phi = np.where(d > 0.0, h - d, 0.0)
    phases: list[float] = []
    for p in sorted(phi):
        if not phases or p - phases[-1] > _SNAP * h:
            phases.append(float(p))
    index = tuple(int(np.argmin(np.abs(np.array(phases) - p))) for p in phi)
    return _Timing(m, d, np.array(phases), index)


class _Periodic:
    """Σ_kl (k <= l) just after each sample phase, from the Stein equations over a period.

    ``after[i][(k, l)]`` is the refined solution, ``correction[i][(k, l)]`` the
    refinement step it took (its size is the error estimate of the solve).
    """

    def __init__(self, flows: _Flows, timing: _Timing) -> None:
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
        self.stein = _Stein(mono)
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


def _scale(flows: _Flows) -> np.ndarray:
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


# ---------------------------------------------------------------- the variance at phase t
class _Terms:
    """The terms of var [z; u](t), 0 <= t < h, each evaluated on an array of phases.

    Each term is smooth between its breaks: t = 0 for all, t = δ_kl = Δ_kl mod h for the
    cross term of wheels k, l.
    """

    def __init__(self, flows: _Flows, timing: _Timing, periodic: _Periodic,
                 V: np.ndarray) -> None:
        self.flows, self.timing, self.per = flows, timing, periodic
        L = flows.loop
        h = L.h
        tau = timing.m * h + timing.d
        self.terms = [("diag", l, l, 0.0, 0) for l in range(4)]
        for k in range(4):
            for l in range(k + 1, 4):
                a, b = (k, l) if tau[k] <= tau[l] else (l, k)
                delta = (timing.d[b] - timing.d[a]) % h
                if delta < _SNAP * h or h - delta < _SNAP * h:
                    delta = 0.0
                lag = int(round((tau[b] - tau[a] - delta) / h))
                self.terms.append(("cross", a, b, delta, lag))
        self.powers: dict = {}
        self.P_noise = None
        if np.any(V > 0):
            self.terms.append(("noise", 0, 0, 0.0, 0))
            # the real loop samples at phase 0: the monodromy J Φ(h) of a copy sampled at
            # the first phase; θ does not reach the filter block, where P stays zero
            k0 = timing.phase_of.index(0)
            M0 = periodic.monodromies[k0]
            Q = L.J_noise @ np.diag(V / h) @ L.J_noise.T
            P = periodic.stein.solve(k0, k0, Q)
            P = 0.5 * (P + P.T)
            dP = periodic.stein.solve(k0, k0, M0 @ P @ M0.T + Q - P)
            self.P_noise, self.dP_noise = P + dP, dP

    @staticmethod
    def breaks(term, h: float) -> tuple[float, ...]:
        delta = term[3]
        return (0.0, delta, h) if delta > 0.0 else (0.0, h)

    def _power(self, k: int, N: int) -> np.ndarray:
        """:math:`J(\\Phi_k(h)J)^{N-1}`."""
        if (k, N) not in self.powers:
            L = self.flows.loop
            step = self.flows.transitions(k, L.h)[0] @ L.J
            self.powers[(k, N)] = L.J @ np.linalg.matrix_power(step, N - 1)
        return self.powers[(k, N)]

    def values(self, term, t: np.ndarray, corrected: bool = False) -> np.ndarray:
        """(len(t), outputs): the term's share of diag var [z; u] at the phases t, all on
        one side of the term's break (``corrected``: of the refinement step, no noise)."""
        kind, k, l, delta, lag = term
        fl, per, C = self.flows, self.per, self.flows.loop.C
        h = fl.loop.h
        if kind == "noise":
            CPhi = C @ fl.transitions(0, t)
            P = self.dP_noise if corrected else self.P_noise
            return _quad(CPhi, P, CPhi)
        if kind == "diag":
            if corrected:
                Phi, Q = fl.transitions(l, t), None
            else:
                (Phi,), Qs = fl.noisy((l,), t)
                Q = Qs[(l, l)]
            CPhi = C @ Phi
            out = _quad(CPhi, per.at(l, l, l, corrected), CPhi)
            return out if Q is None else out + _quad(C, Q, C)
        # a_k(t - ζ_k) = Ψ_k a_k(t - ζ_l) + noise after t - ζ_l; Σ_kl at copy time t - ζ_l
        # from the last sample of copy l (t < δ) or of copy k (t >= δ)
        before = bool(t[0] < delta)
        which, s = (l, t) if before else (k, t - delta)
        N, rho = (lag + 1, delta - t) if before else (lag, h + delta - t)
        nt = t.size
        Phik_all = fl.transitions(k, np.concatenate([t, rho, s] if corrected else [t, rho]))
        if N == 0:
            left = C @ fl.transitions(k, lag * h + delta)
        else:
            left = (C @ Phik_all[:nt]) @ self._power(k, N) @ Phik_all[nt:2 * nt]
        base = per.at(k, l, which, corrected)
        if corrected:
            Phik, Phil, Q = Phik_all[2 * nt:], fl.transitions(l, s), None
        else:
            (Phik, Phil), Qs = fl.noisy((k, l), s)
            Q = Qs[(k, l)]
        out = _quad(left @ Phik, base, C @ Phil)
        if Q is not None:
            out = out + _quad(left, Q, C)
        return 2.0 * out


def _quad(L: np.ndarray, P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """diag(L P Rᵀ) for stacks (N, o, n) or single matrices: (N, o)."""
    return np.sum((L @ P) * R, axis=-1)


def _average(terms: _Terms, term, h: float, rate: float, panels: int, rules,
             corrected: bool = False) -> list[np.ndarray]:
    """(1/h) ∫_0^h of the term by Gauss-Legendre on its pieces, one result per rule
    (nodes, weights on [-1, 1]) in ``rules`` (all nodes of a piece in one evaluation)."""
    totals = [0.0] * len(rules)
    br = terms.breaks(term, h)
    for a, b in zip(br[:-1], br[1:]):
        count = panels * max(1, math.ceil((b - a) * rate / _PANEL_RATE))
        edges = np.linspace(a, b, count + 1)
        half = 0.5 * np.diff(edges)
        mid = edges[:-1] + half
        ts, ws = [], []
        for x, w in rules:
            ts.append((mid[:, None] + half[:, None] * x[None, :]).ravel())
            ws.append((half[:, None] * w[None, :]).ravel())
        values = terms.values(term, np.concatenate(ts), corrected)
        start = 0
        for i, w in enumerate(ws):
            totals[i] = totals[i] + w @ values[start:start + w.size]
            start += w.size
    return [total / h for total in totals]


# ---------------------------------------------------------------- the public function
def sampled_exact_rms(vehicle: Vehicle, track: TrackBlocks, controller: LinearController,
                      sensor_noise=None, *, phase: float | None = None) -> ExactRMS:
    """Stationary RMS of [z; u] of a sampled-data loop on the exact-delay plant.

    Parameters
    ----------
    vehicle, track : the vehicle (16) and the track blocks (filter, W, delays)
    controller : a discrete :class:`~flexrail.runtime.plant.exact.LinearController` (dt set)
    sensor_noise : mapping sensor -> intensity ((unit)² s), an array, or None when the
        controller does not use its measurements
    phase : None (default) for the variance averaged over the sample period; a time in
        [0, dt) for the variance at that time after each sample (0: at the sample
        instants, with the new force applied)

    Returns
    -------
    ExactRMS with the relative error estimate of each RMS; ``details`` holds the sampled
    loop's spectral radius and the parts of the error estimate; ``spectral_abscissa`` is
    log(spectral radius) / dt (s⁻¹).

    Raises
    ------
    DesignError
        The sampled loop is not stable, or I - D D1 is singular.
    """
    _check(vehicle, controller)
    h = controller.dt
    V = sensor_intensities(vehicle.sensors, sensor_noise,
                      bool(np.any(controller.B) or np.any(controller.D)))
    if phase is not None:
        phase = float(phase)
        if not (math.isfinite(phase) and 0.0 <= phase < h):
            raise ParameterError("phase", phase, f"None or a time in [0, dt = {h:g}) s")
    loop = _loop(vehicle, track, controller)
    flows = _Flows(loop)
    nf = flows.nf
    M0 = (loop.J @ flows.transitions(0, h)[0])[nf:, nf:]
    rho = float(np.max(np.abs(np.linalg.eigvals(M0))))
    if not rho < 1.0:
        raise DesignError(f"the sampled-data loop of controller {controller.name} at dt = "
                          f"{h:g} s is unstable (spectral radius {rho:.6g} >= 1): no "
                          f"stationary RMS")
    flows = _Flows(loop.scaled(_scale(flows)))
    timing = _timing(track.delays, h)
    terms = _Terms(flows, timing, _Periodic(flows, timing), V)
    rate = 2.0 * max(np.max(np.abs(np.linalg.eigvals(loop.A))),
                     np.max(np.abs(np.linalg.eigvals(loop.Af))))
    outputs = vehicle.performance + vehicle.actuators
    rules = [np.polynomial.legendre.leggauss(n) for n in _NODES]
    parts = {}
    if phase is not None:
        for term in terms.terms:
            t = np.array([phase])
            parts[term] = (terms.values(term, t)[0], 0.0,
                           np.abs(terms.values(term, t, corrected=True)[0]))
    else:
        for panels in (2 ** i for i in range(_MAX_DOUBLINGS + 1)):
            for term in terms.terms:
                fine, coarse = _average(terms, term, h, rate, panels, rules[::-1])
                solve = np.abs(_average(terms, term, h, rate, panels, rules[:1], True)[0])
                parts[term] = (fine, np.abs(fine - coarse), solve)
            scale = sum(np.abs(p[0]) for p in parts.values())
            if np.all(sum(p[1] for p in parts.values()) <= _RTOL * scale):
                break
    var = np.maximum(sum(p[0] for p in parts.values()), 0.0)
    quad = sum(p[1] for p in parts.values())
    solve = sum(p[2] for p in parts.values())
    err_var = quad + solve + 1e-14 * sum(np.abs(p[0]) for p in parts.values())
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(var > 0, err_var / (2.0 * var), 0.0)
        rel_quad = np.where(var > 0, quad / (2.0 * var), 0.0)
        rel_solve = np.where(var > 0, solve / (2.0 * var), 0.0)
    where = "period-averaged" if phase is None else f"at phase {phase:g} s"
    details = {"dt": h, "spectral_radius": rho,
               "quadrature_error": float(rel_quad.max()), "solve_error": float(rel_solve.max()),
               "sample_phases": float(len(timing.phases))}
    return ExactRMS({k: float(v) for k, v in zip(outputs, np.sqrt(var))},
                    {k: float(e) for k, e in zip(outputs, rel)},
                    f"exact delays, sampled every {h:g} s, {where} (periodic Lyapunov)",
                    math.log(rho) / h if rho > 0 else -math.inf, details)
