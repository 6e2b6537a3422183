"""Tests of flexrail.runtime.report.comfort against values from independent sources."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from flexrail.runtime.report.comfort import (
    ComfortIndices,
    comfort_from_psd,
    iso2631_weighted_rms_from_psd,
    iso2631_weighted_rms_from_signal,
    sperling_weighting,
    sperling_wz_from_psd,
    sperling_wz_from_signal,
    wk_magnitude,
    wk_transfer_function,
)

# ISO 2631-1:1997 Table 3, weighting Wk (factor x 1000), nominal one-third-octave
# centre frequencies 0.1 ... 400 Hz. Tabulated to 3 significant figures.
ISO_F = (0.1, 0.125, 0.16, 0.2, 0.25, 0.315, 0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6,
         2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0, 10.0, 12.5, 16.0, 20.0, 25.0, 31.5,
         40.0, 50.0, 63.0, 80.0, 100.0, 125.0, 160.0, 200.0, 250.0, 315.0, 400.0)
ISO_WK_X1000 = (31.2, 48.6, 79.0, 121, 182, 263, 352, 418, 459, 477, 482, 484, 494,
                531, 631, 804, 967, 1039, 1054, 1036, 988, 902, 768, 636, 513, 405,
                314, 246, 186, 132, 88.7, 54.0, 28.5, 15.2, 7.90, 3.98, 1.95)
TABLE_RTOL = 0.01   # 3-significant-figure rounding is <= 0.4 %; 1 % margin
WK_AT = dict(zip(ISO_F, (w / 1000.0 for w in ISO_WK_X1000)))


def sperling_original(amp_ms2: float, f: float) -> float:
    """Sperling's index of one harmonic, vertical: 3.57 (a^3 F(f)/f)^0.1, a in m/s^2
    (= 0.896 (a^3 F/f)^0.1 with a in cm/s^2), F piecewise 0.325 f^2 | 400/f^2 | 1."""
    ff = 0.325 * f**2 if f < 5.9 else (400.0 / f**2 if f < 20.0 else 1.0)
    return 3.57 * (amp_ms2**3 / f * ff) ** 0.1


def b_reference(f: float) -> float:
    """Vertical Sperling weighting written out independently of the module."""
    return 0.588 * math.sqrt((1.911 * f * f + (0.25 * f * f) ** 2)
                             / ((1 - 0.277 * f * f) ** 2 + (1.563 * f - 0.0368 * f**3) ** 2))


def tones(amps, freqs, fs=1000.0, duration=40.0, offset=0.0):
    t = np.arange(int(round(fs * duration))) / fs
    a = offset + sum(A * np.sin(2 * np.pi * f * t + 0.3 * k)
                     for k, (A, f) in enumerate(zip(amps, freqs)))
    return t, a


def periodogram(t, a):
    return signal.periodogram(a, fs=1.0 / (t[1] - t[0]), window="boxcar",
                              detrend=False, scaling="density")


# ----------------------------------------------------------------------- ISO 2631-1 Wk

def test_wk_magnitude_matches_iso2631_table():
    got = wk_magnitude(np.array(ISO_F))
    np.testing.assert_allclose(got, np.array(ISO_WK_X1000) / 1000.0, rtol=TABLE_RTOL)


def test_wk_transfer_function_is_python_control_and_matches_table():
    h = wk_transfer_function()
    assert h.ninputs == 1 and h.noutputs == 1 and h.isctime()
    poles = h.poles()
    assert poles.size == 8 and np.all(poles.real < 0)
    for f in (0.5, 1.0, 4.0, 8.0, 16.0, 80.0):
        assert abs(h(2j * np.pi * f)) == pytest.approx(WK_AT[f], rel=TABLE_RTOL)


@pytest.mark.parametrize("f", [1.0, 4.0, 6.3, 16.0])
def test_weighted_rms_of_sine_from_signal(f):
    amp = 0.3
    t, a = tones([amp], [f])
    assert iso2631_weighted_rms_from_signal(t, a) == pytest.approx(
        amp / math.sqrt(2) * WK_AT[f], rel=0.015)


def test_weighted_rms_ignores_constant_offset():
    t, a = tones([0.3], [4.0], offset=9.81)
    assert iso2631_weighted_rms_from_signal(t, a) == pytest.approx(
        0.3 / math.sqrt(2) * WK_AT[4.0], rel=0.015)


@pytest.mark.parametrize("f", [1.0, 4.0, 6.3, 16.0])
def test_weighted_rms_of_sine_from_psd(f):
    amp = 0.3
    fp, g = periodogram(*tones([amp], [f]))
    assert iso2631_weighted_rms_from_psd(fp, g) == pytest.approx(
        amp / math.sqrt(2) * WK_AT[f], rel=0.015)
    # analytic narrow band carrying the mean square amp^2/2 around f
    fb = np.linspace(f - 0.01, f + 0.01, 201)
    gb = np.full_like(fb, amp**2 / 2 / 0.02)
    assert iso2631_weighted_rms_from_psd(fb, gb) == pytest.approx(
        amp / math.sqrt(2) * WK_AT[f], rel=0.015)


# ------------------------------------------------------------------------- Sperling

def test_sperling_weighting_peaks_between_5_and_6_hz():
    f = np.linspace(0.1, 40.0, 20000)
    b = sperling_weighting(f)
    assert 5.0 <= f[np.argmax(b)] <= 6.0
    np.testing.assert_allclose(sperling_weighting(f[::997]),
                               [b_reference(x) for x in f[::997]], rtol=1e-12)


@pytest.mark.parametrize("f", [1.0, 2.0, 4.0, 7.0, 10.0])
def test_sperling_single_tone_matches_sperling_formula(f):
    amp = 0.4
    t, a = tones([amp], [f], fs=200.0, duration=20.0)
    energy = sperling_wz_from_signal(t, a)
    assert sperling_wz_from_signal(t, a, summation="cubic") == pytest.approx(energy, rel=1e-9)
    assert energy == pytest.approx(sperling_original(amp, f), rel=0.025)


def test_sperling_two_tone_psd_and_signal_agree():
    amps, freqs = (0.2, 0.5), (2.0, 5.0)
    t, a = tones(amps, freqs, fs=200.0, duration=30.0)
    expected = sum((100 * A * b_reference(f)) ** 2 for A, f in zip(amps, freqs)) ** 0.15
    wz_sig = sperling_wz_from_signal(t, a)
    fp, g = periodogram(t, a)
    assert wz_sig == pytest.approx(expected, rel=1e-9)
    assert sperling_wz_from_psd(fp, g) == pytest.approx(wz_sig, rel=1e-9)
    fw, gw = signal.welch(a, fs=200.0, nperseg=2000)
    assert sperling_wz_from_psd(fw, gw) == pytest.approx(wz_sig, rel=0.02)
    cubic = sum((100 * A * b_reference(f)) ** 3 for A, f in zip(amps, freqs)) ** 0.1
    assert sperling_wz_from_signal(t, a, summation="cubic") == pytest.approx(cubic, rel=1e-9)


def test_psd_and_signal_forms_agree_for_broadband_record():
    fs = 200.0
    t = np.arange(int(300 * fs)) / fs
    b, a_ = signal.butter(4, [0.5, 20.0], btype="band", fs=fs)
    a = signal.lfilter(b, a_, np.random.default_rng(7).normal(size=t.size))
    fp, g = periodogram(t, a)
    assert sperling_wz_from_signal(t, a) == pytest.approx(sperling_wz_from_psd(fp, g), rel=1e-6)
    assert iso2631_weighted_rms_from_signal(t, a) == pytest.approx(
        iso2631_weighted_rms_from_psd(fp, g), rel=0.02)


def test_comfort_from_psd_returns_frozen_indices():
    """Both indices of two tones against closed forms: ISO 2631's weighted RMS is
    sqrt(Σ (A_i W_k(f_i))² / 2) with W_k from Table 3, Sperling's W_z the energy sum
    (Σ (100 A_i B(f_i))²)^0.15 with B written out above (not the module's functions)."""
    amps, freqs = (0.2, 0.1), (1.0, 8.0)
    fp, g = periodogram(*tones(amps, freqs))
    res = comfort_from_psd(fp, g)
    assert isinstance(res, ComfortIndices)
    a_w = math.sqrt(sum((A * WK_AT[f]) ** 2 / 2 for A, f in zip(amps, freqs)))
    wz = sum((100 * A * b_reference(f)) ** 2 for A, f in zip(amps, freqs)) ** 0.15
    assert res.a_w == pytest.approx(a_w, rel=TABLE_RTOL)
    assert res.wz == pytest.approx(wz, rel=1e-6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.a_w = 0.0  # type: ignore[misc]


# ---------------------------------------------------------------------- validation

F_OK = np.linspace(0.0, 10.0, 11)
G_OK = np.ones(11)
T_OK = np.arange(1000) / 100.0


@pytest.mark.parametrize("call, name", [
    (lambda: iso2631_weighted_rms_from_psd(F_OK, np.ones((11, 2))), "psd_one_sided"),
    (lambda: iso2631_weighted_rms_from_psd(F_OK, G_OK[:5]), "psd_one_sided"),
    (lambda: sperling_wz_from_psd(F_OK, np.r_[G_OK[:-1], np.nan]), "psd_one_sided"),
    (lambda: sperling_wz_from_psd(F_OK, np.r_[G_OK[:-1], -1e-3]), "psd_one_sided"),
    (lambda: comfort_from_psd(F_OK, -G_OK), "'psd'"),
    (lambda: comfort_from_psd(F_OK[::-1], G_OK), "f_hz"),
    (lambda: comfort_from_psd(F_OK - 1.0, G_OK), "f_hz"),
    (lambda: comfort_from_psd(F_OK[:1], G_OK[:1]), "f_hz"),
    (lambda: comfort_from_psd(F_OK + 1j, G_OK), "f_hz"),
    (lambda: wk_magnitude(np.array([1.0, np.inf])), "f_hz"),
    (lambda: sperling_weighting(-1.0), "f_hz"),
    (lambda: iso2631_weighted_rms_from_signal(T_OK, np.zeros(999)), "'a'"),
    (lambda: iso2631_weighted_rms_from_signal(T_OK ** 1.01, np.zeros(1000)), "'t'"),
    (lambda: iso2631_weighted_rms_from_signal(T_OK[:300], np.zeros(300)), "'t'"),  # 3 s < settling
    (lambda: iso2631_weighted_rms_from_signal(T_OK, np.zeros(1000), discard_s=-1.0), "discard_s"),
    (lambda: sperling_wz_from_signal(T_OK, np.full(1000, np.nan)), "'a'"),
    (lambda: sperling_wz_from_signal(T_OK, np.zeros(1000), summation="max"), "summation"),
])
def test_bad_inputs_raise_one_line_value_error(call, name):
    with pytest.raises(ValueError, match=name) as info:
        call()
    assert "\n" not in str(info.value)
