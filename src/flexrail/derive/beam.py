"""Free-free Euler-Bernoulli beam modes of the car body and their Galerkin projection.

Eq. (1) of Khadanga & Lee [1]_,

.. math:: EI\\, z'''' + \\mu I\\, \\dot z'''' + \\rho\\, \\ddot z = \\sum_i f_i(t)\\,\\delta(x - l_i),

is separated as :math:`z = Y(x) q(t)`.  The spatial part satisfies
:math:`Y'''' = \\beta^4 Y` with free ends (:math:`Y'' = Y''' = 0` at :math:`x = 0, L`).
Everything here is derived: the characteristic equation is the determinant of the
boundary-condition matrix, the mode shape (3) its null space, the roots are found with
mpmath to 30 digits, and the modal quantities (4)-(7) come from projecting (1) onto the
shapes.  The paper misprints the characteristic equation as cosh + cos = 1; see
``derivation/ERRATA.md``.

Lengths are scaled: :math:`\\xi = x / L \\in [0, 1]`, :math:`\\lambda = \\beta L`.

.. [1] K. K. Khadanga, L. H. Hyol, "Active Linear Quadratic Gaussian Secondary Suspension
   Control of Flexible Bodied Railway Vehicle", eqs (1)-(7).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mpmath
import sympy as sp

from flexrail.derive.symbols import EI, L, muI, rho
from flexrail.errors import DerivationError

lam = sp.Symbol("lambda", positive=True)
xi = sp.Symbol("xi", nonnegative=True)
_a = sp.symbols("a1:5")

DIGITS = 30


def general_solution() -> sp.Expr:
    """General solution of :math:`Y'''' = \\lambda^4 Y` in :math:`\\xi`, coefficients a1..a4."""
    return (_a[0] * sp.cosh(lam * xi) + _a[1] * sp.sinh(lam * xi)
            + _a[2] * sp.cos(lam * xi) + _a[3] * sp.sin(lam * xi))


def boundary_condition_matrix() -> sp.Matrix:
    """Rows: Y''(0), Y'''(0), Y''(1), Y'''(1) (each divided by λ^k) as linear forms in a1..a4.

    Free ends carry neither bending moment (EI Y'') nor shear force (EI Y''').
    """
    return sp.Matrix(_boundary_condition_rows())


@lru_cache(maxsize=None)
def _boundary_condition_rows() -> tuple[tuple[sp.Expr, ...], ...]:
    """The rows of :func:`boundary_condition_matrix`, derived once (it has three users)."""
    Y = general_solution()
    rows = []
    for point in (0, 1):
        for order in (2, 3):
            form = sp.expand(sp.diff(Y, xi, order).subs(xi, point) / lam**order)
            rows.append(tuple(form.coeff(c) for c in _a))
    return tuple(rows)


@lru_cache(maxsize=None)
def characteristic_equation() -> sp.Expr:
    """The frequency equation: det of the boundary-condition matrix, as ``cosh λ cos λ - 1``.

    Returns the expression whose positive roots are the free-free eigenvalues.  The
    determinant is expanded and reduced with sinh² = cosh² - 1 and sin² = 1 - cos²; the
    code checks that what remains is -2 (cosh λ cos λ - 1).
    """
    # cofactor expansion: the 4x4 of cosh, sinh, cos, sin needs no zero test (Bareiss's
    # pivoting calls simplify), and the expanded determinant is the same polynomial
    det = sp.expand(boundary_condition_matrix().det(method="laplace"))
    det = sp.expand(det.subs({sp.sinh(lam) ** 2: sp.cosh(lam) ** 2 - 1,
                              sp.sin(lam) ** 2: 1 - sp.cos(lam) ** 2}))
    expr = sp.expand(det / -2)
    expected = sp.cosh(lam) * sp.cos(lam) - 1
    if sp.expand(expr - expected) != 0:
        raise DerivationError(f"unexpected characteristic equation {expr}")
    return expected


def _is_zero(expr: sp.Expr) -> bool:
    """Zero test for a rational function of cosh λ, sinh λ, cos λ, sin λ: True when its
    numerator expands to the zero polynomial in them (then it is zero).

    A decided answer keeps the row reduction from calling ``simplify`` on each pivot
    candidate (most of a second, and the import of sympy.physics).  False could miss an
    identity such as cosh² - sinh² = 1, so the null vector it leaves is checked against
    the boundary conditions.
    """
    return sp.expand(sp.fraction(sp.together(expr))[0]) == 0


@lru_cache(maxsize=None)
def mode_shape_symbolic() -> sp.Expr:
    """Mode shape (3) from the null space of the first three boundary conditions, a1 = 1.

    The fourth condition holds exactly when λ solves :func:`characteristic_equation`.
    """
    bc = boundary_condition_matrix()[:3, :]
    null = bc.nullspace(iszerofunc=_is_zero)
    if len(null) != 1:
        raise DerivationError("boundary conditions do not leave a one-dimensional null space")
    if not all(_is_zero(r) for r in bc * null[0]):
        raise DerivationError("the null-space vector does not satisfy the boundary conditions")
    vec = [sp.together(c / null[0][0]) for c in null[0]]
    return sp.expand(sum(c * f for c, f in zip(vec, (
        sp.cosh(lam * xi), sp.sinh(lam * xi), sp.cos(lam * xi), sp.sin(lam * xi)))))


@lru_cache(maxsize=None)
def free_free_roots(n: int, digits: int = DIGITS) -> tuple[sp.Float, ...]:
    """The first ``n`` positive roots λ_m of cosh λ cos λ = 1 to ``digits`` digits (mpmath).

    Root m lies close to (2m + 1)π/2; findroot from there converges to it.
    """
    f = sp.lambdify(lam, characteristic_equation(), "mpmath")
    roots = []
    with mpmath.workdps(digits + 10):
        for m in range(1, n + 1):
            root = mpmath.findroot(f, (2 * m + 1) * mpmath.pi / 2)
            roots.append(sp.Float(mpmath.nstr(root, digits + 5), digits))
    return tuple(roots)


@dataclass(frozen=True)
class FreeFreeMode:
    """Bending mode m of the free-free beam: λ_m, σ_m and Y_m(ξ) of eq. (3)."""

    index: int
    lam: sp.Float
    sigma: sp.Float

    def shape(self, at: sp.Expr) -> sp.Expr:
        """Y_m at scaled position ``at`` (= x/L), a SymPy expression."""
        arg = self.lam * at
        return sp.cosh(arg) + sp.cos(arg) - self.sigma * (sp.sinh(arg) + sp.sin(arg))

    def at(self, x_expr: sp.Expr) -> sp.Expr:
        """Y_m at physical position ``x_expr`` (metres, may contain L)."""
        return self.shape(x_expr / L)

    def stable_shape(self, at: sp.Expr) -> sp.Expr:
        """Y_m in the form the generated code evaluates, equal to :meth:`shape`.

        cosh u - σ sinh u = ((1 - σ)eᵘ + (1 + σ)e⁻ᵘ)/2.  For higher modes σ → 1 and
        cosh u ≈ σ sinh u ≈ eᵘ/2 are huge and nearly equal; subtracting them in floating
        point loses digits, while (1 - σ)/2, kept here to 30 digits, loses none.
        """
        arg = self.lam * at
        half_minus = sp.Float((1 - self.sigma) / 2, DIGITS)
        half_plus = sp.Float((1 + self.sigma) / 2, DIGITS)
        return (half_minus * sp.exp(arg) + half_plus * sp.exp(-arg)
                + sp.cos(arg) - self.sigma * sp.sin(arg))


@lru_cache(maxsize=None)
def bending_modes(n: int) -> tuple[FreeFreeMode, ...]:
    """The first ``n`` bending modes, σ from the derived null space, normalisation checked.

    Sign convention: Y_m(0) = +2 (positive at the leading end).  With a1 = 1 the shape of
    (3) already satisfies ∫₀ᴸ Y² dx = L; :func:`check_modes` verifies this.
    """
    shape = mode_shape_symbolic()
    sinh_coeff = shape.coeff(sp.sinh(lam * xi))   # = -sigma(λ)
    modes = []
    for m, root in enumerate(free_free_roots(n), start=1):
        sigma = sp.Float(sp.N(-sinh_coeff.subs(lam, root), DIGITS + 5), DIGITS)
        modes.append(FreeFreeMode(m, root, sigma))
    check_modes(tuple(modes))
    return tuple(modes)


def _memo(f):
    """``f`` remembering its values: every integral of :func:`check_modes` is taken on the
    same quadrature nodes, so each Y_m and Y_m'' is evaluated once per node, not once per
    integral (the same numbers, a fraction of the time)."""
    values: dict = {}

    def g(u):
        v = values.get(u)
        if v is None:
            v = values[u] = f(u)
        return v
    return g


def check_modes(modes: tuple[FreeFreeMode, ...], tol: float = 1e-20) -> dict[str, float]:
    """Verify normalisation and orthogonality by quadrature at 30 digits.

    Checks ∫Y_m² dξ = 1, ∫Y_m dξ = 0 (orthogonal to bounce), ∫(ξ - ½)Y_m dξ = 0 (to pitch),
    ∫Y_m Y_n dξ = 0 (m ≠ n) and ∫Y_m'' Y_n'' dξ = λ_m⁴ δ_mn (the modal stiffness).
    Returns the largest residual of each kind; raises :class:`~flexrail.errors.DerivationError` past ``tol``.
    """
    residual = {"norm": 0.0, "bounce": 0.0, "pitch": 0.0, "cross": 0.0, "curvature": 0.0}
    with mpmath.workdps(DIGITS + 5):
        funcs = []
        for mode in modes:
            expr = mode.shape(xi)
            # Y and Y'' in one function: cosh λξ, sinh λξ, cos λξ, sin λξ once per node
            both = _memo(sp.lambdify(xi, (expr, sp.diff(expr, xi, 2)), "mpmath", cse=True))
            funcs.append((lambda u, f=both: f(u)[0], lambda u, f=both: f(u)[1],
                          mpmath.mpf(str(mode.lam))))
        quad = mpmath.quad
        for i, (Y, Ydd, lm) in enumerate(funcs):
            residual["norm"] = max(residual["norm"], abs(quad(lambda u: Y(u) ** 2, [0, 1]) - 1))
            residual["bounce"] = max(residual["bounce"], abs(quad(Y, [0, 1])))
            residual["pitch"] = max(residual["pitch"],
                                    abs(quad(lambda u: (u - mpmath.mpf(1) / 2) * Y(u), [0, 1])))
            k = quad(lambda u: Ydd(u) ** 2, [0, 1])
            residual["curvature"] = max(residual["curvature"], abs(k / lm**4 - 1))
            for Y2, Ydd2, _ in funcs[i + 1:]:
                residual["cross"] = max(residual["cross"],
                                        abs(quad(lambda u: Y(u) * Y2(u), [0, 1])),
                                        abs(quad(lambda u: Ydd(u) * Ydd2(u), [0, 1])) / lm**4)
    worst = {k: float(v) for k, v in residual.items()}
    bad = {k: v for k, v in worst.items() if v > tol}
    if bad:
        raise DerivationError(f"mode shapes fail normalisation/orthogonality: {bad}")
    return worst


@dataclass(frozen=True)
class ModalProjection:
    """Galerkin projection of eq. (1) onto bending mode m: eqs (6)-(7).

    ``mass`` ρ∫Y² dx, ``damping`` μI∫Y''² dx, ``stiffness`` EI∫Y''² dx; ``omega`` and
    ``zeta`` with ω² = EIβ⁴/ρ and 2ζω = μIβ⁴/ρ.
    """

    mode: FreeFreeMode
    mass: sp.Expr
    damping: sp.Expr
    stiffness: sp.Expr
    omega: sp.Expr
    zeta: sp.Expr


@lru_cache(maxsize=None)
def modal_projection(mode: FreeFreeMode) -> ModalProjection:
    """Project (1) onto Y_m: multiply by Y_m, integrate over [0, L], use (Y'''' = β⁴Y).

    Integration by parts twice moves the derivatives, and the free-end conditions kill the
    boundary terms, so ∫Y Y'''' dx = ∫Y''² dx = β⁴∫Y² dx = β⁴ L (checked by :func:`check_modes`).
    """
    beta4 = (mode.lam / L) ** 4
    integral_Y2 = L                      # normalisation ∫₀ᴸ Y² dx = L
    integral_Ydd2 = beta4 * integral_Y2  # ∫₀ᴸ Y''² dx
    mass = sp.cancel(rho * integral_Y2)
    damping = muI * integral_Ydd2
    stiffness = EI * integral_Ydd2
    omega = sp.sqrt(stiffness / mass)
    zeta = sp.powsimp(sp.cancel(damping / (2 * mass * omega)), force=True)
    return ModalProjection(mode, mass, damping, stiffness, omega, zeta)


def pde() -> sp.Eq:
    """Eq. (1) with z(x, t) as a SymPy function and the two point forces (for display)."""
    from flexrail.derive.symbols import t, x
    z = sp.Function("z")(x, t)
    f1, f2 = sp.Function("f_1")(t), sp.Function("f_2")(t)
    l1, l2 = sp.symbols("l_1 l_2", positive=True)
    lhs = EI * sp.diff(z, x, 4) + muI * sp.diff(z, t, 1, x, 4) + sp.Symbol("rho") * sp.diff(z, t, 2)
    return sp.Eq(lhs, f1 * sp.DiracDelta(x - l1) + f2 * sp.DiracDelta(x - l2))


__all__ = [
    "general_solution", "boundary_condition_matrix", "characteristic_equation",
    "mode_shape_symbolic", "free_free_roots", "FreeFreeMode", "bending_modes", "check_modes",
    "ModalProjection", "modal_projection", "pde",
]
