"""Frequency responses and the variance integral of an LTI system with delayed inputs.

:func:`transfer_matrix` evaluates :math:`C (j\\omega I - A)^{-1}(B + j\\omega B_s)` on many
frequencies (pole-residue form when the eigenvectors are well conditioned, else batched
LU solves).  :func:`delayed_variance` integrates the one-sided spectrum of the outputs of
a loop driven at its wheels by one profile with exact delays, plus undelayed white sensor
noise, by composite Gauss-Legendre with a bound of the tail: the quadrature route of
:func:`flexrail.runtime.plant.exact.exact_rms`.
"""

from __future__ import annotations

import math

import numpy as np

from flexrail.errors import ModelError

__all__ = ["transfer_matrix", "gauss_legendre", "delayed_variance"]

_GL_NODES = 16             # per panel; the error estimate compares with 32
_CHUNK = 2048              # frequencies per batch of LU solves
_MAX_DOUBLINGS = 14        # of ω_max before the tail must be below rtol


def transfer_matrix(A: np.ndarray, B: np.ndarray, C: np.ndarray, omega: np.ndarray,
                    B_s: np.ndarray | None = None) -> np.ndarray:
    """(outputs, inputs, N): :math:`C (j\\omega I - A)^{-1} (B + j\\omega B_s)`.

    With ``B_s`` the high-frequency limit :math:`C B_s` is exact (the s-term is split
    off as :math:`C B_s + C(sI - A)^{-1}(B + A B_s)`).  The pole-residue form is used
    when cond(V) <= 1e6 (at most ~1e-10 of the largest term lost), else LU solves.
    """
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    direct = None
    if B_s is not None:
        B_s = np.asarray(B_s, dtype=float)
        direct = C @ B_s
        B = B + A @ B_s
    n = A.shape[0]
    p, m = C.shape[0], B.shape[1]
    out = None
    if n:
        lam, V = np.linalg.eig(A)
        if np.linalg.cond(V) <= 1e6:
            R = np.einsum("oi,ik->iok", C @ V, np.linalg.solve(V, B)).reshape(n, -1).T
            out = np.empty((p * m, omega.size), dtype=complex)
            for i in range(0, omega.size, 8 * _CHUNK):
                s = 1j * omega[i:i + 8 * _CHUNK]
                out[:, i:i + 8 * _CHUNK] = R @ (1.0 / (s[None, :] - lam[:, None]))
            out = out.reshape(p, m, omega.size)
        else:
            out = np.empty((p, m, omega.size), dtype=complex)
            eye = np.eye(n)
            for i in range(0, omega.size, _CHUNK):
                s = 1j * omega[i:i + _CHUNK, None, None]
                X = np.linalg.solve(s * eye - A, np.broadcast_to(B, (s.shape[0], n, m)))
                out[:, :, i:i + _CHUNK] = np.einsum("oi,wik->okw", C, X)
    else:
        out = np.zeros((p, m, omega.size), dtype=complex)
    if direct is not None:
        out += direct[:, :, None]
    return out


def gauss_legendre(breaks: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the m-point Gauss-Legendre rule on every panel of ``breaks``."""
    x, w = np.polynomial.legendre.leggauss(m)
    lo, hi = breaks[:-1, None], breaks[1:, None]
    half = 0.5 * (hi - lo)
    return (lo + half * (x + 1.0)).ravel(), (half * w).ravel()


def _panel_breaks(start: float, stop: float, poles: np.ndarray, max_width: float) -> np.ndarray:
    """Panels at most half the distance to the nearest singularity and ``max_width``.

    Every singularity of the integrand (the loop's and the filter's poles, mirrored by
    |·|²) then lies outside each panel's Bernstein ellipse of parameter ≈ 4.6, so 16
    nodes converge like 4.6⁻³² (the 32-node repeat checks it).
    """
    breaks = [start]
    w = start
    while w < stop:
        dist = float(np.min(np.abs(1j * w - poles)))
        w = min(w + min(0.5 * dist, max_width), stop)
        breaks.append(w)
    return np.asarray(breaks)


def _track_density(loop, track, omega, bound: bool = False) -> np.ndarray:
    """(outputs, N) one-sided density of the track part; with ``bound`` the delays'
    phases are replaced by the triangle inequality (an upper bound free of oscillation,
    for the tail)."""
    Tk = transfer_matrix(loop.A, loop.B_disp, loop.C, omega, B_s=loop.B_rate)
    if bound:
        G2 = np.abs(Tk).sum(axis=1) ** 2
    else:
        G2 = np.abs(np.einsum("okw,kw->ow", Tk, np.exp(-1j * np.outer(track.delays, omega)))) ** 2
    return G2 * track.psd(omega)


def _noise_density(loop, V, omega) -> np.ndarray:
    Tn = transfer_matrix(loop.A, loop.B_noise, loop.C, omega)
    return np.einsum("ojw,j->ow", np.abs(Tn) ** 2, V) / math.pi


def _beyond(density, omega_max: float, m: int) -> np.ndarray:
    """:math:`\\int_{\\omega_{max}}^\\infty f\\,d\\omega` with ω = ω_max/t, t on geometric
    panels of (2⁻⁵⁰, 1] (the rest contributes nothing for an integrand that falls at
    least like ω⁻²)."""
    breaks = 2.0 ** -np.arange(50, -1, -1, dtype=float)
    t, wt = gauss_legendre(breaks, m)
    return density(omega_max / t) @ (wt * omega_max / t**2)


def delayed_variance(loop, track, V: np.ndarray, rtol: float = 1e-10
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Variance of every loop output and its absolute error estimate, by quadrature.

    :math:`\\sigma^2 = \\int_0^\\infty |\\sum_k T_k e^{-j\\omega\\zeta_k}|^2 S_t\\,d\\omega
    + \\int_0^\\infty \\sum_j |T_{\\theta j}|^2 V_j/\\pi \\, d\\omega`.  The track part is
    integrated on [0, ω_max], ω_max doubling until a bound of the rest is below ``rtol``
    of the variance; the sensor-noise part (no delays, so no oscillation) on [0, ω_max]
    and beyond it after ω = ω_max/t.  The error is :math:`|I_{32} - I_{16}|` plus the
    track tail bound.
    """
    poles = np.concatenate([loop.poles, track.poles])
    d_max = float(np.max(track.delays))
    max_width = 4 * 2.0 * math.pi / d_max if d_max > 0 else math.inf
    omega_max = 16.0 * float(np.max(np.abs(poles)))
    noisy = bool(np.any(V > 0))
    lo = 0.0
    I16 = np.zeros(loop.C.shape[0])
    I32 = np.zeros(loop.C.shape[0])
    for _ in range(_MAX_DOUBLINGS + 1):
        breaks = _panel_breaks(lo, omega_max, poles, max_width)
        for m, acc in ((_GL_NODES, I16), (2 * _GL_NODES, I32)):
            w, wt = gauss_legendre(breaks, m)
            dens = _track_density(loop, track, w)
            if noisy:
                dens = dens + _noise_density(loop, V, w)
            acc += dens @ wt
        tail = _beyond(lambda w: _track_density(loop, track, w, bound=True), omega_max,
                       _GL_NODES)
        total = I32 + (_beyond(lambda w: _noise_density(loop, V, w), omega_max, 2 * _GL_NODES)
                       if noisy else 0.0)
        if np.all(tail <= rtol * np.maximum(total, 1e-300)):
            break
        lo, omega_max = omega_max, 2.0 * omega_max
    else:
        raise ModelError(f"the variance integrand decays too slowly: the tail beyond "
                         f"{omega_max / 2:.3g} rad/s is still "
                         f"{np.max(tail / np.maximum(total, 1e-300)):.3g} of the variance")
    err = np.abs(I32 - I16) + tail
    if noisy:
        hi32 = total - I32
        hi16 = _beyond(lambda w: _noise_density(loop, V, w), omega_max, _GL_NODES)
        err = err + np.abs(hi32 - hi16)
    return total, err
