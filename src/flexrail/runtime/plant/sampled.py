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

import numpy as np

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.plant.blocks import ExactRMS, LinearController, TrackBlocks, Vehicle, \
    sensor_intensities
from flexrail.runtime.plant.periodic import (SNAP, PeriodicCovariance, Timing, sample_timing,
                                             unit_variance_scale)
from flexrail.runtime.plant.sampled_loop import Flows, check_controller, sampled_loop

__all__ = ["sampled_exact_rms"]

_NODES = (3, 6)         # Gauss-Legendre nodes per panel: error estimate and result
_PANEL_RATE = 0.5       # a panel spans at most this over the fastest continuous rate
_RTOL = 1e-10           # panels are doubled until the quadrature error is below this
_MAX_DOUBLINGS = 4


# ---------------------------------------------------------------- the variance at phase t
class _Terms:
    """The terms of var [z; u](t), 0 <= t < h, each evaluated on an array of phases.

    Each term is smooth between its breaks: t = 0 for all, t = δ_kl = Δ_kl mod h for the
    cross term of wheels k, l.
    """

    def __init__(self, flows: Flows, timing: Timing, periodic: PeriodicCovariance,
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
                if delta < SNAP * h or h - delta < SNAP * h:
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
    check_controller(vehicle, controller)
    h = controller.dt
    V = sensor_intensities(vehicle.sensors, sensor_noise,
                      bool(np.any(controller.B) or np.any(controller.D)))
    if phase is not None:
        phase = float(phase)
        if not (math.isfinite(phase) and 0.0 <= phase < h):
            raise ParameterError("phase", phase, f"None or a time in [0, dt = {h:g}) s")
    loop = sampled_loop(vehicle, track, controller)
    flows = Flows(loop)
    nf = flows.nf
    M0 = (loop.J @ flows.transitions(0, h)[0])[nf:, nf:]
    rho = float(np.max(np.abs(np.linalg.eigvals(M0))))
    if not rho < 1.0:
        raise DesignError(f"the sampled-data loop of controller {controller.name} at dt = "
                          f"{h:g} s is unstable (spectral radius {rho:.6g} >= 1): no "
                          f"stationary RMS")
    flows = Flows(loop.scaled(unit_variance_scale(flows)))
    timing = sample_timing(track.delays, h)
    terms = _Terms(flows, timing, PeriodicCovariance(flows, timing), V)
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
