"""The exact-delay plant: stationary RMS of a closed loop with the wheel delays kept exact.

The vehicle (16) is driven at its four wheels by one track profile, wheel k seeing
:math:`z_{w1}(t - \\zeta_k)` (17).  The generated complete system (19) replaces each
:math:`e^{-s\\zeta_k}` by a Padé approximant; this module never does.  It evaluates any
LTI controller closed around the vehicle (or the passive vehicle) with the delays exact,
by two routes that check each other:

``"lyapunov"`` (the closed form, default)
    The loop is linear and time invariant, so the response to the four delayed profiles
    is the sum of the responses to each undelayed profile, delayed:
    :math:`z(t) = \\sum_k w_k(t - \\zeta_k)`, where :math:`w_k` is the loop's response to
    the profile at wheel k alone.  With one copy of the loop per wheel, all driven by the
    same shaping-filter state, the augmented state s obeys one LTI system
    :math:`\\dot s = F s + B_s\\gamma` with stationary covariance P
    (:math:`FP + PF^T + B_s W B_s^T = 0`), and

    .. math::

        \\operatorname{var} z = \\sum_k C_k P C_k^T
        + \\sum_{k<l} \\left(C_k e^{F(\\zeta_l - \\zeta_k)} P C_l^T + (\\cdot)^T\\right)

    with one Lyapunov solve and one matrix exponential of a (filter + one copy) block
    per pair.  No quadrature, no approximation; the error estimate is the first-order
    correction of the Lyapunov residual (iterative refinement).
``"quadrature"``
    :math:`\\sigma^2 = \\int_0^\\infty |\\sum_k T_k(j\\omega)e^{-j\\omega\\zeta_k}|^2
    S_t(\\omega)\\,d\\omega` by composite Gauss-Legendre with a bound of the tail
    (:mod:`flexrail.runtime.plant.quadrature`), :math:`T_k` the loop's response to wheel k.

Sensor noise enters undelayed: its share of the variance is a Lyapunov solve of the
loop alone (in the quadrature route, an integral of the same loop's response).

The track blocks (shaping filter, its intensity W, the delays ζ) come from the generated
module (``track_blocks``), so this module restates no physical formula.

References
----------
.. [1] Khadanga & Lee, eqs (16)-(19) (``paper.txt``).
.. [2] N. J. Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., SIAM
   2002, §16 (the Sylvester / Lyapunov equation and iterative refinement).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ModelError, ParameterError
from flexrail.runtime.plant.blocks import (ExactRMS, LinearController, TrackBlocks, Vehicle,
                                           sensor_intensities)

__all__ = ["TrackBlocks", "Vehicle", "LinearController", "ContinuousLoop", "ExactRMS",
           "close_loop", "loop_wheel_responses", "exact_psd", "exact_rms", "improvement"]

METHODS = ("lyapunov", "quadrature")


# ---------------------------------------------------------------- the loop
@dataclass(frozen=True, eq=False)
class ContinuousLoop:
    """Vehicle and continuous controller closed: state [x; xc].

    :math:`\\dot\\xi = A\\xi + \\sum_k (B^{rate}_k \\dot z_{wk} + B^{disp}_k z_{wk})
    + B_\\theta\\theta`, outputs :math:`[z; u] = C\\xi` (no feedthrough).
    """

    A: np.ndarray
    B_rate: np.ndarray       # (n, 4)
    B_disp: np.ndarray       # (n, 4)
    B_noise: np.ndarray      # (n, r)
    C: np.ndarray            # (p + m, n)
    outputs: tuple[str, ...]
    sensors: tuple[str, ...]

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    @property
    def spectral_abscissa(self) -> float:
        return float(np.max(self.poles.real))


def close_loop(vehicle: Vehicle, controller: LinearController | None) -> ContinuousLoop:
    """The one place a continuous loop is assembled (passive when ``controller`` is None).

    .. math::

        A_{cl} = \\begin{bmatrix} A & B_3 C_c \\\\ B_c C_1 & A_c + B_c D_1 C_c\\end{bmatrix},
        \\quad C_{cl} = \\begin{bmatrix} C_2 & D C_c \\\\ 0 & C_c\\end{bmatrix},
        \\quad B_\\theta = \\begin{bmatrix} 0 \\\\ B_c\\end{bmatrix}.

    The controller must be strictly proper (D = 0): white sensor noise fed through to a
    force would have infinite variance.
    """
    from flexrail.runtime.plant.loops import feedback
    v = vehicle
    outputs = v.performance + v.actuators
    c = controller
    if c is not None and c.is_discrete:
        raise ParameterError("controller", c.name, "a continuous controller (dt None); use "
                             "flexrail.runtime.plant.sampled for a discrete one")
    if c is not None and (c.sensors != v.sensors or c.actuators != v.actuators):
        raise ParameterError("controller", c.name,
                             f"sensors {list(c.sensors)} and actuators {list(c.actuators)} "
                             f"must be the vehicle's {list(v.sensors)}, {list(v.actuators)}")
    f = feedback(v.A, np.hstack([v.B1, v.B2]), v.B3, v.C1, v.D1, v.C2, v.D, c)
    return ContinuousLoop(f.A, f.B_ext[:, :4], f.B_ext[:, 4:], f.B_noise, f.C, outputs,
                          v.sensors)


def loop_wheel_responses(loop: ContinuousLoop, omega) -> np.ndarray:
    """(outputs, 4, N): :math:`T_k(j\\omega) = C (j\\omega I - A)^{-1}(B^{rate}_k j\\omega
    + B^{disp}_k)`, the response to wheel k's profile, undelayed."""
    from flexrail.runtime.plant.quadrature import transfer_matrix
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    return transfer_matrix(loop.A, loop.B_disp, loop.C, w, B_s=loop.B_rate)


def _noise_intensity(loop: ContinuousLoop, sensor_noise) -> np.ndarray:
    return sensor_intensities(loop.sensors, sensor_noise, bool(np.any(loop.B_noise)))


def exact_psd(loop: ContinuousLoop, track: TrackBlocks, omega, sensor_noise=None
              ) -> np.ndarray:
    """One-sided PSD (outputs, N) of every loop output with the delays exact:
    :math:`|\\sum_k T_k e^{-j\\omega\\zeta_k}|^2 S_t + \\sum_j |T_{\\theta j}|^2 V_j/\\pi`."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    Tk = loop_wheel_responses(loop, w)
    G = np.einsum("okw,kw->ow", Tk, np.exp(-1j * np.outer(track.delays, w)))
    out = np.abs(G) ** 2 * track.psd(w)
    V = _noise_intensity(loop, sensor_noise)
    if np.any(V > 0):
        from flexrail.runtime.plant.quadrature import transfer_matrix
        Tn = transfer_matrix(loop.A, loop.B_noise, loop.C, w)
        out = out + np.einsum("ojw,j->ow", np.abs(Tn) ** 2, V) / math.pi
    return out


# ---------------------------------------------------------------- stationary RMS
def improvement(passive: Mapping[str, float], active: Mapping[str, float]) -> dict[str, float]:
    """Percent RMS reduction of every output that has a non-zero passive RMS."""
    return {k: 100.0 * (1.0 - active[k] / passive[k]) for k in passive
            if k in active and passive[k] > 0.0}


def _check_stable(loop: ContinuousLoop) -> None:
    poles = loop.poles
    worst = poles[np.argmax(poles.real)] if poles.size else 0.0
    if poles.size and worst.real >= 0.0:
        raise DesignError(f"the closed loop is not asymptotically stable (pole at s = "
                          f"{worst:.6g}): no stationary RMS")


class _Schur:
    """Real Schur form M = U T Uᵀ, kept to solve many Sylvester equations with M."""

    def __init__(self, M: np.ndarray) -> None:
        self.T, self.U = scipy.linalg.schur(np.asarray(M, dtype=float), output="real")


def _sylvester(a: _Schur, b: _Schur, R: np.ndarray) -> np.ndarray:
    """X with A X + X Bᵀ = R (LAPACK trsyl on the Schur forms)."""
    C = a.U.T @ R @ b.U
    X, scale, info = scipy.linalg.lapack.dtrsyl(a.T, b.T, C, trana="N", tranb="T", isgn=1)
    if info < 0:  # pragma: no cover - an argument error of ours
        raise ModelError(f"LAPACK dtrsyl: argument {-info} is wrong")
    return a.U @ (X / scale) @ b.U.T


class _Augmented:
    """One copy of the loop per wheel, all driven by the same filter state.

    State [x_f; ξ_1; ...; ξ_4], :math:`\\dot x_f = A_f x_f + B_f\\gamma`,
    :math:`\\dot\\xi_k = A\\xi_k + G_k x_f` with :math:`G_k = B^{rate}_k C_f[1] +
    B^{disp}_k C_f[0]`.  F is block lower triangular, so its Lyapunov equation splits
    into 1 + 4 + 10 Sylvester equations with the same two Schur forms.
    """

    def __init__(self, loop: ContinuousLoop, track: TrackBlocks) -> None:
        self.loop, self.track = loop, track
        self.G = [np.outer(loop.B_rate[:, k], track.Cf[1])
                  + np.outer(loop.B_disp[:, k], track.Cf[0]) for k in range(4)]
        self.sa, self.sf = _Schur(loop.A), _Schur(track.Af)
        self.Qff = track.W * (track.Bf @ track.Bf.T)

    def solve(self, Qff, Qkf=None, Qkl=None):
        """Blocks (P_ff, P_kf[k], P_kl[(k, l)] for k <= l) of F P + P Fᵀ + Q = 0."""
        G = self.G
        Pff = _sylvester(self.sf, self.sf, -Qff)
        Pff = 0.5 * (Pff + Pff.T)
        Pkf = [_sylvester(self.sa, self.sf, -((0 if Qkf is None else Qkf[k]) + G[k] @ Pff))
               for k in range(4)]
        Pkl = {}
        for k in range(4):
            for l in range(k, 4):
                R = G[k] @ Pkf[l].T + Pkf[k] @ G[l].T
                if Qkl is not None:
                    R = R + Qkl[(k, l)]
                X = _sylvester(self.sa, self.sa, -R)
                Pkl[(k, l)] = 0.5 * (X + X.T) if k == l else X
        return Pff, Pkf, Pkl

    def residual(self, Pff, Pkf, Pkl):
        """The blocks of F P + P Fᵀ + B_s W B_sᵀ for a computed P."""
        A, Af, G = self.loop.A, self.track.Af, self.G
        Rff = Af @ Pff + Pff @ Af.T + self.Qff
        Rkf = [G[k] @ Pff + A @ Pkf[k] + Pkf[k] @ Af.T for k in range(4)]
        Rkl = {(k, l): G[k] @ Pkf[l].T + A @ X + Pkf[k] @ G[l].T + X @ A.T
               for (k, l), X in Pkl.items()}
        return Rff, Rkf, Rkl

    def pairs(self):
        """For every ordered pair (k, l), k != l, with ζ_l >= ζ_k: the blocks Φ_kf, Φ_kk
        of :math:`e^{F(\\zeta_l - \\zeta_k)}` on the rows of copy k."""
        nf, n = self.track.Af.shape[0], self.loop.A.shape[0]
        d = self.track.delays
        out = []
        for k in range(4):
            for l in range(4):
                lag = d[l] - d[k]
                if k == l or lag < 0.0 or (lag == 0.0 and l < k):
                    continue
                Fk = np.block([[self.track.Af, np.zeros((nf, n))], [self.G[k], self.loop.A]])
                E = scipy.linalg.expm(Fk * lag)
                out.append((k, l, E[nf:, :nf], E[nf:, nf:]))
        return out

    def variance(self, Pff, Pkf, Pkl, pairs) -> np.ndarray:
        """diag var of the loop outputs: the formula of the module docstring."""
        C = self.loop.C

        def P(k, l):
            return Pkl[(k, l)] if k <= l else Pkl[(l, k)].T
        var = np.zeros(C.shape[0])
        for k in range(4):
            var += np.einsum("oi,ij,oj->o", C, Pkl[(k, k)], C)
        for k, l, Phi_f, Phi_k in pairs:
            cross = Phi_f @ Pkf[l].T + Phi_k @ P(k, l)
            var += 2.0 * np.einsum("oi,ij,oj->o", C, cross, C)
        return var


def _balanced(loop: ContinuousLoop) -> ContinuousLoop:
    """The loop in LAPACK's balanced coordinates (a power-of-two diagonal similarity, so
    exact): its outputs and their variances are the same, and the Lyapunov and Sylvester
    solves lose far fewer digits on a loop whose states span many decades (a 20 Hz
    actuator and an estimator with poles near 10 kHz)."""
    from dataclasses import replace
    _, (d, _) = scipy.linalg.matrix_balance(loop.A, permute=False, separate=True)
    d = np.asarray(d, dtype=float)
    return replace(loop, A=loop.A / d[:, None] * d[None, :], B_rate=loop.B_rate / d[:, None],
                   B_disp=loop.B_disp / d[:, None], B_noise=loop.B_noise / d[:, None],
                   C=loop.C * d[None, :])


def _lyapunov_rms(loop, track, V, estimate_error: bool):
    loop = _balanced(loop)
    aug = _Augmented(loop, track)
    Pff, Pkf, Pkl = aug.solve(aug.Qff)
    pairs = aug.pairs()
    var = aug.variance(Pff, Pkf, Pkl, pairs)
    noise = np.zeros_like(var)
    if np.any(V > 0):
        Qn = loop.B_noise @ np.diag(V) @ loop.B_noise.T
        Pn = _sylvester(aug.sa, aug.sa, -Qn)
        Pn = 0.5 * (Pn + Pn.T)
        noise = np.einsum("oi,ij,oj->o", loop.C, Pn, loop.C)
    err = np.zeros_like(var)
    if estimate_error:
        # first-order forward error from the residual (iterative refinement): the
        # correction dP solves F dP + dP F' = -(F P + P F' + Q) with the same factors
        Rff, Rkf, Rkl = aug.residual(Pff, Pkf, Pkl)
        err = np.abs(aug.variance(*aug.solve(Rff, Rkf, Rkl), pairs))
        if np.any(V > 0):
            Rn = loop.A @ Pn + Pn @ loop.A.T + Qn
            dPn = _sylvester(aug.sa, aug.sa, -Rn)
            err += np.abs(np.einsum("oi,ij,oj->o", loop.C, dPn, loop.C))
        # the matrix exponentials (scaling and squaring) are good to ~1e-15 relative
        err += 1e-14 * np.abs(var)
    return var + noise, err


def exact_rms(vehicle: Vehicle, track: TrackBlocks, controller: LinearController | None = None,
              sensor_noise=None, method: str = "lyapunov", rtol: float = 1e-10,
              estimate_error: bool = True) -> ExactRMS:
    """Stationary RMS of [z; u] with the wheel delays exact (module docstring).

    Parameters
    ----------
    vehicle, track : the vehicle (16) and the track blocks
    controller : LinearController or None (passive); a discrete one is evaluated by the
        sampled-data evaluator (:func:`flexrail.runtime.plant.sampled.sampled_exact_rms`)
    sensor_noise : mapping sensor -> intensity ((unit)² s), or an array, or None
    method : "lyapunov" (closed form) or "quadrature"

    Returns
    -------
    ExactRMS, with the relative error estimate of each RMS.
    """
    if method not in METHODS:
        raise ParameterError("method", method, f"one of {', '.join(METHODS)}")
    if controller is not None and controller.is_discrete:
        from flexrail.runtime.plant.sampled import sampled_exact_rms
        return sampled_exact_rms(vehicle, track, controller, sensor_noise)
    loop = close_loop(vehicle, controller)
    _check_stable(loop)
    V = _noise_intensity(loop, sensor_noise if controller is not None else None)
    if method == "lyapunov":
        var, err_var = _lyapunov_rms(loop, track, V, estimate_error)
    else:
        from flexrail.runtime.plant.quadrature import delayed_variance
        var, err_var = delayed_variance(loop, track, V, rtol)
    var = np.maximum(var, 0.0)
    rms = np.sqrt(var)
    rel = np.where(var > 0, err_var / np.maximum(2.0 * var, 1e-300), 0.0)
    names = loop.outputs
    return ExactRMS({k: float(r) for k, r in zip(names, rms)},
                    {k: float(e) for k, e in zip(names, rel)},
                    f"exact delays, {method}", loop.spectral_abscissa)
