"""Tests of flexrail.runtime.plant.simulate, each against an independent source.

Sources: python-control's own discrete-time simulation, closed-form variances of
first- and second-order systems, a long seeded simulation, numerical
integration of the spectra (scipy.integrate) and python-control's evalfr.
"""

from __future__ import annotations


import control
import numpy as np
import pytest
import scipy.integrate
from test_lqg import Q_DEFAULT, R_DEFAULT, half_car_plant

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.control.lqg import closed_loop, design_lqg
from flexrail.runtime.plant.simulate import (SimulationResult, analytic_psd, frequency_response,
                                             maxabs, simulate, simulation_rms, stationary_covariance,
                                             stationary_rms, welch_psd, zoh_discretise, zoh_response)

RHO = [1e-4, 1e-4, 1e-9, 1e-9]


@pytest.fixture(scope="module")
def plant():
    return half_car_plant()


@pytest.fixture(scope="module")
def design(plant):
    return design_lqg(plant, Q_DEFAULT, R_DEFAULT, rho=RHO)


@pytest.fixture(scope="module")
def active(plant, design):
    return closed_loop(plant, design)


@pytest.fixture(scope="module")
def long_runs(plant, design, active):
    """200 s at 1 kHz, passive and active, the same seed."""
    return {"passive": simulate(plant.passive_system(), plant.W, 200.0, 1e-3, seed=7),
            "active": simulate(active, design.noise_intensity, 200.0, 1e-3, seed=7)}


def _relative_error(y: np.ndarray, y_ref: np.ndarray) -> float:
    """Largest error of each output relative to that output's largest magnitude."""
    scale = np.max(np.abs(y_ref), axis=0)
    scale[scale == 0] = 1.0
    return float(np.max(np.abs(y - y_ref) / scale))


# ---- simulation versus python-control ---------------------------------------------------

def test_zoh_discretisation_equals_control_c2d(active):
    Ad, Bd = zoh_discretise(active.A, active.B, 1e-3)
    ref = control.c2d(active, 1e-3, "zoh")
    np.testing.assert_allclose(Ad, ref.A, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(Bd, ref.B, rtol=1e-14, atol=1e-15 * np.abs(ref.B).max())


@pytest.mark.parametrize("duration, dt", [(20.0, 1e-3), (3.0, 2e-3), (0.1, 1e-3)])
def test_simulation_equals_control_forced_response_on_c2d_system(active, design, duration, dt):
    res = simulate(active, design.noise_intensity, duration, dt, seed=3)
    ref = control.forced_response(control.c2d(active, dt, "zoh"), res.t, res.inputs.T)
    assert _relative_error(res.outputs, ref.outputs.T) < 1e-9
    assert res.output_names == tuple(active.output_labels)


@pytest.mark.parametrize("block", [1, 3, 16, 64])
def test_zoh_response_with_initial_state_equals_forced_response_for_any_block(active, block):
    rng = np.random.default_rng(11)
    U = rng.standard_normal((4001, active.ninputs))
    x0 = rng.standard_normal(active.nstates) * 1e-3
    T = np.arange(U.shape[0]) * 1e-3
    ref = control.forced_response(control.c2d(active, 1e-3, "zoh"), T, U.T, X0=x0)
    y = zoh_response(active, U, 1e-3, x0=x0, block=block)
    assert _relative_error(y, ref.outputs.T) < 1e-9


def test_simulation_of_passive_system_equals_forced_response(plant):
    passive = plant.passive_system()
    res = simulate(passive, plant.W, 10.0, 1e-3, seed=5)
    ref = control.forced_response(control.c2d(passive, 1e-3, "zoh"), res.t, res.inputs[:, 0])
    assert _relative_error(res.outputs, ref.outputs.T) < 1e-9


def test_simulation_noise_is_seeded_with_variance_W_over_dt(design, active):
    a = simulate(active, design.noise_intensity, 50.0, 1e-3, seed=1)
    b = simulate(active, design.noise_intensity, 50.0, 1e-3, seed=1)
    c = simulate(active, design.noise_intensity, 50.0, 1e-3, seed=2)
    np.testing.assert_array_equal(a.outputs, b.outputs)
    assert not np.array_equal(a.inputs, c.inputs)
    expected = np.diag(design.noise_intensity) / 1e-3
    np.testing.assert_allclose(np.var(a.inputs, axis=0), expected, rtol=0.03)
    assert a.t[0] == 0.0 and a.t[-1] == pytest.approx(50.0) and len(a.t) == 50001


# ---- stationary statistics ------------------------------------------------------------

def test_lyapunov_variance_of_first_and_second_order_systems_is_closed_form():
    a, W = 3.0, 0.7
    rms = stationary_rms(([[-a]], [[1.0]], [[1.0]], [[0.0]]), W)
    assert rms["y[0]"] == pytest.approx(np.sqrt(W / (2 * a)), rel=1e-12)
    w, z = 2 * np.pi * 1.5, 0.05                     # x'' + 2 z w x' + w^2 x = noise
    osc = control.ss([[0, 1], [-w * w, -2 * z * w]], [[0], [1]], [[1, 0], [0, 1]], 0,
                     inputs=["w"], outputs=["x", "v"])
    rms = stationary_rms(osc, W)
    assert rms["x"] == pytest.approx(np.sqrt(W / (4 * z * w ** 3)), rel=1e-10)
    assert rms["v"] == pytest.approx(np.sqrt(W / (4 * z * w)), rel=1e-10)


@pytest.mark.parametrize("which", ["passive", "active"])
def test_lyapunov_rms_matches_200s_seeded_simulation_within_5_percent(
        plant, design, active, long_runs, which):
    # The sampling error of a 200 s RMS is not small here: from the analytic PSD,
    # std(rms)/rms = sqrt(int G^2 df / T) / (2 var) is 1.6-2.2 % for these outputs, so
    # 5 % is ~2.5 sigma; over 12 seeds the largest deviation was 4.3 %. Seeded, hence
    # deterministic; the tighter tests of the Lyapunov solution are the closed forms
    # above and the PSD integrals below.
    sys_, W = (plant.passive_system(), plant.W) if which == "passive" else \
        (active, design.noise_intensity)
    exact = stationary_rms(sys_, W)
    simulated = simulation_rms(long_runs[which])
    for name in plant.performance + ("u1", "u2"):
        if exact[name] == 0.0:
            assert simulated[name] == 0.0
            continue
        assert simulated[name] == pytest.approx(exact[name], rel=0.05), name


def test_active_suspension_improves_the_weighted_cost(plant, design, active):
    passive = stationary_rms(plant.passive_system(), plant.W)
    act = stationary_rms(active, design.noise_intensity)
    def cost(r):
        z = np.array([r[n] for n in plant.performance])
        return z @ np.diag(np.diag(Q_DEFAULT)) @ z
    assert cost(act) < cost(passive)


def test_stationary_covariance_selects_outputs_by_name(active, design):
    cov = stationary_covariance(active, design.noise_intensity, outputs=["u2", "az_center"])
    assert cov.output_names == ("u2", "az_center")
    full = stationary_covariance(active, design.noise_intensity)
    i, j = full.output_names.index("u2"), full.output_names.index("az_center")
    np.testing.assert_allclose(cov.output, full.output[np.ix_([i, j], [i, j])], rtol=1e-12)
    assert cov.state.shape == (active.nstates, active.nstates)


def test_white_noise_feedthrough_raises_infinite_rms_naming_the_output():
    sys_ = control.ss([[-1.0]], [[1.0]], [[1.0], [1.0]], [[0.0], [0.5]],
                      inputs=["w"], outputs=["clean", "noisy"])
    with pytest.raises(DesignError, match=r"\['noisy'\].*infinite"):
        stationary_rms(sys_, 1.0)
    assert stationary_rms(sys_, 1.0, outputs=["clean"])["clean"] == pytest.approx(0.5 ** 0.5)


def test_unstable_system_has_no_stationary_covariance():
    with pytest.raises(DesignError, match="not asymptotically stable"):
        stationary_rms(([[0.1]], [[1.0]], [[1.0]], [[0.0]]), 1.0)


# ---- spectra and frequency responses -----------------------------------------------------

@pytest.mark.parametrize("output", ["az_center", "pitch_acc", "travel_front", "u1"])
def test_analytic_psd_integrates_to_lyapunov_variance(active, design, output):
    variance = stationary_rms(active, design.noise_intensity)[output] ** 2
    G = lambda f: analytic_psd(active, design.noise_intensity, output, None, f)[0]
    # on a log axis up to 1e7 Hz: accelerations fall only as 1/f^2, the rest is < 1e-8
    total = scipy.integrate.quad(G, 0.0, 1e-3)[0]
    edges = np.log([1e-3, 0.3, 1.0, 3.0, 10.0, 30.0, 1e3, 1e7])
    total += sum(scipy.integrate.quad(lambda s: G(np.exp(s)) * np.exp(s), lo, hi,
                                      limit=200, epsrel=1e-10)[0]
                 for lo, hi in zip(edges[:-1], edges[1:]))
    assert total == pytest.approx(variance, rel=1e-6)


def test_analytic_psd_of_uncorrelated_inputs_adds_up(active, design):
    f = np.linspace(0.1, 30.0, 50)
    names = list(active.input_labels)
    total = analytic_psd(active, design.noise_intensity, "u1", None, f)
    parts = sum(analytic_psd(active, design.noise_intensity, "u1", [n], f) for n in names)
    np.testing.assert_allclose(parts, total, rtol=1e-10)


def test_analytic_psd_is_2_W_abs_H_squared(plant):
    passive = plant.passive_system()
    f = np.array([0.3, 1.0, 5.0])
    H = np.array([control.evalfr(passive["az_center", "gamma"], 2j * np.pi * fk) for fk in f])
    G = analytic_psd(passive, plant.W, "az_center", ["gamma"], f)
    np.testing.assert_allclose(G, 2 * plant.W[0, 0] * np.abs(H) ** 2, rtol=1e-10)


@pytest.mark.parametrize("which, output", [("passive", "az_center"), ("active", "travel_rear"),
                                           ("active", "u2")])
def test_welch_psd_integrates_to_sample_variance(long_runs, which, output):
    res = long_runs[which]
    y = res.output(output)
    # rectangular, non-overlapping segments: Parseval makes the sum exact
    spec = welch_psd(res, output, nperseg=10000, window="boxcar", noverlap=0)
    df = spec.f_hz[1] - spec.f_hz[0]
    segments = y[:len(y) // 10000 * 10000].reshape(-1, 10000)
    assert np.sum(spec.psd) * df == pytest.approx(np.mean(np.var(segments, axis=1)), rel=1e-9)
    assert np.sum(spec.psd) * df == pytest.approx(np.var(y), rel=0.01)
    # the default Hann window weights each segment's middle: a statistical 1-2 %
    spec = welch_psd(res, output, nperseg=8192)
    area = scipy.integrate.trapezoid(spec.psd, spec.f_hz)
    assert area == pytest.approx(np.var(y), rel=0.03)
    assert spec.name == output and spec.f_hz[-1] == pytest.approx(500.0)


def test_welch_psd_follows_analytic_psd_where_the_response_is_strong(plant, long_runs):
    spec = welch_psd(long_runs["passive"], "az_center", nperseg=8192)
    band = (spec.f_hz > 0.5) & (spec.f_hz < 5.0)
    G = analytic_psd(plant.passive_system(), plant.W, "az_center", None, spec.f_hz[band])
    ratio = scipy.integrate.trapezoid(spec.psd[band], spec.f_hz[band]) / \
        scipy.integrate.trapezoid(G, spec.f_hz[band])
    assert ratio == pytest.approx(1.0, rel=0.1)


def test_frequency_response_equals_control_evalfr_by_name(active):
    f = np.array([0.2, 1.0, 7.5])
    H = frequency_response(active, "theta_az_front", "u1", f)
    i, o = active.input_labels.index("theta_az_front"), active.output_labels.index("u1")
    ref = [control.evalfr(active, 2j * np.pi * fk)[o, i] for fk in f]
    np.testing.assert_allclose(H, ref, rtol=1e-10)


def test_unknown_signal_names_raise_parameter_error(active, design):
    with pytest.raises(ParameterError, match="'output_name' = 'nope'"):
        frequency_response(active, "gamma", "nope", [1.0])
    with pytest.raises(ParameterError, match="'input_names' = 'nope'"):
        analytic_psd(active, design.noise_intensity, "u1", ["nope"], [1.0])


# ---- record statistics and argument checks -----------------------------------------------

def test_simulation_rms_and_maxabs_of_a_known_signal():
    t = np.arange(100000) * 1e-4
    y = np.column_stack([3.0 * np.sin(2 * np.pi * 10 * t), -2.0 * np.ones_like(t)])
    res = SimulationResult(t, y, ("sine", "const"), np.zeros((len(t), 1)), ("w",))
    assert simulation_rms(res)["sine"] == pytest.approx(3.0 / np.sqrt(2), rel=1e-9)
    assert simulation_rms(res)["const"] == pytest.approx(2.0)
    assert maxabs(res) == pytest.approx({"sine": 3.0, "const": 2.0}, rel=1e-6)


@pytest.mark.parametrize("kwargs, name", [
    ({"noise_intensity": np.eye(2)}, "noise_intensity"),
    ({"noise_intensity": -1.0}, "noise_intensity"),
    ({"dt": 0.0}, "dt"),
    ({"duration": -1.0}, "duration"),
])
def test_bad_simulation_arguments_raise_parameter_error(plant, kwargs, name):
    args = {"noise_intensity": plant.W, "duration": 1.0, "dt": 1e-3, "seed": 0} | kwargs
    with pytest.raises(ParameterError, match=f"parameter '{name}'"):
        simulate(plant.passive_system(), **args)
