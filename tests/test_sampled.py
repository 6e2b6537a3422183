"""The sampled-data loop on the exact-delay plant (flexrail.runtime.plant.sampled).

What is shown, each against a source that shares none of the evaluator's machinery (loop
copies per wheel, sampling phases, Stein equations, Gauss-Legendre over the period):

* at every instant of a fine grid that holds the delays -- the sample instants, and
  phases between them with delays that are not multiples of dt (two to four distinct
  sampling phases of the wheel copies) -- the variance equals that of one long discrete
  system with the delays as shift registers (tests/sampled_reference.py), to ~1e-12;
* the period average equals Romberg integration of those fine-instant variances, and
  differs from the variance at the samples (the averaging is not the instants);
* a seeded simulation with exactly shifted wheel inputs agrees within its statistical
  error, at 300 km/h and at a speed whose delays are not multiples of 1 ms;
* as dt -> 0 the ZOH-discretised LQG converges linearly to the continuous exact RMS;
* with a zero controller it is the passive vehicle of exact_rms (continuous closed form);
* the spectral radius is that of the loop's own sampled matrix; bad input is one line.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexrail.errors import DesignError, ParameterError
from flexrail.params import load_parameters
from flexrail.runtime.control.unreduced import design
from flexrail.runtime.control.design import lqg_weights
from flexrail.runtime.plant.exact import LinearController, TrackBlocks, Vehicle, exact_rms
from flexrail.runtime.control.lqg import design_lqg
from flexrail.params import preset_path
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.plant.sampled import sampled_exact_rms
from flexrail.runtime.plant.simulate import zoh_discretise
from sampled_reference import register_variances, simulate_sampled

WHEELBASE_DELAY_300 = 0.03     # s, wheel 1 to wheel 2 at 300 km/h (2.5 m)


def _setup(*overrides):
    # the paper's LQG route (ideal actuators): the sampled evaluators are checked on the
    # continuous LQG and its zero-order holds
    params = load_parameters(preset_path("paper_lqg"), list(overrides))
    sys = systems(load_model(), params)
    plant, lqg = design(params, sys)
    veh = sys.exact_vehicle()
    V = np.array([params.lqg.sensor_noise[s] for s in veh.sensors])
    return params, sys, plant, lqg, veh, V


@pytest.fixture(scope="module")
def default():
    return _setup()


def _continuous(lqg, veh) -> LinearController:
    return LinearController(lqg.Ac, lqg.Bc, -lqg.K, np.zeros((2, 4)), veh.sensors,
                            veh.actuators)


def _zoh(lqg, veh, dt) -> LinearController:
    Ad, Bd = zoh_discretise(lqg.Ac, lqg.Bc, dt)
    return LinearController(Ad, Bd, -lqg.K, np.zeros((2, 4)), veh.sensors, veh.actuators,
                            dt=dt, name=f"lqg_zoh_{dt:g}")


def _test_controller(veh, dt) -> LinearController:
    """A small discrete controller with feed-through D (an algebraic loop through the
    accelerometers' D1): any stable loop serves to check the evaluator."""
    rng = np.random.default_rng(1)
    B = rng.standard_normal((3, 4)) * np.array([1.0, 1.0, 100.0, 100.0]) * 0.1
    C = rng.standard_normal((2, 3)) * 1000.0
    D = np.array([[-40.0, 0.0, -2e4, 0.0], [0.0, -40.0, 0.0, -2e4]])
    return LinearController(np.diag([0.5, 0.2, -0.3]), B, C, D, veh.sensors, veh.actuators,
                            dt=dt, name="test")


def _rel(result, variances, names) -> float:
    return max(abs(result.rms[k] / np.sqrt(variances[i]) - 1.0) for i, k in enumerate(names))


def _toy(dt=0.1):
    """One mass on a spring (3 Hz) driven at four wheels; delays 0, 3/8, 13/8, 20/8 dt:
    four distinct sampling phases of the copies."""
    w, z = 2 * np.pi * 3.0, 0.2
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    B2 = np.zeros((2, 4))
    B2[1] = w * w * np.array([0.4, 0.3, 0.2, 0.1])
    B1 = np.zeros((2, 4))
    B1[1] = 2 * z * w * np.array([0.1, 0.2, 0.3, 0.4])
    C1 = np.array([[-w * w, -2 * z * w], [1.0, 0.0]])
    D1 = np.array([[1e-3], [0.0]])
    veh = Vehicle(A, B1, B2, np.array([[0.0], [1e-3]]), C1, D1, C1.copy(), D1.copy(),
                  ("x", "v"), ("acc", "disp"), ("acc", "disp"), ("u",))
    a, b = 4.0, 10.0
    trk = TrackBlocks(np.array([[0.0, 1.0], [-a * b, -(a + b)]]), np.array([[0.0], [a * b]]),
                      np.eye(2), 1e-3, np.array([0, 3, 13, 20]) * dt / 8)
    ctl = LinearController(np.array([[0.6, 0.1], [0.0, 0.3]]), np.array([[0.5, 20.0],
                                                                         [-0.2, 5.0]]),
                           np.array([[-400.0, 150.0]]), np.array([[-50.0, -2000.0]]),
                           ("acc", "disp"), ("u",), dt=dt)
    return veh, trk, ctl


# ---------------------------------------------------------------- exact references
def test_sample_instants_match_shift_register_lyapunov_when_delays_are_multiples(default):
    _, sys, _, _, veh, V = default
    ctl = _test_controller(veh, WHEELBASE_DELAY_300)          # delays 0, 1, 7, 8 samples
    want = register_variances(veh, sys.track, ctl, V, 1)[0]
    got = sampled_exact_rms(veh, sys.track, ctl, V, phase=0.0)
    assert got.details["sample_phases"] == 1.0
    assert _rel(got, want, veh.performance + veh.actuators) < 1e-10


def test_every_phase_matches_shift_register_with_fractional_delays(default):
    """Delays of 0, 3/4, 21/4 and 6 samples: the copies sample at phases 0, h/4 and 3h/4,
    so a copy that sampled at d_k instead of h - d_k (a reversed phase) would show; with
    half-sample delays h - d = d and it could not."""
    _, sys, _, _, veh, V = default
    dt = 4 * WHEELBASE_DELAY_300 / 3
    ctl = _test_controller(veh, dt)
    want = register_variances(veh, sys.track, ctl, V, 4)
    names = veh.performance + veh.actuators
    for i in range(4):
        got = sampled_exact_rms(veh, sys.track, ctl, V, phase=i * dt / 4)
        assert got.details["sample_phases"] == 3.0
        assert _rel(got, want[i], names) < 1e-10, i


def test_period_average_is_romberg_of_fine_instants_four_phases():
    veh, trk, ctl = _toy()
    V = np.array([1e-4, 1e-6])
    fine = register_variances(veh, trk, ctl, V, 32)          # 33 instants over a period

    def trapezoid(step):
        v = fine[::step]
        w = np.ones(len(v))
        w[0] = w[-1] = 0.5
        return w @ v / (len(v) - 1)
    r1 = (4 * trapezoid(1) - trapezoid(2)) / 3
    r1_coarse = (4 * trapezoid(2) - trapezoid(4)) / 3
    romberg = (16 * r1 - r1_coarse) / 15
    names = veh.performance + veh.actuators
    got = sampled_exact_rms(veh, trk, ctl, V)
    assert got.details["sample_phases"] == 4.0
    assert _rel(got, romberg, names) < 1e-8
    assert got.max_error < 1e-9
    # between the samples the loop moves: the average is not the value at the instants
    assert _rel(got, fine[0], names) > 0.01
    for j in (5, 12, 31):
        at = sampled_exact_rms(veh, trk, ctl, V, phase=j * ctl.dt / 32)
        assert _rel(at, fine[j], names) < 1e-10


def test_spectral_radius_is_that_of_the_sampled_loop_matrix(default):
    _, sys, _, lqg, veh, V = default
    ctl = _zoh(lqg, veh, 1e-3)
    Phi, Gam = zoh_discretise(veh.A, veh.B3, 1e-3)
    # D = 0: u_j = C xc_j, xc_{j+1} = A xc_j + B (C1 x_j + D1 u_j)
    loop = np.block([[Phi, Gam @ ctl.C],
                     [ctl.B @ veh.C1, ctl.A + ctl.B @ veh.D1 @ ctl.C]])
    rho = np.max(np.abs(np.linalg.eigvals(loop)))
    got = sampled_exact_rms(veh, sys.track, ctl, V)
    assert got.details["spectral_radius"] == pytest.approx(rho, rel=1e-9)
    assert got.max_error <= 1e-6


def test_zero_controller_is_the_passive_exact_vehicle_at_every_phase(default):
    """With u = 0 the loop is the passive vehicle: exact_rms's continuous closed form."""
    _, sys, _, _, veh, _ = default
    zero = LinearController(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((2, 1)),
                            np.zeros((2, 4)), veh.sensors, veh.actuators, dt=1e-3)
    want = exact_rms(veh, sys.track)
    for phase in (None, 0.0, 4e-4):
        got = sampled_exact_rms(veh, sys.track, zero, phase=phase)
        for k in veh.performance:
            assert got.rms[k] == pytest.approx(want.rms[k], rel=1e-9)
        assert got.rms["u1"] == got.rms["u2"] == 0.0


def test_continuous_in_the_delays_across_a_multiple_of_dt(default):
    """At 300 km/h every delay is a multiple of 1 ms (one sampling phase); moved by
    ±1e-9 s they are not (four phases): the RMS moves by ~1e-8, not by a jump."""
    _, sys, _, lqg, veh, V = default
    ctl = _zoh(lqg, veh, 1e-3)
    at = sampled_exact_rms(veh, sys.track, ctl, V)
    trk = sys.track
    for eps in (1e-9, -1e-9):
        moved = TrackBlocks(trk.Af, trk.Bf, trk.Cf, trk.W,
                            trk.delays + eps * np.array([0.0, 1.0, 2.0, -1.0]))
        got = sampled_exact_rms(veh, moved, ctl, V)
        assert got.details["sample_phases"] == 4.0
        assert max(abs(got.rms[k] / at.rms[k] - 1) for k in at.rms) < 1e-6


# ---------------------------------------------------------------- simulation
@pytest.mark.parametrize("speed_kmh", [None, 3.6 * 2.5 / (151 * 2.5e-4)])
def test_seeded_simulation_with_exactly_shifted_wheels(speed_kmh):
    """300 km/h (delays 0, 30, 210, 240 samples) and 238.4 km/h (37.75, 264.25, 302 ms:
    three sampling phases); the LQG designed at that speed, sampled at 1 ms."""
    _, sys, _, lqg, veh, V = _setup(*([] if speed_kmh is None else
                                      [f"speed_kmh={float(speed_kmh)!r}"]))
    ctl = _zoh(lqg, veh, 1e-3)
    got = sampled_exact_rms(veh, sys.track, ctl, V)
    mean_square, stderr = simulate_sampled(veh, sys.track, ctl, V, 4, 200.0, seed=2026)
    var = np.array([got.rms[k] ** 2 for k in veh.performance + veh.actuators])
    assert np.all(np.abs(mean_square - var) < 4.0 * stderr), (mean_square / var - 1,
                                                              stderr / var)
    assert np.all(stderr / var < 0.06)


# ---------------------------------------------------------------- the continuous limit
def _limit_errors(veh, track, lqg, V, dts):
    want = exact_rms(veh, track, _continuous(lqg, veh), V)
    return [max(abs(sampled_exact_rms(veh, track, _zoh(lqg, veh, dt), V).rms[k]
                    / want.rms[k] - 1.0) for k in want.rms) for dt in dts]


def test_converges_linearly_to_the_continuous_exact_rms(default):
    params, sys, plant, lqg, veh, V = default
    dts = (1e-3, 5e-4, 2.5e-4)
    # the default design, track only (its estimator pole near 950 Hz keeps the share of
    # white sensor noise from the asymptotic regime until dt ~ 1e-5)
    e = _limit_errors(veh, sys.track, lqg, np.zeros(4), dts)
    assert 1.7 < e[0] / e[1] < 2.6 and 1.7 < e[1] / e[2] < 2.6 and e[2] < 0.03
    # a design for 100 times the sensor noise (fastest pole ~110 Hz), with its noise
    Q, R, Vd = lqg_weights(params, plant)
    slow = design_lqg(plant, Q, R, 100.0 * Vd)
    e = _limit_errors(veh, sys.track, slow, 100.0 * V, dts)
    assert 1.7 < e[0] / e[1] < 2.6 and 1.7 < e[1] / e[2] < 2.6 and e[2] < 0.005


def test_exact_rms_dispatches_a_discrete_controller(default):
    _, sys, _, lqg, veh, V = default
    ctl = _zoh(lqg, veh, 1e-3)
    assert exact_rms(veh, sys.track, ctl, V).rms == sampled_exact_rms(veh, sys.track, ctl,
                                                                      V).rms


# ---------------------------------------------------------------- errors
def test_unstable_sampled_loop_is_a_design_error(default):
    _, sys, _, lqg, veh, V = default
    with pytest.raises(DesignError, match="unstable .*spectral radius"):
        sampled_exact_rms(veh, sys.track, _zoh(lqg, veh, 0.01), V)


def test_bad_input_names_the_parameter(default):
    _, sys, _, lqg, veh, V = default
    ctl = _zoh(lqg, veh, 1e-3)
    with pytest.raises(ParameterError, match="'phase'"):
        sampled_exact_rms(veh, sys.track, ctl, V, phase=1e-3)
    with pytest.raises(ParameterError, match="'sensor_noise'"):
        sampled_exact_rms(veh, sys.track, ctl, None)
    with pytest.raises(ParameterError, match="'sensor_noise'"):
        sampled_exact_rms(veh, sys.track, ctl, {"az_front": 1e-6})
    with pytest.raises(ParameterError, match="'controller'"):
        sampled_exact_rms(veh, sys.track, _continuous(lqg, veh), V)
    other = LinearController(ctl.A, ctl.B[:, :2], ctl.C, ctl.D[:, :2], veh.sensors[:2],
                             veh.actuators, dt=1e-3)
    with pytest.raises(ParameterError, match="'controller'"):
        sampled_exact_rms(veh, sys.track, other, V[:2])


def test_singular_algebraic_loop_is_a_design_error(default):
    _, sys, _, _, veh, V = default
    # D D1 = I on the forces: (I - D D1) u = ... has no unique solution
    D = np.zeros((2, 4))
    D[:, :2] = np.linalg.inv(veh.D1[:2])
    ctl = LinearController(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((2, 0)), D,
                           veh.sensors, veh.actuators, dt=1e-3)
    with pytest.raises(DesignError, match="I - D D1"):
        sampled_exact_rms(veh, sys.track, ctl, V)
