"""A controller family scheduled on speed and payload (issue 18): local LQG/LTR designs on
a grid, blended in the observer-based form.

1. **Local designs.** At each node (speed, payload) of the grid the LQG/LTR route of
   :mod:`flexrail.runtime.control.robust` (the 20 Hz actuator in the design model) with
   the weights of a rule (:class:`WeightRule`): the reference weights (the ``ltr_20hz``
   preset, tuned at 300 km/h, empty) with each output's weight divided by the square of
   its passive RMS at the node relative to the reference point, so every output keeps its
   share of the cost where the track excites the car more or less; then, optionally, a
   short Nelder-Mead on log-multipliers of some knobs (:data:`DEFAULT_KNOBS`: Q of
   az_center, of pitch_acc, of both travels, R of both commands; :data:`ADJUSTED` lists
   every knob the rule can move) that maximises min(az_center − 60 %, pitch_acc − 50 %)
   with travel ≤ ``travel_limit`` (slack under the +10 % limit for the blend between
   nodes), the bogie ends no worse than passive, the forces within Table IV and the disk
   margins above 1.0 / 0.8 held as constraints (:func:`tune_node`).  Few knobs keep the
   neighbouring designs alike, and so the blend between them good: with the Kalman
   filter's knobs free as well the nodes gain 0.5-1.5 points but the blend between two
   payload nodes exceeds the travel limit by up to 2 points.
2. **Coordinates in which the state keeps its meaning.** The design model's states are the
   vehicle's, the two actuator forces, the track filter's (z_w1, ż_w1: physical) and the
   Padé states of each wheel delay.  A Padé delay is realised as A₀/τ, B₀/√τ, C₀/√τ
   (:func:`flexrail.runtime.plant.blocks.pade_delay`), so its states scale with √τ, i.e.
   with the speed.  The schedule holds every node in the coordinates
   :math:`x_s = T^{-1}x`, T = √τ_k on the Padé states of wheel k and 1 elsewhere: there a
   delay is (A₀/τ, B₀/τ, C₀), its states are weighted averages of the track profile over
   the fixed distance between wheel 1 and wheel k, the same functional at every speed.
3. **The rule** (:data:`RULE`): the design model A, B_u, C₁ and the gains K, L are blended
   bilinearly in (speed, payload) between the four nodes around the point (clamped to the
   grid), and the controller is the observer of the blend,

   .. math::

       \\dot{\\hat x} = (A - B_uK - LC_1)\\hat x + L y, \\qquad u = -K\\hat x,

   itself an observer-based controller at every point; at a node the weight of that node
   is exactly 1 and the controller is the local design.  The Padé blocks' A₀/τ and B₀/τ
   are linear in the speed, so the blend of their model is exact; the filter's entries
   (∝ V²) and the mass terms (∝ 1/M) are approximated.
4. **At a sample time** (``dt``, default 1 ms): each node also holds its current-estimator
   design at dt in the same coordinates, blended by :data:`DISCRETE_RULE`
   (:mod:`flexrail.runtime.control.schedule_discrete`): :meth:`ControllerFamily.
   discrete_controller`.

:class:`ControllerFamily` holds what a ``flexrail-controller/2`` document or a C table
needs: the grid axes, the rule, the names, and per node the arrays and the design knobs
(:meth:`ControllerFamily.arrays`).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
import scipy.optimize

from flexrail.errors import FlexrailError, ParameterError
from flexrail.params import Parameters
from flexrail.runtime.control.design_model import DEFAULT_DT, design_plant
from flexrail.runtime.control.envelope import MUST, operating_point
from flexrail.runtime.control.margins import disk_margins, input_loop
from flexrail.runtime.control.robust import (DEFAULT_ROBUST_WEIGHTS, RobustWeights,
                                             actuator_design_model, command_rolloff,
                                             robust_on, weights_of)
from flexrail.runtime.control.schedule_discrete import (DISCRETE_KEYS, DISCRETE_RULE,
                                                        DiscreteNode, current_estimator,
                                                        discrete_node)
from flexrail.runtime.control.tune import margins_of
from flexrail.runtime.model import GeneratedModel, load_model, systems
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.plant.blocks import LinearController
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.plant.system import Plant

__all__ = ["bracket", "RULE", "DISCRETE_RULE", "COORDINATES", "SPEED_RANGE_KMH",
           "DEFAULT_SPEEDS_KMH", "DEFAULT_PAYLOADS",
           "ADJUSTED", "DEFAULT_KNOBS", "delay_state_scale", "WeightRule", "NodeDesign",
           "ControllerFamily", "reference_rule", "design_node", "tune_node", "design_family"]

RULE = "observer-bilinear"
COORDINATES = "Padé delay states divided by sqrt(delay): speed-invariant"
SPEED_RANGE_KMH = (200.0, 360.0)
DEFAULT_SPEEDS_KMH = (200.0, 240.0, 280.0, 300.0, 320.0, 340.0, 360.0)
DEFAULT_PAYLOADS = (0.0, 0.5, 1.0)
REFERENCE = (300.0, 0.0)              # km/h, payload: where the preset's weights were tuned

_TUNE_OMEGA = 2.0 * math.pi * np.geomspace(0.05, 300.0, 260)    # rad/s, as tune's
# the knobs a node's tune moves (log10 multipliers on the rule's weights)
ADJUSTED = ("az_center", "pitch_acc", "travel_front", "travel_rear", "R", "ltr_q",
            "kalman_noise_scale")
# what a node's tune moves by default: each group of knobs one variable
DEFAULT_KNOBS = (("az_center",), ("pitch_acc",), ("travel_front", "travel_rear"), ("R",))


def delay_state_scale(plant: Plant, delays) -> np.ndarray:
    """T (one entry per state) with x = T x_s: √τ_k on the Padé states ``d<k>_<i>`` of
    wheel k (``delays`` ζ₁..ζ₄, s), 1 elsewhere (module docstring, point 2)."""
    T = np.ones(len(plant.states))
    for i, name in enumerate(plant.states):
        head, _, tail = name.partition("_")
        if head[:1] == "d" and head[1:].isdigit() and tail.isdigit():
            T[i] = math.sqrt(float(delays[int(head[1:]) - 1]))
    return T


@dataclass(frozen=True)
class WeightRule:
    """Node weights: the reference ``weights`` with each Q divided by (passive RMS at the
    node / passive RMS at the reference)², then the node's log10 multipliers ``adjust``,
    one per knob of :data:`ADJUSTED` (Q of four outputs, both R, the LTR q and the Kalman
    filter's noise scale)."""

    weights: RobustWeights
    reference_passive: tuple[tuple[str, float], ...]
    name: str = "passive-normalised"

    def at(self, passive, adjust=None) -> RobustWeights:
        ref = dict(self.reference_passive)
        f = dict(zip(ADJUSTED, (10.0 ** float(a) for a in (() if adjust is None else adjust))))
        Q = tuple((k, q * (ref[k] / passive[k]) ** 2 * f.get(k, 1.0))
                  for k, q in self.weights.Q)
        w = self.weights
        return replace(w, Q=Q, R=tuple(x * f.get("R", 1.0) for x in w.R),
                       ltr_q=w.ltr_q * f.get("ltr_q", 1.0),
                       kalman_noise_scale=w.kalman_noise_scale * f.get("kalman_noise_scale",
                                                                       1.0))


@dataclass(frozen=True, eq=False)
class NodeDesign:
    """One local design in the schedule's coordinates (x = T x_s): the design model's
    A, B_u, C₁ and the gains K, L; its weights, the multipliers its tune chose, the passive
    RMS at the node and the wheel delays; ``discrete``: its design at a sample time, or
    None."""

    speed_kmh: float
    payload: float
    weights: RobustWeights
    adjust: tuple[float, ...]
    A: np.ndarray
    Bu: np.ndarray
    C1: np.ndarray
    K: np.ndarray
    L: np.ndarray
    scale: np.ndarray
    delays: tuple[float, ...]
    passive: tuple[tuple[str, float], ...]
    discrete: DiscreteNode | None = None


def _observer(A, Bu, C1, K, L, sensors, actuators, states, name) -> LinearController:
    return LinearController(A - Bu @ K - L @ C1, L, -K, np.zeros((K.shape[0], L.shape[1])),
                            sensors, actuators, None, name, states)


@dataclass(frozen=True, eq=False)
class ControllerFamily:
    """The grid (``speeds_kmh`` × ``payloads``), its nodes (speed-major: node (i, j) is
    ``nodes[i * len(payloads) + j]``), the rule and what the controllers connect to."""

    speeds_kmh: tuple[float, ...]
    payloads: tuple[float, ...]
    nodes: tuple[NodeDesign, ...]
    states: tuple[str, ...]
    sensors: tuple[str, ...]
    actuators: tuple[str, ...]
    actuator_bandwidth_hz: float
    design_pade_order: int
    weight_rule: str
    rule: str = RULE
    coordinates: str = COORDINATES
    dt: float | None = None                   # the nodes' sample time (None: continuous)
    discrete_rule: str = DISCRETE_RULE
    rolloff_hz: float = 0.0                   # the commands' roll-off at dt (0: none)

    def __post_init__(self) -> None:
        for name in ("speeds_kmh", "payloads"):
            axis = tuple(float(x) for x in getattr(self, name))
            if not axis or any(b <= a for a, b in zip(axis, axis[1:])):
                raise ParameterError(name, axis, "a non-empty, strictly increasing axis")
            object.__setattr__(self, name, axis)
        if len(self.nodes) != len(self.speeds_kmh) * len(self.payloads):
            raise ParameterError("nodes", len(self.nodes), "one per grid point")
        if self.dt is not None and any(n.discrete is None or n.discrete.dt != self.dt
                                       for n in self.nodes):
            raise ParameterError("dt", self.dt, "every node designed at the family's dt")
        if self.dt is not None and any(n.weights.discrete_rolloff_hz != self.rolloff_hz
                                       for n in self.nodes):
            raise ParameterError("rolloff_hz", self.rolloff_hz,
                                 "every node's weights with the family's roll-off")

    def node(self, i: int, j: int) -> NodeDesign:
        return self.nodes[i * len(self.payloads) + j]

    def corners(self, speed_kmh: float, payload: float) -> tuple[tuple[int, float], ...]:
        """(node index, weight) of the bilinear blend at the point, clamped to the grid;
        corners of weight 0 left out (at a node: that node, weight exactly 1)."""
        out = []
        for i, a in bracket(self.speeds_kmh, speed_kmh):
            for j, b in bracket(self.payloads, payload):
                if a * b > 0.0:
                    out.append((i * len(self.payloads) + j, a * b))
        return tuple(out)

    def matrices(self, speed_kmh: float, payload: float) -> dict[str, np.ndarray]:
        """The blended A, Bu, C1, K, L at the point (schedule coordinates)."""
        c = self.corners(speed_kmh, payload)
        return {k: sum(w * getattr(self.nodes[n], k) for n, w in c)
                for k in ("A", "Bu", "C1", "K", "L")}

    def controller(self, speed_kmh: float, payload: float) -> LinearController:
        """The scheduled controller frozen at the point: the observer of the blend."""
        m = self.matrices(speed_kmh, payload)
        return _observer(m["A"], m["Bu"], m["C1"], m["K"], m["L"], self.sensors,
                         self.actuators, tuple(f"xs_{s}" for s in self.states),
                         f"scheduled LQG/LTR at {float(speed_kmh):g} km/h, "
                         f"payload {float(payload):g}")

    def discrete_matrices(self, speed_kmh: float, payload: float) -> dict[str, np.ndarray]:
        """The blended Φ, Γ_u, C₁, K, M at the point (schedule coordinates, at ``dt``)."""
        if self.dt is None:
            raise ParameterError("dt", None, "a family designed at a sample time")
        c = self.corners(speed_kmh, payload)
        return {k: sum(w * getattr(self.nodes[n].discrete, k) for n, w in c)
                for k in DISCRETE_KEYS}

    def discrete_controller(self, speed_kmh: float, payload: float) -> LinearController:
        """The scheduled controller at ``dt`` frozen at the point: the current estimator of
        the blend (:mod:`flexrail.runtime.control.schedule_discrete`), followed by the
        command roll-off of the nodes' weights (``rolloff_hz`` > 0, as
        :func:`flexrail.runtime.control.robust.command_rolloff`: two more states)."""
        c = current_estimator(self.discrete_matrices(speed_kmh, payload), self.dt,
                              self.sensors, self.actuators,
                              tuple(f"xs_{s}" for s in self.states),
                              f"scheduled LQG/LTR at dt = {self.dt:g} s, "
                              f"{float(speed_kmh):g} km/h, payload {float(payload):g}")
        return command_rolloff(c, self.rolloff_hz) if self.rolloff_hz > 0.0 else c

    def arrays(self) -> dict[str, object]:
        """Everything a controller document or a C table is written from: the axes, the
        rule, the names, and per node (shape (speeds, payloads, …)) the arrays and knobs."""
        ns, npl = len(self.speeds_kmh), len(self.payloads)

        def stack(key):
            return np.stack([getattr(n, key) for n in self.nodes]).reshape(
                (ns, npl) + np.shape(getattr(self.nodes[0], key)))
        w0 = self.nodes[0].weights
        out: dict[str, object] = {
            "rule": self.rule, "coordinates": self.coordinates,
            "weight_rule": self.weight_rule, "speed_kmh": np.array(self.speeds_kmh),
            "payload": np.array(self.payloads), "states": self.states,
            "sensors": self.sensors, "actuators": self.actuators,
            "actuator_bandwidth_hz": self.actuator_bandwidth_hz,
            "design_pade_order": self.design_pade_order,
            "Q_outputs": tuple(k for k, _ in w0.Q), "adjusted": ADJUSTED}
        for key in ("A", "Bu", "C1", "K", "L", "scale", "delays", "adjust"):
            out[key] = stack(key)
        out["dt"] = self.dt
        if self.dt is not None:
            out["discrete_rule"] = self.discrete_rule
            out["discrete_rolloff_hz"] = self.rolloff_hz
            out["discrete"] = {k: np.stack([getattr(n.discrete, k) for n in self.nodes])
                               .reshape((ns, npl) + getattr(self.nodes[0].discrete, k).shape)
                               for k in DISCRETE_KEYS}
        out["Q"] = np.array([[q for _, q in n.weights.Q] for n in self.nodes]).reshape(
            ns, npl, -1)
        out["R"] = np.array([n.weights.R for n in self.nodes]).reshape(ns, npl, -1)
        for key in ("kalman_noise_scale", "ltr_q", "bending_noise"):
            out[key] = np.array([getattr(n.weights, key) for n in self.nodes]).reshape(ns, npl)
        return out


def bracket(axis: tuple[float, ...], x: float) -> tuple[tuple[int, float], ...]:
    """(node index, weight) of the linear blend of ``x`` on ``axis`` (clamped to it; at a
    node the next one has weight 0)."""
    x = float(x)
    if not math.isfinite(x):
        raise ParameterError("scheduling variable", x, "a finite number")
    if len(axis) == 1 or x <= axis[0]:
        return ((0, 1.0),)
    if x >= axis[-1]:
        return ((len(axis) - 1, 1.0),)
    i = bisect.bisect_right(axis, x) - 1
    t = (x - axis[i]) / (axis[i + 1] - axis[i])
    return ((i, 1.0 - t), (i + 1, t))


# ---------------------------------------------------------------- local designs
@dataclass(frozen=True, eq=False)
class _NodeProblem:
    params: Parameters
    sys: object
    plant: Plant
    passive: dict


def _problem(params: Parameters, model: GeneratedModel, speed_kmh, payload,
             pade_order: int, bandwidth_hz: float) -> _NodeProblem:
    p = operating_point(params, speed_kmh, payload)
    s = systems(model, p)
    plant = actuator_design_model(design_plant(s, pade_order), len(s.states), bandwidth_hz)
    return _NodeProblem(p, s, plant, exact_rms(s.exact_vehicle(), s.track).rms)


def _score(prob: _NodeProblem, w: RobustWeights, travel_limit: float,
           omega=_TUNE_OMEGA) -> float:
    """min(az − 60, pitch − 50)/100 plus 10 × the most violated constraint (module doc)."""
    v, bw = prob.sys.exact_vehicle(), w.actuator_bandwidth_hz
    try:
        ctrl = robust_on(prob.plant, prob.params, w, dt=None).continuous
        act = exact_rms(v, prob.sys.track, with_actuator_lag(ctrl, bw),
                        prob.params.lqg.sensor_noise, estimate_error=False).rms
    except FlexrailError:
        return -10.0
    m, imp = margins_of(prob.passive, act)
    dm = disk_margins(input_loop(v, ctrl, bw), omega)
    if not dm.stable:
        return -10.0
    hard = min((travel_limit + imp["travel_front"]) / 100.0,
               (travel_limit + imp["travel_rear"]) / 100.0,
               m["az_front_reduction"], m["az_rear_reduction"], m["u1_rms"], m["u2_rms"],
               dm.smallest_loop_at_a_time - 1.1 * MUST["disk_each"],
               dm.simultaneous - 1.1 * MUST["disk_both"])
    return min(m["az_center_reduction"], m["pitch_acc_reduction"]) + 10.0 * min(0.0, hard)


def _spread(x, knobs) -> tuple[float, ...]:
    """One value per :data:`ADJUSTED` knob from one per group of ``knobs``."""
    out = dict.fromkeys(ADJUSTED, 0.0)
    for group, v in zip(knobs, x):
        for k in group:
            out[k] = float(v)
    return tuple(out.values())


def tune_node(prob: _NodeProblem, rule: WeightRule, evaluations: int,
              travel_limit: float = 9.5, knobs=DEFAULT_KNOBS) -> tuple[float, ...]:
    """The log10 multipliers of :class:`WeightRule` at a node (one per :data:`ADJUSTED`
    knob, each group of ``knobs`` moved together): Nelder-Mead from 0 over
    ``evaluations`` designs, each judged on the exact plant (module docstring)."""
    unknown = sorted({k for g in knobs for k in g} - set(ADJUSTED))
    if unknown:
        raise ParameterError("knobs", unknown, f"knobs of {list(ADJUSTED)}")
    n = len(knobs)
    if evaluations <= 0 or n == 0:
        return _spread((), knobs)
    res = scipy.optimize.minimize(
        lambda x: -_score(prob, rule.at(prob.passive, _spread(x, knobs)), travel_limit),
        np.zeros(n), method="Nelder-Mead",
        options={"maxfev": int(evaluations), "xatol": 1e-3,
                 "initial_simplex": 0.3 * np.vstack([np.zeros(n), np.eye(n)])})
    return _spread(res.x, knobs)           # never worse than 0: the simplex holds it


def design_node(params: Parameters, model: GeneratedModel, speed_kmh: float,
                payload: float, rule: WeightRule, evaluations: int = 0,
                travel_limit: float = 9.5, knobs=DEFAULT_KNOBS,
                dt: float | None = None) -> NodeDesign:
    """The local design at one node (rule weights, tuned over ``evaluations`` designs);
    with ``dt``, its current-estimator design at dt too."""
    from threadpoolctl import threadpool_limits
    w0 = rule.weights
    with threadpool_limits(limits=1):
        prob = _problem(params, model, speed_kmh, payload, int(w0.design_pade_order),
                        w0.actuator_bandwidth_hz)
        adjust = tune_node(prob, rule, evaluations, travel_limit, knobs)
        w = rule.at(prob.passive, adjust)
        lqg = robust_on(prob.plant, prob.params, w, dt=None).lqg
        T = delay_state_scale(prob.plant, prob.sys.track.delays)
        disc = None if dt is None else discrete_node(prob.plant, prob.params, w, dt, T)
    pl = prob.plant
    return NodeDesign(float(speed_kmh), float(payload), w, adjust,
                      pl.A * T[None, :] / T[:, None], pl.Bu / T[:, None], pl.C1 * T[None, :],
                      lqg.K * T[None, :], lqg.L / T[:, None], T,
                      tuple(float(d) for d in prob.sys.track.delays),
                      tuple(prob.passive.items()), disc)


@lru_cache(maxsize=4)
def _model(model_dir: str | None) -> GeneratedModel:
    return load_model(model_dir)


def _node_job(args) -> NodeDesign:
    params, model_dir, speed, payload, rule, evaluations, travel_limit, knobs, dt = args
    return design_node(params, _model(model_dir), speed, payload, rule, evaluations,
                       travel_limit, knobs, dt)


def reference_rule(params: Parameters, model: GeneratedModel,
                   weights: RobustWeights | None = None) -> WeightRule:
    """The weight rule of ``weights`` (default: the parameter set's LQG/LTR knobs, or the
    robust default) normalised at :data:`REFERENCE`."""
    if weights is None:
        weights = weights_of(params) if params.lqg.ltr_q > 0.0 else DEFAULT_ROBUST_WEIGHTS
    s = systems(model, operating_point(params, *REFERENCE))
    ref = exact_rms(s.exact_vehicle(), s.track).rms
    return WeightRule(weights, tuple((k, ref[k]) for k, _ in weights.Q))


def design_family(params: Parameters, model_dir: str | None = None,
                  speeds_kmh=DEFAULT_SPEEDS_KMH, payloads=DEFAULT_PAYLOADS,
                  evaluations: int = 80, travel_limit: float = 9.5,
                  weights: RobustWeights | None = None, knobs=DEFAULT_KNOBS,
                  mapper=map, dt: float | None = DEFAULT_DT) -> ControllerFamily:
    """The local designs on the grid and the rule, each node at ``dt`` too (None: the
    continuous family only).  ``mapper(fn, jobs)`` runs the node designs (``map``: here,
    one after the other; an executor's ``map``: in parallel)."""
    model = _model(model_dir)
    rule = reference_rule(params, model, weights)
    knobs = tuple(tuple(g) for g in knobs)
    jobs = [(params, model_dir, float(s), float(p), rule, int(evaluations),
             float(travel_limit), knobs, None if dt is None else float(dt))
            for s in speeds_kmh for p in payloads]
    nodes = tuple(mapper(_node_job, jobs))
    prob = _problem(params, model, speeds_kmh[0], payloads[0],
                    int(rule.weights.design_pade_order), rule.weights.actuator_bandwidth_hz)
    return ControllerFamily(tuple(speeds_kmh), tuple(payloads), nodes, prob.plant.states,
                            prob.plant.measurements, prob.plant.control_inputs,
                            rule.weights.actuator_bandwidth_hz,
                            int(rule.weights.design_pade_order),
                            f"{rule.name}, {len(knobs)} knobs tuned over "
                            f"{int(evaluations)} designs per node (travel <= "
                            f"{travel_limit:g} %)", dt=None if dt is None else float(dt),
                            rolloff_hz=0.0 if dt is None else
                            float(rule.weights.discrete_rolloff_hz))
