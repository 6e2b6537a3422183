# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # 04 — LQG active secondary suspension: design, Tables III–IV, Figs 2–6
#
# The runtime (numpy, scipy, python-control; no SymPy) loads the generated complete system
# (19), designs the LQG of Section IV and compares passive and active suspensions.
#
# * Regulator: minimise J = ∫ zᵀQz + uᵀRu with z = C̃₂x̃ + Du, so the state weight is
#   C̃₂ᵀQC̃₂, the cross term N = C̃₂ᵀQD and the control weight R + DᵀQD.
# * Kalman filter: process noise B̃₁γ with the track intensity W, sensor noise θ with
#   intensity V = diag(ρ_i); the sensor feedthrough D₁u is subtracted in the estimator
#   (the paper's (20) writes B̃₁u where B̃₂u is meant: ERRATA.md).
# * By the separation principle the closed loop's poles are the regulator's and the
#   estimator's.

# %%
import os
import tempfile

import control
import numpy as np

from flexrail.params import default_parameters
from flexrail.runtime.comparison import compare
from flexrail.emit import write
from flexrail.runtime.figures import render_figures
from flexrail.runtime.lqg import closed_loop
from flexrail.runtime.tables import format_tables

params = default_parameters()
c = compare(params)
plant, lqg = c.systems.plant(), c.design
print("Q =", dict(params.lqg.Q))
print("R =", params.lqg.R, " sensors:", params.lqg.sensors)

# %% [markdown]
# ## The gains agree with python-control's `lqr` (with N) and `lqe`

# %%
Q = np.diag([params.lqg.Q[n] for n in plant.performance])
R = np.diag(params.lqg.R)
Qx, N, Rx = plant.C2.T @ Q @ plant.C2, plant.C2.T @ Q @ plant.D, R + plant.D.T @ Q @ plant.D
Qx, Rx = (Qx + Qx.T) / 2, (Rx + Rx.T) / 2   # symmetric to rounding, as control.care asks
K_ctrl, _, _ = control.lqr(plant.A, plant.Bu, Qx, Rx, N)
L_ctrl, _, _ = control.lqe(plant.A, plant.Bw, plant.C1, plant.W, lqg.V)
print("max |K - K_control| / max |K| =", np.abs(lqg.K - K_ctrl).max() / np.abs(K_ctrl).max())
assert np.allclose(lqg.K, K_ctrl, rtol=1e-6, atol=1e-9 * np.abs(K_ctrl).max())
assert np.allclose(lqg.L, L_ctrl, rtol=1e-6, atol=1e-9 * np.abs(L_ctrl).max())
# ERRATA 14: the control enters through B̃2 (the complete system's B2), the noise through B̃1
assert np.array_equal(plant.Bu, c.systems.combined["B2"])
assert np.array_equal(plant.Bw, c.systems.combined["B1"])

# %% [markdown]
# ## Separation: closed-loop poles = regulator poles ∪ estimator poles

# %%
from scipy.optimize import linear_sum_assignment

loop = closed_loop(plant, lqg)
poles = np.linalg.eigvals(loop.A)
union = np.concatenate([lqg.regulator_poles, lqg.estimator_poles])
dist = np.abs(poles[:, None] - union[None, :])
rows, cols = linear_sum_assignment(dist)      # pair each pole with its nearest partner
mismatch = (dist[rows, cols] / np.maximum(np.abs(union[cols]), 1.0)).max()
print("largest relative pole mismatch:", mismatch)
assert mismatch < 1e-6
assert poles.real.max() < 0

# %% [markdown]
# ## Tables III and IV (exact stationary RMS by Lyapunov), comfort indices

# %%
print(format_tables(c))
imp = c.improvement_percent
assert imp["az_center"] >= 60 and imp["pitch_acc"] >= 50
assert imp["travel_front"] >= -10 and imp["travel_rear"] >= -10

# %% [markdown]
# ## Figs 2–6: time series, PSD at the centre, frequency responses

# %%
out = os.environ.get("FLEXRAIL_FIGURES") or tempfile.mkdtemp(prefix="flexrail-04-")
paths = write(render_figures(c), out)
for p in paths:
    print(p)
    assert p.stat().st_size > 10_000
# the PSD integrates to the variance (analytic spectrum over 0.05-50 Hz)
var = np.trapezoid(c.psd["passive"]["az_center"], c.f_hz)
print("∫PSD df / RMS² (passive az_center) =", var / c.rms["passive"]["az_center"] ** 2)
assert 0.97 < var / c.rms["passive"]["az_center"] ** 2 <= 1.0 + 1e-6

# %% [markdown]
# ## The same controller on a plant with accurate delays
# The design model's [2/2] Padé delays are 22° and 61° off at the bending mode for ζ₃, ζ₄
# (notebook 03).  Connected to the plant with order-12 delays (within 1 % of exact), the
# controller still helps, but less than the design model promises.

# %%
from flexrail.runtime.robustness import evaluate_on_higher_order

r = evaluate_on_higher_order(c.systems, lqg, 12)
for name, v in r.improvement_percent.items():
    print(f"{name:<14} design model {imp[name]:6.1f} %   order-12 plant {v:6.1f} %")
assert r.improvement_percent["az_center"] > 0 and r.improvement_percent["pitch_acc"] > 0
print("04_lqg: all assertions hold")
