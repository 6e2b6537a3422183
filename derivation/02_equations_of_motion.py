# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # 02 — Equations of motion of the flexible car body on two bogies (eqs 8–16)
#
# `flexrail.derive.vehicle` writes the kinetic energy T, potential energy V and Rayleigh
# dissipation R of the vehicle in physical coordinates (car body bounce z_b, pitch θ_b,
# bending q_m; bogie bounce z_tj and pitch θ_tj), applies Lagrange's equations, and changes
# to the state variables of Table III.  Nothing is typed in from the paper's (8)–(15),
# which carry sign misprints (ERRATA.md).  Every cell asserts what it shows.

# %%
import numpy as np
import sympy as sp

from flexrail.derive.display import show
from flexrail.derive.symbols import Cs, Ib, Ks, Lb, Mb
from flexrail.derive.vehicle import VehicleModel
from flexrail.params import default_parameters

vm = VehicleModel(1)

# %% [markdown]
# ## Energies
# The body's kinetic energy ½ρ∫ż² dx reduces, by the orthogonality of notebook 01, to a
# diagonal form; Table II's measured pitch inertia I_b replaces the uniform beam's ρL³/12.
# Springs and dampers act on the elongations: secondary = body at l_j minus bogie centre,
# primary = bogie frame above wheelset minus wheel.

# %%
show("T", vm.kinetic_energy)
show("V", vm.potential_energy)
show("R", vm.dissipation)
show("W_u", vm.actuator_work)
M = vm.mass_matrix
assert M.is_diagonal()
assert M[1, 1] == Ib and M[0, 0] == Mb and sp.simplify(M[6, 6] - Mb) == 0

# %% [markdown]
# ## Connecting forces (8)–(9)
# f_j = −K_s(z(l_j) − z_tj) − C_s(ż(l_j) − ż_tj) − U_j.  At l₁ = L/2 − L_b the pitch term is
# −L_b θ_b, at l₂ = L/2 + L_b it is **+L_b θ_b** (the paper prints −L_b θ_b in both).

# %%
sec, _ = vm._elongations(vm.coordinates, vm.wheel_inputs[0])
zb, thb = vm.coordinates[:2]
show("s_1", sec[0])
show("s_2", sec[1])
assert sp.expand(sec[0]).coeff(thb) == -Lb and sp.expand(sec[1]).coeff(thb) == Lb   # ERRATA 5
# ERRATA 6: the elongation is the body at l_j (rigid and bending) minus the bogie centre
assert all(sp.expand(sec[j] - vm.body_displacement(pt) + vm.coordinates[2 + 2 * j]) == 0
           for j, pt in enumerate(("l1", "l2")))
# ERRATA 4: Y_m at l_1, l_2 and L/2 are the symbols Ym_l1, Ym_l2, Ym_c
assert [s.name for k in ("l1", "l2", "c") for s in vm.shape_symbols[k]] == [
    "Y1_l1", "Y1_l2", "Y1_c"]

# %% [markdown]
# ## Lagrange's equations: (10)–(15) and (7)
# M q̈ = −∂V/∂q − ∂R/∂q̇ + ∂W_u/∂q.  Both actuators appear in the body's bounce equation
# (the paper's (10) lacks −U₁).

# %%
eoms = vm.equations_of_motion()
for e in eoms:
    show("", e)
u1, u2 = vm.actuator_inputs
bounce = sp.expand(eoms[0].rhs)
assert bounce.coeff(u1) == -1 and bounce.coeff(u2) == -1     # ERRATA 7
pitch = sp.expand(eoms[1].rhs)
assert pitch.coeff(u1) == Lb and pitch.coeff(u2) == -Lb       # ERRATA 8
# ERRATA 8: in the pitch equation a damper carries the sign of its spring
Kpitch, Cpitch = vm.stiffness_matrix[1, :6], vm.damping_matrix[1, :6]
assert sp.simplify(Cpitch.subs(Cs, 1) - Kpitch.subs(Ks, 1)) == sp.zeros(1, 6)
assert sp.expand(eoms[2].rhs).coeff(u1) == 1      # +U1 on bogie 1

# %% [markdown]
# ## The same equations as matrices: M q̈ + C q̇ + K q = F_z z_w + F_ż ż_w + F_u u
# q = (z_b, θ_b, z_t1, θ_t1, z_t2, θ_t2, q_1).  M is diagonal, C and K are symmetric (each
# spring and damper is a rank-one term k g gᵀ), and each row is one of the equations above.

# %%
Mm, Cm, Km, F = vm.mass_matrix, vm.damping_matrix, vm.stiffness_matrix, vm.input_matrices
show("M", Mm)
show("C", Cm)
show("K", Km)
show("F_z", F["zw"])
show("F_zdot", F["zw_dot"])
show("F_u", F["u"])
assert Cm == Cm.T and Km == Km.T
q, qd = sp.Matrix(vm.coordinates), sp.Matrix(vm.velocities)
qdd = sp.Matrix([sp.Symbol(f"{c.name}_ddot", real=True) for c in vm.coordinates])
zw, zwd = sp.Matrix(vm.wheel_inputs[0]), sp.Matrix(vm.wheel_inputs[1])
rhs = -Cm * qd - Km * q + F["zw"] * zw + F["zw_dot"] * zwd + F["u"] * sp.Matrix([u1, u2])
for k, e in enumerate(eoms):
    assert sp.expand(e.lhs - (Mm * qdd)[k]) == 0 and sp.expand(e.rhs - rhs[k]) == 0, k

# %% [markdown]
# ## State space (16) in the variables of Table III
# z1 = z_b − L_bθ_b, z2 = z_b + L_bθ_b; bogie frame points z_j1 = z_tj − L_wθ_tj,
# z_j2 = z_tj + L_wθ_tj.  Check one entry by hand: the coefficient of z1 in z̈1 is
# −K_s(1/M_b + L_b²/I_b).

# %%
ss = vm.state_space
names = vm.state_names
i, j = names.index("z1_dot"), names.index("z1")
show("A[z1_dot, z1]", ss["A"][i, j])
assert sp.simplify(ss["A"][i, j] + Ks * (1 / Mb + Lb**2 / Ib)) == 0
assert sp.simplify(ss["A"][i, names.index("z1_dot")] + Cs * (1 / Mb + Lb**2 / Ib)) == 0
for r in range(6):   # kinematic rows: d/dt position = velocity
    assert ss["A"][r, :] == sp.Matrix([[1 if c == r + 6 else 0 for c in range(len(names))]])
assert all(ss["B1"][i, k] == 0 and ss["B2"][i, k] == 0 for k in range(4))
# ERRATA 9: B1 multiplies ż_w (dampers C_p only), B2 z_w (springs K_p only)
from flexrail.derive.symbols import Cp, Kp  # noqa: E402
assert not ss["B1"].has(Kp) and ss["B1"].has(Cp) and not ss["B2"].has(Cp) and ss["B2"].has(Kp)

# %% [markdown]
# ## (16) in block form
# With r = T q the Table III positions and x = P (r, ṙ) (P orders them as Table III does),
#
#   A = P [[0, I], [−T M⁻¹ K T⁻¹, −T M⁻¹ C T⁻¹]] Pᵀ,  B₁ = P [0; T M⁻¹ F_ż],
#   B₂ = P [0; T M⁻¹ F_z],  B₃ = P [0; T M⁻¹ F_u].

# %%
T = vm.transformation
show("T", T)
n = len(vm.coordinates)
G = T * Mm.inv()
Tinv = T.inv()
blocks = sp.Matrix(sp.BlockMatrix([[sp.zeros(n, n), sp.eye(n)],
                                   [-G * Km * Tinv, -G * Cm * Tinv]]))
r_names = [s for s in names if not s.endswith("_dot")] + [s for s in names if s.endswith("_dot")]
P = sp.Matrix([[1 if names[i] == r_names[j] else 0 for j in range(2 * n)] for i in range(2 * n)])
assert (P * blocks * P.T - ss["A"]).applyfunc(sp.simplify) == sp.zeros(2 * n, 2 * n)
for key, Fk in (("B1", F["zw_dot"]), ("B2", F["zw"]), ("B3", F["u"])):
    lifted = P * sp.Matrix.vstack(sp.zeros(n, Fk.shape[1]), G * Fk)
    assert (lifted - ss[key]).applyfunc(sp.simplify) == sp.zeros(*ss[key].shape), key

# %% [markdown]
# ## Performance outputs and the passive vehicle at the E6 preset

# %%
C2, D = vm.outputs(("az_center", "pitch_acc", "travel_front", "travel_rear"))
show("D", D)
p = default_parameters()
subs = {sp.Symbol(k, positive=True): v for k, v in p.vehicle.items()}
defs = {s: e.xreplace(subs) for s, e in vm.shape_definitions}
A = np.array(ss["A"].xreplace(defs).xreplace(subs).evalf(), dtype=float)
ev = np.linalg.eigvals(A)
for lam in sorted(ev[ev.imag >= 0], key=abs):
    print(f"{abs(lam) / (2 * np.pi):7.3f} Hz  zeta = {-lam.real / abs(lam):6.3f}")
assert ev.real.max() < 0
print("02_equations_of_motion: all assertions hold")
