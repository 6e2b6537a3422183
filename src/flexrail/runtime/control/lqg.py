"""LQG design of the active secondary suspension, section IV of [1]_.

The complete system of eq. (19) with the sensor noise of section IV is
:math:`\\dot x = A x + B_w \\gamma + B_u u`, :math:`y = C_1 x + D_1 u + \\theta`,
:math:`z = C_2 x + D u`, with white noises of intensities W and :math:`V = \\rho I`.
The regulator minimises eq. (22), the Kalman filter of eq. (20) estimates
:math:`\\hat x`; by the separation principle they are designed apart and joined
by :math:`u = -K\\hat x`.

.. [1] K. K. Khadanga, L. H. Hyol, "Active Linear Quadratic Gaussian Secondary
   Suspension Control of Flexible Bodied Railway Vehicle", eqs (19)-(22).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.plant.system import Plant, _matrix, _Shape, _square, _symmetric
from flexrail.runtime.control.scaling import Scaling

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["LQGDesign", "lqr_gain", "kalman_gain", "design_lqg", "closed_loop"]

_RANK_RTOL = 1e-10    # PBH rank test: singular value below this times ||[A B]|| is zero
_MARGINAL = 1e-9      # a mode with Re(s) >= -_MARGINAL * max(1, |s|) counts as not stable


def _pbh_defects(A: np.ndarray, B: np.ndarray) -> list[complex]:
    """Unstable or marginal modes s of A at which [A - sI, B] loses rank (PBH test)."""
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(np.hstack([A, B]), 2)))
    bad = []
    for s in np.linalg.eigvals(A):
        if s.real < -_MARGINAL * max(1.0, abs(s)) or s.imag < 0:
            continue
        M = np.hstack([A - s * np.eye(n), B.astype(complex)])
        if np.linalg.svd(M, compute_uv=False)[-1] <= _RANK_RTOL * scale:
            bad.append(complex(s))
    return bad


def _dominant_state(M: np.ndarray, s: complex, names: Sequence[str] | None) -> str:
    """Name of the state that dominates the eigenvector of M at s (for messages).

    For a mode the inputs cannot reach, M = A^T: the left eigenvector lives on the
    states the mode is made of (a track mode's right eigenvector also spreads over
    the vehicle it drives). For a mode the sensors cannot see, M = A.
    """
    if names is None:
        return ""
    lam, vec = np.linalg.eig(M)
    k = int(np.argmin(np.abs(lam - s)))
    return f", mostly state '{names[int(np.argmax(np.abs(vec[:, k])))]}'"


def _check_pbh(A, B, names=None, dual: bool = False) -> None:
    """Raise unless (A, B) is stabilisable or, with ``dual``, (A, C = B) is detectable."""
    bad = _pbh_defects(A.T, B.T) if dual else _pbh_defects(A, B)
    if bad:
        what = ("(A, C1) is not detectable", "sensors cannot see") if dual else \
            ("(A, Bu) is not stabilisable", "actuators cannot move")
        raise DesignError(f"{what[0]}: the mode at s = {bad[0]:.6g}"
                          f"{_dominant_state(A if dual else A.T, bad[0], names)} is not "
                          f"stable and the {what[1]} it")


def _solve_are(which: str, A, B, Q, R, S=None) -> np.ndarray:
    """The stabilising solution, Newton-refined (:func:`flexrail.runtime.control.riccati.care`)."""
    from flexrail.runtime.control.riccati import care
    return care(A, B, Q, R, S, which).X


def _check_stable(which: str, Acl: np.ndarray) -> None:
    poles = np.linalg.eigvals(Acl)
    if np.max(poles.real, initial=-np.inf) >= 0.0:
        raise DesignError(f"no stabilising solution of the {which} Riccati equation "
                          f"(closed-loop pole at s = {poles[np.argmax(poles.real)]:.6g})")


def lqr_gain(A, Bu, C2, D, Q, R, names=None) -> tuple[np.ndarray, np.ndarray]:
    """Regulator gain for the output-weighted cost of eq. (22).

    Minimises :math:`J = \\int_0^\\infty z^T Q z + u^T R u \\, dt` with
    :math:`z = C_2 x + D u`, i.e. the state cost with cross term

    .. math::

        Q_x = C_2^T Q C_2, \\quad N = C_2^T Q D, \\quad R_x = R + D^T Q D,

        A^T P + P A - (P B_u + N) R_x^{-1} (B_u^T P + N^T) + Q_x = 0,

        K = R_x^{-1} (B_u^T P + N^T), \\qquad u = -K x.

    Parameters
    ----------
    A : (n, n) array_like
    Bu : (n, m) array_like
    C2 : (p, n) array_like
    D : (p, m) array_like
    Q : (p, p) array_like, symmetric positive semidefinite
    R : (m, m) array_like, symmetric positive definite
    names : sequence of str, optional
        State names, to name the mode a failed stabilisability test is about.

    Returns
    -------
    K : (m, n) ndarray
    P : (n, n) ndarray, the stabilising solution.

    Raises
    ------
    ParameterError
        A matrix has the wrong shape (the message names it and the expected shape).
    DesignError
        Q, R or R_x are not (semi)definite, (A, Bu) is not stabilisable, or there is
        no stabilising solution.
    """
    A = _square("A", A)
    n = A.shape[0]
    Bu = _matrix("Bu", Bu, n, None, " (states x actuators)")
    C2 = _matrix("C2", C2, None, n, " (performance outputs x states)")
    m, p = Bu.shape[1], C2.shape[0]
    D = _matrix("D", D, p, m, " (performance outputs x actuators)")
    Q = _symmetric("Q", _matrix("Q", Q, p, p, " (performance outputs)"), definite=False)
    R = _symmetric("R", _matrix("R", R, m, m, " (actuators)"), definite=True)
    Qx, N = C2.T @ Q @ C2, C2.T @ Q @ D
    Rx = _symmetric("Rx = R + D' Q D", R + D.T @ Q @ D, definite=True)
    _check_pbh(A, Bu, names)
    P = _solve_are("regulator", A, Bu, 0.5 * (Qx + Qx.T), Rx, N)
    K = np.linalg.solve(Rx, Bu.T @ P + N.T)
    _check_stable("regulator", A - Bu @ K)
    return K, P


def kalman_gain(A, Bw, C1, W, V, names=None) -> tuple[np.ndarray, np.ndarray]:
    """Kalman filter gain of eq. (20), from the dual Riccati equation.

    .. math::

        A S + S A^T - S C_1^T V^{-1} C_1 S + B_w W B_w^T = 0, \\qquad
        L = S C_1^T V^{-1},

    for :math:`\\dot{\\hat x} = A\\hat x + B_u u + L(y - C_1\\hat x - D_1 u)`;
    process and sensor noise are uncorrelated.

    Parameters
    ----------
    A : (n, n) array_like
    Bw : (n, q) array_like
    C1 : (r, n) array_like
    W : (q, q) array_like or float, process noise intensity, symmetric PSD
    V : (r, r) array_like, sensor noise intensity, symmetric positive definite
    names : sequence of str, optional
        State names, to name the mode a failed detectability test is about.

    Returns
    -------
    L : (n, r) ndarray
    S : (n, n) ndarray, the stationary estimation error covariance.
    """
    A = _square("A", A)
    n = A.shape[0]
    Bw = _matrix("Bw", Bw, n, None, " (states x noise inputs)")
    C1 = _matrix("C1", C1, None, n, " (measurements x states)")
    q, r = Bw.shape[1], C1.shape[0]
    W = _symmetric("W", _matrix("W", W, q, q, " (noise inputs)"), definite=False)
    V = _symmetric("V", _matrix("V", V, r, r, " (sensors)"), definite=True)
    _check_pbh(A, C1, names, dual=True)
    G = Bw @ W @ Bw.T
    S = _solve_are("estimator", A.T, C1.T, 0.5 * (G + G.T), V)
    L = np.linalg.solve(V, C1 @ S).T
    _check_stable("estimator", A - L @ C1)
    return L, S


@dataclass(frozen=True, eq=False)
class LQGDesign:
    """Result of :func:`design_lqg`: gains, Riccati solutions, weights and controller.

    ``controller`` maps the measurements y to the actuator forces u; its states
    are the estimates ``xhat_<state>``. ``regulator_poles`` are the eigenvalues
    of A - Bu K, ``estimator_poles`` those of A - L C1; by the separation
    principle the closed loop has exactly their union.
    """

    K: np.ndarray
    L: np.ndarray
    P: np.ndarray
    S: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    V: np.ndarray
    W: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    measurements: tuple[str, ...]
    control_inputs: tuple[str, ...]
    states: tuple[str, ...]
    regulator_poles: np.ndarray
    estimator_poles: np.ndarray

    @cached_property
    def controller(self) -> "control.StateSpace":
        """The controller y -> u as a named python-control system (built on first use,
        so that designing does not import python-control)."""
        import control
        return control.StateSpace(
            self.Ac, self.Bc, -self.K, np.zeros((self.K.shape[0], self.Bc.shape[1])),
            inputs=list(self.measurements), outputs=list(self.control_inputs),
            states=[f"xhat_{s}" for s in self.states], name="lqg_controller")

    @property
    def noise_intensity(self) -> np.ndarray:
        """Intensity of the closed-loop inputs [gamma..., theta...]: blockdiag(W, V)."""
        return scipy.linalg.block_diag(self.W, self.V)


def _sensor_intensity(rho, r: int) -> np.ndarray:
    arr = np.asarray(rho, dtype=float)
    if arr.ndim == 0:
        arr = np.full(r, float(arr))
    if arr.shape != (r,):
        raise ParameterError("rho", _Shape(arr.shape),
                             f"a positive number or one positive intensity per sensor ({r})")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ParameterError("rho", rho, "sensor noise intensity must be finite and > 0")
    return np.diag(arr)


def design_lqg(plant: Plant, Q, R, rho) -> LQGDesign:
    """Design the LQG controller of section IV for ``plant``.

    Parameters
    ----------
    plant : Plant
    Q : (p, p) array_like
        Weight on the performance outputs ``plant.performance``, symmetric PSD.
    R : (m, m) array_like
        Weight on the actuator forces ``plant.control_inputs``, symmetric PD.
    rho : float or (r,) array_like
        Sensor noise intensity, :math:`V = \\rho I` (or ``diag(rho)``), > 0.

    Returns
    -------
    LQGDesign
    """
    V = _sensor_intensity(rho, len(plant.measurements))
    p, m = len(plant.performance), len(plant.control_inputs)
    Q = _symmetric("Q", _matrix("Q", Q, p, p, f" (one row and column per performance "
                                f"output, {', '.join(plant.performance)})"), definite=False)
    R = _symmetric("R", _matrix("R", R, m, m, f" (one row and column per actuator, "
                                f"{', '.join(plant.control_inputs)})"), definite=True)
    # posed in scaled variables (exact powers of two), solved there, mapped back
    sc = Scaling.for_design(plant.A, plant.Bw, plant.W, Q, R, V, plant.D)
    As, Bws, Bus, C1s, _, C2s, Ds = sc.matrices(plant.A, plant.Bw, plant.Bu, plant.C1,
                                                plant.D1, plant.C2, plant.D)
    Qs, Rs, Vs, Ws = sc.weights(Q, R, V, plant.W)
    Ks, Ps = lqr_gain(As, Bus, C2s, Ds, Qs, Rs, plant.states)
    Ls, Ss = kalman_gain(As, Bws, C1s, Ws, Vs, plant.states)
    K, P, L, S = sc.regulator(Ks), sc.cost(Ps), sc.estimator(Ls), sc.covariance(Ss)
    A, Bu = plant.A, plant.Bu
    return LQGDesign(K=K, L=L, P=P, S=S, Q=Q, R=R, V=V, W=np.array(plant.W),
                     Ac=A - Bu @ K - L @ (plant.C1 - plant.D1 @ K), Bc=L,
                     measurements=plant.measurements, control_inputs=plant.control_inputs,
                     states=plant.states,
                     regulator_poles=np.linalg.eigvals(A - Bu @ K),
                     estimator_poles=np.linalg.eigvals(A - L @ plant.C1))


def closed_loop(plant: Plant, design: LQGDesign) -> "control.StateSpace":
    """Plant with the LQG controller: state [x; x_hat], inputs [gamma; theta], outputs [z; u].

    .. math::

        \\frac{d}{dt}\\begin{bmatrix} x \\\\ \\hat x \\end{bmatrix} =
        \\begin{bmatrix} A & -B_u K \\\\ L C_1 & A - B_u K - L C_1 \\end{bmatrix}
        \\begin{bmatrix} x \\\\ \\hat x \\end{bmatrix} +
        \\begin{bmatrix} B_w & 0 \\\\ 0 & L \\end{bmatrix}
        \\begin{bmatrix} \\gamma \\\\ \\theta \\end{bmatrix}, \\qquad
        \\begin{bmatrix} z \\\\ u \\end{bmatrix} =
        \\begin{bmatrix} C_2 & -D K \\\\ 0 & -K \\end{bmatrix}
        \\begin{bmatrix} x \\\\ \\hat x \\end{bmatrix}.

    The sensor feedthrough D1 cancels because the estimator subtracts D1 u.
    The sensor noise inputs are named ``theta_<measurement>``; their intensity
    together with gamma's is ``design.noise_intensity``.
    """
    from flexrail.runtime.plant.exact import LinearController
    from flexrail.runtime.plant.loops import feedback
    ctrl = LinearController(design.Ac, design.Bc, -design.K,
                            np.zeros((design.K.shape[0], design.Bc.shape[1])),
                            plant.measurements, plant.control_inputs)
    f = feedback(plant.A, plant.Bw, plant.Bu, plant.C1, plant.D1, plant.C2, plant.D, ctrl)
    Acl, Bcl, Ccl = f.A, np.hstack([f.B_ext, f.B_noise]), f.C
    q, r = plant.Bw.shape[1], plant.C1.shape[0]
    p, m = plant.C2.shape[0], plant.Bu.shape[1]
    import control
    return control.StateSpace(
        Acl, Bcl, Ccl, np.zeros((p + m, q + r)),
        inputs=list(plant.noise_inputs) + [f"theta_{s}" for s in plant.measurements],
        outputs=list(plant.performance + plant.control_inputs),
        states=list(plant.states) + [f"xhat_{s}" for s in plant.states], name="active")
