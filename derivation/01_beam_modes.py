# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # 01 — Free-free beam modes of the car body (eqs 1–7)
#
# The car body is a uniform Euler–Bernoulli beam with Kelvin–Voigt damping, free at both
# ends (Khadanga & Lee, eq. 1).  This notebook derives, with `flexrail.derive.beam`:
# the characteristic equation from the boundary-condition determinant, the mode shape (3)
# from its null space, the roots λ_m, the normalisation and orthogonality of the shapes,
# and the modal quantities (4)–(7).  Every cell asserts what it shows.
# Run as a script (`python derivation/01_beam_modes.py`) or open with jupytext.

# %%
import math

import sympy as sp

from flexrail.derive import beam
from flexrail.derive.display import show
from flexrail.derive.symbols import Mb
from flexrail.params import default_parameters



# %% [markdown]
# ## The PDE (1) and separation of variables
# With z(x, t) = Y(x) q(t), the unforced, undamped part gives Y'''' = β⁴ Y.  In the scaled
# coordinate ξ = x/L with λ = βL its general solution is:

# %%
show("", beam.pde())
Y = beam.general_solution()
show("Y(xi)", Y)
assert sp.simplify(sp.diff(Y, beam.xi, 4) - beam.lam**4 * Y) == 0

# %% [markdown]
# ## Free ends: Y'' = Y''' = 0 at ξ = 0 and ξ = 1
# The four conditions are linear in a1..a4.  A non-trivial solution needs the determinant
# to vanish: that is the characteristic equation, **cosh λ · cos λ = 1** (the paper prints
# cosh + cos = 1, a misprint: see ERRATA.md).

# %%
Mbc = beam.boundary_condition_matrix()
show("BC", Mbc)
char = beam.characteristic_equation()
show("characteristic equation", sp.Eq(char, 0))
det = sp.expand(Mbc.det())
det = sp.expand(det.subs({sp.sinh(beam.lam)**2: sp.cosh(beam.lam)**2 - 1,
                          sp.sin(beam.lam)**2: 1 - sp.cos(beam.lam)**2}))
assert sp.expand(det + 2 * char) == 0                                   # ERRATA 1
assert math.cosh(4.730040744862704) + math.cos(4.730040744862704) > 50  # ERRATA 1: no root

# %% [markdown]
# ## Roots, to 30 digits (mpmath)

# %%
roots = beam.free_free_roots(3)
for m, r in enumerate(roots, 1):
    print(f"lambda_{m} = {r}")
published = (4.730040744862704, 7.853204624095838, 10.99560783800167)
assert all(abs(float(r) - p) < 1e-14 for r, p in zip(roots, published))

# %% [markdown]
# ## Mode shape (3) from the null space
# With a1 = 1 the shape is Y = cosh λξ + cos λξ − σ (sinh λξ + sin λξ),
# σ = (cosh λ − cos λ)/(sinh λ − sin λ).

# %%
shape = beam.mode_shape_symbolic()
show("Y(xi)", shape)
modes = beam.bending_modes(3)
for m in modes:
    print(f"mode {m.index}: sigma = {m.sigma}, Y(0) = {float(m.shape(0)):.6f}")
    assert abs(float(m.shape(0)) - 2) < 1e-12

# %% [markdown]
# ## Normalisation ∫Y² dx = L and orthogonality, by quadrature at 30 digits
# The modes are orthogonal to bounce (Y₁ = 1), to pitch (Y₂ = x − L/2) and to each other;
# ∫Y_m''Y_n'' dx = β_m⁴ L δ_mn gives the modal stiffness.

# %%
residual = beam.check_modes(modes)
print(residual)
assert max(residual.values()) < 1e-25          # ERRATA 10 (curvature: modal damping diagonal)

# %% [markdown]
# ## Galerkin projection: eqs (4)–(7)
# Multiplying (1) by Y_m and integrating over the body gives the modal mass ρL = M_b,
# stiffness EIβ⁴L and damping μIβ⁴L, so ω_m² = EIβ⁴/ρ and 2ξ_mω_m = μIβ⁴/ρ.

# %%
proj = beam.modal_projection(modes[0])
show("m_1", proj.mass)
show("omega_1", proj.omega)
show("xi_1", proj.zeta)
assert sp.simplify(proj.mass - Mb) == 0
p = default_parameters()
subs = {sp.Symbol(k, positive=True): v for k, v in p.vehicle.items()}
f1 = float(proj.omega.xreplace(subs)) / (2 * math.pi)
z1 = float(proj.zeta.xreplace(subs))
print(f"first bending mode: {f1:.4f} Hz, damping {100 * z1:.3f} %")
assert abs(f1 - 8.5024) < 5e-5 and abs(100 * z1 - 0.907) < 5e-4   # ERRATA 3 (μI in N·m²·s)
# the paper's beta_3 = 4.73/L, not 0.54 (misprint)
assert abs(4.730040744862704 / p.vehicle["L"] - 0.19306) < 1e-5    # ERRATA 2

# %% [markdown]
# ## Y at the suspensions and the centre (used by eqs 8–15)

# %%
l1 = p.vehicle["L"] / 2 - p.vehicle["Lb"]
for name, x in (("Y(l1)", l1), ("Y(l2)", p.vehicle["L"] - l1), ("Y(L/2)", p.vehicle["L"] / 2)):
    value = float(modes[0].shape(sp.Float(x / p.vehicle["L"], 30)))
    print(f"{name} = {value:.6f}")
assert abs(float(modes[0].shape(sp.Float(l1 / p.vehicle["L"], 30))) - 0.687276) < 1e-6
assert abs(float(modes[0].shape(sp.Rational(1, 2))) + 1.215644) < 1e-6
print("01_beam_modes: all assertions hold")
