"""run's robustness table: the controllers behind the parameter set's actuators, checked
against python-control's own interconnection and disk margins (independent of
flexrail's loop assembly and margin code)."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from flexrail.cli import main
from flexrail.params import load_parameters
from flexrail.runtime.control.design import design_default
from flexrail.runtime.control.robust import design_robust
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.report.robustness import robustness_rows


@pytest.fixture(scope="module")
def case():
    # the paper's LQG (design) beside the shipped LQG/LTR (robust), on the same vehicle
    from flexrail.params import preset_path
    p = load_parameters()
    s = systems(load_model(), p)
    paper = load_parameters(preset_path("paper_lqg"))
    return p, s, design_default(paper, s), design_robust(p, s)


def _loop_poles_by_python_control(s, ctrl, bandwidth_hz: float) -> np.ndarray:
    """The closed loop vehicle + actuators + controller, assembled by python-control."""
    v = s.vehicle
    plant = control.ss(v["A"], v["B3"], v["C1"], v["D1"])          # forces -> sensors
    wa = 2 * math.pi * bandwidth_hz
    act = control.ss(-wa * np.eye(2), wa * np.eye(2), np.eye(2), np.zeros((2, 2)))
    k = control.ss(ctrl.A, ctrl.B, ctrl.C, ctrl.D)                # sensors -> commands
    open_loop = plant * act * k                                   # sensors -> sensors
    eye = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.eye(4))
    loop = control.feedback(open_loop, eye, sign=1)               # u = +K y
    return np.linalg.eigvals(loop.A)


def test_the_actuator_bandwidth_is_a_parameter_and_inf_is_the_papers_ideal_one():
    # the built-in preset has 20 Hz actuators (DESIGN.md); paper_lqg the paper's ideal ones
    from flexrail.params import preset_path
    assert load_parameters().actuator_bandwidth_hz == 20.0
    assert load_parameters(preset_path("paper_lqg")).actuator_bandwidth_hz == math.inf
    assert load_parameters(None, ["actuator_bandwidth_hz=inf"]).actuator_bandwidth_hz == math.inf
    assert load_parameters(None, ["actuator_bandwidth_hz=12.5"]).actuator_bandwidth_hz == 12.5


def test_rows_say_what_python_control_says_of_each_loop(case):
    p, s, design, robust = case
    rows = robustness_rows(s, 20.0, {"lqg": design.continuous, "ltr": robust.continuous},
                           design.sensor_noise)
    by = {r.label: r for r in rows}
    # the shipped LQG is unstable behind 20 Hz actuators; the LQG/LTR design is stable
    assert np.max(_loop_poles_by_python_control(s, design.continuous, 20.0).real) > 0
    assert np.max(_loop_poles_by_python_control(s, robust.continuous, 20.0).real) < 0
    assert by["lqg"].improvement is None and not by["lqg"].margins.stable
    assert by["ltr"].meets_targets is True and by["ltr"].margins.stable
    # the loop-at-a-time margin at u1 (u2 closed) from python-control's disk_margins
    v = s.vehicle
    wa = 2 * math.pi * 20.0
    plant = control.ss(v["A"], v["B3"], v["C1"], v["D1"]) * control.ss(
        -wa * np.eye(2), wa * np.eye(2), np.eye(2), np.zeros((2, 2)))
    k = control.ss(robust.continuous.A, robust.continuous.B, robust.continuous.C,
                   robust.continuous.D)
    L = -k * plant                                    # broken at the commands, u = +K y
    inner = control.feedback(L, control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                                           np.diag([0.0, 1.0])), sign=-1)
    omega = 2 * np.pi * np.geomspace(0.05, 500, 3000)
    alpha, _, _ = control.disk_margins(inner[0, 0], omega, skew=0.0)
    assert by["ltr"].margins.loop_at_a_time[0] == pytest.approx(float(np.min(alpha)), rel=2e-3)


def test_the_skyhook_row_is_its_loop_behind_the_actuators_as_python_control_sees_it(case):
    """The skyhook reads its own sensors (az_center among them): its row is judged on that
    vehicle, and its u1 margin (u2 closed) is python-control's disk margin of that loop."""
    from flexrail.runtime.control.skyhook import (skyhook_controller, skyhook_noise,
                                                  skyhook_vehicle)
    p, s, design, robust = case
    sky = skyhook_controller(s)
    sv = skyhook_vehicle(s, sky.sensors)
    [row] = robustness_rows(s, 20.0, {}, design.sensor_noise,
                            {"skyhook": (sky, sv, skyhook_noise(p, sky.sensors))})
    assert row.label == "skyhook" and row.margins.stable and row.controller_stable
    assert row.improvement["az_center"] > 30.0 and row.bandwidth.covers(10.0, math.inf)
    wa = 2 * math.pi * 20.0
    plant = control.ss(sv.A, sv.B3, sv.C1, sv.D1) * control.ss(
        -wa * np.eye(2), wa * np.eye(2), np.eye(2), np.zeros((2, 2)))
    L = -control.ss(sky.A, sky.B, sky.C, sky.D) * plant
    inner = control.feedback(L, control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                                           np.diag([0.0, 1.0])), sign=-1)
    omega = 2 * np.pi * np.geomspace(0.01, 500, 4000)
    alpha, _, _ = control.disk_margins(inner[0, 0], omega, skew=0.0)
    assert row.margins.loop_at_a_time[0] == pytest.approx(float(np.min(alpha)), rel=2e-3)


def test_run_prints_the_table_and_writes_it_to_its_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "--no-figures", "--front", "0", "--out", str(tmp_path / "res"),
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Robustness on the EXACT-DELAY plant with first-order actuators of 20 Hz" in text
    doc = json.loads(out.read_text())["robustness"]
    assert doc["actuator_bandwidth_hz"] == 20.0
    ltr = doc["controllers"]["LQG/LTR (shipped)"]
    assert ltr["meets_targets"] is True and ltr["disk_margins"]["disk_margin.u1"] >= 1.0
    assert ltr["disk_margins"]["disk_margin.simultaneous"] >= 0.8
    assert doc["controllers"]["LQG/LTR 1 ms"]["meets_targets"] is True
    assert doc["controllers"]["paper's LQG"]["improvement_percent"] is None
    assert doc["controllers"]["skyhook"]["disk_margins"]["disk_margin.u1"] > 0


def test_the_closed_form_agrees_with_quadrature_on_the_ltr_loop_behind_its_actuators(case):
    """The LQG/LTR loop (a 20 Hz lag, estimator poles near 8 kHz) spans many decades: posed
    in balanced coordinates the closed form agrees with the frequency-domain quadrature to
    1e-9 (unbalanced it was 3e-3 off, and said so)."""
    from flexrail.runtime.plant.actuator import with_actuator_lag
    from flexrail.runtime.plant.exact import exact_rms
    p, s, design, robust = case
    ctrl = with_actuator_lag(robust.continuous, 20.0)
    a = exact_rms(s.exact_vehicle(), s.track, ctrl, design.sensor_noise)
    b = exact_rms(s.exact_vehicle(), s.track, ctrl, design.sensor_noise, method="quadrature",
                  rtol=1e-10)
    for k in a.rms:
        assert a.rms[k] == pytest.approx(b.rms[k], rel=1e-9), k
        assert a.error[k] < 1e-9


def test_the_ltr_preset_is_judged_behind_its_actuators_and_meets_the_targets(tmp_path):
    from flexrail.params import preset_path
    from flexrail.runtime.report.comparison import Settings, compare
    p = load_parameters(preset_path("ltr_20hz"))
    assert p.actuator_bandwidth_hz == 20.0 and p.lqg.ltr_q > 0
    c = compare(p, settings=Settings(duration=20.0))
    imp = c.improvement("active")
    assert imp["az_center"] >= 60 and imp["pitch_acc"] >= 50
    assert imp["travel_front"] >= -10 and imp["travel_rear"] >= -10
    assert c.rms["active"]["u1"] <= 7892 and c.rms["active"]["u2"] <= 19060
    # the 1 ms current-estimator controller within 1 point of the continuous one (on the
    # ltr_20hz preset, the shipped design: its 1 ms trim meets every target too)
    d = c.improvement("discrete")
    assert d["az_center"] >= 60 and d["pitch_acc"] >= 50
    assert d["travel_front"] >= -10 and d["travel_rear"] >= -10
    assert abs(d["az_center"] - imp["az_center"]) <= 1.0
    assert abs(d["pitch_acc"] - imp["pitch_acc"]) <= 1.0


def test_loop_transfer_recovery_buys_margin_as_q_grows(case):
    """Fig. 8's family: Doyle-Stein recovery, the loop at the commands tends to the
    regulator's as q grows, so the guaranteed margin rises from below the 0.8 target at
    small q to the shipped q's, and the shipped point is the robustness table's."""
    from flexrail.runtime.report.robustness import margin_trade_off
    p, s, design, robust = case
    pts = {pt.ltr_q: pt for pt in margin_trade_off(p, s, 20.0, (50.0, 300.0, 1138.0))}
    assert pts[50.0].simultaneous < 0.8 < pts[1138.0].simultaneous
    assert pts[50.0].simultaneous < pts[300.0].simultaneous < pts[1138.0].simultaneous
    rows = robustness_rows(s, 20.0, {"ltr": robust.continuous}, design.sensor_noise)
    assert pts[1138.0].simultaneous == pytest.approx(rows[0].margins.simultaneous, rel=1e-9)
    assert pts[1138.0].az_center == pytest.approx(rows[0].improvement["az_center"], rel=1e-9)


@pytest.mark.parametrize("ideal", [False, True])
def test_a_current_estimator_loop_is_the_one_python_control_closes(case, ideal):
    """sampled_data_loop with Dd != 0 against python-control's discrete feedback of the
    same blocks (its algebraic loop solved by python-control), on the design model with
    the actuators (D1 = 0) and on the ideal-actuator one (D1 != 0 from the forces):
    the closed-loop poles and the stationary RMS of the forces."""
    import scipy.linalg
    from flexrail.runtime.control.design import design_plant
    from flexrail.runtime.control.discrete import DiscreteLQG, sampled_data_loop
    from flexrail.runtime.plant.simulate import zoh_discretise
    p, s, design, robust = case
    k = robust.discrete
    plant = design_plant(s, 12) if ideal else robust.plant
    assert np.any(plant.D1) == ideal
    dl = DiscreteLQG(k.A, k.B, k.C, k.D, k.dt, k.sensors, k.actuators, k.states,
                     weights={"V": design.sensor_noise})
    loop = sampled_data_loop(plant, dl)
    q, r = plant.Bw.shape[1], plant.C1.shape[0]
    Phi, G = zoh_discretise(plant.A, np.hstack([plant.Bw, plant.Bu]), k.dt)
    # plant inputs [gamma, theta, u] -> outputs [y (theta added); u passed through]
    n, m = Phi.shape[0], plant.Bu.shape[1]
    P = control.ss(Phi, np.hstack([G[:, :q], np.zeros((n, r)), G[:, q:]]),
                   np.vstack([plant.C1, np.zeros((m, n))]),
                   np.block([[np.zeros((r, q)), np.eye(r), plant.D1],
                             [np.zeros((m, q + r)), np.eye(m)]]), k.dt)
    # the controller reads y and adds u = Cd xc + Dd y to the plant's u input; python-
    # control solves the algebraic loop of Dd and D1 itself
    K = control.ss(k.A, np.hstack([k.B, np.zeros((k.A.shape[0], m))]),
                   np.vstack([np.zeros((q + r, k.A.shape[0])), k.C]),
                   np.block([[np.zeros((q + r, r + m))], [k.D, np.zeros((m, m))]]), k.dt)
    cl = control.feedback(P, K, sign=1)
    cl = control.ss(cl.A, cl.B[:, :q + r], cl.C[r:], cl.D[r:, :q + r], k.dt)   # to u
    # the poles, paired (the loop's light modes are sensitive at ~1e-9)
    got, want = np.linalg.eigvals(loop.A), np.linalg.eigvals(cl.A)
    assert max(np.min(np.abs(want - z)) for z in got) < 1e-6
    cov = loop.noise_covariance
    # python-control's realisation, balanced (unbalanced the Lyapunov residual is ~1e-6)
    _, (t, _) = scipy.linalg.matrix_balance(cl.A, permute=False, separate=True)
    A, B, C = cl.A / t[:, None] * t[None, :], cl.B / t[:, None], cl.C * t[None, :]
    X = scipy.linalg.solve_discrete_lyapunov(A, B @ cov @ B.T)
    assert np.abs(A @ X @ A.T - X + B @ cov @ B.T).max() < 1e-12 * np.abs(X).max()
    u_var = np.diag(C @ X @ C.T + cl.D @ cov @ cl.D.T)
    rms = loop.stationary_rms()
    assert [rms["u1"], rms["u2"]] == pytest.approx(np.sqrt(u_var).tolist(), rel=1e-8)
