"""Systematic search of the LQG weights for targets on the exact (Lyapunov) RMS figures.

The targets of the default design (README, "The trade-off"): ``az_center`` RMS reduced
by at least 60 %, ``pitch_acc`` by at least 50 %, the accelerations above the bogies
(``az_front``, ``az_rear``) no worse than passive, each suspension travel at most 10 %
above passive, and each actuator's RMS force within the paper's Table IV.  Every target
becomes a normalised margin (> 0 when met); the search maximises the smallest margin, so
the design it returns meets all targets with the most room: first a coarse grid over the
logarithms of the weights, then Nelder-Mead (scipy) from the best grid point.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize

from flexrail.errors import DesignError
from flexrail.params import LQGSettings, Parameters
from flexrail.runtime.comparison import PAPER_TABLE_IV
from flexrail.runtime.lqg import Plant, closed_loop, design_lqg
from flexrail.runtime.model import GeneratedModel, load_model, systems
from flexrail.runtime.simulate import stationary_rms

TARGETS = {"az_center_reduction": 60.0, "pitch_acc_reduction": 50.0,
           "ends_reduction": 0.0, "travel_increase": 10.0, "u1_rms": PAPER_TABLE_IV["u1"][0],
           "u2_rms": PAPER_TABLE_IV["u2"][0]}

# search variables: log10 of Q[az_center], Q[pitch_acc], Q[travel_*], Q[az_front/rear], R
VARIABLES = ("log10_Q_az_center", "log10_Q_pitch_acc", "log10_Q_travel", "log10_Q_az_ends",
             "log10_R")
GRID = ((-1.0, 0.0, 1.0), (1.0, 2.0, 3.0, 4.0), (2.0, 3.0, 4.0, 5.0, 6.0), (-3.0, -1.0),
        (-10.0, -9.0, -8.0))


@dataclass(frozen=True)
class Evaluation:
    weights: LQGSettings
    margins: dict[str, float]
    improvement: dict[str, float]
    actuator_rms: dict[str, float]

    @property
    def worst(self) -> float:
        return min(self.margins.values())


def settings_from(vector, base: LQGSettings) -> LQGSettings:
    qa, qp, qt, qe, r = (10.0 ** float(v) for v in vector)
    Q = {"az_center": qa, "pitch_acc": qp, "travel_front": qt, "travel_rear": qt,
         "az_front": qe, "az_rear": qe}
    return replace(base, Q=Q, R=(r, r))


@dataclass(frozen=True, eq=False)
class Problem:
    """The plant of one parameter set and its passive RMS, shared by every evaluation."""

    plant: Plant
    passive: dict[str, float]

    @classmethod
    def of(cls, params: Parameters, model: GeneratedModel) -> "Problem":
        sys = systems(model, params)
        plant = sys.plant()
        return cls(plant, stationary_rms(plant.passive_system(), sys.W))


def evaluate(problem: Problem, weights: LQGSettings) -> Evaluation:
    """Exact RMS of passive and active for ``weights``, and the margins to the targets."""
    plant, passive = problem.plant, problem.passive
    Q = np.diag([weights.Q.get(n, 0.0) for n in plant.performance])
    V = np.array([weights.sensor_noise[s] for s in plant.measurements])
    try:
        d = design_lqg(plant, Q, np.diag(weights.R), V)
    except DesignError:
        return Evaluation(weights, {"design": -math.inf}, {}, {})
    active = stationary_rms(closed_loop(plant, d), d.noise_intensity)
    imp = {n: 100.0 * (1 - active[n] / passive[n]) for n in plant.performance}
    margins = {
        "az_center_reduction": (imp["az_center"] - TARGETS["az_center_reduction"]) / 100,
        "pitch_acc_reduction": (imp["pitch_acc"] - TARGETS["pitch_acc_reduction"]) / 100,
        "az_front_reduction": (imp["az_front"] - TARGETS["ends_reduction"]) / 100,
        "az_rear_reduction": (imp["az_rear"] - TARGETS["ends_reduction"]) / 100,
        "travel_front_increase": (TARGETS["travel_increase"] + imp["travel_front"]) / 100,
        "travel_rear_increase": (TARGETS["travel_increase"] + imp["travel_rear"]) / 100,
        "u1_rms": 1 - active["u1"] / TARGETS["u1_rms"],
        "u2_rms": 1 - active["u2"] / TARGETS["u2_rms"],
    }
    return Evaluation(weights, margins, imp, {u: active[u] for u in plant.control_inputs})


def tune(params: Parameters, model: GeneratedModel | None = None,
         maxiter: int = 300) -> Evaluation:
    """Grid, then Nelder-Mead on the smallest margin; returns the best evaluation."""
    problem = Problem.of(params, model or load_model())
    base = params.lqg
    best_x, best = None, None
    for x in itertools.product(*GRID):
        ev = evaluate(problem, settings_from(x, base))
        if best is None or ev.worst > best.worst:
            best_x, best = np.array(x), ev

    def cost(x):
        return -evaluate(problem, settings_from(x, base)).worst

    res = scipy.optimize.minimize(cost, best_x, method="Nelder-Mead",
                                  options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-5,
                                           "initial_simplex": best_x + 0.5 * np.vstack(
                                               [np.zeros(len(best_x)), np.eye(len(best_x))])})
    final = evaluate(problem, settings_from(res.x, base))
    return final if final.worst >= best.worst else best


def format_evaluation(ev: Evaluation) -> str:
    lines = ["margins to the targets (> 0: met):"]
    lines += [f"  {k:<24}{v:+.3f}" for k, v in ev.margins.items()]
    lines += ["improvement over passive (exact RMS):"]
    lines += [f"  {k:<24}{v:+.1f} %" for k, v in ev.improvement.items()]
    lines += [f"  {u:<24}{v:.0f} N RMS" for u, v in ev.actuator_rms.items()]
    lines += ["", "# A parameter file with these weights over the built-in preset: save the",
              "# lines from here on as FILE.toml and pass --params FILE.toml (add the speed",
              "# or track you tuned for under [operation] and [track])."]
    lines += parameter_file(ev.weights).splitlines()
    return "\n".join(lines)


def parameter_file(weights: LQGSettings) -> str:
    """TOML that :func:`flexrail.params.load_parameters` reads back to these weights."""
    lines = ['base = "e6_shinkansen"', "", "[lqg]",
             f"R = [{weights.R[0]:.6g}, {weights.R[1]:.6g}]", "", "[lqg.Q]"]
    lines += [f"{k} = {v:.6g}" for k, v in weights.Q.items()]
    return "\n".join(lines) + "\n"
