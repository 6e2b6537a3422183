"""The scheduled family at a sample time dt (1 ms): each node's current-estimator LQG/LTR
in the schedule's coordinates, and the rule that blends them (issue 18).

1. **A node at dt.** The node's design model (the 20 Hz actuators in it) discretised as
   the shipped 1 ms controller is (:func:`flexrail.runtime.control.robust.
   discrete_lqg_current`): zero-order hold on the command, the continuous cost and the
   process noise integrated over a sample (Van Loan), the sensor noise V/dt, LTR at
   q · ``ltr_q_discrete_factor``, Q trimmed by ``discrete_Q``; both discrete Riccati
   equations solved in the design's power-of-two scaled variables
   (:func:`flexrail.runtime.control.design_model.sampled_riccati`).  The node keeps the
   sampled model Φ, Γ_u, C₁, the regulator K and the current estimator's gain
   :math:`M = SC_1^T(C_1SC_1^T + V_d)^{-1}`, all in physical units and then in the
   schedule's coordinates :math:`x = Tx_s` (:mod:`flexrail.runtime.control.schedule`,
   point 2): :math:`\\Phi_s = T^{-1}\\Phi T`, :math:`\\Gamma_s = T^{-1}\\Gamma_u`,
   :math:`C_s = C_1T`, :math:`K_s = KT`, :math:`M_s = T^{-1}M`.  Because T is a
   similarity, :math:`\\Phi_s = e^{A_s dt}` with :math:`A_s` the node's continuous model
   in the same coordinates.
2. **The rule** (:data:`DISCRETE_RULE`): Φ, Γ_u, C₁, K, M blended bilinearly in
   (speed, payload) with the weights of the continuous rule (the four nodes around the
   point, clamped to the grid; at a node that node with weight exactly 1), and the
   controller is the current estimator of the blend, with :math:`x_c = \\hat x[k|k-1]`:

   .. math::

       \\hat x[k|k] = x_c[k] + M(y[k] - C_1x_c[k]), \\qquad u[k] = -K\\hat x[k|k], \\qquad
       x_c[k+1] = \\Phi\\hat x[k|k] + \\Gamma_u u[k],

   i.e. :math:`A_d = (\\Phi - \\Gamma_uK)(I - MC_1)`, :math:`B_d = (\\Phi - \\Gamma_uK)M`,
   :math:`C_d = -K(I - MC_1)`, :math:`D_d = -KM` (DESIGN.md's convention: u[k] uses the
   sample y[k] it is computed from).  The state keeps its meaning while the point moves:
   it is the estimate of the same speed-invariant state at every node.
3. **Roll-off.** With the weights' ``discrete_rolloff_hz`` > 0 (the same at every node)
   each command then passes the first-order digital low-pass of the shipped 1 ms
   controller (:func:`flexrail.runtime.control.robust.command_rolloff`),
   :math:`u[k] = p\\,u[k-1] + (1 - p)\\,v[k]`, :math:`p = e^{-2\\pi f_r dt}`, v the
   estimator's command above (the estimator predicts with v): not blended, it is the same
   filter at every point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexrail.errors import DesignError, ParameterError
from flexrail.params import Parameters, parse_sample_time
from flexrail.runtime.control.design_model import sampled_riccati
from flexrail.runtime.control.robust import (RobustWeights, kalman_design_model,
                                             robust_weight_matrices)
from flexrail.runtime.plant.blocks import LinearController
from flexrail.runtime.plant.system import Plant

__all__ = ["DISCRETE_RULE", "DISCRETE_KEYS", "DiscreteNode", "discrete_node",
           "current_estimator"]

DISCRETE_RULE = "current-estimator-bilinear"
DISCRETE_KEYS = ("Phi", "Gu", "C1", "K", "M")     # what a discrete node holds, blended


@dataclass(frozen=True, eq=False)
class DiscreteNode:
    """A node's design at ``dt`` in the schedule's coordinates (module docstring, 1)."""

    dt: float
    Phi: np.ndarray
    Gu: np.ndarray
    C1: np.ndarray
    K: np.ndarray
    M: np.ndarray


def discrete_node(plant: Plant, params: Parameters, weights: RobustWeights, dt: float,
                  scale: np.ndarray) -> DiscreteNode:
    """The current-estimator LQG/LTR of ``weights`` at ``dt`` on ``plant`` (the design
    model with the actuators), in the coordinates x = ``scale`` · x_s."""
    dt = parse_sample_time(dt)
    if np.any(plant.D1):
        raise DesignError("the current-estimator form needs D1 = 0 (the command reaches "
                          "the sensors only through the actuator states)")
    w = weights
    Q, R, V = robust_weight_matrices(w, plant, params)
    trim = dict(w.discrete_Q)
    Qd = Q @ np.diag([float(trim.get(name, 1.0)) for name in plant.performance])
    kd = kalman_design_model(plant, w.ltr_q * w.ltr_q_discrete_factor, w.bending_noise)
    r = sampled_riccati(kd, Qd, R, V, dt)
    Mk = r.S @ r.C1.T @ np.linalg.inv(r.C1 @ r.S @ r.C1.T + r.Vd)
    F = r.Phi - r.Gu @ r.K
    for what, Acl in (("regulator", F), ("estimator", r.Phi - r.Phi @ Mk @ r.C1)):
        rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
        if not rho < 1.0:
            raise DesignError(f"the discrete {what} at dt = {dt:g} s is not stable "
                              f"(spectral radius {rho:.6g})")
    x, u, y = r.sc.x, r.sc.u, r.sc.y            # physical = factor * scaled (powers of 2)
    T = np.asarray(scale, dtype=float)
    if T.shape != x.shape or not np.all(np.isfinite(T) & (T > 0.0)):
        raise ParameterError("scale", f"array of shape {T.shape}",
                             f"{x.size} finite factors > 0, one per state")
    xs = x / T                                   # schedule coordinates = factor * scaled
    return DiscreteNode(dt, r.Phi * xs[:, None] / xs[None, :], r.Gu * xs[:, None] / u[None, :],
                        r.C1 * y[:, None] / xs[None, :], r.K * u[:, None] / xs[None, :],
                        Mk * xs[:, None] / y[None, :])


def current_estimator(m, dt: float, sensors, actuators, states, name: str
                      ) -> LinearController:
    """The current-estimator controller (module docstring, 2) of the matrices ``m``
    (a mapping of :data:`DISCRETE_KEYS`) at ``dt``."""
    Phi, Gu, C1, K, M = (np.asarray(m[k], dtype=float) for k in DISCRETE_KEYS)
    n = Phi.shape[0]
    F = Phi - Gu @ K
    Imc = np.eye(n) - M @ C1
    return LinearController(F @ Imc, F @ M, -K @ Imc, -K @ M, tuple(sensors),
                            tuple(actuators), float(dt), name, tuple(states))
