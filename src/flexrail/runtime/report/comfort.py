"""Ride-comfort indices of the vertical car-body acceleration, from a one-sided PSD
or a uniformly sampled time series: the ISO 2631-1:1997 Wk-weighted r.m.s.
acceleration :math:`a_w` and the Sperling ride index :math:`W_z` (spectral form).
The weightings they apply are in :mod:`flexrail.runtime.report.weighting` (importable
from here as before).

Units: m/s^2, (m/s^2)^2/Hz, Hz, s. Needs numpy, scipy, python-control (never sympy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexrail.errors import ParameterError
from flexrail.runtime.report.signal_checks import check_psd, check_signal, describe
from flexrail.runtime.report.weighting import (WEIGHTINGS, sperling_weighting,
                                              wb_magnitude, weighting_magnitude,
                                              weighting_sections, weighting_statespace,
                                              wk_magnitude, wk_transfer_function)

__all__ = ["WEIGHTINGS", "weighting_sections", "weighting_magnitude", "weighting_statespace",
           "wb_magnitude", "ComfortIndices", "comfort_from_psd", "iso2631_weighted_rms_from_psd",
           "iso2631_weighted_rms_from_signal", "sperling_weighting", "sperling_wz_from_psd",
           "sperling_wz_from_signal", "wk_magnitude", "wk_transfer_function"]

_SETTLE_DECADES = 3.0                       # discard the transient until decayed by 1e-3
_CM_PER_M = 100.0                           # Sperling's formula takes a in cm/s^2


def iso2631_weighted_rms_from_psd(f_hz: np.ndarray, psd_one_sided: np.ndarray) -> float:
    r"""ISO 2631-1 weighted r.m.s. acceleration from a one-sided PSD.

    .. math:: a_w = \left(\int |W_k(j2\pi f)|^2\, G_a(f)\, df\right)^{1/2}

    by the trapezoidal rule on the given grid.

    Parameters
    ----------
    f_hz : numpy.ndarray
        1-D, strictly increasing, >= 0 Hz, at least 2 points.
    psd_one_sided : numpy.ndarray
        :math:`G_a` in (m/s^2)^2/Hz, same shape, finite and >= 0.

    Returns
    -------
    float
        :math:`a_w` in m/s^2.
    """
    f, g = check_psd(f_hz, psd_one_sided)
    return float(math.sqrt(np.trapezoid(wk_magnitude(f) ** 2 * g, f)))


def iso2631_weighted_rms_from_signal(t: np.ndarray, a: np.ndarray,
                                     discard_s: float | None = None) -> float:
    r"""ISO 2631-1 weighted r.m.s. acceleration of a time series.

    The sections of :func:`wk_transfer_function` are discretised by the bilinear
    transform without pre-warping (``scipy.signal.bilinear``, as in published Wk
    programs, e.g. GOST R 59701.1-2022 Fig. C.1) and run by ``sosfilt`` from the
    steady state of a constant ``a[0]``; the magnitude error (frequency warping
    :math:`f \to (f_s/\pi)\tan(\pi f/f_s)`) is below 1.5 % for
    :math:`f < \min(f_s/20, 80\,\mathrm{Hz})`. Then

    .. math:: a_w = \Big(\frac{1}{T - t_d}\int_{t_0 + t_d}^{t_0 + T} a_w(t)^2\,dt\Big)^{1/2}

    where the settling time :math:`t_d = 3\ln 10/\sigma_{min} \approx 3.9` s lets
    the start transient decay by 60 dB; :math:`\sigma_{min} = 2\pi f_1/\sqrt{2}
    = 1.78\ \mathrm{s}^{-1}` is the slowest decay rate of the Wk poles.

    Parameters
    ----------
    t : numpy.ndarray
        1-D sample times in s, strictly increasing, uniformly spaced.
    a : numpy.ndarray
        Acceleration in m/s^2, same shape as `t`, finite.
    discard_s : float, optional
        Settling time to discard instead of :math:`t_d`, >= 0 s.

    Returns
    -------
    float
        :math:`a_w` in m/s^2.
    """
    t, a, fs = check_signal(t, a)
    if discard_s is None:
        discard_s = _SETTLE_DECADES * math.log(10.0) * math.sqrt(2.0) / (2.0 * math.pi * WEIGHTINGS["Wk"]["f1"])
    elif not (math.isfinite(discard_s) and discard_s >= 0.0):
        raise ParameterError("discard_s", discard_s, "must be a finite number >= 0 s")
    keep = t >= t[0] + discard_s - 0.5 / fs
    if np.count_nonzero(keep) < 2:
        raise ParameterError("t", describe(t), "record must be longer than the discarded "
                             f"settling time {discard_s:.3g} s")
    sos = np.vstack([_bilinear_sos(num, den, fs) for num, den in weighting_sections("Wk")])
    from scipy import signal
    y, _ = signal.sosfilt(sos, a, zi=signal.sosfilt_zi(sos) * a[0])
    return float(math.sqrt(np.mean(y[keep] ** 2)))


def sperling_wz_from_psd(f_hz: np.ndarray, psd_one_sided: np.ndarray) -> float:
    r"""Sperling ride index :math:`W_z` (vertical) from a one-sided PSD.

    One harmonic of peak amplitude :math:`\hat a` in cm/s^2 has Sperling's
    :math:`W_z = 0.896\,(\hat a^3 F(f)/f)^{1/10} \approx (\hat a B(f))^{0.3}`.
    The spectral form adds the weighted squared amplitudes, :math:`\hat a^2 =
    2\,G_a\,df` per band (:math:`10^4` converts (m/s^2)^2 to (cm/s^2)^2):

    .. math:: W_z = \left(2\cdot 10^4 \int B(f)^2\, G_a(f)\, df\right)^{0.15}
              = 4.42\; a_{B,rms}^{0.3}

    (Forstberg 2000, eq. 3.1, :math:`a_{B,rms}` the B-weighted r.m.s. in m/s^2),
    equal to Sperling's value for one tone. Sperling's method covers
    0.5-30 Hz: restrict the PSD to that band if wanted.

    Parameters
    ----------
    f_hz, psd_one_sided : numpy.ndarray
        As for :func:`iso2631_weighted_rms_from_psd`.

    Returns
    -------
    float
        :math:`W_z`, dimensionless.
    """
    f, g = check_psd(f_hz, psd_one_sided)
    ms = float(np.trapezoid(sperling_weighting(f) ** 2 * g, f))
    return (2.0 * _CM_PER_M**2 * ms) ** 0.15


def sperling_wz_from_signal(t: np.ndarray, a: np.ndarray, summation: str = "energy") -> float:
    r"""Sperling ride index :math:`W_z` (vertical) of a time series, by FFT.

    The record (rectangular window, :math:`N` samples) gives lines
    :math:`f_k = k f_s/N` with mean square :math:`P_k = c_k |X_k|^2/N^2`
    (:math:`c_k = 2`; 1 at DC and Nyquist) and peak amplitude
    :math:`\hat a_k = 100\sqrt{c_k P_k}` cm/s^2.

    * ``"energy"`` (default): :math:`W_z = (2\cdot 10^4 \sum_k B(f_k)^2 P_k)^{0.15}`,
      by Parseval identical to :func:`sperling_wz_from_psd` of the periodogram.
    * ``"cubic"``: Sperling's component sum :math:`W_z = (\sum_k W_{z,k}^{10})^{1/10}
      = (\sum_k (\hat a_k B(f_k))^3)^{1/10}`; equal to ``"energy"`` for one
      tone, smaller for several, and dependent on :math:`N` for broadband data.

    Parameters
    ----------
    t, a : numpy.ndarray
        As for :func:`iso2631_weighted_rms_from_signal`.
    summation : {"energy", "cubic"}
        How the spectral lines are combined.

    Returns
    -------
    float
        :math:`W_z`, dimensionless.
    """
    t, a, fs = check_signal(t, a)
    if summation not in ("energy", "cubic"):
        raise ParameterError("summation", summation, "must be 'energy' or 'cubic'")
    n, x = a.size, np.fft.rfft(a)
    k = np.arange(x.size)
    c = np.where((k == 0) | (2 * k == n), 1.0, 2.0)    # DC and Nyquist lines count once
    p = c * np.abs(x) ** 2 / n**2
    b = sperling_weighting(np.fft.rfftfreq(n, d=1.0 / fs))
    if summation == "energy":
        return float((2.0 * _CM_PER_M**2 * np.sum(b**2 * p)) ** 0.15)
    return float(np.sum((_CM_PER_M * np.sqrt(c * p) * b) ** 3) ** 0.1)


@dataclass(frozen=True)
class ComfortIndices:
    """Ride-comfort indices of one vertical acceleration.

    Attributes
    ----------
    a_w : float
        ISO 2631-1 Wk-weighted r.m.s. acceleration in m/s^2.
    wz : float
        Sperling ride index Wz (spectral form), dimensionless.
    """

    a_w: float
    wz: float


def comfort_from_psd(f_hz: np.ndarray, psd: np.ndarray) -> ComfortIndices:
    """Both indices of one one-sided PSD in (m/s^2)^2/Hz (see
    :func:`iso2631_weighted_rms_from_psd` and :func:`sperling_wz_from_psd`)."""
    f, g = check_psd(f_hz, psd, psd_name="psd")
    return ComfortIndices(a_w=iso2631_weighted_rms_from_psd(f, g), wz=sperling_wz_from_psd(f, g))


# ----------------------------------------------------------------------------- helpers

def _bilinear_sos(num: np.ndarray, den: np.ndarray, fs: float) -> np.ndarray:
    from scipy import signal
    bz, az = signal.bilinear(num, den, fs)
    bz, az = (np.concatenate([np.zeros(3 - v.size), v]) for v in (bz, az))
    return np.concatenate([bz, az]) / az[0]
