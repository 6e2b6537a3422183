"""Composing the generated track blocks: Padé delays of any order and the complete system.

The generated module gives the shaping filter, its intensity, the wheel delays and the
derived [n/n] Padé coefficients of :math:`e^{-p}` (:class:`~flexrail.runtime.exact.TrackBlocks`);
this module only composes them, so that a design model of any Padé order needs no
regeneration and restates no formula.

A Padé delay is realised as a series of lossless-balanced all-pass sections, one per real
pole or conjugate pair of its denominator (the numerator is D(-p)): for a real pole -q,
(-q, √(2q), √(2q), -1); for a pair (α = -2 Re r, β = |r|²),
A = [[-α, -√β], [√β, 0]], B = [√(2α), 0]ᵀ, C = -Bᵀ, D = 1.  In s: A = A₀/τ, B = B₀/√τ,
C = C₀/√τ.  The same realisation as the generator's (``derive.track.pade_realisation``),
so at the generated order the matrices are the generated ``complete_system``'s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from flexrail.errors import ModelError, ParameterError
from flexrail.params import MAX_PADE_ORDER
from flexrail.runtime.exact import TrackBlocks

__all__ = ["pade_delay", "track_model", "complete_system"]


def _order(track: TrackBlocks, order) -> int:
    allowed = f"must be an integer from 1 to {MAX_PADE_ORDER}"
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not (
            1 <= int(order) <= MAX_PADE_ORDER):
        raise ParameterError("pade_order", order, allowed)
    if int(order) not in track.pade:
        raise ModelError(f"the model module has no Padé coefficients of order {order}: "
                         f"regenerate it with `flexrail generate`")
    return int(order)


def pade_delay(track: TrackBlocks, tau: float, order: int):
    """(A, B, C, D) of the [n/n] Padé approximant of :math:`e^{-s\\tau}` (balanced cascade)."""
    order = _order(track, order)
    if not (math.isfinite(tau) and tau > 0.0):
        raise ParameterError("tau", tau, "a delay must be a finite number > 0 (s)")
    _, den = track.pade[order]
    roots = np.roots(np.asarray(den, dtype=float)[::-1])
    if np.any(roots.real >= 0.0):  # pragma: no cover - a property of the Padé table
        raise ModelError(f"Padé order {order}: denominator root in the right half plane")
    tol = 1e-9 * np.abs(roots)
    real = np.sort(-roots[np.abs(roots.imag) <= tol].real)
    pairs = roots[roots.imag > tol]
    pairs = pairs[np.argsort(np.abs(pairs))]
    if real.size + 2 * pairs.size != order:  # pragma: no cover
        raise ModelError(f"Padé order {order}: could not pair the denominator roots")
    sections = []
    for q in real:
        g = math.sqrt(2.0 * q)
        sections.append((np.array([[-q]]), np.array([[g]]), np.array([[g]]), -1.0))
    for r in pairs:
        alpha, w = -2.0 * r.real, abs(r)
        g = math.sqrt(2.0 * alpha)
        sections.append((np.array([[-alpha, -w], [w, 0.0]]), np.array([[g], [0.0]]),
                         np.array([[-g, 0.0]]), 1.0))
    A, B, C, D = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0
    for a2, b2, c2, d2 in sections:        # u -> (A, B, C, D) -> section -> y
        n0, n1 = A.shape[0], a2.shape[0]
        A = np.block([[A, np.zeros((n0, n1))], [b2 @ C, a2]])
        B = np.vstack([B, b2 * D])
        C = np.hstack([d2 * C, c2])
        D = d2 * D
    root = math.sqrt(tau)
    return A / tau, B / root, C / root, float(D)


def track_model(track: TrackBlocks, order: int) -> dict[str, np.ndarray]:
    """(18) numerically: filter states (z_w1, ż_w1), then ``order`` Padé states for each of
    wheels 2, 3, 4, each delay driven by z_w1.  Returns Aw, Bw, Cw (z_w1..z_w4)."""
    order = _order(track, order)
    nf = track.Af.shape[0]
    nw = nf + 3 * order
    Aw, Bw, Cw = np.zeros((nw, nw)), np.zeros((nw, 1)), np.zeros((4, nw))
    Aw[:nf, :nf], Bw[:nf] = track.Af, track.Bf
    Cw[0, :nf] = track.Cf[0]
    if track.delays[0] != 0.0:  # pragma: no cover - ζ₁ = 0 by (17)
        raise ModelError("the leading wheel's delay must be 0")
    for k, tau in enumerate(track.delays[1:], start=1):
        A, B, C, D = pade_delay(track, float(tau), order)
        sl = slice(nf + (k - 1) * order, nf + k * order)
        Aw[sl, sl] = A
        Aw[sl, :nf] = B @ track.Cf[:1]
        Cw[k, sl] = C[0]
        Cw[k, :nf] = D * track.Cf[0]
    return {"Aw": Aw, "Bw": Bw, "Cw": Cw}


def complete_system(vehicle: Mapping[str, np.ndarray], track: TrackBlocks,
                    order: int) -> dict[str, np.ndarray | float]:
    """The complete system (19) for any Padé order, composed from the blocks.

    .. math::

        \\tilde A = \\begin{bmatrix} A & B_1 C_w A_w + B_2 C_w \\\\ 0 & A_w \\end{bmatrix},
        \\quad \\tilde B_1 = \\begin{bmatrix} B_1 C_w B_w \\\\ B_w \\end{bmatrix},
        \\quad \\tilde B_2 = \\begin{bmatrix} B_3 \\\\ 0 \\end{bmatrix},

    :math:`\\tilde C_i = [C_i\\ 0]`; keys A, B1, B2, C1, D1, C2, D, W as the generated
    ``complete_system``.
    """
    trk = track_model(track, order)
    A, B1, B2, B3 = (np.asarray(vehicle[k], dtype=float) for k in ("A", "B1", "B2", "B3"))
    Aw, Bw, Cw = trk["Aw"], trk["Bw"], trk["Cw"]
    nx, nw = A.shape[0], Aw.shape[0]
    out: dict[str, np.ndarray | float] = {
        "A": np.block([[A, B1 @ Cw @ Aw + B2 @ Cw], [np.zeros((nw, nx)), Aw]]),
        "B1": np.vstack([B1 @ Cw @ Bw, Bw]),
        "B2": np.vstack([B3, np.zeros((nw, B3.shape[1]))]),
    }
    for key in ("C1", "C2"):
        C = np.asarray(vehicle[key], dtype=float)
        out[key] = np.hstack([C, np.zeros((C.shape[0], nw))])
    out["D1"] = np.array(vehicle["D1"], dtype=float)
    out["D"] = np.array(vehicle["D"], dtype=float)
    out["W"] = track.W
    return out
