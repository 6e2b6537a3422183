"""Search of the LQG weights for the default targets, scored on the exact-delay plant.

The targets (DESIGN.md, "Track excitation"): ``az_center`` RMS reduced by at least 60 %,
``pitch_acc`` by at least 50 %, the accelerations above the bogies (``az_front``,
``az_rear``) no worse than passive, each suspension travel at most 10 % above passive,
each actuator's RMS within the paper's Table IV.  Every target becomes a normalised margin
(> 0 when met).  A candidate is designed on the Padé design model
(:func:`flexrail.runtime.control.design.design_plant`, order ``lqg.design_pade_order``) and scored
with :func:`flexrail.runtime.plant.exact.exact_rms` on the vehicle with the delays exact: the
design model is a means, never the judge.

The search maximises the smallest margin: a coarse grid over the logarithms of the
weights, then Nelder-Mead (scipy) from the best grid point.  ``front`` traces the
trade-off between the two headline reductions with every other limit held.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize

from flexrail.errors import DesignError
from flexrail.params import LQGSettings, Parameters
from flexrail.runtime.control.design import design_plant, exogenous_lqr, lqg_controller, lqg_weights
from flexrail.runtime.plant.exact import exact_rms, improvement
from flexrail.runtime.control.robust import actuator_design_model, kalman_design_model
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.control.lqg import kalman_gain
from flexrail.runtime.control.margins import disk_margins, input_loop
from flexrail.runtime.plant.system import Plant
from flexrail.runtime.model import GeneratedModel, VehicleSystems, load_model, systems

# Khadanga & Lee, Table IV: RMS actuator forces of their LQG, N
PAPER_ACTUATOR_RMS = {"u1": 7892.2, "u2": 19060.0}
TARGETS = {"az_center_reduction": 60.0, "pitch_acc_reduction": 50.0,
           "ends_reduction": 0.0, "travel_increase": 10.0, "u1_rms": PAPER_ACTUATOR_RMS["u1"],
           "u2_rms": PAPER_ACTUATOR_RMS["u2"]}

# DESIGN.md's robustness of the default controller: symmetric disk margin at each actuator
# command (loop at a time) and both at once; scored on the LQG/LTR route, whose design
# model holds the actuators, on a grid that resolves the peaks to ~1 %
DISK_TARGETS = {"disk_loop_at_a_time": 1.0, "disk_both": 0.8}
_DISK_OMEGA = 2.0 * math.pi * np.geomspace(0.05, 300.0, 260)

# search variables: log10 of the weights; the grid ties front and rear (travel, forces),
# Nelder-Mead then moves them apart
VARIABLES = ("log10_Q_az_center", "log10_Q_pitch_acc", "log10_Q_travel_front",
             "log10_Q_travel_rear", "log10_Q_az_ends", "log10_R1", "log10_R2")
GRID = ((-1.0, 0.5, 2.0), (1.0, 2.5, 4.0), (3.0, 4.5, 6.0), (-3.0, -1.0),
        (-10.0, -9.0, -8.0))


@dataclass(frozen=True)
class Evaluation:
    """One candidate's exact-plant figures and its margins to the targets."""

    weights: LQGSettings
    margins: dict[str, float]
    improvement: dict[str, float]
    actuator_rms: dict[str, float]
    rms: dict[str, float]

    @property
    def worst(self) -> float:
        return min(self.margins.values())


def margins_of(passive: dict[str, float], active: dict[str, float]) -> tuple[dict, dict]:
    """(margins, improvement %) of an active RMS against the passive one."""
    imp = improvement(passive, active)
    m = {
        "az_center_reduction": (imp["az_center"] - TARGETS["az_center_reduction"]) / 100,
        "pitch_acc_reduction": (imp["pitch_acc"] - TARGETS["pitch_acc_reduction"]) / 100,
        "az_front_reduction": (imp["az_front"] - TARGETS["ends_reduction"]) / 100,
        "az_rear_reduction": (imp["az_rear"] - TARGETS["ends_reduction"]) / 100,
        "travel_front_increase": (TARGETS["travel_increase"] + imp["travel_front"]) / 100,
        "travel_rear_increase": (TARGETS["travel_increase"] + imp["travel_rear"]) / 100,
        "u1_rms": 1 - active["u1"] / TARGETS["u1_rms"],
        "u2_rms": 1 - active["u2"] / TARGETS["u2_rms"],
    }
    return m, imp


def settings_from(vector, base: LQGSettings) -> LQGSettings:
    """Weights from a point of the search (``VARIABLES``)."""
    qa, qp, qtf, qtr, qe, r1, r2 = (10.0 ** float(v) for v in vector)
    Q = {"az_center": qa, "pitch_acc": qp, "travel_front": qtf, "travel_rear": qtr,
         "az_front": qe, "az_rear": qe}
    return replace(base, Q=Q, R=(r1, r2))


def vector_of(weights: LQGSettings) -> np.ndarray:
    Q = weights.Q
    return np.log10([max(v, 1e-12) for v in (
        Q["az_center"], Q["pitch_acc"], Q["travel_front"], Q["travel_rear"], Q["az_front"],
        weights.R[0], weights.R[1])])


def _grid_point(x) -> np.ndarray:
    qa, qp, qt, qe, r = x
    return np.array([qa, qp, qt, qt, qe, r, r], dtype=float)


@dataclass(frozen=True, eq=False)
class Problem:
    """The exact plant of one parameter set, its passive RMS and the design model."""

    params: Parameters
    sys: VehicleSystems
    design_model: Plant
    passive: dict[str, float]
    kalman: np.ndarray       # the Kalman gain: it depends on the noises only, not on Q, R

    @property
    def n_regulated(self) -> int:
        """States the regulator moves: the vehicle's, and the actuators' on the LQG/LTR
        route (the track states after them are exogenous)."""
        forces = sum(s.startswith("force_") for s in self.design_model.states)
        return len(self.sys.states) + forces

    @classmethod
    def of(cls, params: Parameters, model: GeneratedModel | None = None) -> "Problem":
        sys = systems(model or load_model(), params)
        passive = exact_rms(sys.exact_vehicle(), sys.track).rms
        plant = design_plant(sys, params.lqg.design_pade_order)
        kalman_plant = plant
        if params.lqg.ltr_q > 0.0:       # the LQG/LTR route (flexrail.runtime.control.robust)
            plant = actuator_design_model(plant, len(sys.states), params.actuator_bandwidth_hz)
            kalman_plant = kalman_design_model(plant, params.lqg.ltr_q,
                                               params.lqg.bending_noise)
        _, _, V = lqg_weights(params, plant)
        L, _ = kalman_gain(kalman_plant.A, kalman_plant.Bw, kalman_plant.C1, kalman_plant.W,
                           np.diag(V))
        return cls(params, sys, plant, passive, L)


def evaluate(problem: Problem, weights: LQGSettings) -> Evaluation:
    """Design on the design model with ``weights``, score on the exact plant."""
    plant = problem.design_model
    p = replace(problem.params, lqg=weights)
    Q, R, V = lqg_weights(p, plant)
    try:
        K = exogenous_lqr(plant, Q, R, problem.n_regulated)
        bare = lqg_controller(plant, K, problem.kalman)
        ctrl = with_actuator_lag(bare, problem.params.actuator_bandwidth_hz)
        active = exact_rms(problem.sys.exact_vehicle(), problem.sys.track, ctrl,
                           weights.sensor_noise, estimate_error=False).rms
    except DesignError:
        return Evaluation(weights, {"design": -math.inf}, {}, {}, {})
    m, imp = margins_of(problem.passive, active)
    if weights.ltr_q > 0.0:
        dm = disk_margins(input_loop(problem.sys.exact_vehicle(), bare,
                                     problem.params.actuator_bandwidth_hz), _DISK_OMEGA)
        for key, got in (("disk_loop_at_a_time", dm.smallest_loop_at_a_time),
                         ("disk_both", dm.simultaneous)):
            m[key] = (got - DISK_TARGETS[key]) / DISK_TARGETS[key] if dm.stable else -math.inf
    return Evaluation(weights, m, imp, {u: active[u] for u in ("u1", "u2")}, active)


class Progress:
    """Counts evaluations and prints progress with an estimate of the time left, measured
    from the evaluations done so far (not guessed)."""

    def __init__(self, total: int, say: Callable[[str], None] | None, every: float = 2.0):
        self.total, self.say, self.every = total, say, every
        self.done, self.t0, self.last = 0, time.perf_counter(), -math.inf

    def tick(self, best: float | None = None) -> None:
        self.done += 1
        now = time.perf_counter()
        if self.say is None or now - self.last < self.every:
            return
        self.last = now
        rate = self.done / max(now - self.t0, 1e-9)
        left = max(self.total - self.done, 0) / rate
        best_txt = "" if best is None else f", best smallest margin {best:+.3f}"
        self.say(f"{self.done}/{self.total} designs scored on the exact plant "
                 f"({rate:.1f}/s), about {left:.0f} s left{best_txt}")


def tune(params: Parameters, model: GeneratedModel | None = None, maxiter: int = 300,
         progress: Callable[[str], None] | None = None, start: LQGSettings | None = None,
         grid: bool = True) -> Evaluation:
    """Grid, then Nelder-Mead on the smallest margin; returns the best evaluation.

    ``start`` (default: ``params.lqg``) joins the grid as a candidate, so a tune never
    returns worse than the weights it started from.  One BLAS thread (small matrices).
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return _tune(params, model, maxiter, progress, start, grid)


def _tune(params, model, maxiter, progress, start, grid) -> Evaluation:
    problem = Problem.of(params, model)
    base = start or params.lqg
    points = [vector_of(base)] + ([_grid_point(x) for x in itertools.product(*GRID)]
                                  if grid else [])
    bar = Progress(len(points) + maxiter + 1, progress)
    best_x, best = None, None
    for x in points:
        ev = evaluate(problem, settings_from(x, base))
        if best is None or ev.worst > best.worst:
            best_x, best = np.array(x, dtype=float), ev
        bar.tick(best.worst)

    def cost(x):
        ev = evaluate(problem, settings_from(x, base))
        bar.tick(best.worst)
        return -ev.worst

    res = scipy.optimize.minimize(cost, best_x, method="Nelder-Mead",
                                  options={"maxfev": maxiter, "xatol": 1e-3, "fatol": 1e-5,
                                           "initial_simplex": best_x + 0.3 * np.vstack(
                                               [np.zeros(len(best_x)), np.eye(len(best_x))])})
    final = evaluate(problem, settings_from(res.x, base))
    return final if final.worst >= best.worst else best


def front(params: Parameters, n: int, model: GeneratedModel | None = None,
          progress: Callable[[str], None] | None = None, maxiter: int = 120
          ) -> list[Evaluation]:
    """``n`` points of the trade-off between the az_center and pitch_acc reductions.

    For each point the pitch weight is fixed on a log grid around the default and the
    other weights maximise the az_center reduction with every other limit held (travel,
    bogie-end accelerations, forces as margins that must stay >= 0).
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return _front(params, n, model, progress, maxiter)


def _front(params, n, model, progress, maxiter) -> list[Evaluation]:
    problem = Problem.of(params, model)
    base = params.lqg
    x0 = vector_of(base)
    pitch = np.linspace(x0[1] - 1.5, x0[1] + 1.0, n)
    bar = Progress(n * (maxiter + 1), progress)
    out = []
    for qp in pitch:
        def cost(y, qp=qp):
            x = np.insert(y, 1, qp)
            ev = evaluate(problem, settings_from(x, base))
            bar.tick()
            if not ev.improvement:
                return 10.0
            held = min(v for k, v in ev.margins.items()
                       if k not in ("az_center_reduction", "pitch_acc_reduction"))
            return -ev.improvement["az_center"] / 100 + 10.0 * max(0.0, -held)
        res = scipy.optimize.minimize(cost, np.delete(x0, 1), method="Nelder-Mead",
                                      options={"maxfev": maxiter, "xatol": 1e-2})
        out.append(evaluate(problem, settings_from(np.insert(res.x, 1, qp), base)))
    return out


def format_evaluation(ev: Evaluation, params: Parameters) -> str:
    """The tune's result: margins, improvements and a loadable parameter file."""
    lines = ["margins to the targets on the exact-delay plant (> 0: met):"]
    lines += [f"  {k:<24}{v:+.3f}" for k, v in ev.margins.items()]
    lines += ["improvement over passive (exact delays, continuous controller):"]
    lines += [f"  {k:<24}{v:+.1f} %" for k, v in ev.improvement.items()]
    lines += [f"  {u:<24}{v:.0f} N RMS" for u, v in ev.actuator_rms.items()]
    lines += ["", "# A parameter file with these weights over the built-in preset: save the",
              "# lines from here on as FILE.toml and pass --params FILE.toml (add the speed",
              "# or track you tuned for under [operation] and [track])."]
    lines += parameter_file(ev.weights, params.actuator_bandwidth_hz).splitlines()
    return "\n".join(lines)


def parameter_file(weights: LQGSettings, actuator_bandwidth_hz: float = math.inf) -> str:
    """TOML that :func:`flexrail.params.load_parameters` reads back to these weights (and,
    on the LQG/LTR route, the LTR settings and the actuators they were designed for)."""
    # every knob is printed: the base preset's (the LQG/LTR's) must not leak into the
    # paper's route, nor its actuators into a design for others
    bw = "inf" if math.isinf(actuator_bandwidth_hz) else f"{actuator_bandwidth_hz:g}"
    lines = ['base = "e6_shinkansen"', "", "[actuator]", f"bandwidth_hz = {bw}", ""]
    lines += ["[lqg]",
              f"design_pade_order = {weights.design_pade_order}",
              f"controller_states = {weights.controller_states}",
              f"kalman_noise_scale = {weights.kalman_noise_scale:g}",
              f"R = [{weights.R[0]:.6g}, {weights.R[1]:.6g}]",
              f"ltr_q = {weights.ltr_q:g}",
              f"ltr_q_discrete_factor = {weights.ltr_q_discrete_factor:g}",
              f"bending_noise = {weights.bending_noise:g}",
              f"discrete_rolloff_hz = {weights.discrete_rolloff_hz:g}"]
    lines += ["", "[lqg.Q]"]
    lines += [f"{k} = {v:.6g}" for k, v in weights.Q.items()]
    if weights.discrete_Q:
        lines += ["", "[lqg.discrete_Q]"]
        lines += [f"{k} = {v:.6g}" for k, v in weights.discrete_Q.items()]
    return "\n".join(lines) + "\n"
