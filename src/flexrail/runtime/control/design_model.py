"""The design model and the pieces every controller design shares: the complete system
(19) with Padé delays of the design order (:func:`design_plant`), the preset's weights
(:func:`lqg_weights`), the observer-based controller of two gains, and the exact
integrals of a held input's cost and of the process noise over a sample (Van Loan).

Below :mod:`flexrail.runtime.control.design` (the LQG route) and
:mod:`flexrail.runtime.control.robust` (the LQG/LTR route), which both build on it.

.. [1] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE
   Trans. Automatic Control 23(3), 1978 (the sampled cost and noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError
from flexrail.params import Parameters
from flexrail.runtime.control.lqg import LQGDesign
from flexrail.runtime.control.riccati import dare
from flexrail.runtime.control.scaling import Scaling
from flexrail.runtime.model import VehicleSystems
from flexrail.runtime.plant.blocks import complete_system
from flexrail.runtime.plant.exact import LinearController
from flexrail.runtime.plant.system import Plant

__all__ = ["DEFAULT_DT", "design_plant", "lqg_weights", "lqg_controller",
           "continuous_controller", "SampledRiccati", "sampled_riccati"]

DEFAULT_DT = 1e-3     # s, the sample time of the shipped discrete controller


def design_plant(sys: VehicleSystems, order: int) -> Plant:
    """The complete system (19) with Padé order ``order``: the LQG's design model."""
    c = complete_system(sys.vehicle, sys.track, order)
    sensors, perf = tuple(sys.sensors), tuple(sys.performance)
    nw = c["A"].shape[0] - len(sys.states)
    states = tuple(sys.states) + ("zw1", "zw1_dot") + tuple(
        f"d{k}_{i}" for k in (2, 3, 4) for i in range(1, order + 1))
    if len(states) != len(sys.states) + nw:  # pragma: no cover - a property of blocks
        raise DesignError("the design model's track states do not match its order")
    # C1, D1 are the vehicle's, whose sensors systems() selected (model.select_sensors)
    return Plant(A=c["A"], Bw=c["B1"], Bu=c["B2"], C1=c["C1"], D1=c["D1"],
                 C2=c["C2"], D=c["D"], W=np.array([[float(c["W"])]]), states=states,
                 noise_inputs=("gamma",), control_inputs=tuple(sys.actuators),
                 measurements=sensors, performance=perf)


def lqg_weights(params: Parameters, plant: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Q (diagonal over the performance outputs), R (diagonal) and the sensor intensities
    the Kalman filter is designed for (``kalman_noise_scale`` times the physical ones)."""
    lqg = params.lqg
    Q = np.diag([lqg.Q.get(name, 0.0) for name in plant.performance])
    R = np.diag(lqg.R)
    V = lqg.kalman_noise_scale * np.array([lqg.sensor_noise[s] for s in plant.measurements])
    return Q, R, V


def lqg_controller(plant: Plant, K: np.ndarray, L: np.ndarray, name: str = "lqg"
                   ) -> LinearController:
    """The observer-based controller of gains K, L on ``plant``:
    :math:`\\dot{\\hat x} = (A - B_uK - L(C_1 - D_1K))\\hat x + L y`, u = -K x̂."""
    Ac = plant.A - plant.Bu @ K - L @ (plant.C1 - plant.D1 @ K)
    return LinearController(Ac, L, -K, np.zeros((K.shape[0], L.shape[1])),
                            plant.measurements, plant.control_inputs, None, name,
                            tuple(f"xhat_{s}" for s in plant.states))


def continuous_controller(design: LQGDesign, name: str = "lqg") -> LinearController:
    """The LQG controller y -> u: :math:`\\dot{\\hat x} = A_c\\hat x + L y`, u = -K x̂."""
    return LinearController(design.Ac, design.Bc, -design.K,
                            np.zeros((design.K.shape[0], design.Bc.shape[1])),
                            design.measurements, design.control_inputs, None, name,
                            tuple(f"xhat_{s}" for s in design.states))


def _van_loan_cost(A, B, M, dt):
    """:math:`\\int_0^{dt} \\Psi(t)^T M \\Psi(t)\\,dt` with
    :math:`\\Psi(t) = e^{[A\\ B; 0\\ 0]t}` (the cost of a held input over a sample)."""
    n, m = B.shape
    Ab = np.zeros((n + m, n + m))
    Ab[:n, :n], Ab[:n, n:] = A, B
    k = n + m
    H = np.zeros((2 * k, 2 * k))
    H[:k, :k], H[:k, k:], H[k:, k:] = -Ab.T, M, Ab
    E = scipy.linalg.expm(H * dt)
    Md = E[k:, k:].T @ E[:k, k:]
    return 0.5 * (Md + Md.T), E[k:, k:]


def _van_loan_noise(A, G, dt):
    """Covariance of :math:`\\int_0^{dt} e^{A(dt-s)} w(s)\\,ds` for white w of intensity
    G (n x n): :math:`\\int_0^{dt} e^{At} G e^{A^Tt}dt`."""
    n = A.shape[0]
    H = np.zeros((2 * n, 2 * n))
    H[:n, :n], H[:n, n:], H[n:, n:] = -A, G, A.T
    E = scipy.linalg.expm(H * dt)
    Wd = E[n:, n:].T @ E[:n, n:]
    return 0.5 * (Wd + Wd.T)


@dataclass(frozen=True, eq=False)
class SampledRiccati:
    """The two discrete Riccati solutions of a sampled LQG, in scaled variables (``sc``):
    the plant ZOH-discretised (Phi, Gu), the regulator gain K (u~ = -K x~), the prediction
    error covariance S and the sampled sensor noise Vd; C1, D1 the scaled sensors."""

    sc: Scaling
    Phi: np.ndarray
    Gu: np.ndarray
    C1: np.ndarray
    D1: np.ndarray
    K: np.ndarray
    S: np.ndarray
    Vd: np.ndarray


def sampled_riccati(plant: Plant, Q, R, V, dt: float) -> SampledRiccati:
    """The design model discretised exactly with a zero-order hold on u, the continuous
    cost integrated over a sample and the process noise too (Van Loan), the sensor noise
    averaged over a sample (V/dt); both discrete Riccati equations solved in scaled
    variables and Newton-refined (:mod:`flexrail.runtime.control.riccati`)."""
    n = plant.Bu.shape[0]
    V = np.broadcast_to(np.asarray(V, dtype=float), (plant.C1.shape[0],))
    sc = Scaling.for_design(plant.A, plant.Bw, plant.W, Q, R, V, plant.D)
    A, Bw, Bu, C1, D1, C2, D = sc.matrices(plant.A, plant.Bw, plant.Bu, plant.C1, plant.D1,
                                          plant.C2, plant.D)
    Qs, Rs, Vs, Ws = sc.weights(Q, R, V, plant.W)
    CD = np.hstack([C2, D])
    M = CD.T @ Qs @ CD
    M[n:, n:] += Rs
    Md, Psi = _van_loan_cost(A, Bu, M, dt)
    Phi, Gu = Psi[:n, :n], Psi[:n, n:]
    Wd = _van_loan_noise(A, Bw @ Ws @ Bw.T, dt)
    Vd = Vs / dt
    try:
        K = dare(Phi, Gu, Md[:n, :n], Md[n:, n:], Md[:n, n:], "regulator").K
        S = dare(Phi.T, C1.T, Wd, Vd, None, "estimator").X
    except DesignError as exc:
        raise DesignError(f"{exc} at dt = {dt:g} s") from None
    return SampledRiccati(sc, Phi, Gu, C1, D1, K, S, Vd)

