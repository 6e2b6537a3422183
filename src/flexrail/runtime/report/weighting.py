"""The frequency weightings of the comfort indices: ISO 2631-1:1997 Wk, ISO 2631-4 / EN
12299 Wb (as second-order sections, magnitudes, a state space and a python-control
transfer function) and Sperling's vertical weighting B(f).

Units: Hz, m/s^2.  The indices themselves are in :mod:`flexrail.runtime.report.comfort`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from flexrail.errors import ParameterError
from flexrail.runtime.report.signal_checks import check_frequencies

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

__all__ = ["WEIGHTINGS", "weighting_sections", "weighting_magnitude", "weighting_statespace",
           "wb_magnitude", "wk_magnitude", "wk_transfer_function", "sperling_weighting"]

# Wk parameters, ISO 2631-1:1997 Annex A (the same values are tabulated in ISO 8041).
_WK_F1, _WK_F2 = 0.4, 100.0                 # band limits, Butterworth Q1 = Q2 = 1/sqrt(2)
_WK_F3, _WK_F4, _WK_Q4 = 12.5, 12.5, 0.63   # acceleration-velocity transition
_WK_F5, _WK_Q5, _WK_F6, _WK_Q6 = 2.37, 0.91, 3.35, 0.91   # upward step
_WK_GAIN = 1.0                              # K = 1 for Wk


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
    s = 2j * math.pi * check_frequencies("f_hz", f_hz)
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
    s = 2j * math.pi * check_frequencies("f_hz", f_hz)
    h = np.ones_like(s)
    for num, den in _wk_sections():       # section by section: well conditioned
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return np.abs(h)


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
    f = check_frequencies("f_hz", f_hz)
    num = 1.911 * f**2 + (0.25 * f**2) ** 2
    den = (1.0 - 0.277 * f**2) ** 2 + (1.563 * f - 0.0368 * f**3) ** 2
    return 0.588 * np.sqrt(num / den)
