"""Stationary statistics and analytic spectra of a linear system under white noise.

Every function takes a continuous-time :class:`control.StateSpace` (or an (A, B, C, D)
tuple) whose inputs are all white noise with intensity matrix ``W`` (``E[w(t) w(t+tau)^T]
= W delta(tau)``), e.g. :meth:`flexrail.runtime.plant.system.Plant.passive_system` with the
track intensity, or :func:`flexrail.runtime.control.lqg.closed_loop` with
``design.noise_intensity``: the exact stationary covariance and RMS (Lyapunov), the
frequency response and the one-sided PSD of an output.  RMS values are about zero, not
about the mean.  The seeded simulation and its spectra are in
:mod:`flexrail.runtime.plant.simulate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["Matrices", "NamedMatrices", "named_matrices", "intensity_matrix", "signal_index",
           "StationaryCovariance", "stationary_covariance", "stationary_rms",
           "frequency_response", "analytic_psd"]

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class NamedMatrices:
    """A linear system's matrices and its input, output and state names."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]


def named_matrices(sys: control.StateSpace | Matrices) -> NamedMatrices:
    """Matrices and signal names of a StateSpace, or of an (A, B, C, D) tuple."""
    if hasattr(sys, "input_labels") and hasattr(sys, "isctime"):   # a control.StateSpace
        if not sys.isctime(strict=True):
            raise ParameterError("sys", sys.name, "a continuous-time system (dt = 0)")
        return NamedMatrices(np.asarray(sys.A, float), np.asarray(sys.B, float),
                    np.asarray(sys.C, float), np.asarray(sys.D, float),
                    tuple(sys.input_labels), tuple(sys.output_labels), tuple(sys.state_labels))
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in sys)
    n = A.shape[0]
    for name, M, shape in (("A", A, (n, n)), ("B", B, (n, B.shape[1])),
                           ("C", C, (C.shape[0], n)), ("D", D, (C.shape[0], B.shape[1]))):
        if M.ndim != 2 or M.shape != shape:
            raise ParameterError(name, f"array of shape {M.shape}", f"expected shape {shape}")
    return NamedMatrices(A, B, C, D, tuple(f"u[{i}]" for i in range(B.shape[1])),
                tuple(f"y[{i}]" for i in range(C.shape[0])), tuple(f"x[{i}]" for i in range(n)))


def intensity_matrix(noise_intensity, m: int) -> np.ndarray:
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


def signal_index(names: Sequence[str], name: str, what: str) -> int:
    """The position of ``name`` in ``names``; ParameterError naming ``what`` if absent."""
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
    s = named_matrices(sys_or_matrices)
    W = intensity_matrix(noise_intensity, s.B.shape[1])
    keep = [signal_index(s.outputs, o, "outputs") for o in (s.outputs if outputs is None else outputs)]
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


def frequency_response(sys: control.StateSpace, input_name: str, output_name: str,
                       f_hz) -> np.ndarray:
    """Complex frequency response :math:`H(j 2\\pi f)` from one named input to one output."""
    signal_index(sys.input_labels, input_name, "input_name")
    signal_index(sys.output_labels, output_name, "output_name")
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
    s = named_matrices(sys)
    W = intensity_matrix(noise_intensity, s.B.shape[1])
    names = s.inputs if input_names is None else tuple(input_names)
    cols = [signal_index(s.inputs, name, "input_names") for name in names]
    row = signal_index(s.outputs, output_name, "output_name")
    omega = 2.0 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    import control
    sub = control.StateSpace(s.A, s.B[:, cols], s.C[[row]], s.D[[row]][:, cols])
    h = np.asarray(control.frequency_response(sub, omega, squeeze=False).complex)[0]
    Wss = W[np.ix_(cols, cols)]
    return 2.0 * np.real(np.einsum("if,ij,jf->f", h, Wss, h.conj()))
