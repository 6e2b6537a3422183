"""Independent references for a sampled-data loop on the exact-delay plant (test helpers).

Both work on a fine grid of step hf = dt / n_sub that holds every wheel delay exactly
(τ_k = r_k hf), and neither uses loop copies, sampling phases or quadrature over the
period (flexrail.runtime.plant.sampled does):

* :func:`register_variances` -- the loop at the fine instants as ONE long periodic
  discrete system whose state carries, per wheel, the last r_k steps of that wheel's
  forcing (shift registers); its covariance follows from a discrete Lyapunov equation.
* :func:`simulate_sampled` -- a seeded simulation: the filter and each wheel's forcing
  over a fine step drawn from their exact joint distribution, the wheel inputs shifted by
  exactly r_k steps, the plant propagated exactly (ZOH of u), the controller run every
  n_sub steps.

Over one fine step the filter state and the four "wheel forcings"
:math:`f_k = \\int_0^{h_f} e^{A(h_f - s)} G_k x_f(t + s)\\,ds` (the vehicle state a wheel's
profile alone produces from rest) are jointly Gaussian given x_f(t): their mean and
covariance come from one Van Loan matrix exponential of (x_f, w_1..w_4).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal


def van_loan(F: np.ndarray, noise: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{F dt}, ∫_0^dt e^{Fs} noise e^{Fᵀs} ds)."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -F, noise, F.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


class _FineStep:
    """Exact one-step maps of filter, wheel forcings and vehicle on the fine grid."""

    def __init__(self, veh, trk, hf: float) -> None:
        n, m, nf = veh.A.shape[0], veh.B3.shape[1], trk.Af.shape[0]
        G = [np.outer(veh.B1[:, k], trk.Cf[1]) + np.outer(veh.B2[:, k], trk.Cf[0])
             for k in range(4)]
        N = nf + 4 * n
        F = np.zeros((N, N))
        F[:nf, :nf] = trk.Af
        for k in range(4):
            F[nf + k * n:nf + (k + 1) * n, :nf] = G[k]
            F[nf + k * n:nf + (k + 1) * n, nf + k * n:nf + (k + 1) * n] = veh.A
        noise = np.zeros((N, N))
        noise[:nf, :nf] = trk.W * trk.Bf @ trk.Bf.T
        Phi, self.Q = van_loan(F, noise, hf)
        self.Ef = Phi[:nf, :nf]
        self.Lam = [Phi[nf + k * n:nf + (k + 1) * n, :nf] for k in range(4)]
        E = scipy.linalg.expm(np.block([[veh.A, veh.B3], [np.zeros((m, n + m))]]) * hf)
        self.eA, self.Gam = E[:n, :n], E[:n, n:]
        self.n, self.m, self.nf, self.N = n, m, nf, N


def _grid(trk, ctl, n_sub: int) -> tuple[float, np.ndarray]:
    hf = ctl.dt / n_sub
    r = np.round(trk.delays / hf).astype(int)
    assert np.allclose(r * hf, trk.delays, rtol=0, atol=1e-12 * max(1.0, trk.delays.max())), \
        "the delays must be multiples of dt / n_sub"
    return hf, r


def _loop_inverse(veh, ctl) -> np.ndarray:
    """M = (I - D D1)⁻¹: u = M (C xc + D C1 x + D θ), then y = C1 x + D1 u + θ."""
    return np.linalg.inv(np.eye(veh.B3.shape[1]) - ctl.D @ veh.D1)


def register_variances(veh, trk, ctl, V, n_sub: int) -> np.ndarray:
    """var [z; u] at the n_sub + 1 fine instants of a period: index 0 just after a sample
    (new force applied), index n_sub just before the next one."""
    h = ctl.dt
    hf, r = _grid(trk, ctl, n_sub)
    st = _FineStep(veh, trk, hf)
    n, m, nf, N = st.n, st.m, st.nf, st.N
    nc, ny = ctl.A.shape[0], veh.C1.shape[0]
    sizes = [n, m, nc, nf] + [int(r[k]) * n for k in range(4)]
    off = np.cumsum([0] + sizes)
    D = int(off[-1])
    ix, iu, ic, iff = (slice(off[i], off[i + 1]) for i in range(4))
    T, Bn = np.zeros((D, D)), np.zeros((D, N))       # one fine step; its noise enters via Bn
    T[ix, ix], T[ix, iu] = st.eA, st.Gam
    T[iu, iu], T[ic, ic] = np.eye(m), np.eye(nc)
    T[iff, iff], Bn[iff, :nf] = st.Ef, np.eye(nf)
    for k in range(4):
        fresh = np.zeros((n, N))
        fresh[:, nf + k * n:nf + (k + 1) * n] = np.eye(n)
        if r[k] == 0:
            T[ix, iff] += st.Lam[k]
            Bn[ix] += fresh
            continue
        s0 = int(off[4 + k])
        T[ix, s0 + (r[k] - 1) * n:s0 + r[k] * n] += np.eye(n)   # the oldest slot acts now
        T[s0:s0 + n, iff], Bn[s0:s0 + n] = st.Lam[k], fresh     # the newest is this step's
        for j in range(1, r[k]):
            T[s0 + j * n:s0 + (j + 1) * n, s0 + (j - 1) * n:s0 + j * n] = np.eye(n)
    Mi = _loop_inverse(veh, ctl)
    S, St = np.eye(D), np.zeros((D, ny))
    S[iu, :] = 0.0
    S[iu, ix], S[iu, ic], St[iu] = Mi @ ctl.D @ veh.C1, Mi @ ctl.C, Mi @ ctl.D
    ux, uc, ut = S[iu, ix].copy(), S[iu, ic].copy(), St[iu].copy()
    S[ic, :] = 0.0
    S[ic, ix] = ctl.B @ (veh.C1 + veh.D1 @ ux)
    S[ic, ic] = ctl.A + ctl.B @ veh.D1 @ uc
    St[ic] = ctl.B @ (np.eye(ny) + veh.D1 @ ut)
    Qs = Bn @ st.Q @ Bn.T
    Qt = St @ np.diag(np.asarray(V, dtype=float) / h) @ St.T
    Mon, Qm = S, Qt                           # from just before a sample to just before the next
    for _ in range(n_sub):
        Mon, Qm = T @ Mon, T @ Qm @ T.T + Qs
    P = scipy.linalg.solve_discrete_lyapunov(Mon, Qm)
    for _ in range(2):    # again in coordinates of unit variance (the states span 13 decades)
        d = np.sqrt(np.maximum(np.abs(np.diag(P)), 1e-30 * np.abs(np.diag(P)).max()))
        P = scipy.linalg.solve_discrete_lyapunov(Mon * d[None, :] / d[:, None],
                                                 Qm / np.outer(d, d)) * np.outer(d, d)
    P = S @ P @ S.T + Qt
    p = veh.C2.shape[0]
    Cout = np.zeros((p + m, D))
    Cout[:p, ix], Cout[:p, iu], Cout[p:, iu] = veh.C2, veh.D, np.eye(m)
    out = [np.diag(Cout @ P @ Cout.T)]
    for _ in range(n_sub):
        P = T @ P @ T.T + Qs
        out.append(np.diag(Cout @ P @ Cout.T))
    return np.array(out)


def _closed_loop_run(veh, ctl, eAh, Gh, g, theta) -> tuple[np.ndarray, np.ndarray]:
    """x_j and u_j of the loop at the samples, from rest, for the forcing g_j and noise θ_j.

    The recursion in ξ = [x; xc] is run mode by mode (ξ = V η, one first-order recursion
    per eigenvalue, by scipy.signal.lfilter) instead of step by step in Python.
    """
    n, nc = veh.A.shape[0], ctl.A.shape[0]
    Mi = _loop_inverse(veh, ctl)
    Ku = np.hstack([Mi @ ctl.D @ veh.C1, Mi @ ctl.C])            # u = Ku ξ + Kθ θ
    Kt = Mi @ ctl.D
    y_xi = np.hstack([veh.C1, np.zeros((veh.C1.shape[0], nc))]) + veh.D1 @ Ku
    Acl = np.vstack([np.hstack([eAh, np.zeros((n, nc))]) + Gh @ Ku,
                     np.hstack([np.zeros((nc, n)), ctl.A]) + ctl.B @ y_xi])
    drive = np.hstack([g + theta @ (Gh @ Kt).T,
                       theta @ (ctl.B @ (np.eye(theta.shape[1]) + veh.D1 @ Kt)).T])
    lam, Vm = np.linalg.eig(Acl)
    w = np.linalg.solve(Vm, drive.T.astype(complex))              # (modes, periods)
    eta = np.vstack([scipy.signal.lfilter([0.0, 1.0], [1.0, -lam[i]], w[i])
                     for i in range(lam.size)])
    xi = (Vm @ eta).real.T
    return xi[:, :n], xi @ Ku.T + theta @ Kt.T


def simulate_sampled(veh, trk, ctl, V, n_sub: int, duration: float, seed: int,
                     batches: int = 20, burn: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Period-averaged mean square of [z; u] (trapezoid over the fine instants of each
    period) and its standard error from batch means."""
    h = ctl.dt
    hf, r = _grid(trk, ctl, n_sub)
    st = _FineStep(veh, trk, hf)
    n, nf = st.n, st.nf
    d = np.sqrt(np.diag(st.Q))
    lam, U = np.linalg.eigh(st.Q / np.outer(d, d))
    keep = lam > 1e-13 * lam.max()
    L = d[:, None] * U[:, keep] * np.sqrt(lam[keep])              # Q = L Lᵀ
    periods = int(round((duration + burn) / h))
    steps = periods * n_sub
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((steps + r.max() + 1, L.shape[1])) @ L.T
    mu, Vf = np.linalg.eig(st.Ef)
    assert np.all(np.isreal(mu)), "the helper diagonalises a filter with real poles"
    mu, Vf = mu.real, Vf.real
    e = noise[:, :nf] @ np.linalg.inv(Vf).T
    y = np.column_stack([scipy.signal.lfilter([1.0], [1.0, -mu[j]], e[:, j])
                         for j in range(nf)])
    xf = np.zeros((noise.shape[0], nf))
    xf[1:] = y[:-1] @ Vf.T                                        # from the noise before step i
    force = np.zeros((steps, n))                 # fine step i: wheel k sees step i - r_k
    for k in range(4):
        idx = np.arange(steps) + r.max() - r[k]
        force += xf[idx] @ st.Lam[k].T + noise[idx, nf + k * n:nf + (k + 1) * n]
    force = force.reshape(periods, n_sub, n)
    powers = [np.linalg.matrix_power(st.eA, i) for i in range(n_sub + 1)]
    eAh, Gh = powers[n_sub], sum(powers[:n_sub]) @ st.Gam
    g = sum(force[:, i] @ powers[n_sub - 1 - i].T for i in range(n_sub))
    theta = rng.standard_normal((periods, veh.C1.shape[0])) * np.sqrt(np.asarray(V) / h)
    X, Uu = _closed_loop_run(veh, ctl, eAh, Gh, g, theta)
    first = int(round(burn / h))
    X, Uu, force = X[first:], Uu[first:], force[first:]
    w = np.full(n_sub + 1, 1.0 / n_sub)
    w[0] = w[-1] = 0.5 / n_sub
    ms, xi = 0.0, X
    for i in range(n_sub + 1):
        z = np.hstack([xi @ veh.C2.T + Uu @ veh.D.T, Uu])
        ms = ms + w[i] * z * z
        if i < n_sub:
            xi = xi @ st.eA.T + Uu @ st.Gam.T + force[:, i]
    per_batch = ms.shape[0] // batches
    means = ms[:per_batch * batches].reshape(batches, per_batch, -1).mean(axis=1)
    return means.mean(axis=0), means.std(axis=0, ddof=1) / np.sqrt(batches)
