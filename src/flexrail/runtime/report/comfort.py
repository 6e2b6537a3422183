"""Ride-comfort indices of the vertical car-body acceleration, from a one-sided PSD
or a uniformly sampled time series: the ISO 2631-1:1997 Wk-weighted r.m.s.
acceleration :math:`a_w` and the Sperling ride index :math:`W_z` (spectral form).

Units: m/s^2, (m/s^2)^2/Hz, Hz, s. Needs numpy, scipy, python-control (never sympy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexrail.errors import ParameterError

if TYPE_CHECKING:  # imported where used: python-control and scipy.signal load slowly
    import control

__all__ = ["WEIGHTINGS", "weighting_sections", "weighting_magnitude", "weighting_statespace",
           "wb_magnitude", "ComfortIndices", "comfort_from_psd", "iso2631_weighted_rms_from_psd",
           "iso2631_weighted_rms_from_signal", "sperling_weighting", "sperling_wz_from_psd",
           "sperling_wz_from_signal", "wk_magnitude", "wk_transfer_function"]

# Wk parameters, ISO 2631-1:1997 Annex A (the same values are tabulated in ISO 8041).
_WK_F1, _WK_F2 = 0.4, 100.0                 # band limits, Butterworth Q1 = Q2 = 1/sqrt(2)
_WK_F3, _WK_F4, _WK_Q4 = 12.5, 12.5, 0.63   # acceleration-velocity transition
_WK_F5, _WK_Q5, _WK_F6, _WK_Q6 = 2.37, 0.91, 3.35, 0.91   # upward step
_WK_GAIN = 1.0                              # K = 1 for Wk
_SETTLE_DECADES = 3.0                       # discard the transient until decayed by 1e-3
_CM_PER_M = 100.0                           # Sperling's formula takes a in cm/s^2


# Wb parameters, ISO 2631-4:2001 Table A.1 and EN 12299 (ISO 8041 gives Q1 exactly): the
# weighting of vertical acceleration for comfort in fixed-guideway (railway) vehicles.
_WB = {"f1": 0.4, "f2": 100.0, "f3": 16.0, "f4": 16.0, "Q4": 0.55, "f5": 2.5, "Q5": 0.9,
       "f6": 4.0, "Q6": 0.95, "K": 1.024}
_WK = {"f1": _WK_F1, "f2": _WK_F2, "f3": _WK_F3, "f4": _WK_F4, "Q4": _WK_Q4, "f5": _WK_F5,
       "Q5": _WK_Q5, "f6": _WK_F6, "Q6": _WK_Q6, "K": _WK_GAIN}
WEIGHTINGS = {"Wk": _WK, "Wb": _WB}


def weighting_sections(name: str = "Wk") -> list[tuple[np.ndarray, np.ndarray]]:
    """A weighting of ISO 2631 / ISO 8041 (``"Wk"`` or ``"Wb"``) as four (num, den)
    pairs of polynomials in s (rad/s), descending powers: band limits (Butterworth,
    Q1 = Q2 = 1/sqrt(2)), acceleration-velocity transition, upward step, gain K."""
    if name not in WEIGHTINGS:
        raise ParameterError("weighting", name, f"must be one of {', '.join(WEIGHTINGS)}")
    p = WEIGHTINGS[name]
    w1, w2, w3, w4, w5, w6 = (2.0 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5",
                                                               "f6"))
    q = 1.0 / math.sqrt(2.0)
    return [
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / q, w1 * w1])),                    # H_h
        (np.array([w2 * w2]), np.array([1.0, w2 / q, w2 * w2])),                          # H_l
        (np.array([1.0 / w3, 1.0]), np.array([1.0 / w4**2, 1.0 / (p["Q4"] * w4), 1.0])),  # H_t
        (p["K"] * np.array([1.0, w5 / p["Q5"], w5 * w5]),                                 # K H_s
         np.array([1.0, w6 / p["Q6"], w6 * w6])),
    ]


def _wk_sections() -> list[tuple[np.ndarray, np.ndarray]]:
    """Wk as four (num, den) pairs of polynomials in s (rad/s), descending powers."""
    return weighting_sections("Wk")


def weighting_magnitude(f_hz: np.ndarray, name: str = "Wk") -> np.ndarray:
    r"""Weighting factor :math:`|W(j2\pi f)|` of ``"Wk"`` or ``"Wb"``, section by section."""
    s = 2j * math.pi * _check_freq("f_hz", f_hz)
    h = np.ones_like(s)
    for num, den in weighting_sections(name):
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return np.abs(h)


def wb_magnitude(f_hz: np.ndarray) -> np.ndarray:
    r"""Weighting factor :math:`|W_b(j2\pi f)|` (EN 12299, ISO 2631-4; see
    :func:`weighting_sections`)."""
    return weighting_magnitude(f_hz, "Wb")


def weighting_statespace(name: str = "Wk") -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the weighting (SISO, acceleration in, weighted acceleration out): the
    four sections of :func:`weighting_sections` in series, each in controllable form.
    D = 0 (the low-pass band limit makes the weighting strictly proper)."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for num, den in weighting_sections(name):
        num = np.concatenate([np.zeros(3 - num.size), num]) / den[0]
        den = den / den[0]
        # controllable canonical form of (b0 s^2 + b1 s + b2) / (s^2 + a1 s + a2)
        a1, a2 = den[1], den[2]
        b0 = num[0]
        As = np.array([[0.0, 1.0], [-a2, -a1]])
        Bs = np.array([[0.0], [1.0]])
        Cs = np.array([[num[2] - a2 * b0, num[1] - a1 * b0]])
        Ds = np.array([[b0]])
        n = A.shape[0]
        # series: this section's input is the previous output y = C x + D u
        A = np.block([[A, np.zeros((n, 2))], [Bs @ C, As]])
        B = np.vstack([B, Bs @ D])
        C = np.hstack([Ds @ C, Cs])
        D = Ds @ D
    return A, B, C, D


def wk_transfer_function() -> control.TransferFunction:
    r"""ISO 2631-1:1997 (Annex A) frequency weighting :math:`W_k` in s (rad/s).

    With :math:`\omega_i = 2\pi f_i`:

    .. math::

        H_h &= \frac{s^2}{s^2 + \sqrt{2}\,\omega_1 s + \omega_1^2}, \qquad
        H_l = \frac{\omega_2^2}{s^2 + \sqrt{2}\,\omega_2 s + \omega_2^2}, \qquad
        H_t = \frac{1 + s/\omega_3}{1 + s/(Q_4\omega_4) + s^2/\omega_4^2}, \\
        H_s &= \frac{1 + s/(Q_5\omega_5) + s^2/\omega_5^2}
                    {1 + s/(Q_6\omega_6) + s^2/\omega_6^2}
               \left(\frac{\omega_5}{\omega_6}\right)^2, \qquad
        W_k = K\,H_h H_l H_t H_s,

    :math:`f_1 = 0.4`, :math:`f_2 = 100`, :math:`f_3 = f_4 = 12.5`,
    :math:`f_5 = 2.37`, :math:`f_6 = 3.35` Hz, :math:`Q_4 = 0.63`,
    :math:`Q_5 = Q_6 = 0.91`, :math:`K = 1`.

    Returns
    -------
    control.TransferFunction
        Continuous-time SISO transfer function with 8 poles.
    """
    import control
    h = control.tf([1.0], [1.0])
    for num, den in _wk_sections():
        h = h * control.tf(num, den)
    return h


def wk_magnitude(f_hz: np.ndarray) -> np.ndarray:
    r"""Weighting factor :math:`|W_k(j 2\pi f)|` (see :func:`wk_transfer_function`).

    Parameters
    ----------
    f_hz : array_like
        Frequencies in Hz, finite and >= 0, any shape.

    Returns
    -------
    numpy.ndarray
        Weighting factors, same shape as `f_hz`.
    """
    s = 2j * math.pi * _check_freq("f_hz", f_hz)
    h = np.ones_like(s)
    for num, den in _wk_sections():       # section by section: well conditioned
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return np.abs(h)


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
    f, g = _check_psd(f_hz, psd_one_sided)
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
    t, a, fs = _check_signal(t, a)
    if discard_s is None:
        discard_s = _SETTLE_DECADES * math.log(10.0) * math.sqrt(2.0) / (2.0 * math.pi * _WK_F1)
    elif not (math.isfinite(discard_s) and discard_s >= 0.0):
        raise ParameterError("discard_s", discard_s, "must be a finite number >= 0 s")
    keep = t >= t[0] + discard_s - 0.5 / fs
    if np.count_nonzero(keep) < 2:
        raise ParameterError("t", _describe(t), "record must be longer than the discarded "
                             f"settling time {discard_s:.3g} s")
    sos = np.vstack([_bilinear_sos(num, den, fs) for num, den in _wk_sections()])
    from scipy import signal
    y, _ = signal.sosfilt(sos, a, zi=signal.sosfilt_zi(sos) * a[0])
    return float(math.sqrt(np.mean(y[keep] ** 2)))


def sperling_weighting(f_hz: np.ndarray) -> np.ndarray:
    r"""Sperling weighting :math:`B(f)`, vertical (Forstberg 2000, after Sperling).

    .. math:: B(f) = 0.588 \left[\frac{1.911 f^2 + (0.25 f^2)^2}
              {(1 - 0.277 f^2)^2 + (1.563 f - 0.0368 f^3)^2}\right]^{1/2}

    It fits Sperling's frequency factor, :math:`B^3 \approx 0.896^{10} F(f)/f`,
    peaks at :math:`f \approx 5.2` Hz (:math:`B \approx 0.81`); lateral is
    :math:`1.25\,B`. Source: J. Forstberg, *Ride comfort and motion sickness in
    tilting trains*, KTH, 2000.

    Parameters
    ----------
    f_hz : array_like
        Frequencies in Hz, finite and >= 0, any shape.

    Returns
    -------
    numpy.ndarray
        :math:`B(f)`, same shape as `f_hz`.
    """
    f = _check_freq("f_hz", f_hz)
    num = 1.911 * f**2 + (0.25 * f**2) ** 2
    den = (1.0 - 0.277 * f**2) ** 2 + (1.563 * f - 0.0368 * f**3) ** 2
    return 0.588 * np.sqrt(num / den)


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
    f, g = _check_psd(f_hz, psd_one_sided)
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
    t, a, fs = _check_signal(t, a)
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
    f, g = _check_psd(f_hz, psd, psd_name="psd")
    return ComfortIndices(a_w=iso2631_weighted_rms_from_psd(f, g), wz=sperling_wz_from_psd(f, g))


# ----------------------------------------------------------------------------- helpers

def _bilinear_sos(num: np.ndarray, den: np.ndarray, fs: float) -> np.ndarray:
    from scipy import signal
    bz, az = signal.bilinear(num, den, fs)
    bz, az = (np.concatenate([np.zeros(3 - v.size), v]) for v in (bz, az))
    return np.concatenate([bz, az]) / az[0]


def _describe(x: np.ndarray) -> str:
    bad = ~np.isfinite(x)
    if x.size == 0 or bad.any():
        return f"array of shape {x.shape} with {int(bad.sum())} non-finite entries"
    return f"array of shape {x.shape}, min {x.min():.6g}, max {x.max():.6g}"


def _as_real_array(name: str, x: object) -> np.ndarray:
    try:
        if not np.iscomplexobj(x):
            return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        pass
    raise ParameterError(name, type(x).__name__, "must be an array of real numbers")


def _check_freq(name: str, f_hz: object) -> np.ndarray:
    f = _as_real_array(name, f_hz)
    if not np.all(np.isfinite(f)) or np.any(f < 0.0):
        raise ParameterError(name, _describe(f), "frequencies must be finite and >= 0 Hz")
    return f


def _as_1d(name: str, x: object, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = _as_real_array(name, x)
    if arr.ndim != 1 or arr.size < 2 or (shape is not None and arr.shape != shape):
        need = f"shape {shape}" if shape is not None else "at least 2 points"
        raise ParameterError(name, f"shape {arr.shape}", f"must be a 1-D array with {need}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, _describe(arr), "all entries must be finite")
    return arr


def _check_psd(f_hz: object, psd: object,
               psd_name: str = "psd_one_sided") -> tuple[np.ndarray, np.ndarray]:
    f = _as_1d("f_hz", f_hz)
    if f[0] < 0.0 or np.any(np.diff(f) <= 0.0):
        raise ParameterError("f_hz", _describe(f), "must be >= 0 Hz and strictly increasing")
    g = _as_1d(psd_name, psd, f.shape)
    if np.any(g < 0.0):
        raise ParameterError(psd_name, _describe(g), "a PSD must be >= 0 everywhere")
    return f, g


def _check_signal(t: object, a: object) -> tuple[np.ndarray, np.ndarray, float]:
    t = _as_1d("t", t)
    a = _as_1d("a", a, t.shape)
    dt = np.diff(t)
    if np.any(dt <= 0.0) or np.ptp(dt) > 1e-3 * dt.mean():
        raise ParameterError("t", _describe(t), "must be strictly increasing and uniformly "
                             "spaced (spread of steps <= 0.1 %)")
    return t, a, 1.0 / float(dt.mean())
