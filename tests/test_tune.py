"""flexrail tune: the search finds weights that meet every target, with a margin."""

from __future__ import annotations

import pytest

from flexrail.params import default_parameters
from flexrail.runtime.report.comparison import compare
from flexrail.runtime.model import load_model
from flexrail.runtime.control.tune import Problem, evaluate, tune


def test_default_weights_meet_every_target_and_the_tuner_scores_as_run_does():
    """The tuner scores the unreduced 52-state design; run reports the shipped 28-state
    reduction: within half a point of each other (the reduction's cost).  The independent
    side: the tuner's controller closed around tests/reference.py's vehicle by hand
    (its RMS), the passive RMS of reference.exact_delay_rms, and every percentage and
    margin worked by hand from those RMS values and DESIGN.md's targets."""
    import reference
    from flexrail.runtime.control.design import exogenous_lqr, lqg_controller, lqg_weights
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.report.comparison import Settings
    params = load_parameters(preset_path("paper_lqg"))      # the LQG route, by hand below
    problem = Problem.of(params, load_model())
    ev = evaluate(problem, params.lqg)
    assert ev.worst > 0.0, ev.margins
    Q, R, _ = lqg_weights(params, problem.design_model)
    ctrl = lqg_controller(problem.design_model, exogenous_lqr(problem.design_model, Q, R,
                                                               len(problem.sys.states)),
                          problem.kalman)
    values = problem.sys.values
    active = reference.closed_loop_exact_delay_rms(values, ctrl, params.lqg.sensors,
                                                   params.lqg.sensor_noise)
    passive = reference.exact_delay_rms(values)
    for name, v in active.items():
        assert ev.rms[name] == pytest.approx(v, rel=1e-7), name
    pct = {n: 100.0 * (1.0 - active[n] / passive[n]) for n in passive}
    assert ev.improvement == pytest.approx(pct, rel=1e-7)
    want = {"az_center_reduction": (pct["az_center"] - 60.0) / 100,
            "pitch_acc_reduction": (pct["pitch_acc"] - 50.0) / 100,
            "az_front_reduction": pct["az_front"] / 100, "az_rear_reduction": pct["az_rear"] / 100,
            "travel_front_increase": (10.0 + pct["travel_front"]) / 100,
            "travel_rear_increase": (10.0 + pct["travel_rear"]) / 100,
            "u1_rms": 1 - active["u1"] / 7892.2, "u2_rms": 1 - active["u2"] / 19060.0}
    assert ev.margins == pytest.approx(want, rel=1e-6, abs=1e-9)
    assert min(want.values()) > 0.0
    c = compare(params, settings=Settings(front_points=0))
    for name, v in pct.items():
        run = 100.0 * (1.0 - c.rms["active"][name] / c.rms["passive"][name])
        assert abs(v - run) < 0.5, name


def test_margins_of_made_up_figures_are_the_targets_worked_by_hand():
    """DESIGN.md's targets on made-up RMS figures, each margin worked out by hand: a
    margin is the distance to its target as a fraction (positive: met).  Travel 12 % over
    passive against the +10 % limit is -0.02, 8 % over is +0.02; u1 at 90 % of Table IV's
    7892.2 N is +0.10, u2 at 125 % of its 19060 N is -0.25."""
    from flexrail.runtime.control.tune import margins_of
    passive = {"az_center": 0.8, "pitch_acc": 0.25, "travel_front": 0.01, "travel_rear": 0.02,
               "az_front": 1.5, "az_rear": 2.0, "u1": 0.0, "u2": 0.0}
    active = {"az_center": 0.28, "pitch_acc": 0.1125, "travel_front": 0.0112,
              "travel_rear": 0.0216, "az_front": 1.5, "az_rear": 1.8,
              "u1": 0.9 * 7892.2, "u2": 1.25 * 19060.0}
    margins, imp = margins_of(passive, active)
    want_imp = {"az_center": 65.0, "pitch_acc": 55.0, "travel_front": -12.0,
                "travel_rear": -8.0, "az_front": 0.0, "az_rear": 10.0}
    want = {"az_center_reduction": 0.05, "pitch_acc_reduction": 0.05,
            "az_front_reduction": 0.0, "az_rear_reduction": 0.10,
            "travel_front_increase": -0.02, "travel_rear_increase": 0.02,
            "u1_rms": 0.10, "u2_rms": -0.25}
    assert imp == pytest.approx(want_imp, abs=1e-12)
    assert margins == pytest.approx(want, abs=1e-12)
    # exactly at every limit, every margin is zero
    at = {"az_center": 0.32, "pitch_acc": 0.125, "travel_front": 0.011, "travel_rear": 0.022,
          "az_front": 1.5, "az_rear": 2.0, "u1": 7892.2, "u2": 19060.0}
    assert margins_of(passive, at)[0] == pytest.approx(dict.fromkeys(want, 0.0), abs=1e-12)


def test_search_from_worse_weights_finds_every_margin_positive():
    from dataclasses import replace
    params = default_parameters()
    worse = replace(params.lqg, R=(6e-9, 6e-9))
    p = replace(params, lqg=worse)
    assert evaluate(Problem.of(p, load_model()), worse).worst < 0
    ev = tune(p, maxiter=120, grid=False)
    assert ev.worst > 0.0, ev.margins
    assert set(ev.margins) >= {"az_center_reduction", "pitch_acc_reduction", "u1_rms",
                               "travel_front_increase", "az_rear_reduction"}


def test_the_printed_table_is_a_loadable_parameter_file(tmp_path):
    """What `flexrail tune` prints after its comment line loads back to the same weights."""
    from dataclasses import replace

    from flexrail.params import load_parameters
    from flexrail.runtime.control.tune import Evaluation, format_evaluation
    base = default_parameters().lqg
    weights = replace(base, Q=dict(base.Q, az_center=12.345678, travel_rear=3.2e5),
                      R=(4.5e-9, 7.25e-10))
    text = format_evaluation(Evaluation(weights, {"u1_rms": 0.1}, {"az_center": 60.0},
                                        {"u1": 1000.0}, {}), default_parameters())
    lines = text.splitlines()
    start = max(i for i, line in enumerate(lines) if line.startswith("#")) + 1
    (tmp_path / "w.toml").write_text("\n".join(lines[start:]) + "\n")
    got = load_parameters(tmp_path / "w.toml").lqg
    assert got.R == (4.5e-9, 7.25e-10)
    assert got.Q["az_center"] == 12.3457 and got.Q["travel_rear"] == 3.2e5
    assert got.Q["pitch_acc"] == base.Q["pitch_acc"]


def test_a_tune_on_the_ltr_route_prints_a_file_that_loads_back_to_that_route(tmp_path):
    """The LQG/LTR settings and the actuators they were designed for travel with the
    weights; a file without them would design the paper's LQG for ideal actuators."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.control.tune import Evaluation, format_evaluation
    p = load_parameters(preset_path("ltr_20hz"))
    text = format_evaluation(Evaluation(p.lqg, {"u1_rms": 0.1}, {"az_center": 60.0},
                                        {"u1": 1000.0}, {}), p)
    lines = text.splitlines()
    start = max(i for i, line in enumerate(lines) if line.startswith("#")) + 1
    (tmp_path / "w.toml").write_text("\n".join(lines[start:]) + "\n")
    got = load_parameters(tmp_path / "w.toml")
    assert got.actuator_bandwidth_hz == 20.0
    assert (got.lqg.ltr_q, got.lqg.ltr_q_discrete_factor, got.lqg.bending_noise) == (
        p.lqg.ltr_q, p.lqg.ltr_q_discrete_factor, p.lqg.bending_noise)
    assert got.lqg.R == p.lqg.R and got.lqg.Q == p.lqg.Q


def test_on_the_ltr_route_the_tune_scores_the_disk_margins_too():
    """DESIGN.md's robustness targets (disk margin >= 1.0 at each command, >= 0.8 both at
    once) join the margins the tune maximises, on its coarser grid within 1 % of the
    robustness report's (700 frequencies); the paper's LQG route has none."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.control.margins import disk_margins, input_loop
    from flexrail.runtime.control.tune import Problem, evaluate
    p = load_parameters(preset_path("ltr_20hz"))
    problem = Problem.of(p)
    m = evaluate(problem, p.lqg).margins
    dm = disk_margins(input_loop(problem.sys.exact_vehicle(),
                                 design_controller(p, problem.sys, None).continuous, 20.0))
    assert 1.0 + m["disk_loop_at_a_time"] == pytest.approx(dm.smallest_loop_at_a_time, rel=1e-2)
    assert 0.8 * (1.0 + m["disk_both"]) == pytest.approx(dm.simultaneous, rel=1e-2)
    lqg = load_parameters(preset_path("paper_lqg"))
    assert "disk_both" not in evaluate(Problem.of(lqg), lqg.lqg).margins


def test_the_ltr_route_scores_the_disk_margins_that_python_control_finds():
    """`tune` and `tune --front` score an LQG/LTR candidate's disk margins (constraints
    >= 1.0 loop at a time, >= 0.8 both at once): the smaller loop-at-a-time margin it
    scores is python-control's disk margin of the same loop, closed by python-control."""
    import math

    import control
    import numpy as np

    from flexrail.params import load_parameters
    from flexrail.runtime.control.design import exogenous_lqr, lqg_controller, lqg_weights
    from flexrail.runtime.control.tune import DISK_TARGETS
    params = load_parameters()                       # the LQG/LTR default
    problem = Problem.of(params, load_model())
    ev = evaluate(problem, params.lqg)
    scored = DISK_TARGETS["disk_loop_at_a_time"] * (1 + ev.margins["disk_loop_at_a_time"])
    Q, R, _ = lqg_weights(params, problem.design_model)
    c = lqg_controller(problem.design_model, exogenous_lqr(problem.design_model, Q, R,
                                                           problem.n_regulated),
                       problem.kalman)
    v = problem.sys.vehicle
    wa = 2 * math.pi * params.actuator_bandwidth_hz
    plant = control.ss(v["A"], v["B3"], v["C1"], v["D1"]) * control.ss(
        -wa * np.eye(2), wa * np.eye(2), np.eye(2), np.zeros((2, 2)))
    L = -control.ss(c.A, c.B, c.C, c.D) * plant
    omega = 2 * np.pi * np.geomspace(0.05, 500, 3000)
    alphas = []
    for i in range(2):                                # loop i broken, the other closed
        P = np.diag([1.0 if j != i else 0.0 for j in range(2)])
        inner = control.feedback(L, control.ss(np.zeros((0, 0)), np.zeros((0, 2)),
                                               np.zeros((2, 0)), P), sign=-1)
        alphas.append(float(np.min(control.disk_margins(inner[i, i], omega, skew=0.0)[0])))
    assert scored == pytest.approx(min(alphas), rel=3e-3)
