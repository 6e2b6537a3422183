"""Tests of flexrail.runtime.report.track_report (exact versus Padé wheel delays, eqs 16-19).

Every figure of the report is checked against a source that shares no code with the
runtime: tests/reference.py (a hand-coded vehicle, its own shaping filter and Padé
cascade, and a lagged-covariance closed form of the exact-delay RMS); the factorial
closed form of the [n/n] Padé coefficients and ``control.pade``; the closed forms of
(17) and of the free-free bending frequency.  The last tests change the generator's
track spectrum and check that the report, the exact-delay evaluation and the figures of
``flexrail run`` all follow it.
"""

from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

import reference
from conftest import generated
from flexrail.cli import main
from flexrail.errors import OptionError, ParameterError
from flexrail.params import load_parameters
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.report.track_report import (format_track_report, pade_phase_error,
                                                  track_report)

OUTPUTS = reference.PERFORMANCE_OUTPUTS
MAX_ORDER = 20                    # flexrail.params.MAX_PADE_ORDER: the report searches to it


@pytest.fixture(scope="module")
def default():
    params = load_parameters()                       # E6, 300 km/h, FRA6
    return params, params.symbol_values(), track_report(params)


@pytest.fixture(scope="module")
def track():
    return systems(load_model(), load_parameters()).track


# ---------------------------------------------------------------- independent figures
def reference_pade_rms(values, order: int) -> dict[str, float]:
    """Passive RMS of the reference's complete system of Padé order n (scipy Lyapunov)."""
    ref = reference.complete_system(values, modes=1, pade_order=order)
    P = scipy.linalg.solve_continuous_lyapunov(ref["A"], -ref["W"] * ref["B1"] @ ref["B1"].T)
    return dict(zip(OUTPUTS, np.sqrt(np.diag(ref["C2"] @ P @ ref["C2"].T))))


def reference_errors(values, orders) -> dict[int, dict[str, float]]:
    """(RMS_Padé - RMS_exact)/RMS_exact from the reference alone."""
    exact = reference.exact_delay_rms(values)
    return {n: {o: r / exact[o] - 1.0 for o, r in reference_pade_rms(values, n).items()}
            for n in orders}


def needed_order(errors, tolerance=0.01):
    """The report's definition applied to independent figures: the smallest n such that
    every order from n to the highest searched is within the tolerance on every output."""
    needed = None
    for n in sorted(errors, reverse=True):
        if max(abs(e) for e in errors[n].values()) >= tolerance:
            break
        needed = n
    return needed


def factorial_coefficients(n: int) -> list[Fraction]:
    """c_i = (2n - i)! n! / ((2n)! i! (n - i)!): D(p) = Σ c_i p^i, N(p) = D(-p)."""
    f = math.factorial
    return [Fraction(f(2 * n - i) * f(n), f(2 * n) * f(i) * f(n - i)) for i in range(n + 1)]


def wrapped(deg):
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


# ---------------------------------------------------------------- phase error
@pytest.mark.parametrize("order", range(1, 9))
@pytest.mark.parametrize("tau", [0.03, 0.21, 0.24, 1.7])
def test_pade_phase_error_equals_factorial_closed_form_and_control_pade(track, order, tau):
    w = np.linspace(0.0, 200.0, 801)
    got = pade_phase_error(track, tau, order, w)
    assert got.shape == w.shape and np.all((got > -180.0) & (got <= 180.0))
    x = w * tau
    c = np.array([float(v) for v in factorial_coefficients(order)])
    # N(jx) = D(-jx) = conj D(jx): the approximant's phase is -2 arg D(jx)
    closed = np.degrees(-2.0 * np.angle(np.polyval(c[::-1], 1j * x)) + x)
    np.testing.assert_allclose(wrapped(got - closed), 0.0, atol=1e-8)
    num, den = control.pade(tau, order)
    pc = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    np.testing.assert_allclose(wrapped(got - np.degrees(np.angle(pc) + w * tau)), 0.0,
                               atol=1e-7)


def test_pade_phase_error_of_order_one_is_minus_two_arctan(track):
    # [1/1]: (1 - p/2)/(1 + p/2), phase -2 atan(ωτ/2)
    w = np.linspace(0.0, 30.0, 301)
    got = pade_phase_error(track, 0.21, 1, w)
    np.testing.assert_allclose(wrapped(got - np.degrees(-2 * np.arctan(0.105 * w) + 0.21 * w)),
                               0.0, atol=1e-9)


# ---------------------------------------------------------------- the report
def test_report_delays_are_those_of_eq_17(default):
    params, values, rep = default
    V, Lw, Lb = values["V"], values["Lw"], values["Lb"]
    np.testing.assert_allclose(rep.delays, [2 * Lw / V, 2 * Lb / V, (2 * Lw + 2 * Lb) / V],
                               rtol=1e-14)
    # E6 at 300 km/h (Lw = 1.25 m, Lb = 8.75 m): 30, 210 and 240 ms
    np.testing.assert_allclose(rep.delays, [0.03, 0.21, 0.24], rtol=1e-14)


def test_report_exact_rms_equals_lagged_covariance_closed_form(default):
    params, values, rep = default
    exact = reference.exact_delay_rms(values)
    for o in OUTPUTS:
        assert rep.exact_rms[o] == pytest.approx(exact[o], rel=1e-8), o
        assert 0.0 <= rep.exact_rms_error[o] < 1e-8, o
    assert rep.outputs == OUTPUTS


def test_report_pade_rms_and_errors_equal_the_reference_pade_models(default):
    params, values, rep = default
    assert rep.orders == (1, 2, 3, 4, 5, 6)
    errors = reference_errors(values, rep.orders)
    for n in rep.orders:
        pade = reference_pade_rms(values, n)
        for o in OUTPUTS:
            assert rep.pade_rms[n][o] == pytest.approx(pade[o], rel=1e-9), (n, o)
            assert rep.relative_error[n][o] == pytest.approx(errors[n][o], abs=1e-8), (n, o)
    # the paper's order 2 at 300 km/h overstates the pitch acceleration by a third
    assert errors[2]["pitch_acc"] > 0.25


def test_required_order_is_what_the_independent_sources_need(default):
    params, values, rep = default
    errors = reference_errors(values, range(1, MAX_ORDER + 1))
    needed = needed_order(errors)
    assert rep.max_order_searched == MAX_ORDER
    assert rep.required_order == needed
    assert rep.required_order_error == pytest.approx(max(
        abs(e) for n in range(needed, MAX_ORDER + 1) for e in errors[n].values()), abs=1e-8)


@pytest.mark.parametrize("speed_kmh, spectrum", [(80, "FRA4"), (360, "GERMAN_HIGH")])
def test_report_at_other_speeds_and_tracks_equals_the_reference(speed_kmh, spectrum):
    params = load_parameters(overrides=[f"speed_kmh={speed_kmh}", f"spectrum={spectrum}"])
    values = params.symbol_values()
    rep = track_report(params, orders=(2, 4), max_order=4)
    exact = reference.exact_delay_rms(values)
    errors = reference_errors(values, (1, 2, 3, 4))
    assert rep.max_order_searched == 4 and rep.required_order == needed_order(errors)
    for o in OUTPUTS:
        assert rep.exact_rms[o] == pytest.approx(exact[o], rel=1e-8), o
        for n in (2, 4):
            assert rep.relative_error[n][o] == pytest.approx(errors[n][o], abs=1e-8), (n, o)


def test_phase_errors_are_at_the_coupled_bending_frequency(default, track):
    params, values, rep = default
    # the coupled frequency is a natural frequency of the reference vehicle, the one
    # nearest the free-free body's (the others are below 5 Hz)
    freqs = np.abs(np.linalg.eigvals(reference.vehicle_state_space(values)["A"])) / (2 * np.pi)
    uncoupled = reference.bending_modes(values)["omega"][0] / (2 * np.pi)
    nearest = freqs[np.argmin(np.abs(freqs - uncoupled))]
    assert rep.bending_frequency_hz == pytest.approx(nearest, rel=1e-9)
    x = 2 * np.pi * rep.bending_frequency_hz * np.array(rep.delays)
    for n in rep.orders:
        c = np.array([float(v) for v in factorial_coefficients(n)])
        closed = np.degrees(-2.0 * np.angle(np.polyval(c[::-1], 1j * x)) + x)
        np.testing.assert_allclose(wrapped(np.array(rep.phase_error_deg[n]) - closed), 0.0,
                                   atol=1e-8)


@pytest.mark.parametrize("overrides", [[], ["EI=3.1e9", "L=26.0"]])
def test_uncoupled_bending_frequency_is_the_free_free_closed_form(overrides):
    params = load_parameters(overrides=overrides)
    values = params.symbol_values()
    rep = track_report(params, orders=(2,), max_order=2)
    closed = reference.bending_modes(values)["omega"][0] / (2 * np.pi)
    assert rep.uncoupled_bending_frequency_hz == pytest.approx(closed, rel=1e-10)
    if not overrides:
        # DESIGN.md's reference figure, and the generator's own ω in model.json
        assert rep.uncoupled_bending_frequency_hz == pytest.approx(8.5024, abs=5e-5)
        omega = load_model().document["modes"][0]["omega"]
        assert rep.uncoupled_bending_frequency_hz == pytest.approx(omega / (2 * np.pi),
                                                                   rel=1e-12)


def test_report_text_names_every_figure(default):
    params, values, rep = default
    text = format_track_report(rep)
    assert "300 km/h" in text and "FRA6" in text
    assert "zeta2 = 30.000 ms, zeta3 = 210.000 ms, zeta4 = 240.000 ms" in text
    assert f"order needed for 1 % on every output: {rep.required_order} " in text
    assert f"first bending: {rep.bending_frequency_hz:.4f} Hz coupled" in text
    for o in OUTPUTS:
        assert o in text
    rows = [line for line in text.splitlines() if re.match(r"^ [ *]\s+order \d+ ", line)]
    assert len(rows) == len(rep.orders)
    assert " *     order 2" in text            # the configured order is marked


# ---------------------------------------------------------------- CLI and loader
def _model_folder(tmp_path: Path, files) -> Path:
    from flexrail.emit import write
    out = tmp_path / "model"
    write(files, out)
    return out


def test_track_report_reads_a_model_folder_through_the_checked_loader(tmp_path, capsys):
    folder = _model_folder(tmp_path, generated(1, 2)[2])
    assert main(["track-report"]) == 0
    builtin = capsys.readouterr().out
    assert main(["track-report", "--model", str(folder)]) == 0
    theirs = capsys.readouterr().out
    assert f"(model: {folder})" in theirs
    assert builtin.splitlines()[1:] == theirs.splitlines()[1:]
    # an edited file is refused by the manifest check, in one line naming it
    path = folder / "flexrail_model.py"
    path.write_text(path.read_text().replace("N_MODES = 1", "N_MODES = 1  # edited"))
    assert main(["track-report", "--model", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "flexrail_model.py" in err and len(err.strip().splitlines()) == 1


def test_track_report_refuses_a_structure_the_model_was_not_generated_with(capsys):
    assert main(["track-report", "--set", "modes=2"]) == 2
    err = capsys.readouterr().err
    assert "'modes' = 2" in err and len(err.strip().splitlines()) == 1
    assert main(["track-report", "--model", "/nonexistent/flexrail-model"]) == 2
    assert "--model" in capsys.readouterr().err


@pytest.mark.parametrize("call, error, name", [
    (lambda t: track_report(load_parameters(), orders=()), OptionError, "orders"),
    (lambda t: track_report(load_parameters(), orders=(0,)), OptionError, "orders"),
    (lambda t: track_report(load_parameters(), orders=(2.5,)), OptionError, "orders"),
    (lambda t: track_report(load_parameters(), tolerance=1.5), OptionError, "tolerance"),
    (lambda t: track_report(load_parameters(), max_order=0), OptionError, "max_order"),
    (lambda t: pade_phase_error(t, 0.1, 0, [1.0]), ParameterError, "pade_order"),
    (lambda t: pade_phase_error(t, -0.1, 2, [1.0]), ParameterError, "tau"),
    (lambda t: pade_phase_error(t, 0.1, 2, [[1.0, np.nan]]), OptionError, "omega"),
])
def test_bad_inputs_raise_one_line_errors_naming_them(track, call, error, name):
    with pytest.raises(error, match=name) as info:
        call(track)
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------- the physics exists once
# The generator's track spectrum is changed: roughness ×4 and cut-off Ω_c ×2.  The
# spectrum keeps its form, so the changed generator at the default parameters must give
# what the unchanged physics (tests/reference.py) gives at Av' = 4 Av, Ω_c' = 2 Ω_c.
ROUGHER = {"Av": 4.0, "Omega_c": 2.0}


@pytest.fixture(scope="module")
def changed_model(tmp_path_factory):
    from flexrail.derive import track as derive_track
    from flexrail.derive.model import build_model
    from flexrail.derive.symbols import Omega_c
    from flexrail.emit import render_all

    original = derive_track.spatial_psd

    def changed():
        return 4 * original().subs(Omega_c, 2 * Omega_c)

    def clear():
        derive_track.shaping_filter.cache_clear()
        derive_track.track_model.cache_clear()

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(derive_track, "spatial_psd", changed)
        clear()
        try:
            files = render_all(build_model(load_parameters()))
        finally:
            mp.undo()
            clear()
    folder = _model_folder(tmp_path_factory.mktemp("changed"), files)
    params = load_parameters()
    values = params.symbol_values()
    rougher = {k: v * ROUGHER.get(k, 1.0) for k, v in values.items()}
    return load_model(folder), params, values, rougher


def test_the_changed_generator_changes_the_figures_materially(changed_model):
    _, _, values, rougher = changed_model
    before, after = reference.exact_delay_rms(values), reference.exact_delay_rms(rougher)
    # the gain alone doubles every RMS; the corner moves each by a further 3-16 %, far
    # beyond the tolerances below (1e-7 and finer)
    assert all(after[o] / (2.0 * before[o]) - 1.0 > 0.025 for o in OUTPUTS)


def test_track_report_follows_the_generators_filter(changed_model):
    model, params, _, rougher = changed_model
    rep = track_report(params, model, orders=(2, 6), max_order=6)
    exact = reference.exact_delay_rms(rougher)
    errors = reference_errors(rougher, range(1, 7))
    for o in OUTPUTS:
        assert rep.exact_rms[o] == pytest.approx(exact[o], rel=1e-8), o
        for n in (2, 6):
            assert rep.relative_error[n][o] == pytest.approx(errors[n][o], abs=1e-8), (n, o)
    assert rep.generated_check < 1e-9 and rep.required_order == needed_order(errors)


@pytest.mark.parametrize("method", ["lyapunov", "quadrature"])
def test_exact_delay_evaluation_follows_the_generators_filter(changed_model, method):
    from flexrail.runtime.plant.exact import exact_rms
    model, params, _, rougher = changed_model
    sys = systems(model, params)
    got = exact_rms(sys.exact_vehicle(), sys.track, method=method).rms
    exact = reference.exact_delay_rms(rougher)
    for o in OUTPUTS:
        assert got[o] == pytest.approx(exact[o], rel=1e-8), o


def test_run_figures_follow_the_generators_filter(changed_model):
    """Table III's passive column, the Padé design-model column and Fig. 4's spectra."""
    from flexrail.runtime.report.comparison import Settings, compare
    model, params, _, rougher = changed_model
    c = compare(params, model, Settings(duration=20.0, front_points=0, n_freq=200))
    exact = reference.exact_delay_rms(rougher)
    pade = reference_pade_rms(rougher, params.pade_order)
    for o in OUTPUTS:
        assert c.rms["passive"][o] == pytest.approx(exact[o], rel=1e-8), o
        assert c.pade2["passive"][o] == pytest.approx(pade[o], rel=1e-8), o
    # the exact-delay PSD of the passive vehicle from the reference and python-control:
    # |Σ_k T_k(jω) e^{-jωζ_k}|² S_t(ω), per Hz
    veh = reference.vehicle_state_space(rougher)
    w = 2 * np.pi * c.f_hz
    zero = np.zeros((len(OUTPUTS), 4))
    T = (1j * w * control.ss(veh["A"], veh["B1"], veh["C2"], zero).frequency_response(w).complex
         + control.ss(veh["A"], veh["B2"], veh["C2"], zero).frequency_response(w).complex)
    G = np.einsum("okw,kw->ow", T, np.exp(-1j * np.outer(reference.wheel_delays(rougher), w)))
    psd = np.abs(G) ** 2 * reference.track_psd(rougher, w) * 2 * np.pi
    for name in c.psd["passive"]:
        want = psd[OUTPUTS.index(name)]
        # where the four delayed wheels cancel (~1e-25 of the peak) only an absolute
        # tolerance makes sense
        np.testing.assert_allclose(c.psd["passive"][name], want, rtol=1e-8,
                                   atol=1e-12 * want.max(), err_msg=name)
    assert c.systems.W == pytest.approx(reference.track_state_space(rougher)["W"], rel=1e-13)
