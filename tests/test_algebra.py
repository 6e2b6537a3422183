"""derive/algebra.py gives the very expressions SymPy's general routes give (``==``).

The vehicle's matrices are derived by expanding the energies and reading off coefficients;
here the same quantities are also computed the textbook way (``jacobian``, ``hessian``,
``expand`` of matrix products) and compared entry by entry, so the faster route cannot
drift from the general one.
"""

from __future__ import annotations

import pytest
import sympy as sp

from flexrail.derive import algebra
from flexrail.derive.symbols import Cs, Ks, L, Lb, Lw, Mb
from flexrail.derive.vehicle import VehicleModel

x, y, z = sp.symbols("x y z", real=True)


@pytest.mark.parametrize("expr", [
    (x + 2 * y) * (Ks * x - Lb / (2 * Cs)) + sp.Rational(1, 3) * (x - z) ** 2,
    sp.Float("500.563901", 30) * Ks / L ** 3 * (x - Lw * y) * (y + z) - Mb * x,
    (x * Ks + y) ** 3 / (2 * Lb) - (x - y) * (x + y) * sp.Rational(-5, 7),
    3 * (x + 1) * (Lb * y - 1 / Lw) * z - 3 * x * z,
    x / (Ks + Cs) + sp.sqrt(Lb) * (x + y),
    (x + y) / (Mb * (2 * Lb + 2 * Lw)) + z / Mb,
])
def test_expand_is_sympys(expr):
    assert algebra.expand(expr) == sp.expand(expr)


def test_matmul_and_combination_are_expanded_products():
    A = sp.Matrix([[x + Ks, 0], [Lb / Mb, x * y - 1]])
    B = sp.Matrix([[y, 2 * x - Lw], [0, sp.Rational(1, 2) / Lb]])
    assert algebra.matmul(A, B) == (A * B).applyfunc(sp.expand)
    assert algebra.combination([(y, A), (1 / (2 * Lb), B)]) == (y * A + B / (2 * Lb)).applyfunc(
        sp.expand)
    # a sum in a denominator: expand multiplies it out with the other factors
    A = sp.Matrix([[x / (2 * Lb + 2 * Lw), Ks]])
    B = sp.Matrix([[1 / Mb], [y]])
    assert algebra.matmul(A, B) == (A * B).applyfunc(sp.expand)


def test_gradient_and_coefficients_are_jacobians():
    V = sp.Rational(1, 2) * Ks * (x - Lb * y + z) ** 2 + Cs * x * z
    variables = (x, y, z)
    grad = algebra.gradient(algebra.terms(sp.expand(V), variables), variables, variables)
    grad = sp.Matrix([sp.Add(*parts) for parts in grad])
    assert grad == sp.Matrix([V]).jacobian(variables).T.applyfunc(sp.expand)
    assert algebra.linear_coefficients(grad, variables) == sp.hessian(V, variables)
    assert algebra.hessian(V, variables) == sp.hessian(V, variables)
    with pytest.raises(Exception, match="not linear"):
        algebra.linear_coefficients([sp.expand(V)], variables)


@pytest.mark.parametrize("n_modes", [1, 2])
def test_vehicle_matrices_are_the_textbook_route(n_modes):
    """Lagrange's equations by jacobian of the energies, M by hessian, the blocks of (16)
    by expanding the matrix products: the same expressions as the model's."""
    vm = VehicleModel(n_modes)
    q, qd = sp.Matrix(vm.coordinates), sp.Matrix(vm.velocities)
    F = (-sp.Matrix([vm.potential_energy]).jacobian(q).T
         - sp.Matrix([vm.dissipation]).jacobian(qd).T
         + sp.Matrix([vm.actuator_work]).jacobian(q).T).applyfunc(sp.expand)
    assert vm._generalised_forces == F
    assert vm.mass_matrix == sp.hessian(vm.kinetic_energy, vm.velocities)
    K, C = -F.jacobian(vm.coordinates), -F.jacobian(vm.velocities)
    assert vm.stiffness_matrix == K and vm.damping_matrix == C
    zw, zwd = vm.wheel_inputs
    inputs = {"zw": F.jacobian(zw), "zw_dot": F.jacobian(zwd), "u": F.jacobian(vm.actuator_inputs)}
    assert vm.input_matrices == inputs
    T = vm.transformation
    G = T * sp.diag(*[1 / vm.mass_matrix[i, i] for i in range(len(vm.coordinates))])
    blocks = vm.table_iii_blocks
    assert blocks["K"] == (G * K * T.inv()).applyfunc(sp.expand)
    assert blocks["C"] == (G * C * T.inv()).applyfunc(sp.expand)
    for k, v in inputs.items():
        assert blocks[k] == (G * v).applyfunc(sp.expand)
    # (16) in Table III's order: the permutation applied as a matrix product
    n = len(vm.coordinates)
    P = sp.zeros(2 * n, 2 * n)
    for row, col in enumerate(vm._state_order()):
        P[row, col] = 1
    A_pv = sp.Matrix(sp.BlockMatrix([[sp.zeros(n), sp.eye(n)], [-blocks["K"], -blocks["C"]]]))
    assert vm.state_space["A"] == P * A_pv * P.T
    assert vm.state_space["B3"] == P * sp.Matrix.vstack(sp.zeros(n, 2), blocks["u"])


@pytest.mark.parametrize("n_modes", [1, 3])
def test_damping_shown_from_the_stiffness_is_its_own_factorisation(n_modes):
    """derivation.md shows C (and T M^-1 C T^-1, F_zdot) as K's factored entries with the
    springs replaced by the dampers: the very expressions ``factor`` gives for C itself."""
    from flexrail.derive import equations as E
    vm = VehicleModel(n_modes)
    pairs = [(vm.damping_matrix, vm.stiffness_matrix),
             (vm.table_iii_blocks["C"], vm.table_iii_blocks["K"]),
             (vm.input_matrices["zw_dot"], vm.input_matrices["zw"])]
    for C, K in pairs:
        C, K = E._with_lambda(C, vm.modes), E._with_lambda(K, vm.modes)
        assert E._compact(C, K) == C.applyfunc(lambda e: sp.factor(e) if e != 0 else e)
