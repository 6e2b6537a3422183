"""Tests of flexrail.runtime.delays (exact versus Padé wheel delays, eqs 16-19).

Each result is checked against a source that does not share its method:
a seeded time-domain simulation with exactly shifted wheel inputs; a closed form of the
exact-delay variance from lagged state covariances (Lyapunov + matrix exponential, no
frequency domain); the factorial closed form of the [n/n] Padé coefficients; the closed
form of the track variance; python-control's frequency response; the hand-coded
reference model (tests/reference.py) and the generated model.
"""

from __future__ import annotations

import math
from fractions import Fraction

import control
import numpy as np
import pytest
import scipy.linalg
from scipy import signal

import reference
from flexrail.errors import ParameterError
from flexrail.generated import flexrail_model as fm
from flexrail.params import load_parameters
from flexrail.runtime import delays

OUTPUTS = fm.OUTPUTS["C2"]


@pytest.fixture(scope="module")
def setup():
    params = load_parameters()                       # E6, 300 km/h, FRA6
    values = params.symbol_values()
    vehicle = fm.state_space(values)
    return params, values, vehicle


@pytest.fixture(scope="module")
def exact(setup):
    _, values, vehicle = setup
    return delays.exact_rms(vehicle, values)


# ---------------------------------------------------------------- independent sources
def lagged_covariance_rms(vehicle, values) -> np.ndarray:
    """Exact-delay RMS without any frequency domain.

    By linearity the output is y(t) = Σ_k y_k(t - ζ_k), y_k the response to z_w1 applied
    at wheel k alone.  Stack the shaping filter and four copies of the vehicle (copy k
    driven by the filter at wheel k); with P the stationary covariance of that stack,
    E[y_k(t + Δ) y_l(t)] = C_k e^{ÃΔ} P C_lᵀ for Δ ≥ 0, and
    E[y²] = Σ_kl E[y_k(t - ζ_k) y_l(t - ζ_l)] = Σ_kl R_kl(ζ_l - ζ_k).
    """
    V, Av, Om_c, Om_s = (values[k] for k in ("V", "Av", "Omega_c", "Omega_s"))
    a, b, W = V * Om_s, V * Om_c, math.pi * Av / (V * Om_s**2)
    zeta = [0.0, 2 * values["Lw"] / V, 2 * values["Lb"] / V,
            (2 * values["Lw"] + 2 * values["Lb"]) / V]
    A, B1, B2, C2 = (vehicle[k] for k in ("A", "B1", "B2", "C2"))
    n = A.shape[0]
    N = 2 + 4 * n
    At = np.zeros((N, N))
    At[:2, :2] = [[0.0, 1.0], [-a * b, -(a + b)]]
    Bt = np.zeros((N, 1))
    Bt[1, 0] = a * b
    C = []
    for k in range(4):
        blk = slice(2 + k * n, 2 + (k + 1) * n)
        At[blk, blk] = A
        At[blk, 0] = B2[:, k]        # z_w = filter state 1
        At[blk, 1] = B1[:, k]        # ż_w = filter state 2 (no γ feed-through: Bf[0] = 0)
        Ck = np.zeros((C2.shape[0], N))
        Ck[:, blk] = C2
        C.append(Ck)
    P = scipy.linalg.solve_continuous_lyapunov(At, -W * (Bt @ Bt.T))
    var = np.zeros(C2.shape[0])
    for k in range(4):
        for l in range(4):
            lag = zeta[l] - zeta[k]
            if lag >= 0:
                R = C[k] @ scipy.linalg.expm(At * lag) @ P @ C[l].T
            else:
                R = (C[l] @ scipy.linalg.expm(-At * lag) @ P @ C[k].T).T
            var += np.diag(R)
    return np.sqrt(var)


def simulate_exact_delays(vehicle, values, dt, duration, seed, warmup=20.0):
    """Outputs (n_out, N) of a simulation in which wheel k gets z_w1 shifted by ζ_k/dt steps.

    The shaping filter is discretised exactly with its white noise (Van Loan: the
    samples have the filter's exact statistics); the vehicle by first-order hold on
    (ż_w, z_w) (scipy cont2discrete 'foh'), run mode by mode with lfilter.
    """
    V, Av, Om_c, Om_s = (values[k] for k in ("V", "Av", "Omega_c", "Omega_s"))
    a, b, W = V * Om_s, V * Om_c, math.pi * Av / (V * Om_s**2)
    zeta = np.array([0.0, 2 * values["Lw"], 2 * values["Lb"],
                     2 * values["Lw"] + 2 * values["Lb"]]) / V
    shift = np.rint(zeta / dt).astype(int)
    assert np.allclose(shift * dt, zeta, rtol=0, atol=1e-12), "delays must be whole steps"
    n_keep, n_warm = int(round(duration / dt)), int(round(warmup / dt))
    n_run = n_warm + n_keep
    n_all = n_run + shift[-1]

    Af = np.array([[0.0, 1.0], [-a * b, -(a + b)]])
    Bf = np.array([[0.0], [a * b]])
    M = np.block([[-Af, W * Bf @ Bf.T], [np.zeros((2, 2)), Af.T]])
    E = scipy.linalg.expm(M * dt)
    Phi = E[2:, 2:].T
    Qd = Phi @ E[:2, 2:]
    noise = np.random.default_rng(seed).standard_normal((n_all, 2)) @ np.linalg.cholesky(
        0.5 * (Qd + Qd.T)).T
    mu, Vf = np.linalg.eig(Phi)                      # distinct real poles -a, -b
    eta = noise @ np.linalg.inv(Vf).T
    xf = np.stack([signal.lfilter([0.0, 1.0], [1.0, -m], eta[:, i]) for i, m in enumerate(mu)],
                  axis=1) @ Vf.T
    zw, zw_dot = xf[:, 0].real, xf[:, 1].real

    def wheel(x, k):            # sample j of wheel k = sample j - shift_k of wheel 1
        return x[shift[-1] - shift[k]: shift[-1] - shift[k] + n_run]

    U = [wheel(zw_dot, k) for k in range(4)] + [wheel(zw, k) for k in range(4)]
    B = np.hstack([vehicle["B1"], vehicle["B2"]])
    C = vehicle["C2"]
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((vehicle["A"], B, C, np.zeros((C.shape[0], 8))),
                                             dt, method="foh")
    mu, Vv = np.linalg.eig(Ad)
    G, H = np.linalg.solve(Vv, Bd), Cd @ Vv
    Y = Dd @ np.array(U)
    for i, m in enumerate(mu):
        if m.imag < 0:
            continue            # its conjugate carries it (factor 2 below)
        xi = signal.lfilter([0.0, 1.0], [1.0, -m], sum(G[i, j] * U[j] for j in range(8)))
        factor = 2.0 if m.imag > 0 else 1.0
        for o in range(C.shape[0]):
            Y[o] += factor * (H[o, i] * xi).real
    return Y[:, n_warm:]


# ---------------------------------------------------------------- exact RMS
def test_exact_rms_agrees_with_simulation_of_exactly_shifted_wheels(setup, exact):
    _, values, vehicle = setup
    Y = simulate_exact_delays(vehicle, values, dt=1e-3, duration=3000.0, seed=20240607)
    rms = np.sqrt(np.mean(Y**2, axis=1))
    # Standard error of each RMS from 60 batch means: the 3 % must be a real test.
    batches = np.mean(Y[:, : Y.shape[1] // 60 * 60].reshape(len(OUTPUTS), 60, -1) ** 2, axis=2)
    stderr = np.std(batches, axis=1, ddof=1) / math.sqrt(60) / np.mean(batches, axis=1) / 2
    assert np.all(stderr < 0.01), stderr
    for i, name in enumerate(OUTPUTS):
        assert rms[i] == pytest.approx(exact[name].rms, rel=0.03), name
    # ... and it tells the exact delays from the generated Padé order 2 (+34 % pitch).
    pade2 = delays.pade_rms(fm.complete_system(values))["pitch_acc"]
    assert abs(rms[OUTPUTS.index("pitch_acc")] / pade2 - 1.0) > 0.2


def test_exact_rms_equals_closed_form_from_lagged_covariances(setup, exact):
    _, values, vehicle = setup
    ref = lagged_covariance_rms(vehicle, values)
    for i, name in enumerate(OUTPUTS):
        assert exact[name].rms == pytest.approx(ref[i], rel=1e-9), name


@pytest.mark.parametrize("speed_kmh, spectrum", [(80, "FRA4"), (200, "GERMAN_LOW"),
                                                 (360, "GERMAN_HIGH")])
def test_exact_rms_equals_closed_form_at_other_speeds_and_tracks(speed_kmh, spectrum):
    values = load_parameters(overrides=[f"speed_kmh={speed_kmh}",
                                        f"spectrum={spectrum}"]).symbol_values()
    vehicle = fm.state_space(values)
    got = delays.exact_rms(vehicle, values)
    ref = lagged_covariance_rms(vehicle, values)
    for i, name in enumerate(OUTPUTS):
        assert got[name].rms == pytest.approx(ref[i], rel=1e-9), name
        assert got[name].error / got[name].rms < 1e-6


def test_quadrature_error_estimate_is_small_and_finite(exact):
    for name, (rms, err) in exact.items():
        assert math.isfinite(rms) and rms > 0, name
        assert 0 <= err < 1e-6 * rms, name


def test_quadrature_of_track_psd_alone_equals_closed_form(setup):
    # A "vehicle" with G ≡ 1 from wheel 1 and nothing from the others: (jω + 1)/(jω + 1).
    _, values, _ = setup
    unit = {"A": np.array([[-1.0]]), "B1": np.array([[1.0, 0, 0, 0]]),
            "B2": np.array([[1.0, 0, 0, 0]]), "C2": np.array([[1.0]])}
    got = delays.exact_rms(unit, values, outputs=("zw1",))["zw1"]
    Av, Om_c, Om_s = values["Av"], values["Omega_c"], values["Omega_s"]
    variance = math.pi * Av * Om_c / (2 * Om_s * (Om_s + Om_c))   # ∫0^∞ S(Ω) dΩ
    assert got.rms**2 == pytest.approx(variance, rel=1e-12)
    assert got.error < 1e-10 * got.rms


def test_shaping_filter_reproduces_temporal_psd(setup):
    _, values, _ = setup
    w = np.logspace(-2, 4, 301)
    W = math.pi * values["Av"] / (values["V"] * values["Omega_s"] ** 2)
    H = delays.shaping_filter_response(values, w)
    np.testing.assert_allclose(W * np.abs(H) ** 2 / math.pi,
                               reference.track_psd(values, w), rtol=1e-13)
    np.testing.assert_allclose(delays.temporal_psd(values, w), reference.track_psd(values, w),
                               rtol=1e-14)


# ---------------------------------------------------------------- frequency responses
def test_exact_frequency_response_matches_python_control(setup):
    _, values, vehicle = setup
    w = np.linspace(0.0, 400.0, 801)
    A, B1, B2, C2 = (vehicle[k] for k in ("A", "B1", "B2", "C2"))
    zero = np.zeros((C2.shape[0], 4))
    G1 = control.ss(A, B1, C2, zero).frequency_response(w).complex    # (out, 4, N)
    G2 = control.ss(A, B2, C2, zero).frequency_response(w).complex
    zeta = delays.wheel_delays(values)
    want = np.einsum("okw,kw->ow", 1j * w * G1 + G2, np.exp(-1j * np.outer(zeta, w)))
    got = delays.exact_frequency_response(vehicle, values, w)
    assert got.shape == (len(OUTPUTS), w.size)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_pade_response_approaches_exact_response_where_the_delays_are_short(setup):
    _, values, vehicle = setup
    exact = delays.exact_response_to_noise(vehicle, values, np.linspace(0.1, 20.0, 200))
    scale = np.abs(exact).max(axis=1, keepdims=True)
    errors = []
    for order in (2, 6, 12):
        combined = delays.assemble_complete_system(vehicle, values, order)
        pade = delays.pade_frequency_response(combined, np.linspace(0.1, 20.0, 200))
        errors.append(np.max(np.abs(pade - exact) / scale))
    # ωζ₄ ≤ 4.8 rad here: the [n/n] error falls like (ωζ)^(2n+1) / ((2n)!(2n+1)!)·(n!)².
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-8
    combined = fm.complete_system(values)
    low = np.linspace(0.01, 1.0, 50)                 # ωζ₄ ≤ 0.24: order 2 is enough
    np.testing.assert_allclose(delays.pade_frequency_response(combined, low),
                               delays.exact_response_to_noise(vehicle, values, low),
                               rtol=0, atol=2e-5 * scale.max())


# ---------------------------------------------------------------- Padé
def factorial_coefficients(n: int) -> list[Fraction]:
    f = math.factorial
    return [Fraction(f(2 * n - i) * f(n), f(2 * n) * f(i) * f(n - i)) for i in range(n + 1)]


@pytest.mark.parametrize("order", range(1, 13))
def test_pade_coefficients_of_control_generator_and_closed_form_agree(order):
    from flexrail.derive.track import pade_coefficients       # the generator's (SymPy)

    c = factorial_coefficients(order)
    num, den = pade_coefficients(order)
    assert [Fraction(int(x.p), int(x.q)) for x in den] == c
    assert [Fraction(int(x.p), int(x.q)) for x in num] == [ci * (-1) ** i
                                                           for i, ci in enumerate(c)]
    pnum, pden = control.pade(1.0, order)                      # descending, monic in s
    scale = float(c[order])
    np.testing.assert_allclose(np.asarray(pden)[::-1] * scale, [float(x) for x in c],
                               rtol=1e-13)
    np.testing.assert_allclose(np.asarray(pnum)[::-1] * scale,
                               [float(x) * (-1) ** i for i, x in enumerate(c)], rtol=1e-13)


@pytest.mark.parametrize("order", range(1, 7))
@pytest.mark.parametrize("tau", [0.03, 0.21, 0.24, 1.7])
def test_pade_phase_error_matches_factorial_closed_form(order, tau):
    w = np.linspace(0.0, 200.0, 2001)
    c = np.array([float(x) for x in factorial_coefficients(order)])
    x = w * tau
    # N(jx) = D(-jx) = conj D(jx): the approximant's phase is -2 arg D(jx).
    phase = -2.0 * np.angle(np.polyval(c[::-1], 1j * x))
    want = np.degrees(phase + x)
    got = delays.pade_phase_error(tau, order, w)
    assert np.all((got > -180.0) & (got <= 180.0))
    diff = (got - want + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(diff, 0.0, atol=1e-8)
    if order == 1:      # [1/1]: (1 - p/2)/(1 + p/2), phase -2 atan(x/2)
        d1 = (got - np.degrees(-2 * np.arctan(x / 2) + x) + 180.0) % 360.0 - 180.0
        np.testing.assert_allclose(d1, 0.0, atol=1e-8)


@pytest.mark.parametrize("form, orders", [("cascade", range(1, 21)), ("companion", range(1, 9))])
def test_pade_realisations_have_the_transfer_function_of_control_pade(form, orders):
    tau = 0.21
    s = 1j * np.linspace(0.0, 150.0, 61)
    for n in orders:
        A, B, C, D = delays.pade_delay(tau, n, form)
        num, den = control.pade(tau, n)
        want = np.polyval(num, s) / np.polyval(den, s)
        got = np.array([(C @ np.linalg.solve(si * np.eye(n) - A, B))[0, 0] + D for si in s])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=f"order {n}")


def test_cascade_assembly_reproduces_the_generated_complete_system(setup):
    _, values, vehicle = setup
    gen = fm.complete_system(values)
    ours = delays.assemble_complete_system(vehicle, values, fm.PADE_ORDER, form="cascade")
    for key in ("A", "B1", "B2", "C1", "D1", "C2", "D"):
        np.testing.assert_allclose(ours[key], gen[key], rtol=1e-12,
                                   atol=1e-12 * np.abs(gen[key]).max(initial=1.0), err_msg=key)
    assert ours["W"] == pytest.approx(gen["W"], rel=1e-14)


def test_numeric_assembly_rms_matches_generated_complete_system(setup):
    _, values, vehicle = setup
    gen = delays.pade_rms(fm.complete_system(values))
    for form in delays.PADE_FORMS:
        ours = delays.pade_rms(delays.assemble_complete_system(vehicle, values,
                                                               fm.PADE_ORDER, form))
        for name in OUTPUTS:
            assert ours[name] == pytest.approx(gen[name], rel=1e-9), (form, name)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 6, 8])
def test_numeric_assembly_rms_matches_hand_coded_reference(setup, order):
    _, values, vehicle = setup
    ref = reference.complete_system(values, modes=1, pade_order=order)
    ref_rms = delays.pade_rms(ref)
    ours = delays.pade_rms(delays.assemble_complete_system(vehicle, values, order))
    for name in OUTPUTS:
        assert ours[name] == pytest.approx(ref_rms[name], rel=1e-9), name


def reference_pade_rms(values, order: int) -> np.ndarray:
    """Stationary RMS of the hand-coded reference's complete system with Padé order n
    (scipy's Lyapunov solver; nothing of flexrail.runtime)."""
    ref = reference.complete_system(values, modes=1, pade_order=order)
    P = scipy.linalg.solve_continuous_lyapunov(ref["A"], -ref["W"] * ref["B1"] @ ref["B1"].T)
    return np.sqrt(np.diag(ref["C2"] @ P @ ref["C2"].T))


@pytest.fixture(scope="module")
def pade_errors(setup):
    """Relative error of the Padé-n RMS, from independent sources only: the reference's
    Padé model against the lagged-covariance closed form of the exact delays.  The
    figures asserted on it below (order 12 is the first within 1 %, order 2 overstates
    the pitch acceleration by > 25 %) are facts of these two computations, which share
    no code with the runtime; the runtime's track report must then say the same."""
    _, values, vehicle = setup
    exact = lagged_covariance_rms(vehicle, values)
    return {n: dict(zip(OUTPUTS, reference_pade_rms(values, n) / exact - 1.0))
            for n in range(1, 21)}


def test_pade_rms_converges_to_exact_rms(pade_errors):
    worst = {n: max(abs(e) for e in pade_errors[n].values()) for n in pade_errors}
    # Not monotone order by order for the accelerations (the bending peak at 8.4 Hz sits
    # at ωζ₃,₄ ≈ 11-13 rad, where low orders alternate in sign), but block by block:
    blocks = [max(worst[n] for n in rng) for rng in (range(1, 5), range(5, 9),
                                                     range(9, 13), range(13, 21))]
    assert blocks == sorted(blocks, reverse=True) and blocks[-1] < 0.01, blocks
    # Within 1 % on every output from order 12 on (and not at 11): what the report says.
    assert all(worst[n] < 0.01 for n in range(12, 21))
    assert worst[11] > 0.01
    for name in ("az_center", "pitch_acc"):
        assert abs(pade_errors[20][name]) < 0.005
    # The travels are dominated by the body modes (≤ 4 Hz) and converge monotonically.
    for name in ("travel_front", "travel_rear"):
        errs = [abs(pade_errors[n][name]) for n in range(1, 9)]
        assert errs == sorted(errs, reverse=True), (name, errs)


def test_default_pade_order_two_overstates_pitch_acceleration(pade_errors):
    # The paper's order 2 at 300 km/h: ζ₃, ζ₄ ≈ 0.2 s are far too long for it.
    assert pade_errors[2]["pitch_acc"] > 0.25
    assert abs(pade_errors[2]["az_center"]) < 0.05


# ---------------------------------------------------------------- report
def test_wheel_delays_and_bending_frequencies(setup):
    _, values, vehicle = setup
    np.testing.assert_allclose(delays.wheel_delays(values), [0.0, 0.03, 0.21, 0.24],
                               rtol=1e-14, atol=1e-16)
    assert delays.uncoupled_bending_frequency(values) == pytest.approx(8.5024, abs=5e-5)
    f = delays.bending_frequency(vehicle, fm.STATES)
    assert f == pytest.approx(8.5024, rel=0.02) and f != pytest.approx(8.5024, rel=1e-4)


def test_track_report_at_default_operating_point(setup, pade_errors):
    params, values, vehicle = setup
    rep = delays.track_report(params)
    assert rep.orders == (1, 2, 3, 4, 5, 6) and rep.outputs == OUTPUTS
    np.testing.assert_allclose(rep.delays, [0.03, 0.21, 0.24], rtol=1e-14)
    assert rep.generated_check < 1e-9
    # the order the independent sources need for 1 % on every output (12: see pade_errors)
    needed = min(n for n in pade_errors if all(abs(e) < 0.01 for e in
                                               pade_errors[n].values()))
    assert rep.required_order == needed == 12 and rep.required_order_error < 0.01
    assert rep.configured_order == 2 == rep.generated_order
    exact = dict(zip(OUTPUTS, lagged_covariance_rms(vehicle, values)))
    for n in rep.orders:
        pade = dict(zip(OUTPUTS, reference_pade_rms(values, n)))
        for o in OUTPUTS:
            assert rep.exact_rms[o] == pytest.approx(exact[o], rel=1e-6), o
            assert rep.pade_rms[n][o] == pytest.approx(pade[o], rel=1e-9), (n, o)
            assert rep.relative_error[n][o] == pytest.approx(pade_errors[n][o], abs=1e-6)
    # ζ₂ω = 1.6 rad: order 3 is already within 0.1°, ζ₄ω = 12.7 rad: order 6 is not.
    assert abs(rep.phase_error_deg[3][0]) < 0.1 and abs(rep.phase_error_deg[6][2]) > 10
    text = delays.format_track_report(rep)
    assert "300 km/h" in text and "order needed for 1 % on every output: 12" in text
    for o in OUTPUTS:
        assert o in text
    assert len(text.splitlines()) > 20


def test_track_report_refuses_a_model_with_other_modes():
    from flexrail.errors import ModelError

    with pytest.raises(ModelError, match="bending mode"):
        delays.track_report(load_parameters(overrides=["modes=2"]))


@pytest.mark.parametrize("call, name", [
    (lambda: delays.pade_delay(0.1, 0), "pade_order"),
    (lambda: delays.pade_delay(-0.1, 2), "tau"),
    (lambda: delays.pade_delay(0.1, 2, "balanced"), "form"),
    (lambda: delays.pade_phase_error(0.1, 2.5, [1.0]), "pade_order"),
    (lambda: delays.wheel_delays({"V": 10.0, "Lw": 1.0}), "Lb"),
    (lambda: delays.exact_frequency_response({}, {}, [[1.0, np.nan]]), "omega"),
])
def test_bad_inputs_raise_one_line_parameter_error(call, name):
    with pytest.raises(ParameterError, match=name) as info:
        call()
    assert "\n" not in str(info.value)
