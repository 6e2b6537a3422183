"""Seeded white-noise simulation of a linear system, and the spectra of its record.

A continuous-time system driven by white noise (intensity ``W``, see
:mod:`flexrail.runtime.plant.stationary`) is simulated on a fixed grid with each input held
over a step (zero-order hold, exact), from rest; :func:`simulate_wheels` drives a loop at
its wheels by one track profile with the delays exact.  :func:`welch_psd` estimates the
one-sided PSD of a record.  The exact stationary statistics it is checked against
(:func:`stationary_rms`, :func:`analytic_psd`, ...) live in
:mod:`flexrail.runtime.plant.stationary` and are importable from here as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.linalg.blas

from flexrail.errors import ParameterError
from flexrail.runtime.plant.stationary import (Matrices, StationaryCovariance, analytic_psd,
                                               frequency_response, intensity_matrix,
                                               named_matrices, signal_index,
                                               stationary_covariance, stationary_rms)

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["StationaryCovariance", "SimulationResult", "Spectrum", "stationary_covariance",
           "stationary_rms", "zoh_discretise", "zoh_response", "simulate", "simulation_rms",
           "maxabs", "welch_psd", "analytic_psd", "frequency_response", "simulate_wheels"]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Sampled response: ``outputs[k, i]`` is output i at ``t[k]``, ``inputs`` the noise used."""

    t: np.ndarray
    outputs: np.ndarray
    output_names: tuple[str, ...]
    inputs: np.ndarray
    input_names: tuple[str, ...]

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    def output(self, name: str) -> np.ndarray:
        return self.outputs[:, signal_index(self.output_names, name, "name")]


def zoh_discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation, the same expm as scipy's cont2discrete.

    .. math::

        \\exp\\left(\\begin{bmatrix} A & B \\\\ 0 & 0 \\end{bmatrix} \\Delta t\\right)
        = \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix}
    """
    n, m = B.shape
    M = np.vstack([np.hstack([A, B]), np.zeros((m, n + m))])
    E = scipy.linalg.expm(dt * M)[:n]
    return E[:, :n], E[:, n:]


def _block_length(n: int, p: int, m: int, n_steps: int) -> int:
    # Time model (measured): the loop over the block boundaries ~ 1 us each, 1e-6 N / b;
    # per unit of b, the longdouble powers ~ 4e-9 n^2 (p + m) and the Toeplitz
    # product ~ 1.2e-10 p m N. Minimise the sum, as a power of two.
    b = np.sqrt(1e-6 * n_steps / (4e-9 * n * n * (p + m) + 1.2e-10 * p * m * n_steps + 1e-9))
    return int(2 ** np.clip(np.round(np.log2(max(b, 1.0))), 2, 7))


def _lifted_matrices(Ad, Bd, C, D, b: int):
    """F = Ad^b, O = [C; C Ad; ...], Toeplitz T and G = [Ad^(b-1) Bd ... Bd], transposed.

    Formed in numpy.longdouble and rounded once (see :func:`zoh_response`).
    """
    n, m, p = Ad.shape[0], Bd.shape[1], C.shape[0]
    AdL, BdL = Ad.astype(np.longdouble), Bd.astype(np.longdouble)
    CA = np.empty((b, p, n), dtype=np.longdouble)       # CA[i] = C Ad^i
    AB = np.empty((b, n, m), dtype=np.longdouble)       # AB[i] = Ad^i Bd
    CA[0], AB[0] = C, BdL
    for i in range(1, b):
        CA[i] = CA[i - 1] @ AdL
        AB[i] = AdL @ AB[i - 1]
    F, base, k = np.eye(n, dtype=np.longdouble), AdL, b      # F = Ad^b by squaring
    while k:
        F, base, k = (F @ base if k & 1 else F), base @ base, k >> 1
    markov = np.empty((b, p, m), dtype=np.longdouble)   # markov[k] = C Ad^(k-1) Bd
    markov[0] = D
    markov[1:] = CA[:b - 1] @ BdL
    rows, cols = np.tril_indices(b)
    T = np.zeros((b, b, p, m))
    T[rows, cols] = markov.astype(float)[rows - cols]
    Tt = np.ascontiguousarray(T.transpose(1, 3, 0, 2).reshape(b * m, b * p))
    Ot = np.ascontiguousarray(CA.astype(float).reshape(b * p, n).T)
    Gt = np.ascontiguousarray(AB[::-1].astype(float).transpose(0, 2, 1).reshape(b * m, n))
    return np.asfortranarray(F.astype(float)), Ot, Tt, Gt


def zoh_response(sys: control.StateSpace | Matrices, U: np.ndarray, dt: float,
                 x0: np.ndarray | None = None, block: int | None = None) -> np.ndarray:
    """Response to inputs held constant over each step, by a lifted (blocked) recurrence.

    Computes what ``control.forced_response(control.c2d(sys, dt, 'zoh'), T, U.T)``
    computes, :math:`x_{k+1} = A_d x_k + B_d u_k`, :math:`y_k = C x_k + D u_k`,
    ``b`` steps at a time: with :math:`s_j = x_{jb}` and the block input
    :math:`U_j = [u_{jb}; \\dots; u_{jb+b-1}]`,

    .. math::

        s_{j+1} = A_d^b s_j + [A_d^{b-1}B_d\\ \\cdots\\ B_d]\\, U_j, \\qquad
        Y_j = \\mathcal{O}_b s_j + \\mathcal{T}_b U_j,

    with :math:`\\mathcal{O}_b = [C; CA_d; \\dots; CA_d^{b-1}]` and the block
    lower-triangular Toeplitz matrix :math:`\\mathcal{T}_b` of the Markov
    parameters :math:`D, CB_d, CA_dB_d, \\dots`. All blocks take three matrix
    products (BLAS); only the N / b boundary states need a Python loop.

    Why this scheme: a modal decomposition (one scalar filter per eigenvalue)
    loses accuracy by the condition number of the eigenvector matrix, large for
    the nearly defective poles of Pade delays and shaping filters, and fails for
    a defective A. The lifted recurrence needs no decomposition. Its one weak
    point: powers of a non-normal A_d formed in double lose digits that the
    step-by-step loop keeps (on a deliberately badly scaled 40-state system,
    1e-5 instead of 1e-9). So the coefficient matrices are formed in
    ``numpy.longdouble`` and rounded once; then the result agrees with the loop
    to ~3e-14 on the 44-state closed loop of the generated model, and on the
    badly scaled system both are within ~1e-8 of an extended-precision loop.
    Where longdouble is double (Windows, some ARM) only physically scaled
    models keep the 1e-9 agreement.

    Parameters
    ----------
    sys : control.StateSpace or (A, B, C, D), continuous time
    U : (N, m) array_like
        Input samples at t = k dt, time along the first axis, each held one step.
    dt : float
        Step, > 0.
    x0 : (n,) array_like, optional
        Initial state (default zero).
    block : int, optional
        Block length b (default from the sizes; it changes only the speed).

    Returns
    -------
    (N, p) ndarray
        Outputs at t = k dt.
    """
    s = named_matrices(sys)
    n, m, p = s.A.shape[0], s.B.shape[1], s.C.shape[0]
    U = np.asarray(U, dtype=float)
    U = U.reshape(-1, 1) if U.ndim == 1 and m == 1 else U
    if U.ndim != 2 or U.shape[1] != m or U.shape[0] < 1:
        raise ParameterError("U", f"array of shape {U.shape}", f"expected shape (N, {m})")
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError("dt", dt, "time step must be finite and > 0")
    U = np.ascontiguousarray(U)
    N = U.shape[0]
    b = max(1, min(_block_length(n, p, m, U.shape[0]) if block is None else int(block), N))
    Ad, Bd = zoh_discretise(s.A, s.B, dt)
    F, Ot, Tt, Gt = _lifted_matrices(Ad, Bd, s.C, s.D, b)
    nf, r = divmod(N, b)
    Ublk = U[:nf * b].reshape(nf, b * m)                # row j = [u_jb, ..., u_jb+b-1]
    Y = np.empty((N, p))
    Yblk = Y[:nf * b].reshape(nf, b * p)
    # The products go in chunks of block rows small enough (< 2^18 multiply-adds) for
    # OpenBLAS to keep them on one thread: for these thin products its threads gain
    # nothing and stall badly (3x to 100x slower, measured) when the cores are busy.
    rows = max(4, 2 ** 18 // (b * max(m, p) * max(n, b * min(m, p))))
    S = np.empty((rows + 1, n))                         # states at the chunk's block starts
    S[0] = 0.0 if x0 is None else np.asarray(x0, dtype=float).reshape(n)
    gemv = scipy.linalg.blas.get_blas_funcs("gemv", (F,))
    for i0 in range(0, nf, rows):
        k = min(rows, nf - i0)
        Uc = Ublk[i0:i0 + k]
        np.matmul(Uc, Gt, out=S[1:k + 1])
        for j in range(k):                              # S[j+1] += F S[j], in place
            S[j + 1] = gemv(1.0, F, S[j], 1.0, S[j + 1], overwrite_y=True)
        np.matmul(S[:k], Ot, out=Yblk[i0:i0 + k])
        Yblk[i0:i0 + k] += Uc @ Tt
        S[0] = S[k]
    if r:
        Y[nf * b:] = (S[0] @ Ot[:, :r * p]
                      + U[nf * b:].reshape(r * m) @ Tt[:r * m, :r * p]).reshape(r, p)
    return Y


def _white_noise(W: np.ndarray, n_steps: int, dt: float, seed: int) -> np.ndarray:
    """(N, m) piecewise-constant samples with covariance W / dt."""
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((n_steps, W.shape[0]))
    if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
        return E * np.sqrt(np.diag(W) / dt)
    lam, vec = np.linalg.eigh(W / dt)
    return E @ (vec * np.sqrt(np.clip(lam, 0.0, None))).T


def simulate(sys: control.StateSpace | Matrices, noise_intensity, duration: float,
             dt: float, seed: int) -> SimulationResult:
    """Fixed-step simulation under band-limited white noise, from rest.

    Each input is held constant over a step with covariance ``W / dt``
    (``numpy.random.default_rng(seed)``), so that its two-sided PSD is
    :math:`W\\,\\mathrm{sinc}^2(f\\,dt) \\approx W` for :math:`f \\ll 1/dt`; the
    response to those samples is exact (zero-order hold, :func:`zoh_response`).

    Returns
    -------
    SimulationResult
        Samples at ``t = 0, dt, ..., duration``; ``inputs`` holds the noise used,
        so that ``control.forced_response(control.c2d(sys, dt), result.t,
        result.inputs.T)`` reproduces ``result.outputs.T``.
    """
    s = named_matrices(sys)
    W = intensity_matrix(noise_intensity, s.B.shape[1])
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError("dt", dt, "time step must be finite and > 0")
    if not (np.isfinite(duration) and duration >= dt):
        raise ParameterError("duration", duration, f"must be finite and >= dt = {dt}")
    n_steps = int(round(duration / dt)) + 1
    U = _white_noise(W, n_steps, dt, seed)
    Y = zoh_response((s.A, s.B, s.C, s.D), U, dt)
    return SimulationResult(np.arange(n_steps) * dt, Y, s.outputs, U, s.inputs)


def simulation_rms(result: SimulationResult) -> dict[str, float]:
    """RMS about zero of every output over the whole record."""
    rms = np.sqrt(np.mean(result.outputs ** 2, axis=0))
    return {name: float(v) for name, v in zip(result.output_names, rms)}


def maxabs(result: SimulationResult) -> dict[str, float]:
    """Largest absolute value of every output over the whole record."""
    peak = np.max(np.abs(result.outputs), axis=0)
    return {name: float(v) for name, v in zip(result.output_names, peak)}


@dataclass(frozen=True, eq=False)
class Spectrum:
    """One-sided power spectral density ``psd`` (unit^2 / Hz) at ``f_hz``."""

    f_hz: np.ndarray
    psd: np.ndarray
    name: str


def welch_psd(result: SimulationResult, name: str, nperseg: int, window: str = "hann",
              noverlap: int | None = None) -> Spectrum:
    """One-sided PSD per Hz of a simulated output by ``scipy.signal.welch``, means removed.

    With ``window="boxcar", noverlap=0`` it sums (Parseval) to the mean segment variance.
    """
    if not 2 <= int(nperseg) <= len(result.t):
        raise ParameterError("nperseg", nperseg, f"an integer in [2, {len(result.t)}]")
    import scipy.signal   # here: it loads slowly and only the spectra need it
    f, pxx = scipy.signal.welch(result.output(name), fs=1.0 / result.dt, window=window,
                                nperseg=int(nperseg), noverlap=noverlap)
    return Spectrum(f, pxx, name)


def simulate_wheels(loop, track, sensor_noise, duration: float, dt: float, seed: int,
                    settle: float = 5.0) -> SimulationResult:
    """Seeded simulation of a loop driven at its wheels by one profile with the delays exact.

    The shaping filter (``track``, a :class:`flexrail.runtime.plant.exact.TrackBlocks`) is run
    on the grid under band-limited white noise (held over a step, covariance W/dt, exact
    zero-order hold); wheel k gets the profile and its rate shifted by exactly ζ_k
    (linear interpolation between grid points where ζ_k is not a multiple of dt); the
    sensor noise is held over a step with covariance V/dt, undelayed.  ``loop`` is a
    :class:`flexrail.runtime.plant.exact.ContinuousLoop`; the first ``settle`` s after the
    filter has run for ζ₄ are discarded, so the record starts near stationarity.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError("dt", dt, "time step must be finite and > 0")
    if not (np.isfinite(duration) and duration >= dt):
        raise ParameterError("duration", duration, f"must be finite and >= dt = {dt}")
    n = int(round(duration / dt)) + 1
    lead = int(np.ceil(float(np.max(track.delays)) / dt)) + 2
    pre = int(round(settle / dt))
    total = n + pre + lead
    rng = np.random.default_rng(seed)
    gamma = rng.standard_normal(total) * np.sqrt(track.W / dt)
    Af, Bf, Cf = track.Af, track.Bf, track.Cf
    Xf = zoh_response((Af, Bf, Cf, np.zeros((Cf.shape[0], 1))), gamma[:, None], dt)
    prof, rate = Xf[:, 0], Xf[:, 1]
    t_grid = np.arange(total) * dt
    t_out = t_grid[lead:]                 # loop time runs from the first index with a past
    U = np.empty((t_out.size, 8 + len(loop.sensors)))
    for k, tau in enumerate(track.delays):
        U[:, k] = np.interp(t_out - tau, t_grid, rate)
        U[:, 4 + k] = np.interp(t_out - tau, t_grid, prof)
    V = np.zeros(len(loop.sensors)) if sensor_noise is None else np.asarray(
        [sensor_noise[s] for s in loop.sensors] if isinstance(sensor_noise, dict)
        else sensor_noise, dtype=float)
    U[:, 8:] = rng.standard_normal((t_out.size, len(loop.sensors))) * np.sqrt(V / dt)
    B = np.hstack([loop.B_rate, loop.B_disp, loop.B_noise])
    Y = zoh_response((loop.A, B, loop.C, np.zeros((loop.C.shape[0], B.shape[1]))), U, dt)
    keep = slice(pre, pre + n)
    names = tuple(f"zw{k}_dot" for k in range(1, 5)) + tuple(f"zw{k}" for k in range(1, 5)) \
        + tuple(f"theta_{s}" for s in loop.sensors)
    return SimulationResult(np.arange(n) * dt, Y[keep], tuple(loop.outputs), U[keep], names)
