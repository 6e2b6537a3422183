"""The LQG/LTR design with the actuator in the model (control/robust.py) and the actuator
block (plant/actuator.py): the block against hand solutions, the design against issue 17's
targets on the exact-delay judge, its disk margins against complex-gain perturbations, and
a planted 5 % gain error against python-control's disk margin of the scaled loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from flexrail.params import load_parameters
from flexrail.runtime.control.margins import (bandwidth_range, destabilising_perturbation,
                                              disk_gain_phase, disk_margins, input_loop,
                                              perturbed_stable)
from flexrail.runtime.control.robust import (DEFAULT_ROBUST_WEIGHTS, RobustWeights,
                                             actuator_design_model, command_rolloff,
                                             design_robust)
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.plant.actuator import actuated_vehicle, with_actuator_lag
from flexrail.runtime.plant.blocks import LinearController
from flexrail.runtime.plant.exact import exact_rms
from flexrail.runtime.sweep.point import target_margins


@pytest.fixture(scope="module")
def case():
    params = load_parameters()                  # 300 km/h, FRA 6, empty car
    sys_ = systems(load_model(), params)
    design = design_robust(params, sys_)
    return params, sys_, sys_.exact_vehicle(), design


def _response(A, B, C, D, s):
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


# ---------------------------------------------------------------- the actuator block
def test_actuator_force_step_response_is_one_minus_exp(case):
    _, _, v, _ = case
    bw = 20.0
    wa = 2 * math.pi * bw
    va = actuated_vehicle(v, bw)
    n, m = va.A.shape[0], va.B3.shape[1]
    rows = [va.performance.index(f"force_{u}") for u in v.actuators]
    Mx = np.zeros((n + 1, n + 1))
    Mx[:n, :n], Mx[:n, n] = va.A, va.B3[:, 0]          # unit step on u1's command
    for t in (1e-3, 5e-3, 0.02, 0.1):
        x = scipy.linalg.expm(Mx * t)[:n, n]
        f = va.C2[rows] @ x
        assert f[0] == pytest.approx(1.0 - math.exp(-wa * t), rel=1e-10, abs=1e-13)
        assert abs(f[1]) < 1e-13
    assert m == 2


def test_actuator_lag_on_a_static_controller_steps_as_one_minus_exp():
    wa = 2 * math.pi * 15.0
    c = LinearController(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1),
                         ("y",), ("u1",))
    lag = with_actuator_lag(c, 15.0)
    for t in (1e-3, 0.01, 0.05):
        Mx = np.block([[lag.A, lag.B], [np.zeros((1, 2))]])
        x = scipy.linalg.expm(Mx * t)[:1, 1]
        assert float((lag.C @ x)[0]) == pytest.approx(1.0 - math.exp(-wa * t), rel=1e-12)


def test_a_fast_actuator_leaves_the_vehicle_and_the_design_model_unchanged(case):
    # w_a = 1e9 rad/s: F(jw) = 1 - jw/w_a + ..., so up to 100 Hz the error is < 1e-6
    _, sys_, v, design = case
    bw = 1e9 / (2 * math.pi)
    va = actuated_vehicle(v, bw)
    from flexrail.runtime.control.design import design_plant
    p0 = design_plant(sys_, 12)
    pa = actuator_design_model(p0, len(sys_.states), bw)
    for hz in (0.1, 1.0, 8.5, 100.0):
        s = 2j * math.pi * hz
        for (A0, B0, C0, D0), (A1, B1, C1, D1) in (
                ((v.A, v.B3, np.vstack([v.C1, v.C2]), np.vstack([v.D1, v.D])),
                 (va.A, va.B3, np.vstack([va.C1, va.C2[:len(v.performance)]]),
                  np.vstack([va.D1, va.D[:len(v.performance)]]))),
                ((p0.A, np.hstack([p0.Bu, p0.Bw]), np.vstack([p0.C1, p0.C2]),
                  np.vstack([np.hstack([p0.D1, np.zeros((p0.C1.shape[0], 1))]),
                             np.hstack([p0.D, np.zeros((p0.C2.shape[0], 1))])])),
                 (pa.A, np.hstack([pa.Bu, pa.Bw]), np.vstack([pa.C1, pa.C2]),
                  np.zeros((pa.C1.shape[0] + pa.C2.shape[0], 3))))):
            H0, H1 = _response(A0, B0, C0, D0, s), _response(A1, B1, C1, D1, s)
            scale = np.max(np.abs(H0), axis=1, keepdims=True)
            assert np.max(np.abs(H1 - H0) / scale) < 1e-6
    assert pa.states[len(sys_.states):len(sys_.states) + 2] == ("force_u1", "force_u2")


def test_weights_are_checked():
    with pytest.raises(Exception, match="ltr_q"):
        RobustWeights(Q=(), R=(1e-9, 1e-9), kalman_noise_scale=1.0, ltr_q=-1.0)


# ---------------------------------------------------------------- the design (issue 17)
def test_robust_design_meets_the_targets_on_the_exact_plant_with_a_20_hz_actuator(case):
    params, sys_, v, design = case
    c = design.continuous
    passive = exact_rms(v, sys_.track, estimate_error=False).rms
    active = exact_rms(v, sys_.track, with_actuator_lag(c, 20.0), params.lqg.sensor_noise,
                       estimate_error=False).rms
    t = target_margins(passive, active)
    assert all(x > 0 for x in t.values()), t
    # measured on this design: -61.5 % az_center, -51.6 % pitch_acc, +9.6 / +9.2 % travel,
    # u 3067 / 4958 N
    assert t["az_center_reduction"] >= 0.0 and t["pitch_acc_reduction"] >= 0.0
    assert 100 * (1 - active["az_center"] / passive["az_center"]) == pytest.approx(61.5, abs=0.3)
    assert 100 * (1 - active["pitch_acc"] / passive["pitch_acc"]) == pytest.approx(51.6, abs=0.3)
    assert active["u1"] <= 7892.0 and active["u2"] <= 19060.0


def test_robust_design_is_stable_small_and_has_the_margins(case):
    _, _, v, design = case
    for ctrl in (design.continuous, design.discrete):
        assert ctrl.is_stable and ctrl.n_states <= 64
        dm = disk_margins(input_loop(v, ctrl, 20.0))
        # continuous 1.538 / 1.737, both at once 1.281 (sigma-bar 0.981);
        # 1 ms (80 Hz roll-off) 1.373 / 1.152, both at once 1.082
        assert dm.stable and dm.smallest_loop_at_a_time >= 1.0 and dm.simultaneous >= 0.8
        assert dm.unstructured <= dm.simultaneous
    assert design.continuous.n_states == 54
    dm = disk_margins(input_loop(v, design.continuous, 20.0))
    np.testing.assert_allclose(dm.loop_at_a_time, (1.538, 1.737), atol=0.005)
    assert dm.simultaneous == pytest.approx(1.281, abs=0.005)
    for bw in (10.0, 40.0, math.inf):
        assert input_loop(v, design.continuous, bw).is_stable(), bw
    r = bandwidth_range(v, design.continuous)
    assert r.covers(10.0, math.inf)


def test_the_1_ms_controller_is_stable_behind_any_actuator_from_10_hz_to_ideal(case):
    """DESIGN (issue 17): stable for every first-order actuator from 10 Hz to ideal, the
    1 ms controller too; without its roll-off it is not (it overdrives its 20 Hz
    actuators, and a faster one closes that loop within a sample)."""
    from dataclasses import replace
    params, sys_, v, design = case
    assert DEFAULT_ROBUST_WEIGHTS.discrete_rolloff_hz == params.lqg.discrete_rolloff_hz > 0
    grid = [float(b) for b in np.geomspace(10.0, 1e5, 61)] + [math.inf]
    bad = [bw for bw in grid if not input_loop(v, design.discrete, bw).is_stable()]
    assert bad == []
    bare = design_robust(params, sys_, replace(DEFAULT_ROBUST_WEIGHTS, discrete_rolloff_hz=0.0))
    assert bare.discrete.n_states == design.discrete.n_states - 2
    assert input_loop(v, bare.discrete, 20.0).is_stable()
    assert not input_loop(v, bare.discrete, 200.0).is_stable()
    assert not input_loop(v, bare.discrete, 2000.0).is_stable()


def test_the_roll_off_is_the_controller_times_a_first_order_low_pass():
    """Against scipy.signal.freqz of (1 - p) / (1 - p z^-1), p = exp(-2 pi f dt), times the
    controller's own response, at frequencies up to Nyquist (a random stable controller)."""
    import scipy.signal
    rng = np.random.default_rng(17)
    n, r, m, dt, hz = 5, 3, 2, 1e-3, 80.0
    A = rng.normal(size=(n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    c = LinearController(A, rng.normal(size=(n, r)), rng.normal(size=(m, n)),
                         rng.normal(size=(m, r)), ("a", "b", "c"), ("u1", "u2"), dt, "random")
    rc = command_rolloff(c, hz)
    assert rc.n_states == n + m and rc.states[-2:] == ("rolloff_u1", "rolloff_u2")
    p = math.exp(-2 * math.pi * hz * dt)
    w = np.linspace(0.01, math.pi, 40)                       # rad per sample
    _, F = scipy.signal.freqz([1.0 - p], [1.0, -p], worN=w)
    for wk, Fk in zip(w, F):
        z = np.exp(1j * wk)
        np.testing.assert_allclose(_response(rc.A, rc.B, rc.C, rc.D, z),
                                   Fk * _response(c.A, c.B, c.C, c.D, z), rtol=1e-10,
                                   atol=1e-12)
    with pytest.raises(Exception, match="discrete_rolloff_hz"):
        command_rolloff(c, 0.0)


@pytest.mark.parametrize("discrete", [False, True])
def test_disk_margins_agree_with_complex_gain_perturbations(case, discrete):
    _, _, v, design = case
    loop = input_loop(v, design.discrete if discrete else design.continuous, 20.0)
    dm = disk_margins(loop)
    for which in loop.inputs + ("simultaneous",):
        delta = destabilising_perturbation(loop, dm, which)
        assert np.max(np.abs(delta)) == pytest.approx(dm.of(which), rel=1e-6)
        assert perturbed_stable(loop, 0.98 * delta), which
        assert not perturbed_stable(loop, 1.02 * delta), which


def test_a_five_percent_gain_error_on_u1_moves_its_margin_as_the_disk_says(case):
    import control
    _, _, v, design = case
    c = design.continuous
    g = 1.05
    bad = LinearController(c.A, c.B, np.diag([g, 1.0]) @ c.C, c.D, c.sensors, c.actuators,
                           None, "planted")
    nominal = disk_margins(input_loop(v, c, 20.0))
    planted = disk_margins(input_loop(v, bad, 20.0))
    # independent: python-control's SISO disk margin of g L1 (loop 1 with loop 2 closed)
    loop = input_loop(v, c, 20.0)
    Ms = control.ss(control.series(control.ss(loop.A, loop.B, loop.C, loop.D),
                                   control.ss(c.A, c.B, c.C, c.D)))
    P = np.diag([0.0, 1.0])                       # loop 2 closed, loop 1 broken
    L1 = control.ss(Ms.A + Ms.B @ P @ Ms.C, Ms.B[:, :1], -Ms.C[:1], 0.0)
    want = float(control.disk_margins(g * L1, 2 * np.pi * np.geomspace(1e-2, 2e3, 3000))[0])
    assert planted.loop_at_a_time[0] == pytest.approx(want, rel=1e-3)
    assert math.isfinite(planted.loop_at_a_time[0])
    # the direction: first order in g at the nominal peak, |S_g - 1/2| with S_g = 1/(1 + gL)
    L1p = complex(control.evalfr(L1, 2j * math.pi * nominal.loop_at_a_time_hz[0]))
    predicted = 1.0 / abs(1.0 / (1.0 + g * L1p) - 0.5)
    assert np.sign(planted.loop_at_a_time[0] - nominal.loop_at_a_time[0]) == \
        np.sign(predicted - nominal.loop_at_a_time[0])
    assert planted.loop_at_a_time[0] != pytest.approx(nominal.loop_at_a_time[0], rel=1e-3)
    # consistent with the disk: a real gain g shifts the guaranteed gain range by g at most
    G0, G1 = (10 ** (disk_gain_phase(a)[0] / 20) for a in (nominal.loop_at_a_time[0],
                                                             planted.loop_at_a_time[0]))
    assert G0 / g * (1 - 1e-9) <= G1 <= G0 * g * (1 + 1e-9)


def test_default_weights_are_the_researched_ones():
    w = DEFAULT_ROBUST_WEIGHTS
    assert w.ltr_q == 1138.0 and w.actuator_bandwidth_hz == 20.0 and w.design_pade_order == 12
    assert w.Q_map["travel_front"] == 1.616e5 and w.R == (2.316e-9, 2.46e-10)
