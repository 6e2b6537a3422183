"""The controller flexrail ships: LQG on a Padé design model, judged on the exact plant.

The plant of every figure has the wheel delays exact (DESIGN.md, "Track excitation").
A finite-dimensional LQG needs a finite-dimensional model of the delays, so the
controller is designed on a *design model*: the complete system (19) with the delays
replaced by Padé approximants of order ``lqg.design_pade_order``, assembled numerically
from the generated track blocks (:func:`flexrail.runtime.plant.blocks.complete_system`).  The
weights are chosen by :mod:`flexrail.runtime.control.tune` on the exact plant.

Two controllers come out of one design:

* ``continuous`` — the LQG of section IV of [1]_ (regulator and Kalman filter by
  :mod:`flexrail.runtime.control.lqg`), optionally reduced by balanced truncation to
  ``lqg.controller_states`` states;
* ``discrete`` — designed in discrete time at ``dt`` (not a sampled continuous design,
  whose fast estimator poles, near 1 kHz, make a 1 ms loop unstable): the design model
  discretised exactly with a zero-order hold on u, the continuous cost
  :math:`\\int z^TQz + u^TRu\\,dt` integrated exactly over a sample (Van Loan), the
  process noise integrated exactly over a sample, the sensor noise averaged over a
  sample (covariance V/dt); the regulator and a one-step Kalman predictor from the
  discrete Riccati equations (scipy).  In DESIGN.md's convention (u[k] first, then y[k]
  sampled, then the state update):

  .. math::

      \\hat x[k+1] = \\Phi\\hat x[k] + \\Gamma_u u[k] + L(y[k] - C_1\\hat x[k] - D_1 u[k]),
      \\qquad u[k] = -K\\hat x[k].

.. [1] K. K. Khadanga, L. H. Hyol, "Active Linear Quadratic Gaussian Secondary
   Suspension Control of Flexible Bodied Railway Vehicle", eqs (19)-(22).
.. [2] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE
   Trans. Automatic Control 23(3), 1978 (the sampled cost and noise).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError
from flexrail.params import Parameters
from flexrail.runtime.plant.exact import LinearController
from flexrail.runtime.control.lqg import LQGDesign, design_lqg
from flexrail.runtime.plant.system import Plant
from flexrail.runtime.model import VehicleSystems
# the design model's pieces, re-exported here where the LQG route has always offered them
from flexrail.runtime.control.design_model import (  # noqa: F401
    DEFAULT_DT, _van_loan_cost, _van_loan_noise, continuous_controller, design_plant,
    lqg_controller, lqg_weights, sampled_riccati)
from flexrail.runtime.control.riccati import care
from flexrail.runtime.control.robust import actuator_design_model, robust_on, weights_of
from flexrail.runtime.control.scaling import Scaling

__all__ = ["DEFAULT_DT", "ControllerDesign", "design_plant", "lqg_weights",
           "continuous_controller", "discrete_lqg", "balanced_truncation", "design_controller",
           "design_default", "design_default_from_rendered", "design_accuracy"]



@dataclass(frozen=True, eq=False)
class ControllerDesign:
    """One design: the continuous and the discrete controller, and how they were made."""

    continuous: LinearController
    discrete: LinearController | None
    plant: Plant                 # the design model
    lqg: LQGDesign               # the continuous LQG before any reduction
    design_pade_order: int
    weights: dict
    description: str

    @property
    def sensor_noise(self) -> dict[str, float]:
        """The physical sensor noise intensities (what the figures use)."""
        return dict(self.weights["V"])


def exogenous_lqr(plant: Plant, Q, R, n_vehicle: int) -> np.ndarray:
    """Regulator gain of (22) on a design model whose last states are exogenous.

    The track states (shaping filter and Padé delays) are not moved by u and carry no
    weight, so with A = [[A_x, A_xw], [0, A_w]], B_u = [B; 0], the Riccati solution
    splits: P_x solves the vehicle's own Riccati equation and P_xw the Sylvester equation

    .. math::

        (A_x - B K_x)^T P_{xw} + P_{xw} A_w + P_x A_{xw} = 0, \\qquad
        K = R_x^{-1}[B^T P_x + N_x^T,\\; B^T P_{xw}],

    (the feedforward of the previewed track), the same gain as the full Riccati equation
    at a fraction of its cost.  With cross term N = C_2ᵀQD and R_x = R + DᵀQD.
    """
    nx = n_vehicle
    if np.any(plant.Bu[nx:]) or np.any(plant.A[nx:, :nx]) or np.any(plant.C2[:, nx:]):
        raise DesignError("the design model's track states are not exogenous")
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    # posed in scaled variables (exact powers of two: flexrail.runtime.control.scaling)
    sc = Scaling.for_design(plant.A, plant.Bw, plant.W, Q, R, np.ones(len(plant.measurements)),
                            plant.D)
    A, _, Bu, _, _, C2, D = sc.matrices(plant.A, plant.Bw, plant.Bu, plant.C1, plant.D1,
                                        plant.C2, plant.D)
    Q, R, _, _ = sc.weights(Q, R, np.ones(len(plant.measurements)), plant.W)
    Ax, Axw, Aw, B = A[:nx, :nx], A[:nx, nx:], A[nx:, nx:], Bu[:nx]
    Cx = C2[:, :nx]
    Qx, Nx, Rx = Cx.T @ Q @ Cx, Cx.T @ Q @ D, R + D.T @ Q @ D
    sol = care(Ax, B, 0.5 * (Qx + Qx.T), Rx, Nx, "regulator")
    Px, Kx = sol.X, sol.K
    Acl = Ax - B @ Kx
    if np.max(np.linalg.eigvals(Acl).real) >= 0.0:
        raise DesignError("no stabilising solution of the regulator Riccati equation")
    Pxw = scipy.linalg.solve_sylvester(Acl.T, Aw, -Px @ Axw)
    return sc.regulator(np.hstack([Kx, np.linalg.solve(Rx, B.T @ Pxw)]))


def discrete_lqg(plant: Plant, Q, R, V, dt: float, name: str = "lqg_discrete"
                 ) -> LinearController:
    """Discrete-time LQG at ``dt`` for the continuous ``plant`` (module docstring)."""
    dt = float(dt)
    if not (np.isfinite(dt) and 0.0 < dt <= 0.1):
        raise ParameterError("dt", dt, "a sample time in (0, 0.1] s")
    m = plant.Bu.shape[1]
    r = sampled_riccati(plant, Q, R, V, dt)
    sc, Phi, Gu, C1, D1, K, S, Vd = r.sc, r.Phi, r.Gu, r.C1, r.D1, r.K, r.S, r.Vd
    L = Phi @ S @ C1.T @ np.linalg.inv(C1 @ S @ C1.T + Vd)
    for what, Acl in (("regulator", Phi - Gu @ K), ("estimator", Phi - L @ C1)):
        rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
        if not rho < 1.0:
            raise DesignError(f"the discrete {what} at dt = {dt:g} s is not stable "
                              f"(spectral radius {rho:.6g})")
    Ad = sc._map(Phi - Gu @ K - L @ (C1 - D1 @ K), 1.0 / sc.x, 1.0 / sc.x)
    return LinearController(Ad, sc.estimator(L), -sc.regulator(K),
                            np.zeros((m, C1.shape[0])), plant.measurements,
                            plant.control_inputs, dt, name,
                            tuple(f"xhat_{s}" for s in plant.states))


def balanced_truncation(ctrl: LinearController, order: int) -> tuple[LinearController,
                                                                      np.ndarray]:
    """Square-root balanced truncation of a stable continuous controller to ``order``
    states; returns the reduced controller and all Hankel singular values.

    Gramians from scipy's Lyapunov solver, Cholesky factors, SVD (Laub et al. 1987).
    """
    if ctrl.is_discrete:
        raise ParameterError("controller", ctrl.name, "a continuous controller")
    if not 0 < order <= ctrl.n_states:
        raise ParameterError("lqg.controller_states", order,
                             f"an integer from 1 to {ctrl.n_states} (0: no reduction)")
    if not ctrl.is_stable:
        raise DesignError(f"the controller {ctrl.name} is not stable: balanced truncation of "
                          f"an unstable controller is not supported (use controller_states = 0)")
    # Gramians in LAPACK's balanced coordinates (a power-of-two similarity, exact), where
    # the Lyapunov solves lose the fewest digits; x = D xb
    _, (dscale, _) = scipy.linalg.matrix_balance(ctrl.A, permute=False, separate=True)
    A = ctrl.A / dscale[:, None] * dscale[None, :]
    B, C = ctrl.B / dscale[:, None], ctrl.C * dscale[None, :]
    Wc = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)

    def factor(W):
        w, U = np.linalg.eigh(0.5 * (W + W.T))
        return U * np.sqrt(np.clip(w, 0.0, None))
    Lc, Lo = factor(Wc), factor(Wo)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    r = order
    if hsv[r - 1] <= 1e-14 * hsv[0]:
        raise DesignError(f"controller_states = {r}: the controller has only "
                          f"{int(np.sum(hsv > 1e-14 * hsv[0]))} significant Hankel singular values")
    S = np.diag(hsv[:r] ** -0.5)
    T = Lc @ Vt[:r].T @ S          # x = T xr
    Ti = S @ U[:, :r].T @ Lo.T     # xr = Ti x
    # the SVD fixes each balanced state up to its sign: make the largest entry of each
    # row of the reduced B positive, so that the realisation is the same on every machine
    Br = Ti @ B
    sign = np.sign(Br[np.arange(r), np.argmax(np.abs(Br), axis=1)])
    sign[sign == 0.0] = 1.0
    T, Ti = dscale[:, None] * T * sign[None, :], Ti * sign[:, None] / dscale[None, :]
    A, B, C = ctrl.A, ctrl.B, ctrl.C
    red = LinearController(Ti @ A @ T, Ti @ B, C @ T, ctrl.D, ctrl.sensors, ctrl.actuators,
                           None, f"{ctrl.name}_bt{r}")
    return red, hsv


def design_controller(params: Parameters, sys: VehicleSystems, dt: float | None = DEFAULT_DT
                      ) -> ControllerDesign:
    """The LQG of ``params.lqg`` on its design model: continuous (reduced if asked) and
    discrete at ``dt`` (None: no discrete controller).

    Computed with one BLAS thread: the design is reproducible to ~1e-13 of each table's
    scale across kernels, and to the last bit in every process of one machine, whatever
    thread count the caller runs with (a multi-threaded BLAS sums in another order).
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return _design_controller(params, sys, dt)


def _design_controller(params: Parameters, sys: VehicleSystems, dt: float | None
                       ) -> ControllerDesign:
    order = params.lqg.design_pade_order
    plant = design_plant(sys, order)
    if params.lqg.ltr_q > 0.0:
        plant = actuator_design_model(plant, len(sys.states), params.actuator_bandwidth_hz)
        return _ltr_design(params, plant, dt)
    Q, R, V = lqg_weights(params, plant)
    lqg = design_lqg(plant, Q, R, V)
    cont = continuous_controller(lqg)
    desc = f"LQG on the complete system with Padé-{order} delays ({cont.n_states} states)"
    if params.lqg.controller_states:
        cont, _ = balanced_truncation(cont, params.lqg.controller_states)
        desc += f", balanced truncation to {cont.n_states} states"
    disc = None
    if dt is not None:
        disc = discrete_lqg(plant, Q, R, V, dt)
        desc += f"; discrete LQG at dt = {dt:g} s ({disc.n_states} states)"
    weights = {"Q": {n: float(Q[i, i]) for i, n in enumerate(plant.performance)},
               "R": {u: float(R[i, i]) for i, u in enumerate(plant.control_inputs)},
               "V": {s: float(params.lqg.sensor_noise[s]) for s in plant.measurements}}
    if params.lqg.kalman_noise_scale != 1.0:
        desc += (f"; Kalman filter designed for {params.lqg.kalman_noise_scale:g} x the "
                 f"sensor noise")
    return ControllerDesign(cont, disc, plant, lqg, order, weights, desc)


def _ltr_design(params: Parameters, plant: Plant, dt: float | None) -> ControllerDesign:
    """The LQG/LTR route (``lqg.ltr_q`` > 0) on a design model with the actuators."""
    r = robust_on(plant, params, weights_of(params), dt)
    weights = {"Q": dict(params.lqg.Q),
               "R": {u: float(v) for u, v in zip(plant.control_inputs, params.lqg.R)},
               "V": {s: float(params.lqg.sensor_noise[s]) for s in plant.measurements}}
    return ControllerDesign(r.continuous, r.discrete, plant, r.lqg,
                            params.lqg.design_pade_order, weights, r.description)


def design_default(params: Parameters, sys, dt: float = DEFAULT_DT):
    """The shipped controller of ``params`` for the model ``sys``
    (:func:`design_controller`), computed with one BLAS thread.

    The discrete Riccati equations of the 52-state design amplify last-bit differences
    beyond the 12 printed digits, and a multi-threaded BLAS sums in an order that depends
    on the thread count: one thread makes the coefficients (and so ``generate``'s files)
    the same on every run of a machine, whatever OPENBLAS_NUM_THREADS says.
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return design_controller(params, sys, dt)


def design_default_from_rendered(model_json: str, module_text: str, params: Parameters,
                                 dt: float = DEFAULT_DT):
    """:func:`design_default` on a rendered model (what ``flexrail generate`` ships): the
    same generated code evaluated at ``params``, so the numbers are ``flexrail run``'s."""
    import types

    from flexrail.runtime.model import GeneratedModel, systems
    doc = json.loads(model_json)
    module = types.ModuleType(f"flexrail_model_{doc['generator']['content_hash']}")
    exec(compile(module_text, f"<flexrail_model.py {doc['generator']['content_hash']}>",
                 "exec"), module.__dict__)
    model = GeneratedModel("the model being generated", doc, module)
    return design_default(params, systems(model, params), dt)


def _perturbed(plant: Plant, rel: float, seed: int) -> Plant:
    """``plant`` with every entry of A, Bw, Bu, C1, D1, C2 and D moved by ±``rel`` of
    itself (random signs, seeded)."""
    from dataclasses import replace
    rng = np.random.default_rng(seed)
    moved = {k: np.asarray(getattr(plant, k)) * (1.0 + rel * rng.choice(
        (-1.0, 1.0), size=np.shape(getattr(plant, k))))
        for k in ("A", "Bw", "Bu", "C1", "D1", "C2", "D")}
    return replace(plant, **moved)


def _table_spread(a: LinearController, b: LinearController) -> float:
    """Largest difference of an entry of A, B, C, relative to its table's largest entry."""
    worst = 0.0
    for k in ("A", "B", "C"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        scale = max(float(np.max(np.abs(x), initial=0.0)), np.finfo(float).tiny)
        worst = max(worst, float(np.max(np.abs(x - y), initial=0.0)) / scale)
    return worst


def design_accuracy(params: Parameters, design: ControllerDesign, rel: float = 1e-15,
                    seed: int = 0) -> dict[str, float]:
    """How many digits of the design's tables are data, not rounding: the spread of each
    controller's tables (relative to each table's largest entry) when the design model
    is perturbed by ``rel`` of each entry, the size of a rounding error of the inputs.

    A condition estimate by experiment: a well-posed design moves by about ``rel``
    times its condition number, and the tables printed with 12 digits are reproducible
    across BLAS kernels to about this figure (DESIGN.md, "Generated files").
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        plant = _perturbed(design.plant, rel, seed)
        out = {}
        if params.lqg.ltr_q > 0.0:
            again = _ltr_design(params, plant, None if design.discrete is None
                                else design.discrete.dt)
            cont, disc = again.continuous, again.discrete
        else:
            Q, R, V = lqg_weights(params, plant)
            cont = continuous_controller(design_lqg(plant, Q, R, V))
            if params.lqg.controller_states:
                cont, _ = balanced_truncation(cont, params.lqg.controller_states)
            disc = None if design.discrete is None else discrete_lqg(
                plant, Q, R, V, design.discrete.dt)
        out["continuous"] = _table_spread(design.continuous, cont)
        if design.discrete is not None:
            out["discrete"] = _table_spread(design.discrete, disc)
    return out
