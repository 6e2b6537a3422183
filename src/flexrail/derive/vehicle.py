"""Equations of motion of the flexible car body on two bogies, from energies (eqs 8-16).

The vehicle's kinetic energy T, potential energy V and Rayleigh dissipation function R are
written in the physical coordinates (car body bounce z_b, pitch θ_b, bending q_m; bogie
bounce z_tj and pitch θ_tj); Lagrange's equations

.. math:: \\frac{d}{dt}\\frac{\\partial T}{\\partial \\dot q} + \\frac{\\partial R}{\\partial \\dot q}
          + \\frac{\\partial V}{\\partial q} = Q_u

give M q̈ + C q̇ + K q = F_w z_w + F_wd ż_w + F_u u.  Nothing is typed in from the
paper's (8)-(15), which carry sign misprints (``derivation/ERRATA.md``).  The result is
then changed to the state variables of Table III and put in the form (16).

Conventions: DESIGN.md, "Physical conventions".
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from flexrail.derive import algebra
from flexrail.derive.beam import FreeFreeMode, bending_modes, modal_projection
from flexrail.derive.symbols import Cp, Cs, Ib, It, Kp, Ks, L, Lb, Lw, Mb, Mt
from flexrail.errors import DerivationError
from flexrail.params import DEFAULT_MEASUREMENTS, PERFORMANCE_OUTPUTS, SIGNALS

RIGID_STATES = ("z1", "z2", "z111", "z112", "z121", "z122")
WHEELS = ("zw1", "zw2", "zw3", "zw4")
ACTUATORS = ("u1", "u2")


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


@dataclass(frozen=True)
class VehicleModel:
    """The vehicle of Fig. 1 with ``n_modes`` bending modes, derived on first access.

    Read-only results (as SymPy matrices, parametric in the symbols of
    :mod:`flexrail.derive.symbols`): :attr:`mass_matrix`, :attr:`damping_matrix`,
    :attr:`stiffness_matrix`, :attr:`state_space` (A, B1, B2, B3 of (16)) and
    :meth:`outputs` (C, D rows for any signal of the catalogue).
    """

    n_modes: int = 1

    # ------------------------------------------------------------ coordinates
    @cached_property
    def modes(self) -> tuple[FreeFreeMode, ...]:
        return bending_modes(self.n_modes)

    @cached_property
    def coordinates(self) -> tuple[sp.Symbol, ...]:
        """Physical generalised coordinates: z_b, θ_b, z_t1, θ_t1, z_t2, θ_t2, q_1..q_N."""
        names = ["z_b", "theta_b", "z_t1", "theta_t1", "z_t2", "theta_t2"]
        names += [f"q{m}" for m in range(1, self.n_modes + 1)]
        return tuple(_sym(n) for n in names)

    @cached_property
    def velocities(self) -> tuple[sp.Symbol, ...]:
        return tuple(_sym(f"{c.name}_dot") for c in self.coordinates)

    @cached_property
    def wheel_inputs(self) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
        return (tuple(_sym(w) for w in WHEELS), tuple(_sym(f"{w}_dot") for w in WHEELS))

    @cached_property
    def actuator_inputs(self) -> tuple[sp.Symbol, ...]:
        return tuple(_sym(u) for u in ACTUATORS)

    @property
    def suspension_points(self) -> tuple[sp.Expr, sp.Expr]:
        """l1 = L/2 - Lb (front) and l2 = L/2 + Lb (rear)."""
        return (L / 2 - Lb, L / 2 + Lb)

    @property
    def points(self) -> dict[str, sp.Expr]:
        """The body points the model needs: the suspensions l1, l2 and the centre L/2."""
        l1, l2 = self.suspension_points
        return {"l1": l1, "l2": l2, "c": L / 2}

    @cached_property
    def shape_symbols(self) -> dict[str, tuple[sp.Symbol, ...]]:
        """Y_m at each point as a symbol (the paper's Y_1, Y_2), e.g. ``Y1_l1``.

        Keeping them symbolic keeps the matrices short and readable; their definitions
        (:attr:`shape_definitions`) are evaluated first by the generated code.
        """
        return {key: tuple(sp.Symbol(f"Y{m}_{key}", real=True)
                           for m in range(1, self.n_modes + 1)) for key in self.points}

    @cached_property
    def shape_definitions(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        """(symbol, Y_m(point)) for every mode and point, Y_m from eq. (3)."""
        return tuple((self.shape_symbols[key][m], mode.stable_shape(at / L))
                     for key, at in self.points.items() for m, mode in enumerate(self.modes))

    def body_displacement(self, point: str, coords=None) -> sp.Expr:
        """z(x, t) of eq. (2) at a named point: z_b + (x - L/2) θ_b + Σ Y_m(x) q_m."""
        c = self.coordinates if coords is None else coords
        expr = c[0] + (self.points[point] - L / 2) * c[1]
        for Y, q in zip(self.shape_symbols[point], c[6:]):
            expr += Y * q
        return expr

    def _bogie_frame_points(self, coords) -> tuple[sp.Expr, ...]:
        """Bogie frame above wheels 1..4: z_tj ∓ Lw θ_tj (wheelsets at l_j ∓ Lw)."""
        zt1, th1, zt2, th2 = coords[2:6]
        return (zt1 - Lw * th1, zt1 + Lw * th1, zt2 - Lw * th2, zt2 + Lw * th2)

    def _elongations(self, coords, wheels) -> tuple[list[sp.Expr], list[sp.Expr]]:
        """Secondary (body at l_j minus bogie centre) and primary (frame minus wheel)."""
        secondary = [self.body_displacement(point, coords) - coords[2 + 2 * j]
                     for j, point in enumerate(("l1", "l2"))]
        primary = [p - w for p, w in zip(self._bogie_frame_points(coords), wheels)]
        return secondary, primary

    # ------------------------------------------------------------ energies
    @cached_property
    def kinetic_energy(self) -> sp.Expr:
        """T = ½ρ∫ż² dx for the body (modal Gram matrix, beam.py) plus the bogies.

        The uniform beam's pitch inertia ρL³/12 is replaced by Table II's measured I_b
        (a real car body is not uniform; DESIGN.md keeps ρ = M_b/L for the bending modes).
        """
        v = self.velocities
        T = sp.Rational(1, 2) * (Mb * v[0] ** 2 + Ib * v[1] ** 2)
        for m in range(self.n_modes):
            T += sp.Rational(1, 2) * modal_projection(self.modes[m]).mass * v[6 + m] ** 2
        T += sp.Rational(1, 2) * (Mt * v[2] ** 2 + It * v[3] ** 2 + Mt * v[4] ** 2 + It * v[5] ** 2)
        return T

    @cached_property
    def potential_energy(self) -> sp.Expr:
        """V = ½EI∫z''² dx (bending only: rigid shapes have no curvature) + springs."""
        secondary, primary = self._elongations(self.coordinates, self.wheel_inputs[0])
        V = sum((sp.Rational(1, 2) * modal_projection(mode).stiffness * q ** 2
                 for mode, q in zip(self.modes, self.coordinates[6:])), sp.S.Zero)
        V += sum(sp.Rational(1, 2) * Ks * e ** 2 for e in secondary)
        V += sum(sp.Rational(1, 2) * Kp * e ** 2 for e in primary)
        return V

    @cached_property
    def dissipation(self) -> sp.Expr:
        """Rayleigh function R = ½μI∫ż''² dx (Kelvin-Voigt) + dampers."""
        secondary, primary = self._elongations(self.velocities, self.wheel_inputs[1])
        R = sum((sp.Rational(1, 2) * modal_projection(mode).damping * qd ** 2
                 for mode, qd in zip(self.modes, self.velocities[6:])), sp.S.Zero)
        R += sum(sp.Rational(1, 2) * Cs * e ** 2 for e in secondary)
        R += sum(sp.Rational(1, 2) * Cp * e ** 2 for e in primary)
        return R

    @cached_property
    def actuator_work(self) -> sp.Expr:
        """Virtual work of the actuators: U_j acts -U_j on the body at l_j, +U_j on bogie j."""
        q = self.coordinates
        return sum((u * (q[2 + 2 * j] - self.body_displacement(point))
                    for j, (u, point) in enumerate(zip(self.actuator_inputs, ("l1", "l2")))),
                   sp.S.Zero)

    # ------------------------------------------------------------ Lagrange's equations
    @cached_property
    def _generalised_forces(self) -> sp.Matrix:
        """F = -∂V/∂q - ∂R/∂q̇ + ∂W_u/∂q, linear in q, q̇, z_w, ż_w, u."""
        q, qd = self.coordinates, self.velocities
        # each energy is a polynomial in these; differentiated term by term once expanded
        variables = (q + qd + self.wheel_inputs[0] + self.wheel_inputs[1]
                     + self.actuator_inputs)
        forces = [[] for _ in q]
        for energy, wrt, sign in ((self.potential_energy, q, -1), (self.dissipation, qd, -1),
                                  (self.actuator_work, q, 1)):
            terms = algebra.terms(algebra.expand(energy), variables)
            for parts, new in zip(forces, algebra.gradient(terms, variables, wrt, sign)):
                parts.extend(new)
        return sp.Matrix([sp.Add(*parts) for parts in forces])

    @cached_property
    def mass_matrix(self) -> sp.Matrix:
        """∂²T/∂q̇² (diagonal: the modes are orthogonal to bounce, pitch and each other)."""
        return algebra.hessian(self.kinetic_energy, self.velocities)

    @cached_property
    def stiffness_matrix(self) -> sp.Matrix:
        return -algebra.linear_coefficients(self._generalised_forces, self.coordinates)

    @cached_property
    def damping_matrix(self) -> sp.Matrix:
        return -algebra.linear_coefficients(self._generalised_forces, self.velocities)

    @cached_property
    def input_matrices(self) -> dict[str, sp.Matrix]:
        """Generalised-force input matrices for z_w, ż_w and u."""
        F = self._generalised_forces
        zw, zwd = self.wheel_inputs
        coefficients = algebra.linear_coefficients
        return {"zw": coefficients(F, zw), "zw_dot": coefficients(F, zwd),
                "u": coefficients(F, self.actuator_inputs)}

    def equations_of_motion(self) -> list[sp.Eq]:
        """M q̈ = F for each coordinate, for display: the corrected (10)-(15) and (7)."""
        acc = [_sym(f"{c.name}_ddot") for c in self.coordinates]
        return [sp.Eq(self.mass_matrix[i, i] * acc[i], sp.collect(self._generalised_forces[i],
                                                                  [Ks, Cs, Kp, Cp]))
                for i in range(len(acc))]

    # ------------------------------------------------------------ Table III states
    @cached_property
    def state_names(self) -> tuple[str, ...]:
        names = list(RIGID_STATES) + [f"{n}_dot" for n in RIGID_STATES]
        for m in range(1, self.n_modes + 1):
            names += [f"q{m}", f"q{m}_dot"]
        return tuple(names)

    @cached_property
    def transformation(self) -> sp.Matrix:
        """T with p = T q: Table III positions from the physical coordinates.

        z1 = z_b - Lb θ_b, z2 = z_b + Lb θ_b (rigid body at the suspensions), z_j1, z_j2 the
        frame of bogie j above its front and rear wheelsets; q_m unchanged.
        """
        q = self.coordinates
        zb, thb = q[0], q[1]
        rows = [zb - Lb * thb, zb + Lb * thb, *self._bogie_frame_points(q), *q[6:]]
        return algebra.linear_coefficients([algebra.expand(r) for r in rows], q)

    @cached_property
    def table_iii_blocks(self) -> dict[str, sp.Matrix]:
        """T M⁻¹ K T⁻¹ (``K``), T M⁻¹ C T⁻¹ (``C``) and T M⁻¹ F for each input (``zw``,
        ``zw_dot``, ``u``), expanded: the blocks of (16) in the positions p = T q."""
        n = len(self.coordinates)
        T = self.transformation
        Tinv = T.inv()
        Minv = sp.diag(*[1 / self.mass_matrix[i, i] for i in range(n)])
        mul = algebra.matmul           # the products, expanded
        G = mul(T, Minv)
        blocks = {"K": mul(mul(G, self.stiffness_matrix), Tinv),
                  "C": mul(mul(G, self.damping_matrix), Tinv)}
        blocks.update({k: mul(G, v) for k, v in self.input_matrices.items()})
        return blocks

    @cached_property
    def state_space(self) -> dict[str, sp.Matrix]:
        """A, B1 (ż_w), B2 (z_w), B3 (u) of (16) in the Table III state order.

        With p = T q, p̈ = T M⁻¹(-K T⁻¹ p - C T⁻¹ ṗ + F_w z_w + F_wd ż_w + F_u u).
        """
        n = len(self.coordinates)
        blocks = self.table_iii_blocks
        Kp_, Cp_ = blocks["K"], blocks["C"]
        inputs = {k: blocks[k] for k in ("zw", "zw_dot", "u")}
        # first-order form in (p, ṗ), then reorder to Table III
        A_pv = sp.zeros(2 * n, 2 * n)
        A_pv[:n, n:] = sp.eye(n)
        A_pv[n:, :n] = -Kp_
        A_pv[n:, n:] = -Cp_
        # P A_pv Pᵀ with the permutation P (row i of P picks (p, ṗ)[order[i]]): the
        # entries of A_pv in that order, taken rather than multiplied by 0 and 1
        order = self._state_order()
        A = A_pv.extract(order, order)

        def lift(B: sp.Matrix) -> sp.Matrix:
            full = sp.zeros(2 * n, B.shape[1])
            full[n:, :] = B
            return full.extract(order, list(range(B.shape[1])))

        return {"A": A, "B1": lift(inputs["zw_dot"]), "B2": lift(inputs["zw"]),
                "B3": lift(inputs["u"])}

    def _state_order(self) -> list[int]:
        """Indices into (p, ṗ) giving Table III's order: rigid p, rigid ṗ, then (q_m, q̇_m)."""
        n = len(self.coordinates)
        order = list(range(6)) + [n + i for i in range(6)]
        for m in range(self.n_modes):
            order += [6 + m, n + 6 + m]
        return order

    # ------------------------------------------------------------ outputs
    def _accelerations(self) -> tuple[sp.Matrix, sp.Matrix]:
        """Rows of p̈ as (C, D): accelerations of the Table III positions from x and u."""
        ss = self.state_space
        n = len(self.coordinates)
        index = {name: i for i, name in enumerate(self.state_names)}
        acc_rows = [index[f"{p}_dot"] for p in RIGID_STATES] + [
            index[f"q{m}_dot"] for m in range(1, self.n_modes + 1)]
        C = sp.Matrix([ss["A"][r, :] for r in acc_rows])
        D = sp.Matrix([ss["B3"][r, :] for r in acc_rows])
        for key in ("B1", "B2"):  # the body is not connected to the wheels
            if any(ss[key][acc_rows[i], j] != 0 for i in (0, 1) for j in range(4)):
                raise DerivationError(f"the car body's acceleration depends on the wheels "
                                      f"through {key}: the body would touch the track")
        return C, D, n

    def outputs(self, names) -> tuple[sp.Matrix, sp.Matrix]:
        """Rows of C and D (w.r.t. u) for the named signals of the catalogue (DESIGN.md)."""
        Cacc, Dacc, n = self._accelerations()
        index = {name: i for i, name in enumerate(self.state_names)}
        nx = len(self.state_names)

        def position(name: str) -> sp.Matrix:
            row = sp.zeros(1, nx)
            row[0, index[name]] = 1
            return row

        def body_acc(point: str) -> tuple[sp.Matrix, sp.Matrix]:
            # z̈(x) = z̈_b + (x - L/2) θ̈_b + Σ Y_m(x) q̈_m with z_b = (z1+z2)/2, θ_b = (z2-z1)/(2Lb)
            at = self.points[point]
            w1 = algebra.expand(sp.Rational(1, 2) - (at - L / 2) / (2 * Lb))
            w2 = algebra.expand(sp.Rational(1, 2) + (at - L / 2) / (2 * Lb))
            weights = [w1, w2, *self.shape_symbols[point]]
            rows = [0, 1, *range(6, 6 + self.n_modes)]
            return tuple(algebra.combination([(w, M[r, :]) for w, r in zip(weights, rows)])
                         for M in (Cacc, Dacc))

        def travel(j: int, point: str) -> tuple[sp.Matrix, sp.Matrix]:
            rigid = RIGID_STATES[j]
            frame = RIGID_STATES[2 + 2 * j: 4 + 2 * j]
            C = position(rigid) - (position(frame[0]) + position(frame[1])) / 2
            for m, Y in enumerate(self.shape_symbols[point], start=1):
                C += Y * position(f"q{m}")
            return C, sp.zeros(1, 2)

        catalogue = {
            "az_center": lambda: body_acc("c"),
            "pitch_acc": lambda: tuple(algebra.combination([(1 / (2 * Lb), M[1, :]),
                                                            (-1 / (2 * Lb), M[0, :])])
                                       for M in (Cacc, Dacc)),
            "travel_front": lambda: travel(0, "l1"),
            "travel_rear": lambda: travel(1, "l2"),
            "az_front": lambda: body_acc("l1"),
            "az_rear": lambda: body_acc("l2"),
        }
        if set(catalogue) != set(SIGNALS):
            raise DerivationError(f"the output catalogue {sorted(catalogue)} differs from "
                                  f"the schema's signals {sorted(SIGNALS)}")
        rows_C, rows_D = [], []
        for name in names:
            if name not in catalogue:
                raise DerivationError(f"output signal {name!r} is not in the catalogue; "
                                      f"known: {', '.join(catalogue)}")
            if name not in self._signal_rows:    # each signal derived once per model
                C, D = catalogue[name]()
                self._signal_rows[name] = (algebra.expand_matrix(C), algebra.expand_matrix(D))
            C, D = self._signal_rows[name]
            rows_C.append(C)
            rows_D.append(D)
        return sp.Matrix.vstack(*rows_C), sp.Matrix.vstack(*rows_D)

    @cached_property
    def _signal_rows(self) -> dict[str, tuple[sp.Matrix, sp.Matrix]]:
        return {}

    def matrices(self, measurements=DEFAULT_MEASUREMENTS) -> dict[str, sp.Matrix]:
        """All of (16): A, B1, B2, B3, C1, D1 (measurements), C2, D (performance)."""
        out = dict(self.state_space)
        out["C1"], out["D1"] = self.outputs(measurements)
        out["C2"], out["D"] = self.outputs(PERFORMANCE_OUTPUTS)
        return out


__all__ = ["VehicleModel", "RIGID_STATES", "WHEELS", "ACTUATORS"]
