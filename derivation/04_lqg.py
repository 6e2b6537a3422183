# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # 04 — LQG active secondary suspension, judged on the exact-delay plant
#
# This notebook follows the paper's route: the LQG of Section IV for ideal actuators
# (`presets/paper_lqg.toml`).  flexrail's shipped controller is the LQG/LTR with 20 Hz
# actuators in its design model (README, "A controller that a vehicle can carry"): behind
# real actuators the paper's LQG is unstable, which `flexrail run`'s robustness table shows.
#
# The runtime (numpy, scipy, python-control; no SymPy) loads the generated model and
# designs the LQG of Section IV on a *design model*: the complete system (19) with the
# wheel delays replaced by Padé approximants of order 12 (composed from the generated
# track blocks).  Every figure that describes the vehicle is then computed with the delays
# **exact** (`flexrail.runtime.plant.exact`): the design model is a means, never the judge.
#
# * Regulator: minimise J = ∫ zᵀQz + uᵀRu with z = C̃₂x̃ + Du: state weight C̃₂ᵀQC̃₂,
#   cross term N = C̃₂ᵀQD, control weight R + DᵀQD.
# * Kalman filter: process noise B̃₁γ with the track intensity W, sensor noise θ with
#   intensity V (designed for 3 × the physical one, a slower estimator); the sensor
#   feedthrough D₁u is subtracted in the estimator (the paper's (20) writes B̃₁u where
#   B̃₂u is meant: ERRATA.md).
# * The weights were tuned on the exact plant (`flexrail tune`).

# %%
import os
import tempfile

import control
import numpy as np

from flexrail.emit import write
from flexrail.params import load_parameters, preset_path
from flexrail.runtime.report.comparison import Settings, compare, pade_loop_rms
from flexrail.runtime.control.design import balanced_truncation, continuous_controller, design_plant
from flexrail.runtime.plant.exact import exact_rms, improvement
from flexrail.runtime.report.figures import render_figures
from flexrail.runtime.control.lqg import closed_loop
from flexrail.runtime.report.tables import format_tables

params = load_parameters(preset_path("paper_lqg"))       # the paper's route, ideal actuators
c = compare(params, settings=Settings(front_points=3))
d = c.design
plant, lqg = d.plant, d.lqg
print(d.description)
print("Q =", dict(params.lqg.Q))
print("R =", params.lqg.R, " sensors:", params.lqg.sensors)

# %% [markdown]
# ## The gains agree with python-control's `lqr` (with N) and `lqe` on the design model

# %%
Q = np.diag([params.lqg.Q[n] for n in plant.performance])
R = np.diag(params.lqg.R)
Qx, N, Rx = plant.C2.T @ Q @ plant.C2, plant.C2.T @ Q @ plant.D, R + plant.D.T @ Q @ plant.D
Qx, Rx = (Qx + Qx.T) / 2, (Rx + Rx.T) / 2   # symmetric to rounding, as control.care asks
K_ctrl, _, _ = control.lqr(plant.A, plant.Bu, Qx, Rx, N, method="scipy")
L_ctrl, _, _ = control.lqe(plant.A, plant.Bw, plant.C1, plant.W, lqg.V, method="scipy")
print("max |K - K_control| / max |K| =", np.abs(lqg.K - K_ctrl).max() / np.abs(K_ctrl).max())
assert np.allclose(lqg.K, K_ctrl, rtol=1e-5, atol=1e-7 * np.abs(K_ctrl).max())
assert np.allclose(lqg.L, L_ctrl, rtol=1e-5, atol=1e-7 * np.abs(L_ctrl).max())
# ERRATA 14: the control enters through B̃2 (the complete system's B2), the noise through B̃1
assert np.array_equal(plant.Bu[:14], c.systems.combined["B2"][:14])

# %% [markdown]
# ## Separation on the design model: closed-loop poles = regulator ∪ estimator poles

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
# ## Tables III and IV on the exact-delay plant, comfort, and the Padé-2 model below

# %%
print(format_tables(c))
imp = c.improvement_percent
assert imp["az_center"] >= 60 and imp["pitch_acc"] >= 50
assert imp["travel_front"] >= -10 and imp["travel_rear"] >= -10
assert imp["az_front"] >= 0 and imp["az_rear"] >= 0
assert c.rms["active"]["u1"] <= 7892.2 and c.rms["active"]["u2"] <= 19060.0
assert d.continuous.is_stable and d.discrete.is_stable

# %% [markdown]
# ## What each order reduction costs on the exact plant
# The full LQG has 52 states (14 vehicle, 2 filter, 3 × 12 Padé); balanced truncation of
# the (stable) controller keeps the Hankel singular values that matter.

# %%
veh, trk = c.systems.exact_vehicle(), c.systems.track
full = continuous_controller(lqg)
passive = c.rms["passive"]
print(f"{'states':>7}{'az_center %':>13}{'pitch_acc %':>13}")
from flexrail.errors import DesignError

cost = {}
for r in (52, 36, 28, 24, 20):
    ctrl = full if r == full.n_states else balanced_truncation(full, r)[0]
    try:
        i = improvement(passive, exact_rms(veh, trk, ctrl, d.sensor_noise).rms)
    except DesignError:
        print(f"{r:>7}   the closed loop is unstable")
        continue
    cost[r] = i
    print(f"{r:>7}{i['az_center']:>13.1f}{i['pitch_acc']:>13.1f}")
assert abs(cost[28]["az_center"] - cost[52]["az_center"]) < 0.5

# %% [markdown]
# ## The design model's Padé order converges to the exact plant
# The same controller on Padé-n plants (a Lyapunov equation) against the exact delays:
# the paper's order 2 is far off, order 20 close.

# %%
exact = c.rms["active"]
for n in (2, 6, 12, 20):
    pade = pade_loop_rms(design_plant(c.systems, n), d.continuous, d.sensor_noise)
    err = max(abs(pade[k] / exact[k] - 1) for k in ("az_center", "pitch_acc", "u1", "u2"))
    print(f"Padé {n:>2}: largest relative error {100 * err:6.2f} %")
    if n == 20:
        assert err < 0.02

# %% [markdown]
# ## Figs 2–7: time series (exactly shifted wheels), PSD, responses, trade-off front
# The figures of `flexrail run`, as PNG: shown here in Jupyter, and saved to
# `$FLEXRAIL_FIGURES` (default: a temporary folder).

# %%
figures = render_figures(c)
out = os.environ.get("FLEXRAIL_FIGURES") or tempfile.mkdtemp(prefix="flexrail-04-")
paths = write(figures, out)
try:                            # in Jupyter, inline; as a plain script, the paths only
    from IPython import get_ipython
    from IPython.display import Image, display
    inline = get_ipython() is not None
except ImportError:
    inline = False
for name, p in zip(figures, paths):
    print(p)
    assert p.stat().st_size > 10_000
    if inline:
        display(Image(data=figures[name], format="png"))
# the exact PSD integrates to the exact variance (0.05-50 Hz holds nearly all of it)
var = np.trapezoid(c.psd["passive"]["az_center"], c.f_hz)
print("∫PSD df / RMS² (passive az_center) =", var / c.rms["passive"]["az_center"] ** 2)
assert 0.97 < var / c.rms["passive"]["az_center"] ** 2 <= 1.0 + 1e-6
print("04_lqg: all assertions hold")
