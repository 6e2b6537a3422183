"""The derived equations (1)-(19) as LaTeX, in the paper's numbering, for derivation.md.

Written for a reader who checks the model against the paper: matrices are printed as
matrices (M, C, K and the input matrices of (8)-(15); the blocks of (16) and (19)) in the
paper's symbols, accelerations as z̈, constants exact (√3, 1/12) where they are exact
numbers, and every line shorter than :data:`flexrail.derive.display.WIDTH` characters
(:mod:`flexrail.derive.display`).  Nothing here is computed for the model: every matrix is
the one :mod:`flexrail.derive.vehicle` and :mod:`flexrail.derive.track` derived, only shown.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from typing import Mapping

import sympy as sp

from flexrail.derive import beam, track
from flexrail.derive.display import equation, latex, matrix, tex_name, wrap
from flexrail.derive.symbols import EI, Cp, Cs, Kp, Ks, L, muI, t
from flexrail.ir import Equation


def _vector(names) -> str:
    return r"\begin{bmatrix} " + " & ".join(names) + r" \end{bmatrix}^T"


def _lambda_symbol(index: int) -> sp.Symbol:
    return sp.Symbol(f"lambda_{index}", positive=True)


def _with_lambda(expr, modes):
    """Floats of ``expr`` that are r·λ_m^k (k = 1..4, r = 1, 1/2, 2) written as such.

    The modal stiffness EI λ⁴/L³ comes out of the projection as 500.5639... EI/L³; shown
    with the symbol it reads as derived.  Any other float is left alone.
    """
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(lambda e: _with_lambda(e, modes))
    subs = {}
    for f in expr.atoms(sp.Float):
        for value, symbolic in _lambda_powers(tuple(modes)):
            if abs(f - value) <= sp.Float("1e-20") * abs(f):
                subs.setdefault(f, symbolic)
    return expr.xreplace(subs)


@lru_cache(maxsize=None)
def _lambda_powers(modes) -> tuple[tuple[sp.Float, sp.Expr], ...]:
    """(r·λ_m^k as a 30-digit float, r·λ_m^k with the symbol λ_m) in :func:`_with_lambda`'s
    order of preference."""
    out = []
    for mode in modes:
        lam = sp.Float(mode.lam, 30)
        for k in (4, 3, 2, 1):
            for r in (sp.Integer(1), sp.Rational(1, 2), sp.Integer(2)):
                out.append((r * lam**k, r * _lambda_symbol(mode.index) ** k))
    return tuple(out)


def derivation_equations(vm, tm, mats, values: Mapping[str, float] | None = None
                         ) -> tuple[Equation, ...]:
    """Each derived equation as a reader sees it; the numbers are the paper's.

    ``values`` (parameter name -> value) adds the preset's numbers where a symbol stands
    for a number a reader wants to see (Y_m(l_j)).
    """
    eqs = [Equation("1", "Euler-Bernoulli beam with Kelvin-Voigt damping",
                    (latex(beam.pde()),)),
           _modal_expansion(), _beam(vm), _projection(vm)]
    eqs.append(_connecting_forces(vm, values))
    eqs.append(_energies(vm))
    eqs.append(_equations_of_motion(vm))
    eqs.append(_state_space(vm))
    eqs.append(Equation("17", "wheel delays", tuple(
        equation(sp.Symbol(f"zeta_{k + 1}"), z) for k, z in enumerate(track.wheel_delays()))))
    eqs.append(_track(tm))
    eqs.append(_complete(tm))
    return tuple(replace(e, latex=tuple(wrap(text) for text in e.latex)) for e in eqs)


def _modal_expansion() -> Equation:
    x = sp.Symbol("x")
    zb, thb = sp.symbols("z_b theta_b")
    Ym, qm = sp.Function("Y_m")(x), sp.Function("q_m")(t)
    return Equation("2", "modal expansion", (equation(
        sp.Function("z")(x, t),
        zb + (x - L / 2) * thb + sp.Sum(Ym * qm, (sp.Symbol("m"), 1, sp.Symbol("N")))),))


def _vanishes(expr: sp.Expr) -> bool:
    """True when ``expr`` is a fraction whose numerator expands to zero, its functions
    (cosh λξ, cos λ, ...) taken as independent unknowns or, failing that, with the
    hyperbolic functions or all of them written in exponentials: then it is zero for every
    λ and ξ.  (``simplify`` proves the same, ten times slower.)"""
    forms = (lambda: expr, lambda: expr.rewrite([sp.cosh, sp.sinh], sp.exp),
             lambda: expr.rewrite(sp.exp))
    return any(sp.expand(sp.fraction(sp.together(form()))[0]) == 0 for form in forms)


def _beam(vm) -> Equation:
    """(3): the boundary conditions, their determinant and the mode shape they leave.

    The null-space shape of :func:`beam.mode_shape_symbolic` is shown in the textbook form
    cosh λξ + cos λξ − σ(sinh λξ + sin λξ) after checking that the two are one function,
    and so is the cancellation-free form the generated code evaluates.
    """
    from flexrail.errors import DerivationError
    lam, xi = beam.lam, beam.xi
    sig = sp.Symbol("sigma")
    sigma_of_lam = (sp.cosh(lam) - sp.cos(lam)) / (sp.sinh(lam) - sp.sin(lam))
    textbook = sp.cosh(lam * xi) + sp.cos(lam * xi) - sig * (sp.sinh(lam * xi)
                                                            + sp.sin(lam * xi))
    derived = beam.mode_shape_symbolic()
    if not _vanishes(derived - textbook.subs(sig, sigma_of_lam)):
        raise DerivationError("the mode shape of the boundary conditions is not the "
                              "textbook free-free shape")
    stable = ((1 - sig) / 2 * sp.exp(lam * xi) + (1 + sig) / 2 * sp.exp(-lam * xi)
              + sp.cos(lam * xi) - sig * sp.sin(lam * xi))
    if not _vanishes(stable - textbook):
        raise DerivationError("the evaluated form of the mode shape differs from (3)")
    rows = [matrix(beam.boundary_condition_matrix(), r"\mathrm{BC}"),
            equation(beam.characteristic_equation(), 0),
            equation(sp.Function("Y")(xi), textbook) + r",\quad "
            + equation(sig, sigma_of_lam),
            r"\textrm{evaluated as } " + equation(sp.Function("Y")(xi), stable)]
    for m in vm.modes:
        rows.append(rf"\lambda_{{{m.index}}} = {latex(m.lam)},\quad "
                    rf"\sigma_{{{m.index}}} = {latex(m.sigma)}")
    return Equation("3", "free-free boundary conditions, characteristic equation, "
                    "mode shape (ξ = x/L, λ = βL)", tuple(rows))


def _projection(vm) -> Equation:
    rows = []
    for mode in vm.modes:
        i = mode.index
        p = beam.modal_projection(replace(mode, lam=_lambda_symbol(i)))
        rows.append((
            rf"m_{{{i}}} = {latex(p.mass)},\quad c_{{{i}}} = {latex(p.damping)},\quad "
            rf"k_{{{i}}} = {latex(p.stiffness)},\quad \omega_{{{i}}} = {latex(p.omega)},\quad "
            rf"\xi_{{{i}}} = {latex(p.zeta)}"))
    return Equation("4-7", "Galerkin projection: modal mass, damping, stiffness, "
                    "frequency and damping ratio of each bending mode", tuple(rows))


def _connecting_forces(vm, values) -> Equation:
    sec, _ = vm._elongations(vm.coordinates, vm.wheel_inputs[0])
    secd, _ = vm._elongations(vm.velocities, vm.wheel_inputs[1])
    rows = [equation(sp.Symbol(f"f_{j + 1}"), -Ks * sec[j] - Cs * secd[j]
                     - vm.actuator_inputs[j]) for j in range(2)]
    subs = {} if values is None else {sp.Symbol(k, positive=True): v for k, v in values.items()}
    for (sym, expr), (key, at) in zip(vm.shape_definitions, [
            (k, a) for k, a in vm.points.items() for _ in vm.modes]):
        m = int(sym.name[1:].split("_")[0])
        row = f"{tex_name(sym.name)} = Y_{{{m}}}\\left({latex(sp.expand(at / L))}\\right)"
        if subs:
            row += rf" = {float(expr.xreplace(subs)):.6f}\ \mathrm{{(preset)}}"
        rows.append(row)
    return Equation("8-9", "connecting forces at l₁ = L/2 − L_b, l₂ = L/2 + L_b "
                    "(opposite pitch signs; both actuators) and the mode shapes there", tuple(rows))


def _energies(vm) -> Equation:
    return Equation("energies", "kinetic, potential and dissipation energies", tuple(
        equation(sp.Symbol(name), _with_lambda(e, vm.modes)) for name, e in (
            ("T", vm.kinetic_energy), ("V", vm.potential_energy), ("R", vm.dissipation))))


def _coordinates(vm) -> list[str]:
    return [tex_name(c.name) for c in vm.coordinates]


@lru_cache(maxsize=None)
def _factor(expr: sp.Expr) -> sp.Expr:
    """``sp.factor``, once per distinct entry (half the entries of (10)-(16) repeat)."""
    return sp.factor(expr)


def _compact(M: sp.MatrixBase, twin: sp.MatrixBase | None = None) -> sp.MatrixBase:
    """Each entry factored; with ``twin``, an entry equal to the twin's entry with the
    springs and the beam's stiffness replaced by the dampers and its damping
    (:data:`_DAMPERS`, exactly: the dissipation mirrors the potential energy) is shown as
    the twin's factored entry with the same replacement, not factored again."""
    if twin is None:
        return M.applyfunc(lambda e: _factor(e) if e != 0 else e)

    def entry(e, k):
        if e == 0:
            return e
        if k.xreplace(_DAMPERS) == e:
            return _factor(k).xreplace(_DAMPERS)
        return _factor(e)
    return sp.Matrix(M.rows, M.cols, lambda i, j: entry(M[i, j], twin[i, j]))


_DAMPERS = {Ks: Cs, Kp: Cp, EI: muI}


def _equations_of_motion(vm) -> Equation:
    q = _coordinates(vm)
    ddq = [tex_name(c.name + "_ddot") for c in vm.coordinates]
    dq = [tex_name(c.name + "_dot") for c in vm.coordinates]
    F = vm.input_matrices
    K = _with_lambda(vm.stiffness_matrix, vm.modes)
    rows = [
        r"M \ddot{q} + C \dot{q} + K q = F_{z} z_w + F_{\dot z} \dot{z}_w + F_u u,\quad "
        rf"q = {_vector(q)},\ \ddot q = {_vector(ddq)}",
        r"z_w = " + _vector([tex_name(w.name) for w in vm.wheel_inputs[0]])
        + r",\ \dot{z}_w = " + _vector([tex_name(w.name) for w in vm.wheel_inputs[1]])
        + r",\ u = " + _vector([tex_name(u.name) for u in vm.actuator_inputs])
        + rf",\ \dot q = {_vector(dq)}",
        matrix(_with_lambda(vm.mass_matrix, vm.modes), "M"),
        matrix(_compact(_with_lambda(vm.damping_matrix, vm.modes), K), "C"),
        matrix(_compact(K), "K"),
        matrix(_compact(F["zw"]), "F_{z}"),
        matrix(_compact(F["zw_dot"], F["zw"]), r"F_{\dot z}"),
        matrix(_compact(F["u"]), "F_u"),
    ]
    return Equation("10-15", "equations of motion (Lagrange) of body, bogies and bending "
                    "modes: mass, damping and stiffness matrices and the inputs", tuple(rows))


def _state_space(vm) -> Equation:
    T = vm.transformation
    r = [tex_name(s) for s in vm.state_names if not s.endswith("_dot")]
    state = [tex_name(s) for s in vm.state_names]
    rows = [
        r"\dot x = A x + B_1 \dot{z}_w + B_2 z_w + B_3 u,\quad x = " + _vector(state),
        (r"x = P \begin{bmatrix} r \\ \dot r \end{bmatrix},\ r = T q = " + _vector(r)
             + r",\quad A = P \begin{bmatrix} 0 & I \\ -T M^{-1} K T^{-1} & "
             r"-T M^{-1} C T^{-1} \end{bmatrix} P^T,"),
        r"B_1 = P \begin{bmatrix} 0 \\ T M^{-1} F_{\dot z} \end{bmatrix},\ "
        r"B_2 = P \begin{bmatrix} 0 \\ T M^{-1} F_{z} \end{bmatrix},\ "
        r"B_3 = P \begin{bmatrix} 0 \\ T M^{-1} F_u \end{bmatrix}",
        matrix(T, "T"),
    ]
    rows.append(r"\textrm{P puts } (r, \dot r) \textrm{ in the order of Table III: "
                r"rigid positions, rigid velocities, then each } q_m, \dot q_m")
    K, C = (_with_lambda(vm.table_iii_blocks[name], vm.modes) for name in ("K", "C"))
    for name, shown in (("K", _compact(K)), ("C", _compact(C, K))):
        rows.append(matrix(shown, rf"T M^{{-1}} {name} T^{{-1}}"))
    return Equation("16", "state equations in the variables of Table III (block form)",
                    tuple(rows))


def _track(tm) -> Equation:
    f = track.shaping_filter()
    n = (len(tm.states) - 2) // 3   # Padé order: n states for each of wheels 2-4
    tau = sp.Symbol("tau", positive=True)
    A, B, C, D = track.pade_realisation(n, tau)
    s = sp.Symbol("s")
    return Equation("18", "track spectrum, shaping filter, white-noise intensity, Padé delay "
                    f"of order {n} and its realisation (a cascade of all-pass sections)", (
        equation(sp.Function("S")(track.Omega), track.spatial_psd()),
        equation(sp.Function("S_t")(track.omega), track.temporal_psd()),
        equation(sp.Function("H")(s), f.H),
        equation(sp.Symbol("W"), f.W),
        equation(sp.exp(-s * tau), track.pade_transfer_function(n, tau)),
        (matrix(A, r"A_\tau") + r",\quad " + matrix(B, r"B_\tau") + r",\quad "
             + matrix(C, r"C_\tau") + rf",\quad D_\tau = {latex(D)}"),
    ))


def _complete(tm) -> Equation:
    return Equation("19", "complete system", (
        r"\tilde A = \begin{bmatrix} A & B_1 C_w A_w + B_2 C_w \\ 0 & A_w \end{bmatrix},\ "
        r"\tilde B_1 = \begin{bmatrix} B_1 C_w B_w \\ B_w \end{bmatrix},\ "
        r"\tilde B_2 = \begin{bmatrix} B_3 \\ 0 \end{bmatrix},",
        r"\tilde C_1 = \begin{bmatrix} C_1 & 0 \end{bmatrix},\ "
        r"\tilde C_2 = \begin{bmatrix} C_2 & 0 \end{bmatrix},\quad "
        r"x_w = " + _vector([tex_name(s) for s in tm.states]),
        matrix(tm.Aw, "A_w"), matrix(tm.Bw, "B_w"), matrix(tm.Cw, "C_w")))
