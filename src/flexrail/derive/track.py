"""Random track irregularity, wheel-to-wheel delays and the complete system (eqs 17-19).

* The one-sided spatial PSD (rad/m) :math:`S(\\Omega) = A_v\\Omega_c^2/((\\Omega^2+\\Omega_s^2)
  (\\Omega^2+\\Omega_c^2))` becomes the temporal PSD :math:`S_t(\\omega) = S(\\omega/V)/V` at
  speed V (ω = VΩ; the 1/V keeps the variance ∫S dΩ = ∫S_t dω).
* The shaping filter is the stable spectral factor of :math:`S_t(-s^2)`, derived by
  factorising in SymPy.  With white noise γ of intensity W (E[γ(t)γ(t+τ)] = Wδ(τ)) a filter
  H gives the one-sided output PSD W|H(jω)|²/π; W follows from matching S_t.
* Wheels 2-4 see wheel 1 delayed by ζ_k (17); e^{-sζ} is replaced by its [n/n] Padé
  approximant, whose coefficients are derived here by matching the Taylor series.
* (18) stacks the filter and the delays; (19) couples them to the vehicle (16).

The paper writes B̃1 C_w B_w in B̃1 and misnames the inputs of (20); see ERRATA.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import math
from fractions import Fraction

import mpmath
import sympy as sp

from flexrail.derive import algebra
from flexrail.derive.symbols import Av, Lb, Lw, Omega_c, Omega_s, V, s
from flexrail.errors import DerivationError, ParameterError

Omega = sp.Symbol("Omega", positive=True)
omega = sp.Symbol("omega", positive=True)
p = sp.Symbol("p")   # scaled Laplace variable p = s*tau


def spatial_psd() -> sp.Expr:
    """S(Ω), one-sided, Ω in rad/m (DESIGN.md, "Track excitation")."""
    return Av * Omega_c**2 / ((Omega**2 + Omega_s**2) * (Omega**2 + Omega_c**2))


def temporal_psd() -> sp.Expr:
    """S_t(ω) = S(ω/V)/V, one-sided, ω in rad/s."""
    return sp.cancel(spatial_psd().subs(Omega, omega / V) / V)


@dataclass(frozen=True)
class ShapingFilter:
    """H(s) = g/((s + a)(s + b)) realised with states (z_w1, ż_w1), and the intensity W."""

    H: sp.Expr
    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    W: sp.Expr
    poles: tuple[sp.Expr, ...]


@lru_cache(maxsize=None)
def shaping_filter() -> ShapingFilter:
    """Spectral factorisation of S_t: S_t(ω) = (W/π)·H(jω)H(-jω), H stable with unit DC gain.

    S_t as a function of s (ω² = -s²) has denominator (a² - s²)(b² - s²); the factor with
    the left-half-plane roots s = -a, -b gives H.  Unit DC gain makes the filter
    dimensionless, so W carries the roughness: W = π S_t(0)... derived below, not assumed.
    """
    St_s = sp.together(temporal_psd().subs(omega**2, -s**2).subs(omega, sp.sqrt(-s**2)))
    num, den = sp.fraction(St_s)
    roots = sp.roots(sp.Poly(den, s))
    # the old assumptions (Symbol(positive=True)) decide the sign of ±V·Ω without the
    # SAT-based ``ask`` (its import alone costs a twentieth of a second)
    stable = sorted((r for r in roots if r.is_negative), key=sp.default_sort_key)
    if len(stable) != 2:
        raise DerivationError(f"expected two stable roots, found {stable}")
    stable_poly = sp.expand(sp.prod([s - r for r in stable]))
    dc = stable_poly.subs(s, 0)
    H = dc / stable_poly
    # W/π |H(jω)|² = S_t(ω): the ratio is a constant, and that constant is W/π.
    ratio = sp.cancel(sp.expand(temporal_psd() / (H * H.subs(s, -s)).subs(s, sp.I * omega)))
    if ratio.has(omega):
        raise DerivationError("the spectral factor does not reproduce S_t")
    W = sp.pi * ratio
    coeffs = sp.Poly(stable_poly, s).all_coeffs()  # s^2 + c1 s + c0
    c1, c0 = coeffs[1], coeffs[2]
    A = sp.Matrix([[0, 1], [-c0, -c1]])
    B = sp.Matrix([0, dc])
    C = sp.Matrix([[1, 0], [0, 1]])  # outputs z_w1 and ż_w1
    return ShapingFilter(H, A, B, C, W, tuple(stable))


def _rational(q) -> sp.Rational:
    """A fraction as a SymPy Rational."""
    return sp.Rational(int(q.numerator), int(q.denominator))


@lru_cache(maxsize=None)
def pade_coefficients(n: int) -> tuple[tuple[sp.Rational, ...], tuple[sp.Rational, ...]]:
    """[n/n] Padé approximant of e^{-p}: (numerator, denominator) coefficients, p⁰ first.

    Derived by requiring D(p)e^{-p} - N(p) = O(p^{2n+1}) with D(0) = 1: 2n + 1 linear
    equations in the 2n + 1 unknown coefficients, solved exactly.
    """
    if n < 1:
        raise ParameterError("pade_order", n, "must be an integer >= 1")
    # exactly, in integers: e^{-p}'s coefficients times (2n)! are integers, so the system
    # is solved by fraction-free (Bareiss) elimination and one exact back substitution
    # (the same numbers as DomainMatrix.lu_solve over QQ, a quarter of its time)
    e = [Fraction((-1) ** k, math.factorial(k)) for k in range(2 * n + 1)]   # e^{-p}
    scaled = [int(c * math.factorial(2 * n)) for c in e]
    # N has degree n, so the coefficients of p^(n+1) .. p^(2n) of D(p)e^{-p} vanish:
    # sum_i d_i e_(k-i) = 0 with d_0 = 1, n linear equations in d_1 .. d_n.
    M = [[scaled[n + 1 + r - (c + 1)] for c in range(n)] for r in range(n)]
    rhs = [-scaled[n + 1 + r] for r in range(n)]
    d = [Fraction(1)] + _solve_exactly(M, rhs)
    # ... and N is the truncation of D(p)e^{-p} to degree n.
    num = tuple(_rational(sum((d[i] * e[k - i] for i in range(k + 1)), Fraction(0)))
                for k in range(n + 1))
    den = tuple(_rational(c) for c in d)
    return num, den


def _solve_exactly(A: list[list[int]], b: list[int]) -> list[Fraction]:
    """A x = b for an integer matrix A: Bareiss's fraction-free elimination (every division
    exact), then back substitution in fractions."""
    n = len(A)
    M = [list(row) + [bi] for row, bi in zip(A, b)]
    previous = 1
    for k in range(n):
        if M[k][k] == 0:
            swap = next((i for i in range(k + 1, n) if M[i][k] != 0), None)
            if swap is None:
                raise DerivationError("the Padé equations are singular")
            M[k], M[swap] = M[swap], M[k]
        pivot, row_k = M[k][k], M[k]
        for row in M[k + 1:]:
            factor = row[k]
            for j in range(k + 1, n + 1):
                row[j] = (row[j] * pivot - factor * row_k[j]) // previous
            row[k] = 0
        previous = pivot
    x = [Fraction(0)] * n
    for i in range(n - 1, -1, -1):
        rest = sum((M[i][j] * x[j] for j in range(i + 1, n)), Fraction(0))
        x[i] = (M[i][n] - rest) / M[i][i]
    return x


def pade_transfer_function(n: int, tau: sp.Expr) -> sp.Expr:
    """The [n/n] approximant of e^{-sτ} as a rational function of s."""
    num, den = pade_coefficients(n)
    return (sum(c * (s * tau) ** i for i, c in enumerate(num))
            / sum(c * (s * tau) ** i for i, c in enumerate(den)))


def pade_poles(n: int, digits: int = 30) -> tuple[list[sp.Float], list[tuple[sp.Float, sp.Float]]]:
    """Poles of the [n/n] approximant in p = sτ: the roots of D(p), to ``digits`` digits.

    Returns the real poles as q > 0 (pole -q), ascending, and the upper complex poles as
    (α, ω) with α = -2 Re r and ω = |r|, sorted by ω.  All lie in the left half plane.
    """
    _, den = pade_coefficients(n)
    with mpmath.workdps(digits + 20):
        roots = mpmath.polyroots([mpmath.mpf(c.p) / c.q for c in reversed(den)],
                                 maxsteps=400, extraprec=400)
        real, pairs = [], []
        for r in roots:
            if r.real >= 0:  # a property of the Padé table
                raise DerivationError(f"Padé order {n}: pole {r} not in the left half plane")
            if abs(mpmath.im(r)) <= mpmath.mpf(10) ** (-digits) * abs(r):
                real.append(-mpmath.re(r))
            elif mpmath.im(r) > 0:
                pairs.append((-2 * mpmath.re(r), abs(r)))
        real.sort()
        pairs.sort(key=lambda ab: ab[1])
        def to_float(v):
            return sp.Float(mpmath.nstr(v, digits + 5), digits)
        return ([to_float(q) for q in real], [(to_float(a), to_float(w)) for a, w in pairs])


def pade_realisation(n: int, tau: sp.Expr) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Expr]:
    """State space (A, B, C, D) of the [n/n] Padé delay: a cascade of all-pass sections.

    N(p) = D(-p), so N/D factors over the poles of D into first-order sections
    (q - p)/(q + p) and second-order sections (p² - αp + ω²)/(p² + αp + ω²).  Each is
    realised lossless-balanced (both Gramians I, A + Aᵀ = -BBᵀ) in p:
    (-q, √(2q), √(2q), -1) and A = [[-α, -ω], [ω, 0]], B = [√(2α), 0]ᵀ, C = -Bᵀ, D = 1;
    sections in the order of :func:`pade_poles`, real ones first.  In s: A = A₀/τ,
    B = B₀/√τ, C = C₀/√τ.  A controllable canonical form of the same transfer function
    would do on paper, but its conditioning grows so fast with n that a Lyapunov RMS
    loses every digit by order 9; the balanced cascade keeps them up to order 20.
    """
    real, pairs = pade_poles(n)
    sections = []
    for q in real:
        g = sp.sqrt(2 * q)
        sections.append((sp.Matrix([[-q]]), sp.Matrix([[g]]), sp.Matrix([[g]]), sp.Integer(-1)))
    for alpha, w in pairs:
        g = sp.sqrt(2 * alpha)
        sections.append((sp.Matrix([[-alpha, -w], [w, 0]]), sp.Matrix([[g], [0]]),
                         sp.Matrix([[-g, 0]]), sp.Integer(1)))
    A, B, C, D = sp.zeros(0, 0), sp.zeros(0, 1), sp.zeros(1, 0), sp.Integer(1)
    for a2, b2, c2, d2 in sections:           # u -> (A, B, C, D) -> section -> y
        n0, n1 = A.shape[0], a2.shape[0]
        A = sp.Matrix(sp.BlockMatrix([[A, sp.zeros(n0, n1)], [b2 * C, a2]])) if n0 else a2
        B = sp.Matrix.vstack(B, b2 * D) if n0 else b2 * D
        C = sp.Matrix.hstack(d2 * C, c2) if n0 else c2
        D = d2 * D
    root = sp.sqrt(tau)
    return A / tau, B / root, C / root, D


def wheel_delays() -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
    """ζ_1..ζ_4 of (17): 0, 2Lw/V, 2Lb/V, (2Lw + 2Lb)/V."""
    return (sp.S.Zero, 2 * Lw / V, 2 * Lb / V, (2 * Lw + 2 * Lb) / V)


@dataclass(frozen=True)
class TrackModel:
    """(18): ẋ_w = A_w x_w + B_w γ, z_w = C_w x_w, ż_w = C_w A_w x_w + C_w B_w γ."""

    states: tuple[str, ...]
    Aw: sp.Matrix
    Bw: sp.Matrix
    Cw: sp.Matrix
    W: sp.Expr


@lru_cache(maxsize=None)
def track_model(pade_order: int) -> TrackModel:
    """Filter states (z_w1, ż_w1), then n Padé states for each of wheels 2, 3, 4 (ζ_1 = 0)."""
    f = shaping_filter()
    n = pade_order
    nw = 2 + 3 * n
    Aw = sp.zeros(nw, nw)
    Bw = sp.zeros(nw, 1)
    Cw = sp.zeros(4, nw)
    Aw[:2, :2] = f.A
    Bw[:2, 0] = f.B
    Cw[0, 0] = 1
    states = ["zw1", "zw1_dot"]
    for k, tau in enumerate(wheel_delays()[1:], start=2):
        A, B, C, D = pade_realisation(n, tau)
        o = 2 + (k - 2) * n
        Aw[o:o + n, o:o + n] = A
        Aw[o:o + n, 0] = B          # the delay's input is z_w1, the first filter state
        Cw[k - 1, o:o + n] = C
        Cw[k - 1, 0] = D
        states += [f"d{k}_{i}" for i in range(1, n + 1)]
    return TrackModel(tuple(states), Aw, Bw, Cw, f.W)


def complete_system(vehicle: dict[str, sp.Matrix], track: TrackModel) -> dict[str, sp.Matrix]:
    """(19): Ã = [[A, B1 C_w A_w + B2 C_w], [0, A_w]], B̃1 = [B1 C_w B_w; B_w], B̃2 = [B3; 0].

    Outputs: C̃1 = [C1 0], C̃2 = [C2 0]; D1 and D unchanged (they act on u only).
    """
    A, B1, B2, B3 = (vehicle[k] for k in ("A", "B1", "B2", "B3"))
    nx, nw = A.shape[0], track.Aw.shape[0]
    # the products expanded as they are formed (algebra.matmul: expand_matrix(X * Y))
    Cw, Aw, Bw = (algebra.expand_matrix(M) for M in (track.Cw, track.Aw, track.Bw))
    B1Cw = algebra.matmul(algebra.expand_matrix(B1), Cw)
    top = algebra.combination([(1, algebra.matmul(B1Cw, Aw)),
                               (1, algebra.matmul(algebra.expand_matrix(B2), Cw))])
    At = sp.Matrix.vstack(sp.Matrix.hstack(A, top), sp.Matrix.hstack(sp.zeros(nw, nx), track.Aw))
    Bt1 = sp.Matrix.vstack(algebra.matmul(B1Cw, Bw), track.Bw)
    Bt2 = sp.Matrix.vstack(B3, sp.zeros(nw, B3.shape[1]))
    out = {"A": At, "B1": Bt1, "B2": Bt2}
    for key in ("C1", "C2"):
        out[key] = sp.Matrix.hstack(vehicle[key], sp.zeros(vehicle[key].shape[0], nw))
    out["D1"], out["D"] = vehicle["D1"], vehicle["D"]
    return out
