"""Stationary statistics, white-noise simulation and spectra of a linear system.

Every function takes a continuous-time :class:`control.StateSpace` whose inputs
are all white noise with intensity matrix ``W`` (``E[w(t) w(t+tau)^T] = W
delta(tau)``), e.g. :meth:`flexrail.runtime.plant.system.Plant.passive_system` with the
track intensity, or :func:`flexrail.runtime.control.lqg.closed_loop` with
``design.noise_intensity``. RMS values are about zero, not about the mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.linalg.blas

from flexrail.errors import DesignError, ParameterError

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["StationaryCovariance", "SimulationResult", "Spectrum", "stationary_covariance",
           "stationary_rms", "zoh_discretise", "zoh_response", "simulate", "simulation_rms",
           "maxabs", "welch_psd", "analytic_psd", "frequency_response", "simulate_wheels"]

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class _Sys:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]


def _system(sys: control.StateSpace | Matrices) -> _Sys:
    """Matrices and signal names of a StateSpace, or of an (A, B, C, D) tuple."""
    if hasattr(sys, "input_labels") and hasattr(sys, "isctime"):   # a control.StateSpace
        if not sys.isctime(strict=True):
            raise ParameterError("sys", sys.name, "a continuous-time system (dt = 0)")
        return _Sys(np.asarray(sys.A, float), np.asarray(sys.B, float),
                    np.asarray(sys.C, float), np.asarray(sys.D, float),
                    tuple(sys.input_labels), tuple(sys.output_labels), tuple(sys.state_labels))
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in sys)
    n = A.shape[0]
    for name, M, shape in (("A", A, (n, n)), ("B", B, (n, B.shape[1])),
                           ("C", C, (C.shape[0], n)), ("D", D, (C.shape[0], B.shape[1]))):
        if M.ndim != 2 or M.shape != shape:
            raise ParameterError(name, f"array of shape {M.shape}", f"expected shape {shape}")
    return _Sys(A, B, C, D, tuple(f"u[{i}]" for i in range(B.shape[1])),
                tuple(f"y[{i}]" for i in range(C.shape[0])), tuple(f"x[{i}]" for i in range(n)))


def _intensity(noise_intensity, m: int) -> np.ndarray:
    """Intensity matrix from a float (times I), a vector (diagonal) or an (m, m) matrix."""
    W = np.asarray(noise_intensity, dtype=float)
    if W.ndim == 0:
        W = W * np.eye(m)
    elif W.ndim == 1 and W.shape == (m,):
        W = np.diag(W)
    if W.shape != (m, m) or not np.all(np.isfinite(W)):
        raise ParameterError("noise_intensity", f"array of shape {W.shape}",
                             f"a finite float, ({m},) vector or ({m}, {m}) matrix")
    scale, sym = max(1.0, np.abs(W).max(initial=0.0)), 0.5 * (W + W.T)
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * scale) or \
            (m and np.linalg.eigvalsh(sym)[0] < -1e-12 * scale):
        raise ParameterError("noise_intensity", "a matrix", "symmetric positive semidefinite")
    return sym


def _index(names: Sequence[str], name: str, what: str) -> int:
    try:
        return list(names).index(name)
    except ValueError:
        raise ParameterError(what, name, f"one of {list(names)}") from None


@dataclass(frozen=True, eq=False)
class StationaryCovariance:
    """Stationary covariances of the state and of the selected outputs."""

    state: np.ndarray
    output: np.ndarray
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]


def stationary_covariance(sys_or_matrices: control.StateSpace | Matrices, noise_intensity,
                          outputs: Sequence[str] | None = None) -> StationaryCovariance:
    """Exact stationary covariance under white noise, from the Lyapunov equation.

    .. math::

        A P + P A^T + B W B^T = 0, \\qquad \\Sigma_y = C P C^T + D W D^T,

    where the last term must vanish: an output fed through directly by white noise
    has infinite variance (:class:`DesignError`).

    Parameters
    ----------
    sys_or_matrices : control.StateSpace or (A, B, C, D)
        Asymptotically stable, continuous time.
    noise_intensity : float, (m,) or (m, m) array_like
    outputs : sequence of str, optional
        Output names to keep (default all).
    """
    s = _system(sys_or_matrices)
    W = _intensity(noise_intensity, s.B.shape[1])
    keep = [_index(s.outputs, o, "outputs") for o in (s.outputs if outputs is None else outputs)]
    poles = np.linalg.eigvals(s.A)
    if poles.size and np.max(poles.real) >= 0.0:
        raise DesignError(f"the system is not asymptotically stable (pole at s = "
                          f"{poles[np.argmax(poles.real)]:.6g}): no stationary covariance")
    C, D = s.C[keep], s.D[keep]
    feed = np.diag(D @ W @ D.T)
    if np.any(feed > 0.0):
        bad = [s.outputs[keep[i]] for i in np.flatnonzero(feed > 0.0)]
        raise DesignError(f"outputs {bad} are fed through directly by white noise: their "
                          f"stationary RMS is infinite")
    P = scipy.linalg.solve_continuous_lyapunov(s.A, -(s.B @ W @ s.B.T))
    P, Y = 0.5 * (P + P.T), C @ P @ C.T
    return StationaryCovariance(P, 0.5 * (Y + Y.T), s.states,
                                tuple(s.outputs[k] for k in keep))


def stationary_rms(sys_or_matrices: control.StateSpace | Matrices, noise_intensity,
                   outputs: Sequence[str] | None = None) -> dict[str, float]:
    """Exact stationary RMS of every (selected) output, see :func:`stationary_covariance`."""
    cov = stationary_covariance(sys_or_matrices, noise_intensity, outputs)
    return {name: float(np.sqrt(max(v, 0.0)))
            for name, v in zip(cov.output_names, np.diag(cov.output))}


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
        return self.outputs[:, _index(self.output_names, name, "name")]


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
    s = _system(sys)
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
    s = _system(sys)
    W = _intensity(noise_intensity, s.B.shape[1])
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


def frequency_response(sys: control.StateSpace, input_name: str, output_name: str,
                       f_hz) -> np.ndarray:
    """Complex frequency response :math:`H(j 2\\pi f)` from one named input to one output."""
    _index(sys.input_labels, input_name, "input_name")
    _index(sys.output_labels, output_name, "output_name")
    omega = 2.0 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    import control
    resp = control.frequency_response(sys[output_name, input_name], omega, squeeze=False)
    return np.asarray(resp.complex)[0, 0]


def analytic_psd(sys: control.StateSpace, noise_intensity, output_name: str,
                 input_names: Sequence[str] | None, f_hz) -> np.ndarray:
    """One-sided PSD per Hz of an output under white noise, from the frequency response.

    .. math::

        G_y(f) = 2\\, h(j2\\pi f)\\, W_{SS}\\, h(j2\\pi f)^H, \\qquad
        \\int_0^\\infty G_y(f)\\, df = \\sigma_y^2,

    with h the row of H for ``output_name`` restricted to the inputs S =
    ``input_names`` (``None``: all inputs), i.e. :math:`2\\sum_i W_{ii}|H_i|^2`
    for uncorrelated inputs.
    """
    s = _system(sys)
    W = _intensity(noise_intensity, s.B.shape[1])
    names = s.inputs if input_names is None else tuple(input_names)
    cols = [_index(s.inputs, name, "input_names") for name in names]
    row = _index(s.outputs, output_name, "output_name")
    omega = 2.0 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    import control
    sub = control.StateSpace(s.A, s.B[:, cols], s.C[[row]], s.D[[row]][:, cols])
    h = np.asarray(control.frequency_response(sub, omega, squeeze=False).complex)[0]
    Wss = W[np.ix_(cols, cols)]
    return 2.0 * np.real(np.einsum("if,ij,jf->f", h, Wss, h.conj()))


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
