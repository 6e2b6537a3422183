"""A robust design route: LQG with the actuator in the design model and loop-transfer
recovery at the plant input (Doyle–Stein), continuous and at 1 ms.

1. **Design model.** The Padé complete system (:func:`flexrail.runtime.control.design.
   design_plant`, order ``design_pade_order``) with a first-order actuator on each force,
   :math:`\\dot f = \\omega_a(u_c - f)`, states ordered [vehicle, f, track] so the track
   states stay exogenous; the force feed-through to the sensors (D1) and the outputs (D)
   becomes a state column, so D1 = D = 0 from the command (:func:`actuator_design_model`).
2. **Regulator.** The LQR of that model, Q on the performance outputs, R on the commands.
3. **Kalman filter** (:func:`kalman_design_model`): the track noise W, the sensors' noise
   times ``kalman_noise_scale``, and two fictitious process noises,

   .. math::

       q^2 B_u B_u^T \\ \\text{(at the command: LTR, the loop at the input tends to the
       LQR's as } q \\to \\infty), \\qquad
       \\beta\\, e_{\\dot q_j} e_{\\dot q_j}^T \\ \\text{(on each bending rate)},

   the second so the estimator does not cancel the lightly damped bending mode it would
   otherwise trust exactly (without it EI × 0.8 destabilises 46 of the 96 corners).
4. **Controllers.** Continuous: the observer-based LQG, all states (54 for one bending
   mode and Padé 12), from :func:`flexrail.runtime.control.lqg.design_lqg` (scaled and
   Newton-refined).  At ``dt``: the same model discretised as
   :func:`flexrail.runtime.control.design.discrete_lqg` does (ZOH, Van Loan cost and
   noise, V/dt), LTR at :math:`q\\cdot` ``ltr_q_discrete_factor``, with the *current*
   estimator :math:`\\hat x[k|k]` (:func:`discrete_lqg_current`).
5. **Roll-off at 1 ms** (``discrete_rolloff_hz`` > 0, :func:`command_rolloff`): each
   command passes a first-order digital low-pass,
   :math:`u[k] = p\\,u[k-1] + (1 - p)\\,v[k]`, :math:`p = e^{-2\\pi f_r\\,dt}`, unit gain at
   DC, two more states.  Why: the recovered loop tends to the regulator's, whose gain on
   the actuator-force states, :math:`K_f`, speeds the 20 Hz actuators up (their closed
   loop is :math:`\\omega_a(1 + K_f)`).  Behind a faster true actuator the force follows
   a command within a sample, :math:`f[k+1] = (1-a)f[k] + a\\,u[k]`,
   :math:`a = 1 - e^{-\\omega\\,dt}`, and with :math:`u = -K_f f` the loop at the Nyquist
   frequency is unstable once :math:`a(1 + K_f) > 2`: the shipped design's
   :math:`K_f \\approx 4.7` makes it unstable from about 70-90 Hz on (measured: 84 Hz),
   though stable with ideal actuators (the sensors then see the force at once, DESIGN.md's
   D convention).  The continuous controller has no sample delay and stays stable; the
   roll-off takes the loop gain down near the Nyquist frequency, where that inner loop
   closes, at the cost of a few degrees at the 14 Hz crossover.

.. [1] J. C. Doyle, G. Stein, "Robustness with observers", IEEE Trans. Automatic Control
   24(4), 1979.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
import scipy.linalg

from flexrail.errors import DesignError, ParameterError
from flexrail.params import Parameters
from flexrail.runtime.control.design_model import (DEFAULT_DT, continuous_controller,
                                                   design_plant, sampled_riccati)
from flexrail.runtime.control.lqg import LQGDesign, design_lqg
from flexrail.runtime.control.scaling import Scaling
from flexrail.runtime.model import VehicleSystems
from flexrail.runtime.plant.actuator import actuator_block, is_ideal
from flexrail.runtime.plant.blocks import LinearController
from flexrail.runtime.plant.system import Plant

__all__ = ["RobustWeights", "DEFAULT_ROBUST_WEIGHTS", "RobustDesign", "actuator_design_model",
           "kalman_design_model", "robust_weight_matrices", "discrete_lqg_current", "weights_of",
           "command_rolloff",
           "robust_on",
           "design_robust"]


@dataclass(frozen=True)
class RobustWeights:
    """The knobs of the LQG/LTR design (module docstring).

    ``Q``: (output, weight) pairs; ``R``: one weight per command (N⁻²); ``ltr_q``: q of the
    LTR noise q² B_u B_uᵀ (N s^½); ``bending_noise``: intensity on each bending rate
    (s⁻³ in q̇'s units); ``actuator_bandwidth_hz``: the actuator of the design model.
    """

    Q: tuple[tuple[str, float], ...]
    R: tuple[float, ...]
    kalman_noise_scale: float
    ltr_q: float
    ltr_q_discrete_factor: float = 1.0
    bending_noise: float = 0.0
    actuator_bandwidth_hz: float = 20.0
    design_pade_order: int = 12
    # (output, factor) pairs multiplying Q in the 1 ms design only (absent: 1)
    discrete_Q: tuple[tuple[str, float], ...] = ()
    # the 1 ms controller's first-order roll-off on each command, Hz (0: none)
    discrete_rolloff_hz: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kalman_noise_scale", "actuator_bandwidth_hz"):
            x = float(getattr(self, name))
            if not (x > 0.0 and (np.isfinite(x) or name == "actuator_bandwidth_hz")):
                raise ParameterError(f"robust.{name}", x, "a finite number > 0")
        for name in ("ltr_q", "ltr_q_discrete_factor", "bending_noise", "discrete_rolloff_hz"):
            x = float(getattr(self, name))
            if not (np.isfinite(x) and x >= 0.0):
                raise ParameterError(f"robust.{name}", x, "a finite number >= 0")
        if not all(np.isfinite(r) and r > 0 for r in self.R):
            raise ParameterError("robust.R", list(self.R), "finite weights > 0")
        if int(self.design_pade_order) < 1:
            raise ParameterError("robust.design_pade_order", self.design_pade_order, ">= 1")

    @property
    def Q_map(self) -> MappingProxyType:
        return MappingProxyType(dict(self.Q))


# Found by scratch tune at 300 km/h, FRA 6, 20 Hz (research: wt-robust/scratch/robust,
# results.json), rounded to four digits.
DEFAULT_ROBUST_WEIGHTS = RobustWeights(
    Q=(("az_center", 2.03), ("pitch_acc", 786.4), ("travel_front", 1.616e5),
       ("travel_rear", 6.772e4), ("az_front", 1.965e-3), ("az_rear", 1.965e-3)),
    R=(2.316e-9, 2.46e-10), kalman_noise_scale=3.703, ltr_q=1138.0,
    ltr_q_discrete_factor=1.0, bending_noise=9.436e-6, actuator_bandwidth_hz=20.0,
    design_pade_order=12, discrete_Q=(("pitch_acc", 1.03), ("travel_front", 1.03)),
    discrete_rolloff_hz=80.0)


def actuator_design_model(plant: Plant, n_vehicle: int, bandwidth_hz: float) -> Plant:
    """``plant`` (states [vehicle, track], the first ``n_vehicle`` the vehicle's) with the
    first-order actuators: states [vehicle, f, track], inputs the commands.

    .. math::

        A_a = \\begin{bmatrix} A_x & B_x C_a & A_{xw} \\\\ 0 & A_a & 0 \\\\
        0 & 0 & A_w\\end{bmatrix},\\quad B_{u,a} = \\begin{bmatrix} 0 \\\\ B_a
        \\\\ 0\\end{bmatrix},\\quad C_{1,a} = [C_{1x}\\ D_1 C_a\\ C_{1w}],\\quad
        C_{2,a} = [C_{2x}\\ D C_a\\ C_{2w}]

    with the generated actuator block (:func:`flexrail.runtime.plant.actuator.actuator_block`).
    """
    if is_ideal(bandwidth_hz):      # the paper's ideal actuator: the plant as it is
        return plant
    act = actuator_block(bandwidth_hz, plant.Bu.shape[1])
    A, Bu, Bw = plant.A, plant.Bu, plant.Bw
    n, m, nv, na = A.shape[0], Bu.shape[1], int(n_vehicle), act.n_states
    if np.any(Bu[nv:]):
        raise DesignError("the design model's track states are moved by the forces: "
                          "n_vehicle does not split vehicle and track")
    iv, it, f = slice(0, nv), slice(nv, n), slice(nv, nv + na)
    Aa = np.zeros((n + na, n + na))
    Aa[iv, iv], Aa[iv, f], Aa[iv, nv + na:] = A[iv, iv], Bu[iv] @ act.Ca, A[iv, it]
    Aa[f, f] = act.Aa
    Aa[nv + na:, iv], Aa[nv + na:, nv + na:] = A[it, iv], A[it, it]
    Bua = np.zeros((n + na, m))
    Bua[f] = act.Ba
    Bwa = np.vstack([Bw[iv], np.zeros((na, Bw.shape[1])), Bw[it]])

    def cols(C, D):
        return np.hstack([C[:, iv], D @ act.Ca, C[:, it]])
    states = plant.states[:nv] + tuple(f"force_{u}" for u in plant.control_inputs) + \
        plant.states[nv:]
    return Plant(A=Aa, Bw=Bwa, Bu=Bua, C1=cols(plant.C1, plant.D1),
                 D1=np.zeros_like(plant.D1), C2=cols(plant.C2, plant.D),
                 D=np.zeros_like(plant.D), W=plant.W, states=states,
                 noise_inputs=plant.noise_inputs, control_inputs=plant.control_inputs,
                 measurements=plant.measurements, performance=plant.performance)


def kalman_design_model(plant: Plant, ltr_q: float, bending_noise: float = 0.0) -> Plant:
    """The plant the Kalman filter is designed for: ``plant`` with the LTR noise of
    intensity q² at the commands (inputs ``ltr_<u>``, through B_u) and white noise of
    intensity ``bending_noise`` on the rate of each bending mode (states ``q<j>_dot``,
    inputs ``bending_q<j>_dot``)."""
    Bw, W, names = [plant.Bw], [plant.W], list(plant.noise_inputs)
    if ltr_q > 0.0:
        m = plant.Bu.shape[1]
        Bw.append(plant.Bu)
        W.append(ltr_q * ltr_q * np.eye(m))
        names += [f"ltr_{u}" for u in plant.control_inputs]
    if bending_noise > 0.0:
        idx = [i for i, s in enumerate(plant.states)
               if s.startswith("q") and s.endswith("_dot") and s[1:-4].isdigit()]
        if not idx:
            raise DesignError("bending_noise > 0 but the design model has no bending mode")
        E = np.zeros((plant.A.shape[0], len(idx)))
        E[idx, range(len(idx))] = 1.0
        Bw.append(E)
        W.append(bending_noise * np.eye(len(idx)))
        names += [f"bending_{plant.states[i]}" for i in idx]
    return replace(plant, Bw=np.hstack(Bw), W=scipy.linalg.block_diag(*W),
                   noise_inputs=tuple(names))


def robust_weight_matrices(weights: RobustWeights, plant: Plant, params: Parameters
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Q (diagonal over ``plant.performance``), R (diagonal over the commands) and the
    sensor intensities of the Kalman filter (``kalman_noise_scale`` × the physical ones)."""
    Qm = weights.Q_map
    unknown = sorted(set(Qm) - set(plant.performance))
    if unknown:
        raise ParameterError("robust.Q", unknown, f"outputs of {list(plant.performance)}")
    if len(weights.R) != len(plant.control_inputs):
        raise ParameterError("robust.R", list(weights.R),
                             f"one weight per command {list(plant.control_inputs)}")
    Q = np.diag([float(Qm.get(name, 0.0)) for name in plant.performance])
    R = np.diag([float(r) for r in weights.R])
    noise = params.lqg.sensor_noise
    V = weights.kalman_noise_scale * np.array([noise[s] for s in plant.measurements])
    return Q, R, V


def discrete_lqg_current(plant: Plant, Q, R, V, dt: float, name: str = "lqg_ltr_discrete"
                         ) -> LinearController:
    """Discrete LQG at ``dt`` with the current estimator, for a plant with D1 = 0.

    Discretised as :func:`flexrail.runtime.control.design.discrete_lqg` (ZOH, Van Loan
    cost with its cross term, Van Loan noise, V/dt) and posed in its scaled variables;
    with the predictor covariance S of the filter's DARE,
    :math:`M = SC_1^T(C_1SC_1^T + V_d)^{-1}`, the regulator K and the controller state
    :math:`x_c = \\hat x[k|k-1]`:

    .. math::

        u[k] = -K(I - MC_1)x_c[k] - KM\\,y[k], \\qquad
        x_c[k+1] = (\\Phi - \\Gamma K)(I - MC_1)x_c[k] + (\\Phi - \\Gamma K)M\\,y[k].

    D ≠ 0: the command uses the sample it is computed from (DESIGN.md's convention).
    """
    dt = float(dt)
    if not (np.isfinite(dt) and 0.0 < dt <= 0.1):
        raise ParameterError("dt", dt, "a sample time in (0, 0.1] s")
    if np.any(plant.D1):
        raise DesignError("the current-estimator form needs D1 = 0 (the command reaches "
                          "the sensors only through the actuator states)")
    n, m = plant.Bu.shape
    r = sampled_riccati(plant, Q, R, V, dt)
    sc, Phi, Gu, C1, K, S, Vd = r.sc, r.Phi, r.Gu, r.C1, r.K, r.S, r.Vd
    Mk = S @ C1.T @ np.linalg.inv(C1 @ S @ C1.T + Vd)
    F = Phi - Gu @ K
    for what, Acl in (("regulator", F), ("estimator", Phi - Phi @ Mk @ C1)):
        rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
        if not rho < 1.0:
            raise DesignError(f"the discrete {what} at dt = {dt:g} s is not stable "
                              f"(spectral radius {rho:.6g})")
    Imc = np.eye(n) - Mk @ C1
    back = Scaling._map
    return LinearController(back(F @ Imc, 1.0 / sc.x, 1.0 / sc.x), sc.estimator(F @ Mk),
                            sc.regulator(-K @ Imc), back(-K @ Mk, 1.0 / sc.u, 1.0 / sc.y),
                            plant.measurements, plant.control_inputs, dt, name,
                            tuple(f"xhat_{s}" for s in plant.states))


def command_rolloff(c: LinearController, hz: float) -> LinearController:
    """The discrete controller ``c`` (v = its commands) followed by a first-order digital
    low-pass on each command, :math:`u[k] = p\\,u[k-1] + (1-p)\\,v[k]`,
    :math:`p = e^{-2\\pi\\,hz\\,dt}`: states [x_c, u[k-1]],

    .. math::

        A = \\begin{bmatrix} A_c & 0 \\\\ (1-p)C_c & pI \\end{bmatrix},\\quad
        B = \\begin{bmatrix} B_c \\\\ (1-p)D_c \\end{bmatrix},\\quad
        C = [(1-p)C_c \\ \\ pI],\\quad D = (1-p)D_c.
    """
    hz = float(hz)
    if not c.is_discrete:
        raise DesignError("the command roll-off is the 1 ms controller's: this controller "
                          "is continuous")
    if not (np.isfinite(hz) and hz > 0.0):
        raise ParameterError("lqg.discrete_rolloff_hz", hz, "a finite frequency > 0 Hz")
    p = float(np.exp(-2.0 * np.pi * hz * c.dt))
    n, m = c.A.shape[0], c.C.shape[0]
    A = np.block([[c.A, np.zeros((n, m))], [(1.0 - p) * c.C, p * np.eye(m)]])
    B = np.vstack([c.B, (1.0 - p) * c.D])
    C = np.hstack([(1.0 - p) * c.C, p * np.eye(m)])
    return LinearController(A, B, C, (1.0 - p) * c.D, c.sensors, c.actuators, c.dt, c.name,
                            tuple(c.states) + tuple(f"rolloff_{u}" for u in c.actuators))


@dataclass(frozen=True, eq=False)
class RobustDesign:
    """One LQG/LTR design: the controllers, the actuator design model and the weights."""

    continuous: LinearController
    discrete: LinearController | None
    plant: Plant                 # the design model with the actuators
    lqg: LQGDesign               # the continuous design (its plant: with the Kalman noises)
    weights: RobustWeights
    description: str


def weights_of(params: Parameters) -> RobustWeights:
    """The LQG/LTR knobs of a parameter set: its ``[lqg]`` weights and LTR settings, the
    actuators of ``[actuator]`` in the design model."""
    lqg = params.lqg
    return RobustWeights(Q=tuple(lqg.Q.items()), R=tuple(lqg.R),
                         kalman_noise_scale=lqg.kalman_noise_scale, ltr_q=lqg.ltr_q,
                         ltr_q_discrete_factor=lqg.ltr_q_discrete_factor,
                         bending_noise=lqg.bending_noise,
                         actuator_bandwidth_hz=params.actuator_bandwidth_hz,
                         design_pade_order=lqg.design_pade_order,
                         discrete_Q=tuple(sorted(lqg.discrete_Q.items())),
                         discrete_rolloff_hz=lqg.discrete_rolloff_hz)


def design_robust(params: Parameters, sys: VehicleSystems,
                  weights: RobustWeights = DEFAULT_ROBUST_WEIGHTS,
                  dt: float | None = DEFAULT_DT) -> RobustDesign:
    """The LQG/LTR controllers of ``weights`` for the vehicle and track of ``sys``
    (sensors: ``sys.sensors``, noise: ``params.lqg.sensor_noise``); one BLAS thread, as
    :func:`flexrail.runtime.control.design.design_controller`, so the design is the same
    across kernels to the Riccati solvers' accuracy."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        plant = actuator_design_model(design_plant(sys, int(weights.design_pade_order)),
                                      len(sys.states), weights.actuator_bandwidth_hz)
        return robust_on(plant, params, weights, dt)


def robust_on(plant: Plant, params: Parameters, weights: RobustWeights,
              dt: float | None = DEFAULT_DT) -> RobustDesign:
    """The LQG/LTR controllers of ``weights`` on a design model that already holds the
    actuators (:func:`actuator_design_model`)."""
    w = weights
    Q, R, V = robust_weight_matrices(w, plant, params)
    lqg = design_lqg(kalman_design_model(plant, w.ltr_q, w.bending_noise), Q, R, V)
    cont = continuous_controller(lqg, "lqg_ltr")
    act = ("ideal actuators" if is_ideal(w.actuator_bandwidth_hz)
           else f"{w.actuator_bandwidth_hz:g} Hz first-order actuators")
    desc = (f"LQG/LTR on the Padé-{w.design_pade_order} design model with {act} "
            f"({cont.n_states} states, q = {w.ltr_q:g})")
    disc = None
    if dt is not None:
        kd = kalman_design_model(plant, w.ltr_q * w.ltr_q_discrete_factor, w.bending_noise)
        trim = dict(w.discrete_Q)
        Qd = Q @ np.diag([float(trim.get(name, 1.0)) for name in plant.performance])
        disc = discrete_lqg_current(kd, Qd, R, V, dt, "lqg_ltr_discrete")
        desc += f"; current-estimator LQG/LTR at dt = {dt:g} s"
        if w.discrete_rolloff_hz > 0.0:
            disc = command_rolloff(disc, w.discrete_rolloff_hz)
            desc += (f" with a first-order roll-off at {w.discrete_rolloff_hz:g} Hz on each "
                     f"command")
        desc += f" ({disc.n_states} states)"
    return RobustDesign(cont, disc, plant, lqg, w, desc)
