"""Physics of the derived model against closed forms (DESIGN.md, "Reference figures")."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy as sp

import reference as ref
from conftest import generated
from flexrail.derive import beam
from flexrail.derive.symbols import VEHICLE_SYMBOLS
from flexrail.derive.vehicle import VehicleModel

G = 9.80665
E6 = ref.E6_PARAMETERS


def _numeric(M, vm):
    subs = {VEHICLE_SYMBOLS[k]: E6[k] for k in VEHICLE_SYMBOLS}
    defs = {s: e.xreplace(subs) for s, e in vm.shape_definitions}
    return np.array(M.xreplace(defs).xreplace(subs).evalf(), dtype=float)


def test_free_free_roots_match_published_values():
    roots = beam.free_free_roots(3)
    for got, want in zip(roots, (4.730040744862704, 7.853204624095838, 10.99560783800167)):
        assert float(got) == pytest.approx(want, rel=1e-15)
        with mpmath.workdps(40):   # the root solves cosh·cos = 1 to 30 digits
            lam = mpmath.mpf(str(got))
            assert abs(mpmath.cosh(lam) * mpmath.cos(lam) - 1) < 1e-28 * mpmath.cosh(lam)


def test_characteristic_equation_is_derived_not_the_misprint():
    eq = beam.characteristic_equation()
    lam = beam.lam
    assert sp.expand(eq - (sp.cosh(lam) * sp.cos(lam) - 1)) == 0
    # the paper's cosh + cos = 1 is not satisfied at the true first root
    assert abs(math.cosh(4.730040744862704) + math.cos(4.730040744862704) - 1) > 1


def test_mode_shapes_normalised_and_orthogonal():
    residual = beam.check_modes(beam.bending_modes(4))
    assert max(residual.values()) < 1e-25


def test_first_bending_mode_frequency_and_damping():
    module, doc, _ = generated(1)
    mode = doc["modes"][0]
    assert mode["omega"] / (2 * math.pi) == pytest.approx(8.5024, abs=5e-5)
    assert 100 * mode["zeta"] == pytest.approx(0.907, abs=5e-4)


def test_mode_shape_values_at_suspensions_and_centre():
    mode = beam.bending_modes(1)[0]
    L, Lb = E6["L"], E6["Lb"]
    for x, want in ((L / 2 - Lb, 0.687276), (L / 2 + Lb, 0.687276), (L / 2, -1.215644)):
        assert float(mode.shape(sp.Float(x / L, 30))) == pytest.approx(want, abs=5e-7)
        assert float(mode.stable_shape(sp.Float(x / L, 30))) == pytest.approx(want, abs=5e-7)


@pytest.mark.parametrize("modes", [1, 3])
def test_mass_and_stiffness_symmetric_positive(modes):
    vm = VehicleModel(modes)
    M = _numeric(vm.mass_matrix, vm)
    K = _numeric(vm.stiffness_matrix, vm)
    C = _numeric(vm.damping_matrix, vm)
    for name, X in (("M", M), ("K", K), ("C", C)):
        assert np.allclose(X, X.T, rtol=0, atol=1e-9 * np.abs(X).max()), name
    assert np.linalg.eigvalsh(M).min() > 0
    assert np.linalg.eigvalsh(K).min() > 0      # the primary springs hold the vehicle
    assert np.linalg.eigvalsh(C).min() > -1e-9 * np.abs(C).max()


@pytest.mark.parametrize("modes", [1, 2, 3])
def test_passive_vehicle_asymptotically_stable(modes):
    module, _, _ = generated(modes)
    A = module.state_space(E6)["A"]
    assert np.linalg.eigvals(A).real.max() < 0


def test_undamped_vehicle_has_imaginary_eigenvalues():
    module, _, _ = generated(2)
    p = dict(E6, Cs=0.0, Cp=0.0, muI=0.0)
    ev = np.linalg.eigvals(module.state_space(p)["A"])
    assert np.abs(ev.real).max() < 1e-8 * np.abs(ev).max()


@pytest.mark.parametrize("modes", [1, 3])
def test_static_deflection_under_body_weight(modes):
    """Gravity: -g on the accelerations of z1, z2 (body) only; ∫Y dx = 0 gives q̈ no load."""
    module, _, _ = generated(modes)
    m = module.state_space(E6)
    names = list(module.STATES)
    b = np.zeros(len(names))
    for s in ("z1_dot", "z2_dot"):
        b[names.index(s)] = -G
    x = np.linalg.solve(m["A"], -b)
    z = m["C2"] @ x
    out = list(module.OUTPUTS["C2"])
    Mb, Ks, Kp = E6["Mb"], E6["Ks"], E6["Kp"]
    assert z[out.index("travel_front")] == pytest.approx(-Mb * G / (2 * Ks), rel=1e-10)
    assert z[out.index("travel_rear")] == pytest.approx(-Mb * G / (2 * Ks), rel=1e-10)
    for s in ("z111", "z112", "z121", "z122"):
        assert x[names.index(s)] == pytest.approx(-Mb * G / (4 * Kp), rel=1e-10)
    # bending: the suspensions push up with Mb g/2 each; ∫ρgY dx = 0, so
    # Mb ω² q1 = (Mb g/2)(Y(l1) + Y(l2)) = Mb g Y(l1), with the textbook mode shape
    # cosh + cos − σ(sinh + sin) at the published root (not the program's Y(l1))
    lam = 4.730040744862704
    sigma = (math.cosh(lam) - math.cos(lam)) / (math.sinh(lam) - math.sin(lam))
    b = lam * (0.5 - E6["Lb"] / E6["L"])
    y_l1 = math.cosh(b) + math.cos(b) - sigma * (math.sinh(b) + math.sin(b))
    assert y_l1 == pytest.approx(0.687276, abs=5e-7)          # DESIGN.md's figure
    omega2 = E6["EI"] * lam**4 / (E6["Mb"] * E6["L"] ** 3)
    assert x[names.index("q1")] == pytest.approx(G * y_l1 / omega2, rel=1e-9)


def test_accelerations_do_not_depend_on_wheels():
    module, _, _ = generated(1)
    m = module.state_space(E6)
    names = list(module.STATES)
    for s in ("z1_dot", "z2_dot", "q1_dot"):
        i = names.index(s)
        assert not m["B1"][i].any() and not m["B2"][i].any()
