"""The modal skyhook baseline: closed forms, the band-limited integrator, the modal maps
against the paper's geometry, and the shipped gains against a re-tune."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrail.errors import DesignError, ParameterError
from flexrail.params import default_parameters, load_parameters
from flexrail.runtime.plant.exact import TrackBlocks, Vehicle, exact_rms
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.control.skyhook import (DEFAULT_GAINS, HARD_LIMITS, SkyhookGains,
                                              evaluate_skyhook, modal_skyhook, skyhook_controller,
                                              skyhook_vehicle, tune_skyhook, velocity_estimator)

P = np.polynomial.polynomial  # coefficients lowest power first


# ------------------------------------------------------------- closed form, by hand
def white_noise_variance(num, den) -> float:
    """(1/2πj)∮ G(s)G(-s) ds for G = num/den (coefficients lowest power first), stable,
    strictly proper, simple poles: the sum of the residues at the left-half-plane poles,
    Σ num(p)num(-p) / (den'(p) den(-p)).  With white noise of intensity W at the input,
    var = W times this."""
    poles = P.polyroots(den)
    assert np.all(poles.real < 0)
    neg = lambda c: c * (-1.0) ** np.arange(len(c))  # noqa: E731 - c(-s)
    total = sum(P.polyval(p, num) * P.polyval(p, neg(num))
                / (P.polyval(p, P.polyder(den)) * P.polyval(p, neg(den))) for p in poles)
    assert abs(total.imag) <= 1e-9 * abs(total.real)
    return float(total.real)


def test_residue_formula_on_first_and_second_order_known_integrals():
    # 1/(s+a): 1/(2a);  1/(s^2 + 2 z w s + w^2): 1/(4 z w^3)
    assert white_noise_variance([1.0], [3.0, 1.0]) == pytest.approx(1 / 6, rel=1e-12)
    z, w = 0.3, 7.0
    assert white_noise_variance([1.0], [w * w, 2 * z * w, 1.0]) == pytest.approx(
        1 / (4 * z * w ** 3), rel=1e-10)


# A rigid car body M on one secondary suspension (K, C) over one bogie m on a primary
# suspension (Kp, Cp) to one wheel.  The bogie is there because a body on the wheel has an
# acceleration with a feed-through of z_w and ż_w, which the vehicle form (16) (and a
# real car) has not.
M, K, C = 13000.0, 3.5e5, 5.0e4
m, Kp, Cp = 3500.0, 2.4e6, 4.0e4
ALPHA, BETA, GAIN, W = 1.5, 40.0, 30.0, 2.0e-5      # track filter k/((s+α)(s+β))
D_LAG = 0.05


def quarter_car() -> tuple[Vehicle, TrackBlocks]:
    """States [z, z_t, ż, ż_t]; wheel 1 real, wheels 2-4 zero columns; one actuator
    acting -u on the body and +u on the bogie (DESIGN.md); outputs [z̈ (az), u-free]."""
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2] = np.array([-K, K, -C, C]) / M
    A[3] = np.array([K, -(K + Kp), C, -(C + Cp)]) / m
    B1, B2 = np.zeros((4, 4)), np.zeros((4, 4))
    B1[3, 0], B2[3, 0] = Cp / m, Kp / m
    B3 = np.array([[0.0], [0.0], [-1.0 / M], [1.0 / m]])
    C2 = np.vstack([A[2], [1.0, -1.0, 0.0, 0.0]])         # az, travel
    D = np.array([[-1.0 / M], [0.0]])
    veh = Vehicle(A, B1, B2, B3, C2[:1], D[:1], C2, D, states=("z", "zt", "z_dot", "zt_dot"),
                  sensors=("az",), performance=("az", "travel"), actuators=("u",))
    track = TrackBlocks(Af=[[-ALPHA, 1.0], [0.0, -BETA]], Bf=[[0.0], [GAIN]],
                        Cf=[[1.0, 0.0], [-ALPHA, 1.0]], W=W, delays=[0.0, D_LAG, D_LAG, D_LAG])
    return veh, track


def quarter_car_closed_form(c_sky: float, w0: float, V: float) -> dict[str, float]:
    """RMS of az and u by hand: U = c_sky s/(s+w0)^2 (s^2 Z + N), N the accelerometer's
    noise (intensity V), Zw = k/((s+α)(s+β)) Γ.  With a = Ms²+Cs+K, b = Cs+K,
    d = ms²+(C+Cp)s+K+Kp, e = Cp s+Kp, Q = (s+w0)²:
        Δ = (aQ + c s³) d - b (bQ + c s³),
        s²Z = s²[b e Q Zw - c s (d - b) N] / Δ,   U = c s [s² b e Zw + (ad - b²) N] / Δ."""
    a, b = [K, C, M], [K, C]
    d, e = [K + Kp, C + Cp, m], [Kp, Cp]
    Q = P.polymul([w0, 1.0], [w0, 1.0])
    cs3 = [0.0, 0.0, 0.0, c_sky]
    Delta = P.polysub(P.polymul(P.polyadd(P.polymul(a, Q), cs3), d),
                      P.polymul(b, P.polyadd(P.polymul(b, Q), cs3)))
    track_den = P.polymul([ALPHA, 1.0], [BETA, 1.0])
    s2, cs = [0.0, 0.0, 1.0], [0.0, c_sky]
    be = P.polymul(b, e)
    az_w = white_noise_variance(GAIN * P.polymul(s2, P.polymul(be, Q)),
                                P.polymul(Delta, track_den))
    az_n = white_noise_variance(P.polymul(s2, P.polymul(cs, P.polysub(d, b))), Delta)
    u_w = white_noise_variance(GAIN * P.polymul(cs, P.polymul(s2, be)),
                               P.polymul(Delta, track_den))
    u_n = white_noise_variance(P.polymul(cs, P.polysub(P.polymul(a, d), P.polymul(b, b))),
                               Delta)
    return {"az": math.sqrt(W * az_w + V * az_n), "u": math.sqrt(W * u_w + V * u_n)}


@pytest.mark.parametrize("c_sky, w0, V", [(4.0e4, 0.8, 0.0), (1.2e5, 0.3, 1e-6),
                                          (0.0, 1.0, 1e-6)])
def test_skyhook_on_a_rigid_car_matches_the_closed_form(c_sky, w0, V):
    veh, track = quarter_car()
    ctrl = modal_skyhook([[1.0]], [[1.0]], [c_sky], w0, ("az",), ("u",))
    got = exact_rms(veh, track, ctrl, {"az": V})
    want = quarter_car_closed_form(c_sky, w0, V)
    assert got["az"] == pytest.approx(want["az"], rel=1e-8)
    assert got["u"] == pytest.approx(want["u"], rel=1e-8, abs=1e-12)
    assert got.max_error < 1e-6


def test_skyhook_damps_the_rigid_car_and_converges_to_ideal_velocity_feedback():
    # ideal body-velocity feedback U = c s Z: Z/Zw = b e / ((a + c s) d - b (b + c s)),
    # the two-mass form of H = (Cs + K)/(Ms² + (C + c)s + K)
    veh, track = quarter_car()
    c = 1.2e5
    a, b, d, e = [K, C, M], [K, C], [K + Kp, C + Cp, m], [Kp, Cp]
    Delta = P.polysub(P.polymul(P.polyadd(a, [0.0, c]), d), P.polymul(b, P.polyadd(b, [0.0, c])))
    ideal = math.sqrt(W * white_noise_variance(
        GAIN * P.polymul([0.0, 0.0, 1.0], P.polymul(b, e)),
        P.polymul(Delta, P.polymul([ALPHA, 1.0], [BETA, 1.0]))))
    passive = quarter_car_closed_form(0.0, 1.0, 0.0)["az"]
    assert ideal < 0.8 * passive
    errs = [abs(exact_rms(veh, track, modal_skyhook([[1.0]], [[1.0]], [c], w0, ("az",),
                                                    ("u",)), {"az": 0.0})["az"] / ideal - 1)
            for w0 in (0.3, 0.03, 0.003)]
    assert errs[2] < 1e-2 and errs[2] < errs[1] < errs[0]


# ------------------------------------------------------------- the integrator
def test_band_limited_integrator_is_one_over_j_omega_above_its_corner_and_zero_at_dc():
    w0 = 2 * math.pi * 0.15
    A, B, C = velocity_estimator(w0)
    for w in w0 * np.array([200.0, 1e3, 1e4]):
        H = (C @ np.linalg.solve(1j * w * np.eye(2) - A, B))[0, 0]
        assert abs(H * 1j * w - 1.0) < 1e-2
    assert abs((C @ np.linalg.solve(-A, B))[0, 0]) < 1e-12     # an offset integrates to 0
    assert np.max(np.linalg.eigvals(A).real) < 0


def test_skyhook_forces_follow_the_modal_velocities_of_the_paper_geometry():
    """Well above the corner, u = E diag(c) v_m with v_m from the body's true velocities:
    bounce (ż1+ż2)/2, pitch at the bogies (ż2-ż1)/2 = L_b θ̇, bending at the bogies
    Y(l1) q̇1 with Y(l1) = 0.687276 (DESIGN.md's reference figure) and E = [[1,-1,1],[1,1,1]]."""
    sys = systems(load_model(), default_parameters())
    gains = SkyhookGains(3.0e4, 7.0e4, 2.0e4, corner_hz=0.005)
    ctrl = skyhook_controller(sys, gains)
    veh = skyhook_vehicle(sys)
    st = list(sys.states)
    iz1, iz2, iq = (st.index(s) for s in ("z1_dot", "z2_dot", "q1_dot"))
    n = len(st)
    for f in (1.5, 4.0, 8.5):
        s = 2j * math.pi * f
        # the open vehicle driven by wheel 1 (rate and displacement), u = 0
        x = np.linalg.solve(s * np.eye(n) - veh.A, veh.B1[:, 0] * s + veh.B2[:, 0])
        y = veh.C1 @ x
        u = ctrl.C @ np.linalg.solve(s * np.eye(ctrl.n_states) - ctrl.A, ctrl.B @ y)
        vb, vp, vq = (x[iz1] + x[iz2]) / 2, (x[iz2] - x[iz1]) / 2, 0.687276 * x[iq]
        want = np.array([gains.c_bounce * vb - gains.c_pitch * vp + gains.c_bend * vq,
                         gains.c_bounce * vb + gains.c_pitch * vp + gains.c_bend * vq])
        assert np.abs(u - want).max() < 1e-2 * np.abs(want).max(), f


def test_two_accelerometers_cannot_separate_bounce_and_bending():
    sys = systems(load_model(), default_parameters())
    with pytest.raises(DesignError, match="az_center"):
        skyhook_controller(sys, DEFAULT_GAINS, sensors=("az_front", "az_rear"))
    with pytest.raises(ParameterError, match="accelerometer"):
        skyhook_controller(sys, DEFAULT_GAINS, sensors=("az_front", "az_rear", "travel_front"))
    with pytest.raises(ParameterError, match="skyhook.c_pitch"):
        SkyhookGains(1e5, -1.0, 1e5, 0.1)


# ------------------------------------------------------------- the E6 car, exact plant
def test_shipped_skyhook_holds_the_hard_limits_and_is_reached_by_a_retune():
    params = default_parameters()
    shipped = evaluate_skyhook(params)
    assert shipped.held >= 0.0, shipped.margins
    assert shipped.max_error < 1e-6
    assert shipped.controller.n_states == 6 and not np.any(shipped.controller.D)
    assert shipped.controller.is_stable
    lines = []
    tuned = tune_skyhook(params, progress=lines.append)
    assert tuned.held >= 0.0
    # no worse than the shipped gains, and the shipped ones are not stale: 0.5 point
    assert abs(tuned.headline - shipped.headline) < 5e-3, (tuned.gains, shipped.gains)
    # the skyhook helps, but is far from the LQG's targets
    assert 30.0 < shipped.improvement["az_center"] < 60.0
    assert 20.0 < shipped.improvement["pitch_acc"] < 50.0
    assert set(HARD_LIMITS) <= set(shipped.margins)


def test_skyhook_on_the_lqg_sensor_override_equals_the_built_vehicle():
    """Loading the three accelerometers as the parameter set's sensors gives the same
    exact-plant figures as the vehicle the skyhook builds from C2 rows; and both are the
    loop assembled independently: tests/reference.py's vehicle (written from the physics,
    its accelerometer rows its own) closed by the skyhook's matrices by hand, with the
    delays exact by lagged covariances (no select_sensors, no close_loop, no exact_rms)."""
    import reference
    params = load_parameters(overrides=["lqg.sensors=az_front,az_rear,az_center"])
    sys = systems(load_model(), params)
    ctrl = skyhook_controller(sys)
    got = exact_rms(sys.exact_vehicle(), sys.track, ctrl, params.lqg.sensor_noise)
    # the ideal actuator, as the hand loop below has (the judge's 20 Hz lag is tested in
    # test_run.py against its own hand composition)
    want = evaluate_skyhook(load_parameters(overrides=["actuator_bandwidth_hz=inf"]))
    by_hand = reference.closed_loop_exact_delay_rms(
        sys.values, ctrl, ("az_front", "az_rear", "az_center"), params.lqg.sensor_noise)
    assert set(by_hand) == set(want.rms)
    for k, v in want.rms.items():
        assert got[k] == pytest.approx(v, rel=1e-10), k
        assert by_hand[k] == pytest.approx(v, rel=1e-8), k
