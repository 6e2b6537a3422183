"""The exact-delay plant (issue 12): the evaluators check each other and independent sources,
and the shipped controller meets its targets there, read back from its JSON file."""

from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
import pytest
from reference import actuated, lagged

from flexrail.cli import main
from flexrail.params import load_parameters
from flexrail.runtime.plant.exact import exact_rms, improvement
from flexrail.runtime.model import load_model, systems


@lru_cache(maxsize=None)
def setup():
    from flexrail.runtime.control.design import design_default
    params = load_parameters()
    model = load_model()
    sys = systems(model, params)
    return params, model, sys, design_default(params, sys)


def test_closed_form_and_quadrature_agree_to_1e_6_passive_and_controlled():
    """Passive, and the paper's LQG with the ideal actuators it is designed for (28 states:
    2 s of quadrature; the shipped LQG/LTR behind its 20 Hz actuators is cross-checked
    the same way in test_robustness_report, where its 54 states cost 50 s)."""
    from flexrail.params import preset_path
    from flexrail.runtime.control.design import design_default
    params = load_parameters(preset_path("paper_lqg"))
    sys = systems(load_model(), params)
    d = design_default(params, sys)
    veh, trk = sys.exact_vehicle(), sys.track
    for ctrl, noise in ((None, None), (d.continuous, d.sensor_noise)):
        a = exact_rms(veh, trk, ctrl, noise, method="lyapunov")
        b = exact_rms(veh, trk, ctrl, noise, method="quadrature")
        for k, v in a.rms.items():
            assert abs(v - b.rms[k]) <= 1e-6 * max(v, 1e-300), k
            assert a.error[k] <= 1e-6 and b.error[k] <= 1e-6, k


def test_quadrature_error_at_a_loose_rtol_bounds_its_distance_from_the_closed_form():
    """At rtol = 1e-3 the quadrature stops early, and what it leaves out is mostly the
    track tail beyond its last ω_max: the error it reports (|I32 - I16| plus the tail bound)
    must still cover its actual distance from the closed form.  The passive vehicle's four
    wheel responses differ in phase (front and rear bogies, the wheelbase delays), so the
    tail is a sum of oscillating cross terms, bounded by the triangle inequality; its
    closed form is accurate to ~1e-12, far below the distances measured here."""
    params, model, sys, d = setup()
    veh, trk = sys.exact_vehicle(), sys.track
    exact = exact_rms(veh, trk, method="lyapunov")
    loose = exact_rms(veh, trk, method="quadrature", rtol=1e-3)
    for k in veh.performance:
        distance = abs(loose.rms[k] / exact.rms[k] - 1.0)
        assert distance > 100 * exact.error[k], k      # the tail dominates, not the reference
        assert loose.error[k] + exact.error[k] >= distance, (k, loose.error[k], distance)


def test_passive_exact_rms_equals_the_reference_lagged_covariance_closed_form():
    """tests/reference.py computes the passive exact-delay RMS from its own vehicle and
    filter, by lagged state covariances of four vehicle copies (no code shared)."""
    import reference
    params, model, sys, d = setup()
    ours = exact_rms(sys.exact_vehicle(), sys.track).rms
    ref = reference.exact_delay_rms(sys.values)
    for k in sys.performance:
        assert ours[k] == pytest.approx(ref[k], rel=1e-8), k


def test_pade_plants_converge_to_the_exact_figures_as_the_order_grows():
    from flexrail.runtime.report.comparison import pade_loop_rms
    from flexrail.runtime.control.design import design_plant
    params, model, sys, d = setup()
    exact = exact_rms(sys.exact_vehicle(), sys.track, d.continuous, d.sensor_noise).rms
    worst = {}
    for n in (2, 6, 12, 20):
        pade = pade_loop_rms(design_plant(sys, n), d.continuous, d.sensor_noise)
        worst[n] = max(abs(pade[k] / exact[k] - 1) for k in ("az_center", "pitch_acc", "u1"))
    assert worst[20] < worst[12] < worst[6] < worst[2]
    assert worst[20] < 0.02 and worst[2] > 0.05


def test_exactly_shifted_simulation_agrees_with_the_exact_rms_within_its_statistics():
    """200 s at 1 ms; the statistical error from 20 batch means (4 sigma allowed)."""
    from flexrail.runtime.plant.exact import close_loop
    from flexrail.runtime.plant.simulate import simulate_wheels
    params, model, sys, d = setup()
    veh, trk = sys.exact_vehicle(), sys.track
    ctrl = lagged(d.continuous, params.actuator_bandwidth_hz)      # behind its actuators
    want = exact_rms(veh, trk, ctrl, d.sensor_noise).rms
    sim = simulate_wheels(close_loop(veh, ctrl), trk, d.sensor_noise, 200.0, 1e-3, 11)
    for name in ("az_center", "pitch_acc", "travel_front", "u1", "u2"):
        x = sim.output(name)
        batches = np.array([np.mean(b ** 2) for b in np.array_split(x, 20)])
        ms, se = batches.mean(), batches.std(ddof=1) / np.sqrt(batches.size)
        assert abs(ms - want[name] ** 2) <= 4 * se + 0.01 * want[name] ** 2, name


def _forces_as_u(rms: dict) -> dict:
    """The sampled judge's RMS with the actuator forces (``force_u1``) as ``u1``, ``u2``:
    Table IV limits the forces, not the commands."""
    out = dict(rms)
    for u in ("u1", "u2"):
        out[u] = rms[f"force_{u}"]
    return out


def test_the_exported_default_controller_meets_every_target_on_the_exact_plant(tmp_path):
    """Read back from the flexrail-controller/1 file, not from the tuner's record."""
    from flexrail.runtime.control.controller_file import read_controller_document
    from flexrail.runtime.report.comparison import PAPER_TABLE_IV
    path = tmp_path / "c.json"
    assert main(["export-controller", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    assert doc["format"] == "flexrail-controller/1"
    cont, disc = read_controller_document(doc)
    assert cont.n_states <= 64 and disc.n_states <= 64 and disc.dt == 1e-3
    params, model, sys, d = setup()
    veh, trk = sys.exact_vehicle(), sys.track
    bw = params.actuator_bandwidth_hz
    assert bw == 20.0                                  # the judge's actuators (DESIGN.md)
    passive = exact_rms(veh, trk).rms
    active = exact_rms(veh, trk, lagged(cont, bw), doc["design"]["sensor_noise"]).rms
    imp = improvement(passive, active)
    assert imp["az_center"] >= 60.0 and imp["pitch_acc"] >= 50.0
    assert imp["travel_front"] >= -10.0 and imp["travel_rear"] >= -10.0
    assert imp["az_front"] >= 0.0 and imp["az_rear"] >= 0.0
    assert active["u1"] <= PAPER_TABLE_IV["u1"][0] and active["u2"] <= PAPER_TABLE_IV["u2"][0]
    assert cont.is_stable and disc.is_stable
    # the 1 ms controller on the exact plant (sampled-data, period-averaged): every target,
    # and within one percentage point of the continuous one on the headline figures
    sampled = exact_rms(actuated(veh, bw), trk, disc, doc["design"]["sensor_noise"])
    imp_d = improvement(passive, sampled.rms)
    assert sampled.max_error <= 1e-6
    assert imp_d["az_center"] >= 60.0 and imp_d["pitch_acc"] >= 50.0
    assert imp_d["travel_front"] >= -10.0 and imp_d["travel_rear"] >= -10.0
    assert imp_d["az_front"] >= 0.0 and imp_d["az_rear"] >= 0.0
    assert sampled.rms["force_u1"] <= PAPER_TABLE_IV["u1"][0]
    assert sampled.rms["force_u2"] <= PAPER_TABLE_IV["u2"][0]
    for k in ("az_center", "pitch_acc"):          # within a point of the continuous one
        assert abs(imp_d[k] - imp[k]) <= 1.0, k
    # issue 17's robustness, of the controllers read back from the file: disk margins at
    # the commands and the actuator bandwidths the loops stand
    from flexrail.runtime.control.margins import bandwidth_range, disk_margins, input_loop
    for ctrl in (cont, disc):
        dm = disk_margins(input_loop(veh, ctrl, bw))
        assert dm.smallest_loop_at_a_time >= 1.0 and dm.simultaneous >= 0.8
        rng = bandwidth_range(veh, ctrl, bw)
        assert rng.covers(10.0, math.inf), rng          # 10 Hz to ideal, 1 ms too
    # every target behind true actuators of 15 and 40 Hz (designed for 20 Hz)
    for true_bw in (15.0, 40.0):
        for label, rms in (
                ("continuous", exact_rms(veh, trk, lagged(cont, true_bw),
                                         doc["design"]["sensor_noise"]).rms),
                ("1 ms", _forces_as_u(exact_rms(actuated(veh, true_bw), trk, disc,
                                                doc["design"]["sensor_noise"]).rms))):
            i = improvement(passive, rms)
            where = (label, true_bw)
            assert i["az_center"] >= 60.0 and i["pitch_acc"] >= 50.0, where
            assert i["travel_front"] >= -10.0 and i["travel_rear"] >= -10.0, where
            assert i["az_front"] >= 0.0 and i["az_rear"] >= 0.0, where
            assert rms["u1"] <= PAPER_TABLE_IV["u1"][0], where
            assert rms["u2"] <= PAPER_TABLE_IV["u2"][0], where


def test_exogenous_lqr_split_equals_the_full_riccati_gain():
    """The tuner's regulator (vehicle Riccati + Sylvester) against python-control's lqr."""
    import control
    from flexrail.runtime.control.design import design_plant, exogenous_lqr, lqg_weights
    params, model, sys, d = setup()
    plant = design_plant(sys, 4)
    Q, R, _ = lqg_weights(params, plant)
    Qx = plant.C2.T @ Q @ plant.C2
    K_ref, _, _ = control.lqr(plant.A, plant.Bu, 0.5 * (Qx + Qx.T),
                              R + plant.D.T @ Q @ plant.D, plant.C2.T @ Q @ plant.D,
                              method="scipy")
    K = exogenous_lqr(plant, Q, R, len(sys.states))
    assert np.abs(K - K_ref).max() <= 1e-6 * np.abs(K_ref).max()


def test_discrete_design_equals_python_control_dlqr_and_dlqe_on_a_quadrature_cost():
    """The sampled cost by numerical quadrature (scipy quad_vec, not Van Loan), the plant by
    control.c2d; dlqr and dlqe (python-control) give the same K and predictor gain L."""
    import control
    import scipy.integrate
    import scipy.linalg
    from flexrail.runtime.control.design import design_plant, discrete_lqg, lqg_weights
    params, model, sys, d = setup()
    plant = design_plant(sys, 2)
    Q, R, V = lqg_weights(params, plant)
    dt = 1e-3
    n, m = plant.Bu.shape
    ctrl = discrete_lqg(plant, Q, R, V, dt)
    Ab = np.zeros((n + m, n + m))
    Ab[:n, :n], Ab[:n, n:] = plant.A, plant.Bu
    CD = np.hstack([plant.C2, plant.D])
    M = CD.T @ Q @ CD
    M[n:, n:] += R

    def f(t):
        P = scipy.linalg.expm(Ab * t)
        return P.T @ M @ P
    Md = scipy.integrate.quad_vec(f, 0.0, dt, epsabs=0, epsrel=1e-12)[0]
    Md = 0.5 * (Md + Md.T)
    G = plant.Bw @ plant.W @ plant.Bw.T
    Wd = scipy.integrate.quad_vec(lambda t: scipy.linalg.expm(plant.A * t) @ G
                                  @ scipy.linalg.expm(plant.A.T * t), 0.0, dt,
                                  epsabs=0, epsrel=1e-12)[0]
    Wd = 0.5 * (Wd + Wd.T)
    sysd = control.c2d(control.ss(plant.A, plant.Bu, plant.C1, plant.D1), dt, "zoh")
    K, _, _ = control.dlqr(sysd.A, sysd.B, Md[:n, :n], Md[n:, n:], Md[:n, n:])
    assert np.abs(-ctrl.C - K).max() <= 1e-5 * np.abs(K).max()
    # the predictor gain: python-control's dlqe gives the a-priori covariance P of the
    # same discrete problem; L = Phi P C1' (C1 P C1' + V/dt)^-1
    _, P, _ = control.dlqe(sysd.A, np.eye(n), plant.C1, Wd, np.diag(V) / dt)
    C1, Vd = plant.C1, np.diag(V) / dt
    L = sysd.A @ P @ C1.T @ np.linalg.inv(C1 @ P @ C1.T + Vd)
    assert np.abs(ctrl.B - L).max() <= 1e-4 * np.abs(L).max()
