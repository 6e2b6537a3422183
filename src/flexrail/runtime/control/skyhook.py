"""Modal skyhook damping: the classical baseline the LQG is measured against.

Each of the car body's modes that matter for ride, bounce, pitch and the first bending
mode, gets a damper to the "sky": the actuators push against the mode's absolute
velocity, never against the bogie.  The gains are in N s/m per actuator: ``c_bounce`` is
the force each actuator applies per m/s of the bounce velocity, ``c_pitch`` per m/s of
the pitch velocity at the bogies (L_b θ̇), ``c_bend`` per m/s of the bending velocity at
the bogies (Y(l_i) q̇₁).  For the two-actuator E6 car this is

.. math::

    u = E \\operatorname{diag}(c_b, c_p, c_q)\\, \\hat v_m, \\qquad
    E = \\begin{bmatrix} 1 & -1 & 1 \\\\ 1 & 1 & 1 \\end{bmatrix},

and u_i acts −u_i on the body (DESIGN.md), so each term is a damping force.  E, the
modal coordinates and the sensor map are read from the model's own matrices
(:func:`modal_geometry`), never restated.  Since E = Φ T⁻¹ (Φ the body's displacement
at the actuators, T the modal coordinates), u = E diag(c) T ż_body does not depend on
how each mode is scaled: c_m is always the force per m/s of mode m's share of the
velocity at the actuator.

Bounce and bending are driven by the same sum u₁ + u₂ (the first bending mode is
symmetric, Y(l₁) = Y(l₂)), so c_bounce and c_bend act through one force pattern with
two different velocity feedbacks; pitch uses the difference.

The modal velocities are not measured.  They are estimated from car-body accelerometers
by a band-limited integrator per mode,

.. math::

    \\hat v_m = \\frac{s}{(s + \\omega_0)^2}\\, \\hat a_m, \\qquad
    \\hat a_m = T S^{+} y,

a leaky integrator :math:`1/(s+\\omega_0)` followed by a high-pass
:math:`s/(s+\\omega_0)`: the accelerometers' DC offset and drift give a zero velocity
(H(0) = 0), while well above :math:`\\omega_0` the estimate is :math:`a/(j\\omega)`.

Sensors.  With accelerometers over the two bogies only, bounce and bending are not
separable: the first bending mode is symmetric (Y(l₁) = Y(l₂)), so both accelerometers
see bounce plus Y(l₁) times bending.  The skyhook therefore adds ``az_center``
(Y(L/2) ≠ Y(l₁)), with the same noise intensity as the other accelerometers: three
accelerometers for three modes (:data:`SENSORS`).  The map from the three accelerations
to the modes must be invertible; otherwise :func:`modal_geometry` says which.

The gains are tuned on the exact-delay plant (:func:`tune_skyhook`) under the LQG's hard
limits (:func:`flexrail.runtime.control.tune.margins_of`): each suspension travel at most +10 %,
az_front and az_rear no worse than passive, actuator RMS within Table IV; within them,
the smaller of the az_center and pitch_acc margins to the LQG's targets is maximised.

References
----------
.. [1] D. Karnopp, M. J. Crosby, R. A. Harwood, "Vibration control using semi-active
   force generators", J. Eng. Ind. 96 (1974) 619-626 (skyhook damping).
.. [2] Khadanga & Lee, eqs (16)-(19), Table IV (``paper.txt``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from flexrail.errors import DesignError, ModelError, ParameterError
from flexrail.params import Parameters
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.plant.exact import LinearController, Vehicle, exact_rms
from flexrail.runtime.model import GeneratedModel, VehicleSystems, load_model, systems
from flexrail.runtime.control.tune import Progress, margins_of

__all__ = ["SENSORS", "SkyhookGains", "DEFAULT_GAINS", "ModalGeometry", "SkyhookResult",
           "modal_geometry", "skyhook_vehicle", "skyhook_noise", "velocity_estimator",
           "modal_skyhook", "skyhook_controller", "evaluate_skyhook", "tune_skyhook",
           "format_result"]

SENSORS: tuple[str, ...] = ("az_front", "az_rear", "az_center")
MODES: tuple[str, ...] = ("bounce", "pitch", "bend")
# the body's displacement coordinates in the state vector (DESIGN.md, "States"): the rigid
# displacements at the secondary suspensions and the first bending mode
_RIGID, _BEND = ("z1", "z2"), "q1"
_TRAVELS = ("travel_front", "travel_rear")
# the limits held while the headline reductions are maximised (the LQG's hard targets)
HARD_LIMITS = ("az_front_reduction", "az_rear_reduction", "travel_front_increase",
               "travel_rear_increase", "u1_rms", "u2_rms")
HEADLINE = ("az_center_reduction", "pitch_acc_reduction")


@dataclass(frozen=True)
class SkyhookGains:
    """Modal skyhook gains (N s/m per actuator, see the module docstring) and the
    integrator's corner frequency (Hz)."""

    c_bounce: float
    c_pitch: float
    c_bend: float
    corner_hz: float

    def __post_init__(self) -> None:
        for name in ("c_bounce", "c_pitch", "c_bend"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0.0):
                raise ParameterError(f"skyhook.{name}", v, "must be a finite number >= 0 "
                                     "(N s/m)")
        f = self.corner_hz
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not (
                math.isfinite(f) and f > 0.0):
            raise ParameterError("skyhook.corner_hz", f, "must be a finite number > 0 (Hz)")

    @property
    def modal(self) -> np.ndarray:
        return np.array([self.c_bounce, self.c_pitch, self.c_bend])

    @property
    def omega0(self) -> float:
        return 2.0 * math.pi * self.corner_hz


# Found by tune_skyhook(default_parameters()) on the exact-delay plant (E6, 300 km/h,
# FRA6) behind the preset's 20 Hz actuators, then rounded; exact plant: az_center
# -37.4 %, pitch_acc -27.3 %, travel_front at its +10 % limit.  (For ideal actuators the
# tune gave 1.05e5, 4.0e5, 5.0e5, 0.15 Hz: -40.8 %, -30.9 %.)
# tests/test_skyhook.py re-tunes and checks that they are not stale.
DEFAULT_GAINS = SkyhookGains(c_bounce=8.3e4, c_pitch=4.5e5, c_bend=3.8e5, corner_hz=0.19)


@dataclass(frozen=True, eq=False)
class ModalGeometry:
    """The maps between sensors, body coordinates, modes and actuators, read from the
    model's matrices.

    ``S`` (sensors x 3): the accelerations measured = S [z̈₁, z̈₂, q̈₁] (accelerometer rows
    of C2/D against the body's acceleration rows of A/B3); ``T`` (3 x 3): modal velocities
    (bounce, pitch, bending, at the actuators) = T [ż₁, ż₂, q̇₁]; ``E`` (actuators x 3):
    the velocity at actuator i of a unit of mode m, so u = E diag(c) v_m.
    """

    S: np.ndarray
    T: np.ndarray
    E: np.ndarray
    sensors: tuple[str, ...]
    actuators: tuple[str, ...]

    @property
    def accel_to_modes(self) -> np.ndarray:
        """(3, sensors): the modal accelerations from the measured ones, T S⁺."""
        return self.T @ np.linalg.pinv(self.S)


def modal_geometry(sys: VehicleSystems, sensors=SENSORS) -> ModalGeometry:
    """Read :class:`ModalGeometry` from the vehicle matrices of ``sys``.

    * Φ (2 x 3), the body's displacement at the actuators per unit of (z₁, z₂, q₁), is the
      body part of the travel rows of C2: each actuator acts where its travel is measured.
      It is checked against B3: the body's accelerations per unit force must be
      −M⁻¹Φᵀ with M symmetric positive definite, so Φ·B3_body is symmetric negative
      definite.
    * bounce and pitch are the mean and half-difference of the rigid part of Φ, bending
      the mean of its bending column: E = Φ T⁻¹.
    * S solves [C_acc D_acc] = S [A_body B3_body] (least squares, checked exact).
    """
    st = list(sys.states)
    perf = list(sys.performance)
    for name in (*_RIGID, _BEND):
        if name not in st or f"{name}_dot" not in st:
            raise ModelError(f"the model has no state {name} / {name}_dot: the skyhook needs "
                             f"the car body's rigid and first bending coordinates")
    for name in (*_TRAVELS, *sensors):
        if name not in perf:
            raise ParameterError("skyhook.sensors", name,
                                 f"a signal of the model's catalogue ({', '.join(perf)})")
    v = sys.vehicle
    pos = [st.index(s) for s in (*_RIGID, _BEND)]
    vel = [st.index(f"{s}_dot") for s in (*_RIGID, _BEND)]
    Phi = v["C2"][[perf.index(t) for t in _TRAVELS]][:, pos]
    B3b = v["B3"][vel]
    G = Phi @ B3b
    if (np.abs(G - G.T).max() > 1e-9 * np.abs(G).max()
            or np.max(np.linalg.eigvalsh(0.5 * (G + G.T))) >= 0.0):
        raise ModelError("the actuators do not act where the travels are measured "
                         "(Φ·B3 of the car body is not symmetric negative definite)")
    rigid, bend = Phi[:, :2], Phi[:, 2]
    T = np.vstack([0.5 * (rigid[0] + rigid[1]), 0.5 * (rigid[1] - rigid[0]),
                   np.zeros(2)])
    T = np.hstack([T, np.array([[0.0], [0.0], [0.5 * (bend[0] + bend[1])]])])
    if abs(np.linalg.det(T)) < 1e-12:
        raise ModelError("the car body's bounce, pitch and bending are not independent at "
                         "the actuators (the modal coordinates are singular)")
    E = Phi @ np.linalg.inv(T)
    # the accelerometers: rows of C2 / D against the body's acceleration rows of A / B3
    rows = [perf.index(s) for s in sensors]
    meas = np.hstack([v["C2"][rows], v["D"][rows]])
    body = np.hstack([v["A"][vel], B3b])
    if np.any(v["B1"][vel]) or np.any(v["B2"][vel]):
        raise ModelError("the car body is driven by the wheels directly (B1/B2 rows of its "
                         "velocities are not zero)")
    S = meas @ np.linalg.pinv(body)
    resid = np.abs(S @ body - meas).max(axis=1)
    for name, r, m in zip(sensors, resid, np.abs(meas).max(axis=1)):
        if r > 1e-9 * max(m, 1.0):
            raise ParameterError("skyhook.sensors", name,
                                 "a car-body accelerometer (its signal is not a combination "
                                 "of the body's accelerations)")
    if np.linalg.matrix_rank(S, tol=1e-9 * np.abs(S).max()) < 3:
        raise DesignError(f"sensors {list(sensors)} cannot separate bounce, pitch and "
                          f"bending (rank {np.linalg.matrix_rank(S)} < 3): add az_center")
    return ModalGeometry(S, T, E, tuple(sensors), tuple(sys.actuators))


def skyhook_vehicle(sys: VehicleSystems, sensors=SENSORS) -> Vehicle:
    """The exact-plant vehicle of ``sys`` measured by ``sensors`` (rows of C2 / D)."""
    from flexrail.runtime.model import select_sensors
    mats = select_sensors(sys.vehicle, sys.performance, sensors)
    return Vehicle.of(mats, sys.states, sensors, sys.performance, sys.actuators)


def skyhook_noise(params: Parameters, sensors=SENSORS) -> dict[str, float]:
    """Each accelerometer's noise intensity: the parameter set's, or, for an accelerometer
    the LQG does not use (az_center by default), that of its accelerometers."""
    noise = dict(params.lqg.sensor_noise)
    accel = [v for k, v in noise.items() if k.startswith("az_")]
    out = {}
    for s in sensors:
        if s in noise:
            out[s] = noise[s]
        elif accel:
            out[s] = max(accel)
        else:
            raise ParameterError(f"lqg.sensor_noise.{s}", None, "missing: the skyhook's "
                                 "accelerometers need a noise intensity > 0")
    return out


def velocity_estimator(omega0: float, channels: int = 1) -> tuple[np.ndarray, ...]:
    """(A, B, C) of ``channels`` band-limited integrators :math:`s/(s+\\omega_0)^2`.

    State [p; r] per channel: :math:`\\dot p = -\\omega_0 p + a` (leaky integrator),
    :math:`\\dot r = \\omega_0 (p - r)`, :math:`\\hat v = p - r` (its high-pass).
    """
    if not (math.isfinite(omega0) and omega0 > 0.0):
        raise ParameterError("skyhook.corner_hz", omega0 / (2 * math.pi), "must be > 0 (Hz)")
    I, Z = np.eye(channels), np.zeros((channels, channels))
    A = np.block([[-omega0 * I, Z], [omega0 * I, -omega0 * I]])
    B = np.vstack([I, Z])
    C = np.hstack([I, -I])
    return A, B, C


def modal_skyhook(accel_to_modes, E, c, omega0: float, sensors, actuators,
                  name: str = "skyhook") -> LinearController:
    """The skyhook as a LinearController: ``accel_to_modes`` (modes x sensors) makes the
    modal accelerations of the measured ones, one :func:`velocity_estimator` per mode
    integrates them, and u = E diag(c) v̂_m.  Strictly proper (D = 0)."""
    M = np.atleast_2d(np.asarray(accel_to_modes, dtype=float))
    E = np.atleast_2d(np.asarray(E, dtype=float))
    c = np.atleast_1d(np.asarray(c, dtype=float))
    nm = M.shape[0]
    if E.shape != (len(actuators), nm) or c.shape != (nm,) or M.shape[1] != len(sensors):
        raise ParameterError("skyhook", f"maps of shapes {M.shape}, {E.shape}, {c.shape}",
                             f"(modes, {len(sensors)}), ({len(actuators)}, modes), (modes,)")
    A, B, C = velocity_estimator(omega0, nm)
    return LinearController(A, B @ M, E @ np.diag(c) @ C,
                            np.zeros((len(actuators), len(sensors))), sensors=tuple(sensors),
                            actuators=tuple(actuators), name=name,
                            states=tuple(f"{kind}{i}" for kind in ("p", "r")
                                         for i in range(nm)))


def skyhook_controller(sys: VehicleSystems, gains: SkyhookGains = DEFAULT_GAINS,
                       sensors=SENSORS) -> LinearController:
    """The modal skyhook of ``gains`` as a continuous, strictly proper LinearController
    from ``sensors`` (three accelerometers) to the forces (module docstring)."""
    geo = modal_geometry(sys, sensors)
    ctrl = modal_skyhook(geo.accel_to_modes, geo.E, gains.modal, gains.omega0, geo.sensors,
                         geo.actuators)
    states = tuple(f"{kind}_{m}" for kind in ("p", "r") for m in MODES)
    return LinearController(ctrl.A, ctrl.B, ctrl.C, ctrl.D, sensors=ctrl.sensors,
                            actuators=ctrl.actuators, name="skyhook", states=states)


@dataclass(frozen=True)
class SkyhookResult:
    """A skyhook design on the exact-delay plant: its gains and controller, the passive
    and active RMS (every performance output and force), the improvement % and the
    margins to the LQG's targets (> 0: met)."""

    gains: SkyhookGains
    controller: LinearController
    passive: dict[str, float]
    rms: dict[str, float]
    improvement: dict[str, float]
    margins: dict[str, float]
    max_error: float

    @property
    def actuator_rms(self) -> dict[str, float]:
        return {u: self.rms[u] for u in self.controller.actuators}

    @property
    def held(self) -> float:
        """The smallest margin of the hard limits (travel, ends, forces)."""
        return min(self.margins[k] for k in HARD_LIMITS)

    @property
    def headline(self) -> float:
        """The smaller of the az_center and pitch_acc margins to the LQG's targets."""
        return min(self.margins[k] for k in HEADLINE)


@dataclass(frozen=True, eq=False)
class _Problem:
    sys: VehicleSystems
    vehicle: Vehicle
    noise: dict[str, float]
    passive: dict[str, float]
    bandwidth_hz: float = float("inf")     # the judge's actuators (DESIGN.md)

    @classmethod
    def of(cls, params: Parameters, model: GeneratedModel | None) -> "_Problem":
        sys = systems(model or load_model(), params)
        passive = exact_rms(sys.exact_vehicle(), sys.track).rms
        return cls(sys, skyhook_vehicle(sys), skyhook_noise(params), passive,
                   params.actuator_bandwidth_hz)

    def result(self, gains: SkyhookGains, estimate_error: bool = True) -> SkyhookResult:
        ctrl = skyhook_controller(self.sys, gains)
        ex = exact_rms(self.vehicle, self.sys.track, with_actuator_lag(ctrl, self.bandwidth_hz),
                       self.noise, estimate_error=estimate_error)
        m, imp = margins_of(self.passive, ex.rms)
        return SkyhookResult(gains, ctrl, self.passive, ex.rms, imp, m, ex.max_error)


def evaluate_skyhook(params: Parameters, gains: SkyhookGains = DEFAULT_GAINS,
                     model: GeneratedModel | None = None) -> SkyhookResult:
    """The skyhook of ``gains`` on the exact-delay plant of ``params``."""
    return _Problem.of(params, model).result(gains)


def _gains_of(x) -> SkyhookGains:
    cb, cp, cq, f = (10.0 ** float(v) for v in x)
    return SkyhookGains(cb, cp, cq, f)


def _score(res: SkyhookResult | None) -> float:
    """To maximise: the headline margin, with a steep penalty for a broken hard limit."""
    if res is None:
        return -math.inf
    return res.headline - 20.0 * max(0.0, -res.held)


# the search: log10 of (c_bounce, c_pitch, c_bend) in N s/m and of the corner in Hz
_GRID = ((4.0, 4.7, 5.4), (4.0, 4.7, 5.4), (3.0, 4.0, 5.0), (-1.3, -0.7))


def tune_skyhook(params: Parameters, model: GeneratedModel | None = None,
                 progress: Callable[[str], None] | None = None, maxiter: int = 250
                 ) -> SkyhookResult:
    """Tune the skyhook's gains and corner on the exact-delay plant of ``params``.

    A coarse grid over the logarithms of (c_bounce, c_pitch, c_bend, corner), then
    Nelder-Mead (scipy) from its best point, restarted once with a smaller simplex, on
    :func:`_score`: the smaller of the az_center and pitch_acc margins to the LQG's
    targets, with every hard limit held (a broken one is penalised 20:1; the answer is
    the best point that holds them all).  The start is independent of
    :data:`DEFAULT_GAINS`, so re-tuning checks the shipped gains.  ``progress`` receives
    lines with the number of designs scored and the time left, measured from the
    evaluations so far.
    """
    from threadpoolctl import threadpool_limits
    # small matrices: one BLAS thread is ~20x faster than two fighting over 2 cores
    with threadpool_limits(limits=1):
        return _tune(_Problem.of(params, model), progress, maxiter)


def _tune(problem: _Problem, progress, maxiter: int) -> SkyhookResult:
    points = [np.array(x, dtype=float) for x in itertools.product(*_GRID)]
    best = {"score": -math.inf, "x": None}
    say = None if progress is None else (lambda line: progress(
        f"{line}, best az_center/pitch_acc margin {best['score']:+.3f} with the limits held"))
    bar = Progress(len(points) + maxiter + 1, say)
    # the search runs on the smooth penalised score; the answer is the best point that
    # holds every hard limit (the grid holds many: small gains change little)

    def score(x) -> float:
        try:
            res = problem.result(_gains_of(x), estimate_error=False)
        except DesignError:          # an unstable loop
            bar.tick()
            return -1e3
        s = _score(res)
        if res.held >= 0.0 and s > best["score"]:
            best.update(score=s, x=np.array(x, dtype=float))
        bar.tick()
        return s

    start = max(points, key=score)
    # Nelder-Mead, restarted once from its best with a smaller simplex: the optimum sits
    # on the travel limit, where one simplex tends to collapse early
    for step, budget in ((0.2, maxiter // 2), (0.05, maxiter - maxiter // 2)):
        x0 = best["x"] if best["x"] is not None else start
        n = len(x0)
        scipy.optimize.minimize(lambda x: -score(x), x0, method="Nelder-Mead",
                                options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-6,
                                         "initial_simplex": x0 + step * np.vstack(
                                             [np.zeros(n), np.eye(n)])})
    if best["x"] is None:
        raise DesignError("no skyhook gains hold the travel, end-acceleration and force "
                          "limits on this plant")
    return problem.result(_gains_of(best["x"]))


def format_result(res: SkyhookResult) -> str:
    """The skyhook's exact-plant figures, one line each."""
    g = res.gains
    sensors = ", ".join(res.controller.sensors)
    lines = [f"modal skyhook on the exact-delay plant (sensors {sensors}; "
             f"{res.controller.n_states} states; method error <= {res.max_error:.1e}):",
             f"  c_bounce {g.c_bounce:.4g} N s/m, c_pitch {g.c_pitch:.4g} N s/m, "
             f"c_bend {g.c_bend:.4g} N s/m, integrator corner {g.corner_hz:.4g} Hz",
             "RMS reduction over passive (< 0: larger than passive):"]
    lines += [f"  {k:<14}{res.improvement[k]:+7.1f} %  (RMS {res.rms[k]:.4g}, passive "
              f"{res.passive[k]:.4g})" for k in res.improvement]
    lines += [f"  {u:<14}{v:7.0f} N RMS" for u, v in res.actuator_rms.items()]
    lines += ["margins to the LQG's targets (> 0: met):"]
    lines += [f"  {k:<24}{v:+.3f}" for k, v in res.margins.items()]
    return "\n".join(lines)
