"""Passive versus active suspension on the exact-delay plant: Tables III-IV, Figs 2-7.

:func:`compare` designs the shipped controller for a parameter set
(:func:`flexrail.runtime.control.design.design_default`: LQG on the Padé-12 design model,
continuous and 1 ms discrete) and evaluates it where the vehicle lives: on the plant with
the wheel delays exact (:mod:`flexrail.runtime.plant.exact`, DESIGN.md "Track excitation").
For the passive vehicle, the continuous LQG, the 1 ms discrete LQG (sampled-data, when
:mod:`flexrail.runtime.plant.sampled` is there) and the skyhook baseline (when
:mod:`flexrail.runtime.control.skyhook` is there) it gives the stationary RMS of every output and
force with the method's error; the exact PSDs, comfort indices and frequency responses;
a seeded simulation with exactly shifted wheel inputs (time series, maxima).  Below that,
labelled, the same controller on the paper's Padé-2 design model, for comparison with the
paper; optionally the trade-off front (Fig. 7) and the figures at other speeds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from flexrail.errors import FlexrailError
from flexrail.params import PERFORMANCE_OUTPUTS, Parameters
from flexrail.runtime.report import comfort
from flexrail.runtime.plant.exact import (ContinuousLoop, LinearController, close_loop, exact_psd,
                                          exact_rms, improvement, loop_wheel_responses)
from flexrail.runtime.plant.actuator import judged_rms, with_actuator_lag
from flexrail.runtime.model import GeneratedModel, VehicleSystems, load_model, systems
from flexrail.runtime.plant.simulate import (SimulationResult, maxabs, simulate_wheels,
                                             simulation_rms, stationary_rms, welch_psd)

# Khadanga & Lee, Tables III and IV (their units; the paper states none for Table III).
PAPER_TABLE_III = {"az_center": (2.4569, 2.0696), "pitch_acc": (0.2810, 0.2006),
                   "travel_front": (0.0278, 0.0165), "travel_rear": (0.0264, 0.0258)}
PAPER_TABLE_IV = {"u1": (7892.2, 15.7e3), "u2": (19060.0, 37.5e3)}
COMFORT_SIGNALS = ("az_center", "az_front", "az_rear")
CASES = ("passive", "active", "discrete", "skyhook")


@dataclass(frozen=True)
class Settings:
    """Analysis settings (recorded in the results file)."""

    duration: float = 60.0       # s, seeded simulation
    dt: float = 1e-3             # s, fixed ZOH step
    seed: int = 2026
    f_min: float = 0.05          # Hz, spectra and responses
    f_max: float = 50.0
    n_freq: int = 1200
    front_points: int = 0        # Fig. 7: points of the trade-off front (0: none)
    speeds: tuple[float, ...] = ()   # km/h: the fixed controller at other speeds
    # the scheduled family beside it (issue 18): Nelder-Mead designs per node, as
    # ``export-controller --schedule`` (0: the rule's weights alone)
    schedule_evaluations: int = 80


@dataclass(frozen=True, eq=False)
class Comparison:
    """Everything ``flexrail run`` reports."""

    params: Parameters
    model: GeneratedModel
    systems: VehicleSystems
    design: Any                  # flexrail.runtime.control.design.ControllerDesign
    settings: Settings
    rms: dict[str, dict[str, float]]          # case -> output -> exact RMS
    error: dict[str, float]                   # case -> largest relative method error
    pade2: dict[str, dict[str, float]]        # the same on the Padé design model (19)
    sim_rms: dict[str, dict[str, float]]
    maxima: dict[str, dict[str, float]]
    comfort: dict[str, dict[str, dict[str, float]]]
    f_hz: np.ndarray
    psd: dict[str, dict[str, np.ndarray]]
    welch: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]
    response: dict[str, dict[str, np.ndarray]]
    simulation: dict[str, SimulationResult]
    bending_hz: float
    skyhook: Any = None
    front: list = field(default_factory=list)
    speeds: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    accuracy: dict[str, float] = field(default_factory=dict)   # design_accuracy
    robustness: list = field(default_factory=list)   # report.robustness.RobustnessRow
    margin_front: list = field(default_factory=list)  # report.robustness.MarginPoint (Fig. 8)

    @property
    def cases(self) -> tuple[str, ...]:
        return tuple(k for k in CASES if k in self.rms)

    def improvement(self, case: str = "active") -> dict[str, float]:
        return improvement(self.rms["passive"], self.rms[case])

    @property
    def improvement_percent(self) -> dict[str, float]:
        return {k: v for k, v in self.improvement("active").items() if k in PERFORMANCE_OUTPUTS}


def bending_frequency(sys: VehicleSystems) -> float:
    """Frequency (Hz) of the passive vehicle's mode with the largest q1 participation."""
    A = sys.vehicle["A"]
    ev, vec = np.linalg.eig(A)
    i = list(sys.states).index("q1")
    j = int(np.argmax(np.abs(vec[i]) / np.linalg.norm(vec, axis=0) * (ev.imag > 0)))
    return float(abs(ev[j]) / (2 * math.pi))


def pade_loop_rms(plant, controller: LinearController | None, V) -> dict[str, float]:
    """Stationary RMS of [z; u] of ``controller`` on a Padé complete system (a Lyapunov
    equation: the figure the paper's design model gives)."""
    if controller is None:
        res = stationary_rms(plant.passive_system(), plant.W)
        return {k: res[k] for k in plant.performance + plant.control_inputs}
    from flexrail.runtime.plant.loops import feedback
    f = feedback(plant.A, plant.Bw, plant.Bu, plant.C1, plant.D1, plant.C2, plant.D,
                 controller)
    q, r = plant.Bw.shape[1], plant.C1.shape[0]
    W = np.block([[np.asarray(plant.W), np.zeros((q, r))],
                  [np.zeros((r, q)), np.diag([V[s] for s in plant.measurements])]])
    res = stationary_rms((f.A, np.hstack([f.B_ext, f.B_noise]), f.C,
                          np.zeros((f.C.shape[0], q + r))), W)
    names = plant.performance + plant.control_inputs
    return {k: res[f"y[{i}]"] for i, k in enumerate(names)}


def _comfort(f: np.ndarray, psd: np.ndarray) -> dict[str, float]:
    idx = comfort.comfort_from_psd(f, psd)
    return {"iso2631_wk_rms": float(idx.a_w), "sperling_wz": float(idx.wz)}


def _skyhook(params, model):
    """The modal skyhook baseline with its shipped gains (tuned on the exact plant at the
    preset's operating point, :func:`flexrail.runtime.control.skyhook.tune_skyhook`)."""
    from flexrail.runtime.control.skyhook import evaluate_skyhook
    return evaluate_skyhook(params, model=model)


def _robustness_document(c) -> dict | None:
    from flexrail.runtime.report.robustness import robustness_document
    from flexrail.runtime.report.robustness import judged_bandwidth
    return robustness_document(c.robustness, judged_bandwidth(c.params)) \
        if c.robustness else None


def _robustness(params, sys, design, sky, V) -> list:
    """The shipped controller and the other design route behind real actuators (the
    parameter set's, or 20 Hz where it has ideal ones): the LQG/LTR of the built-in
    preset beside the paper's LQG of ``presets/paper_lqg.toml``, or the other way round
    (:mod:`.robustness`)."""
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.report.robustness import (judged_bandwidth, other_route,
                                                    robustness_rows)
    ltr = params.lqg.ltr_q > 0
    name = "LQG/LTR (shipped)" if ltr else "LQG (shipped)"
    controllers = {name: design.continuous}
    if design.discrete is not None:
        controllers[f"{name.split()[0]} 1 ms"] = design.discrete
    try:
        alt = design_controller(other_route(params, ltr=not ltr), sys,
                                design.discrete.dt if design.discrete is not None else None)
        label, short = (("paper's LQG", "LQG") if ltr
                        else ("LQG/LTR, 20 Hz", "LQG/LTR"))
        controllers[label] = alt.continuous
        if alt.discrete is not None:
            controllers[f"{short} 1 ms"] = alt.discrete
    except FlexrailError:          # another structure (more modes, other sensors)
        pass
    others = {}
    if sky is not None:           # the skyhook reads other sensors, az_center among them
        from flexrail.runtime.control.skyhook import skyhook_noise, skyhook_vehicle
        sensors = sky.controller.sensors
        others["skyhook"] = (sky.controller, skyhook_vehicle(sys, sensors),
                             skyhook_noise(params, sensors))
    return robustness_rows(sys, judged_bandwidth(params), controllers, V, others)


def compare(params: Parameters, model: GeneratedModel | None = None,
            settings: Settings = Settings(),
            progress: Callable[[str], None] | None = None) -> Comparison:
    """Design the shipped controller and evaluate it on the exact plant (module docstring).

    Runs with one BLAS thread: its matrices are small (up to ~200), where threads cost
    more than they give (the sampled evaluation: 70 ms against ~1-3 s with two threads
    on a busy 2-core machine).
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):
        return _compare(params, model, settings, progress)


def _compare(params, model, settings, progress) -> Comparison:
    from flexrail.runtime.control.design import design_default, design_plant
    timings: dict[str, float] = {}
    say = progress or (lambda msg: None)
    notes: list[str] = []

    def step(name: str, t0: float) -> None:
        timings[name] = time.perf_counter() - t0

    t0 = time.perf_counter()
    model = model or load_model()
    sys = systems(model, params)
    design = design_default(params, sys, settings.dt)
    from flexrail.runtime.control.design import design_accuracy
    accuracy = design_accuracy(params, design)
    step("design", t0)
    veh, trk = sys.exact_vehicle(), sys.track
    bw = params.actuator_bandwidth_hz      # the judge's actuators (DESIGN.md)
    V = design.sensor_noise
    controllers: dict[str, LinearController | None] = {"passive": None,
                                                       "active": design.continuous}
    if design.discrete is not None:
        controllers["discrete"] = design.discrete
    t0 = time.perf_counter()
    say("exact-delay RMS: passive, LQG continuous, LQG 1 ms, skyhook")
    rms, err = {}, {}
    for case, ctrl in controllers.items():
        try:
            res = judged_rms(veh, trk, ctrl, None if ctrl is None else V, bw)
        except ImportError:
            notes.append(f"{case}: the sampled-data evaluator is not installed")
            continue
        rms[case], err[case] = res.rms, res.max_error
    from flexrail.errors import FlexrailError
    try:
        sky = _skyhook(params, model)
        rms["skyhook"], err["skyhook"] = sky.rms, sky.max_error
    except FlexrailError as exc:      # e.g. more bending modes than its three-mode map
        sky = None
        notes.append(f"skyhook: not evaluated here ({exc})")
    step("exact_rms", t0)

    t0 = time.perf_counter()
    say("robustness behind real actuators: disk margins, "
        "actuator bandwidth range, the LQG/LTR design")
    robustness = _robustness(params, sys, design, sky, V)
    step("robustness", t0)

    t0 = time.perf_counter()
    pade_plant = design_plant(sys, params.pade_order)
    pade2 = {"passive": pade_loop_rms(pade_plant, None, V),
             "active": pade_loop_rms(pade_plant, with_actuator_lag(design.continuous, bw), V)}
    step("pade", t0)

    loops: dict[str, ContinuousLoop] = {
        "passive": close_loop(veh, None),
        "active": close_loop(veh, with_actuator_lag(design.continuous, bw))}
    noise_of = {"passive": None, "active": V}
    t0 = time.perf_counter()
    say(f"simulating {settings.duration:g} s at {1 / settings.dt:g} Hz with exactly "
        f"shifted wheels, passive and active")
    sims = {k: simulate_wheels(loops[k], trk, noise_of[k], settings.duration, settings.dt,
                               settings.seed) for k in loops}
    step("simulation", t0)

    f = np.geomspace(settings.f_min, settings.f_max, settings.n_freq)
    w = 2 * math.pi * f
    t0 = time.perf_counter()
    psd, welch, response, comfort_idx = {}, {}, {}, {}
    for k, loop in loops.items():
        dens = exact_psd(loop, trk, w, noise_of[k]) * 2 * math.pi      # per Hz
        psd[k] = {n: dens[loop.outputs.index(n)] for n in COMFORT_SIGNALS}
        welch[k] = {}
        for n in COMFORT_SIGNALS:
            spec = welch_psd(sims[k], n, nperseg=int(round(10.0 / settings.dt)))
            welch[k][n] = (spec.f_hz, spec.psd)
        Tk = loop_wheel_responses(loop, w)
        G = np.einsum("okw,kw->ow", Tk, np.exp(-1j * np.outer(trk.delays, w)))
        response[k] = {n: G[loop.outputs.index(n)] for n in ("az_center", "pitch_acc")}
        comfort_idx[k] = {n: _comfort(f, psd[k][n]) for n in COMFORT_SIGNALS}
    step("spectra", t0)

    front = []
    if settings.front_points:
        from flexrail.runtime.control.tune import front as trade_off
        t0 = time.perf_counter()
        say(f"trade-off front (Fig. 7): {settings.front_points} points")
        front = trade_off(params, settings.front_points, model, progress=say, maxiter=40)
        step("front", t0)
    margin_front = []
    if settings.front_points:
        from flexrail.runtime.report.robustness import judged_bandwidth, margin_trade_off
        t0 = time.perf_counter()
        say("performance against guaranteed disk margin (Fig. 8): the LQG/LTR family")
        margin_front = margin_trade_off(params, sys, judged_bandwidth(params))
        step("margin_front", t0)
    speeds = []
    if settings.speeds:
        t0 = time.perf_counter()
        speeds = speed_table(params, model, design, settings.speeds, say,
                             settings.schedule_evaluations)
        step("speeds", t0)
    return Comparison(params, model, sys, design, settings, rms, err, pade2,
                      {k: simulation_rms(sims[k]) for k in sims},
                      {k: maxabs(sims[k]) for k in sims}, comfort_idx, f, psd, welch,
                      response, sims, bending_frequency(sys), sky, front, speeds, notes,
                      timings, accuracy, robustness, margin_front)


@dataclass(frozen=True)
class SpeedRow:
    speed_kmh: float
    fixed: dict[str, float]        # % reduction of the default controller (designed at the
    retuned: dict[str, float]      # preset's speed) and of a design retuned at this speed
    fixed_meets: bool
    retuned_meets: bool
    scheduled: dict[str, float] | None = None   # the scheduled family frozen at this speed
    scheduled_meets: bool | None = None


def scheduled_family_for(params: Parameters, speeds, evaluations: int, say,
                         model_dir: str | None = None):
    """The scheduled family (payload of ``params``' car) on the nodes of the default grid
    that the blend at ``speeds`` uses: the two around each speed (one at a node).  The
    nodes are designed independently of one another, so at these speeds this family's
    controller is the full grid's; None for an LQG (not LQG/LTR) parameter set or a speed
    outside the grid's range."""
    from flexrail.runtime.control.schedule import (DEFAULT_SPEEDS_KMH, SPEED_RANGE_KMH,
                                                   bracket, design_family)
    if params.lqg.ltr_q <= 0.0 or any(not SPEED_RANGE_KMH[0] <= float(v) <= SPEED_RANGE_KMH[1]
                                      for v in speeds):
        return None
    grid = DEFAULT_SPEEDS_KMH
    nodes = tuple(sorted({grid[i] for v in speeds for i, w in bracket(grid, v) if w > 0.0}))
    say(f"the scheduled family on its nodes at {', '.join(f'{n:g}' for n in nodes)} km/h "
        f"({evaluations} designs per node)")
    return design_family(params, model_dir, nodes, (0.0,), evaluations=evaluations, dt=None)


def speed_table(params: Parameters, model: GeneratedModel, design, speeds,
                say: Callable[[str], None], schedule_evaluations: int = 80
                ) -> list[SpeedRow]:
    """The default (fixed) controller on the exact plant at other speeds, beside a design
    whose weights are retuned there (Nelder-Mead from the default weights, on the exact
    plant at that speed) and the scheduled family frozen there
    (:func:`scheduled_family_for`), each behind the parameter set's actuators."""
    from flexrail.runtime.control.tune import margins_of, tune
    from pathlib import Path
    family = scheduled_family_for(params, speeds, schedule_evaluations, say,
                                  model.source if Path(model.source).is_dir() else None)
    rows = []
    for v in speeds:
        p = replace(params, V=float(v) / 3.6)
        sys = systems(model, p)
        veh, trk = sys.exact_vehicle(), sys.track
        passive = exact_rms(veh, trk).rms
        fixed = judged_rms(veh, trk, design.continuous, design.sensor_noise,
                           params.actuator_bandwidth_hz).rms
        say(f"retuning at {v:g} km/h")
        ev = tune(p, model, maxiter=150, grid=False)
        m_fixed, imp_fixed = margins_of(passive, fixed)
        sched = sched_meets = None
        if family is not None:
            ctrl = family.controller(float(v), 0.0)
            try:
                active = judged_rms(veh, trk, ctrl, design.sensor_noise,
                                    params.actuator_bandwidth_hz).rms
                m_s, sched = margins_of(passive, active)
                sched_meets = min(m_s.values()) > 0
            except FlexrailError:            # unstable there: no stationary RMS
                sched, sched_meets = {}, False
        rows.append(SpeedRow(float(v), imp_fixed, ev.improvement, min(m_fixed.values()) > 0,
                             ev.worst > 0, sched, sched_meets))
    return rows


def results_document(c: Comparison, figures: list[str]) -> dict[str, Any]:
    """DESIGN.md's ``flexrail-results/1`` document (every figure on the exact plant)."""
    names = list(PERFORMANCE_OUTPUTS)
    acts = list(c.systems.actuators)
    return {
        "format": "flexrail-results/1",
        "plant": "exact wheel delays",
        "rms": {k: {n: c.rms[k][n] for n in names} for k in c.cases},
        "method_error": c.error,
        "improvement_percent": c.improvement_percent,
        "improvement_percent_by_controller": {
            k: {n: v for n, v in c.improvement(k).items() if n in names}
            for k in c.cases if k != "passive"},
        "actuators": {u: {"rms": c.rms["active"][u], "max": c.maxima["active"][u]}
                      for u in acts},
        "actuators_by_controller": {k: {u: c.rms[k][u] for u in acts}
                                    for k in c.cases if k != "passive"},
        "simulation_rms": {k: {n: c.sim_rms[k][n] for n in names + acts}
                           for k in ("passive", "active")},
        "comfort": c.comfort,
        "pade_design_model": {"pade_order": c.params.pade_order,
                              "rms": c.pade2,
                              "improvement_percent": improvement(c.pade2["passive"],
                                                                 c.pade2["active"])},
        "controller": {"description": c.design.description,
                       "continuous_states": c.design.continuous.n_states,
                       "continuous_stable": c.design.continuous.is_stable,
                       "discrete_states": None if c.design.discrete is None
                       else c.design.discrete.n_states,
                       "discrete_stable": None if c.design.discrete is None
                       else c.design.discrete.is_stable,
                       "accuracy": dict(c.accuracy)},
        "robustness": _robustness_document(c),
        "front": [{"az_center": e.improvement.get("az_center"),
                   "pitch_acc": e.improvement.get("pitch_acc")} for e in c.front],
        "speeds": [{"speed_kmh": r.speed_kmh, "fixed": r.fixed, "retuned": r.retuned,
                    "fixed_meets_targets": r.fixed_meets,
                    "retuned_meets_targets": r.retuned_meets,
                    "scheduled": r.scheduled,
                    "scheduled_meets_targets": r.scheduled_meets} for r in c.speeds],
        "figures": figures,
        "settings": {
            "model": c.model.source, "content_hash": c.model.content_hash,
            "preset": c.params.name, "speed_kmh": c.params.speed_kmh,
            "spectrum": c.params.spectrum.name, "n_modes": c.params.modes,
            "pade_order": c.params.pade_order,
            "design_pade_order": c.params.lqg.design_pade_order,
            "sensors": list(c.params.lqg.sensors),
            "Q": {n: c.params.lqg.Q.get(n, 0.0) for n in names}, "R": list(c.params.lqg.R),
            "sensor_noise": dict(c.params.lqg.sensor_noise),
            "noise_intensity": c.systems.W,
            "simulation": {"duration_s": c.settings.duration, "dt_s": c.settings.dt,
                           "seed": c.settings.seed, "wheels": "exactly shifted"},
            "first_bending_hz": c.bending_hz,
        },
    }
