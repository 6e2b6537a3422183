# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # 03 — Track excitation and wheel delays (eqs 17–19)
#
# From the track irregularity spectrum to the complete system (19):
#
# 1. the one-sided spatial PSD S(Ω) and its time-domain form S_t(ω) at speed V;
# 2. the shaping filter H(s) and the white-noise intensity W, by spectral factorisation;
# 3. the wheel delays ζ_k (17) and their [n/n] Padé approximants, coefficients and
#    state-space realisation;
# 4. the track model (18) and the complete system (19);
# 5. what the Padé approximation costs: the filter PSD against the target, and the
#    phase error of orders 1–6 over frequency.
#
# Every step calls `flexrail.derive.track` (SymPy) and asserts what it shows; the
# numbers at the end come from the numeric runtime, which never imports SymPy and only
# composes the generated track blocks (`track_blocks`, `PADE_COEFFICIENTS`):
# `flexrail.runtime.plant.blocks` (Padé models of any order) and
# `flexrail.runtime.report.track_report`.  Opened in Jupyter, each figure shows in the cell
# that draws it; it is also saved to `$FLEXRAIL_FIGURES` (default: a temporary folder).
# Run as `python derivation/03_track_and_delays.py`.

# %%
import math
import os
import tempfile
from math import factorial
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import sympy as sp

from flexrail.derive import track
from flexrail.derive.display import show
from flexrail.derive.symbols import Av, Lb, Lw, Omega_c, Omega_s, V, s
from flexrail.derive.vehicle import VehicleModel
from flexrail.generated import flexrail_model
from flexrail.params import load_parameters, track_spectra
from flexrail.runtime.plant import blocks
from flexrail.runtime.report.comparison import bending_frequency
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.report.track_report import (format_track_report, pade_phase_error,
                                                  track_report)

FIGURES = Path(os.environ.get("FLEXRAIL_FIGURES") or tempfile.mkdtemp(prefix="flexrail-03-"))
FIGURES.mkdir(parents=True, exist_ok=True)


def is_zero(expr) -> bool:
    return sp.simplify(sp.together(expr)) == 0


Omega, omega = track.Omega, track.omega

# %% [markdown]
# ## 1. Spatial and temporal PSD
#
# One-sided, Ω in rad/m (DESIGN.md, "Track excitation").  The variance is the integral
# over Ω from 0 to ∞.

# %%
S = track.spatial_psd()
show("S(Omega)", S)
variance = sp.integrate(S, (Omega, 0, sp.oo))
# ERRATA 12: two different cut-offs in the denominator
assert is_zero(sp.denom(sp.factor(S)) - (Omega**2 + Omega_s**2) * (Omega**2 + Omega_c**2))
# ERRATA 11: the FRA constants are in rad/m (the preset's values)
_fra = load_parameters().spectrum
assert (_fra.Omega_c, _fra.Omega_s) == (0.8245, 0.4380)
show("int_0^oo S dOmega", sp.simplify(variance))
assert is_zero(variance - sp.pi * Av * Omega_c / (2 * Omega_s * (Omega_s + Omega_c)))

# %% [markdown]
# At speed V a wavenumber Ω is met at ω = VΩ rad/s.  The same variance must come out of
# the time-domain PSD, which fixes the 1/V: S_t(ω) = S(ω/V)/V.

# %%
St = track.temporal_psd()
show("S_t(omega)", St)
assert is_zero(St - S.subs(Omega, omega / V) / V)
# term by term over the partial fractions (integrating S_t whole takes SymPy minutes)
St_fractions = sp.apart(St, omega)
show("S_t(omega)", St_fractions)
St_variance = sum(sp.integrate(term, (omega, 0, sp.oo)) for term in sp.Add.make_args(St_fractions))
assert is_zero(St_variance - variance)

# %% [markdown]
# ## 2. Shaping filter (spectral factorisation)
#
# With s = jω, S_t(-s²) has the poles ±VΩ_s, ±VΩ_c; H(s) takes the stable ones and unit
# DC gain.  Driven by white noise γ with E[γ(t)γ(t+τ)] = W δ(τ), its output has the
# one-sided PSD W|H(jω)|²/π; matching S_t gives W.

# %%
f = track.shaping_filter()
show("H(s)", f.H)
show("W", f.W)
show("A_f", f.A)
show("B_f", f.B)
a, b = V * Omega_s, V * Omega_c
assert is_zero(f.H - a * b / ((s + a) * (s + b)))
assert is_zero(f.W - sp.pi * Av / (V * Omega_s**2))           # ERRATA 15
H_jw = f.H.subs(s, sp.I * omega)
H_mjw = f.H.subs(s, -sp.I * omega)
assert is_zero(sp.expand(f.W / sp.pi * H_jw * H_mjw) - St)      # the filter PSD is S_t
assert all(sp.ask(sp.Q.negative(p)) for p in f.poles)            # stable
# the state-space form realises H: C (sI - A)^-1 B, first output z_w1
assert is_zero((f.C[0, :] * (s * sp.eye(2) - f.A).inv() * f.B)[0] - f.H)

# %% [markdown]
# ## 3. Wheel delays and their Padé approximants
#
# Wheel k sees z_w1(t − ζ_k) (17):

# %%
zeta = track.wheel_delays()
for k, z in enumerate(zeta, start=1):
    show(f"zeta_{k}", z)
assert all(is_zero(z - want) for z, want in zip(zeta, (0, 2 * Lw / V, 2 * Lb / V,
                                                      (2 * Lw + 2 * Lb) / V)))

# %% [markdown]
# The [n/n] Padé approximant of e^{−p} (p = sτ) is derived in `track.pade_coefficients` by
# matching the Taylor series to order 2n.  The result is the classical closed form
# D(p) = Σ c_i p^i, N(p) = D(−p), c_i = (2n − i)! n! / ((2n)! i! (n − i)!).

# %%
p = track.p
for n in range(1, 7):
    num, den = track.pade_coefficients(n)
    c = [sp.Rational(factorial(2 * n - i) * factorial(n),
                     factorial(2 * n) * factorial(i) * factorial(n - i)) for i in range(n + 1)]
    assert list(den) == c and list(num) == [(-1) ** i * ci for i, ci in enumerate(c)], n
    approx = sum(cn * p**i for i, cn in enumerate(num)) / sum(cd * p**i for i, cd in enumerate(den))
    err = sp.series(approx - sp.exp(-p), p, 0, 2 * n + 2).removeO()
    assert sp.Poly(err, p).monoms()[-1][0] == 2 * n + 1, n          # error starts at p^(2n+1)
    if n <= 3:
        show(f"[{n}/{n}](p)", sp.factor(approx))

# %% [markdown]
# The realisation used in (18): N(p) = D(−p), so the approximant factors over the poles of
# D (found to 30 digits) into all-pass sections, each realised lossless-balanced and
# connected in series, then scaled to s (A = A₀/τ, B = B₀/√τ, C = C₀/√τ).  A controllable
# canonical form would have the same transfer function but loses every digit of a
# Lyapunov RMS by order 9.  Its transfer function is the approximant (checked at 30 digits
# at several frequencies), and it is lossless: A + Aᵀ = −BBᵀ.

# %%
tau = sp.Symbol("tau", positive=True)
for n in range(1, 9):
    A, B, C, D = track.pade_realisation(n, tau)
    for w in (sp.Rational(1, 10), 3, 40):
        at = {tau: sp.Rational(1, 5), s: sp.I * w}
        tf = (C.xreplace(at) * (at[s] * sp.eye(n) - A.xreplace(at)).inv() * B.xreplace(at))[0]
        tf += D
        want = track.pade_transfer_function(n, tau).xreplace(at)
        assert abs(sp.N(tf - want, 30)) < 1e-25, n
    lossless = (A + A.T + B * B.T).xreplace({tau: sp.Rational(1, 5)})
    assert max(abs(sp.N(v, 30)) for v in lossless) < 1e-25, n
A2, B2, C2, D2 = track.pade_realisation(2, tau)
show("A_d (n=2)", A2)
show("B_d (n=2)", B2)
show("C_d (n=2)", C2)
show("D_d (n=2)", D2)

# %% [markdown]
# ## 4. Track model (18) and complete system (19)
#
# States z_w1, ż_w1 (filter), then n Padé states per delayed wheel, each delay driven by
# z_w1:  ẋ_w = A_w x_w + B_w γ,  z_w = C_w x_w,  ż_w = C_w A_w x_w + C_w B_w γ.

# %%
tm = track.track_model(2)
print("track states:", " ".join(tm.states))
show("A_w", tm.Aw)
show("B_w", tm.Bw)
show("C_w", tm.Cw)
assert (tm.Cw * tm.Bw).is_zero_matrix          # no white noise fed through to ż_w
# ERRATA 13: wheel 1 has no delay states; wheels 2-4 get 2 Padé states each
assert tm.states[:2] == ("zw1", "zw1_dot") and len(tm.states) == 2 + 3 * 2
assert tm.Cw[0, :] == sp.Matrix([[1] + [0] * 7])

# %% [markdown]
# (19) couples them to the vehicle (16):
# Ã = [[A, B₁C_wA_w + B₂C_w], [0, A_w]], B̃₁ = [B₁C_wB_w; B_w], B̃₂ = [B₃; 0].
# Evaluated at the default parameters it must equal both the generated
# `complete_system` and the runtime's composition of the generated blocks
# (`blocks.complete_system`, the same cascade of all-pass sections).

# %%
vm = VehicleModel(1)
vehicle_sym = vm.matrices()
combined_sym = track.complete_system(vehicle_sym, tm)
print({k: v.shape for k, v in combined_sym.items()})

params = load_parameters()
values = params.symbol_values()
subs = {sp.Symbol(k, positive=True): v for k, v in values.items()}
defs = {sym: expr.xreplace(subs) for sym, expr in vm.shape_definitions}
runtime = systems(load_model(), params)       # the checked loader, at these parameters
vehicle = runtime.vehicle
generated = flexrail_model.complete_system(values)
assembled = blocks.complete_system(vehicle, runtime.track, 2)
for key in ("A", "B1", "B2", "C2"):
    M = np.array(combined_sym[key].xreplace(defs).xreplace(subs).evalf(), dtype=float)
    scale = np.abs(M).max()
    assert np.allclose(M, generated[key], rtol=1e-10, atol=1e-12 * scale), key
    assert np.allclose(M, assembled[key], rtol=1e-10, atol=1e-12 * scale), key
assert math.isclose(float(tm.W.xreplace(subs)), generated["W"], rel_tol=1e-14)
assert math.isclose(float(tm.W.xreplace(subs)), runtime.track.W, rel_tol=1e-14)
print("(19) symbolic = generated = composed from the generated blocks at the default parameters")

# %% [markdown]
# ## 5. What it costs
#
# **Filter PSD against the target** at the default speed (300 km/h): the derived W and H,
# evaluated, and the generated track blocks (`TrackBlocks.psd`), against S_t.

# %%
St_num = sp.lambdify(omega, St.xreplace(subs), "numpy")
filt_num = sp.lambdify(omega, (f.W / sp.pi * H_jw * H_mjw).xreplace(subs), "numpy")
w = np.logspace(-1, 3, 400)
target, filtered = St_num(w), np.real(filt_num(w))
assert np.allclose(filtered, target, rtol=1e-12)
assert np.allclose(runtime.track.psd(w), target, rtol=1e-12)

fig, ax = plt.subplots(figsize=(6.4, 4.0))
ax.loglog(w / (2 * np.pi), target, lw=3, alpha=0.4, label="target $S_t(\\omega)=S(\\omega/V)/V$")
ax.loglog(w / (2 * np.pi), filtered, "k--", lw=1, label="filter $W|H(j\\omega)|^2/\\pi$")
ax.set_xlabel("frequency (Hz)")
ax.set_ylabel("PSD of $z_{w1}$ (m$^2$ s/rad)")
ax.set_title(f"Track {params.spectrum.name} at {params.speed_kmh:g} km/h")
ax.legend()
ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
fig.savefig(FIGURES / "03_track_psd.png", dpi=120)

# %% [markdown]
# **Padé phase error** against the exact phase −ωζ for orders 1–6 and the three delays,
# from the derived approximants; the runtime's `pade_phase_error` (the Padé delay it
# composes from the generated coefficients) must agree.  The dashed line is the first
# bending frequency.

# %%
taus = [float(z.xreplace(subs)) for z in zeta[1:]]
f_bend = bending_frequency(runtime)
fw = np.linspace(0.0, 15.0, 1501)
fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
for ax, k, tau_k in zip(axes, (2, 3, 4), taus):
    for n in range(1, 7):
        P = sp.lambdify(s, track.pade_transfer_function(n, sp.Float(tau_k)), "numpy")
        err = np.angle(P(2j * np.pi * fw)) + 2 * np.pi * fw * tau_k
        err_deg = np.degrees(np.angle(np.exp(1j * err)))
        composed = pade_phase_error(runtime.track, tau_k, n, 2 * np.pi * fw)
        assert np.allclose((err_deg - composed + 180) % 360 - 180, 0.0, atol=1e-8), (k, n)
        jumps = np.flatnonzero(np.abs(np.diff(err_deg)) > 180.0) + 1   # break at the wraps
        ax.plot(np.insert(fw, jumps, np.nan), np.insert(err_deg, jumps, np.nan),
                label=f"n = {n}")
    ax.axvline(f_bend, color="k", ls="--", lw=0.8)
    ax.set_title(f"$\\zeta_{k}$ = {1e3 * tau_k:.0f} ms")
    ax.set_xlabel("frequency (Hz)")
    ax.grid(True, alpha=0.3)
axes[0].set_ylabel("phase error (deg)")
axes[-1].legend(fontsize=8)
fig.tight_layout()
fig.savefig(FIGURES / "03_pade_phase_error.png", dpi=120)

# %% [markdown]
# At 300 km/h the short delay ζ₂ = 30 ms is harmless, but ζ₃, ζ₄ ≈ 0.2 s put the bending
# frequency at ωζ ≈ 11–13 rad, far beyond what low orders reproduce.  The runtime's
# `track_report` compares the Padé-Lyapunov RMS with the exact-delay RMS
# (`flexrail.runtime.plant.exact.exact_rms`, a closed form from lagged covariances):

# %%
report = track_report(params)
print(format_track_report(report))
assert report.generated_check < 1e-9
assert report.required_order is not None and report.required_order > params.pade_order
print(f"\nfigures written to {FIGURES}")

# %% [markdown]
# ## 6. The paper's Table III under a stated reading of its track input
#
# The paper prints its passive RMS (Table III: 2.4569, 0.2810, 0.0278, 0.0264) but neither
# its speed nor how it read its PSD.  The ratios between the four numbers do not depend
# on the track's amplitude, only on the spectrum's shape, the speed and the model, so they
# say what the track must have been.  With DESIGN.md's reading (FRA 6, two cut-offs in
# rad/m, 300 km/h) the default preset is off by ×3.7, ×7.9, ×13 and ×12.
#
# The reading `presets/paper_table3.toml` takes (each line commented there):
#
# * the printed form literally, Ω_c in both factors: Ω_s = Ω_c (ERRATA 12, 16);
# * Ω "in cycle/m": the FRA 6 corner 0.8245 rad/m turned into a frequency in cycles
#   (V·Ω_c/2π Hz) and then used as rad/s, i.e. Ω_c = 0.8245/2π = 0.131223 rad/m (ERRATA 11,
#   16); at 345 km/h the track then rolls off at 2.0 Hz, not at 12.6 Hz;
# * the paper's Padé-2 model; speed and A_v fitted (least squares on the logarithms of
#   the ratios ours/paper, flexrail's own Padé-2 Lyapunov RMS, `comparison.pade_loop_rms`
#   on `design.design_plant`: the numbers of `flexrail run`'s Padé section).

# %%
from scipy.optimize import brentq, least_squares, minimize_scalar  # noqa: E402

from flexrail.params import preset_path  # noqa: E402
from flexrail.runtime.report.comparison import PAPER_TABLE_III, pade_loop_rms  # noqa: E402
from flexrail.runtime.control.design import design_plant  # noqa: E402
from flexrail.runtime.plant.exact import exact_rms  # noqa: E402

T3 = ("az_center", "pitch_acc", "travel_front", "travel_rear")
printed = np.array([2.4569, 0.2810, 0.0278, 0.0264])                 # Table III, passive
assert np.array_equal(printed, [PAPER_TABLE_III[k][0] for k in T3])
paper_preset = load_parameters(preset_path("paper_table3"))
model = load_model()


def passive_rms(params, exact: bool = False) -> np.ndarray:
    sys_ = systems(model, params)
    if exact:
        res = exact_rms(sys_.exact_vehicle(), sys_.track).rms
    else:
        res = pade_loop_rms(design_plant(sys_, params.pade_order), None, None)
    return np.array([res[k] for k in T3])


def at(speed, Oc, Os=None, Av=None):
    over = [f"speed_kmh={float(speed)!r}", f"Omega_c={float(Oc)!r}",
            f"Omega_s={float(Oc if Os is None else Os)!r}"]
    return load_parameters(preset_path("paper_table3"), over + ([f"Av={Av!r}"] if Av else []))


def shape_misfit(params, exact: bool = False) -> tuple[np.ndarray, float]:
    """log(ours/paper) with the best amplitude removed, and that amplitude's A_v."""
    d = np.log(passive_rms(params, exact)) - np.log(printed)
    return d - d.mean(), params.spectrum.Av * math.exp(-2 * d.mean())


def worst(params, exact: bool = False) -> float:
    """The largest |ours/paper - 1| of the four, amplitude refitted."""
    return float(np.max(np.abs(np.expm1(shape_misfit(params, exact)[0]))))


OC = 0.8245 / (2 * math.pi)
got = passive_rms(paper_preset)
off = got / printed - 1
for k, g, pp, o in zip(T3, got, printed, off):
    print(f"{k:<13} flexrail Padé-2 {g:.5g}   paper {pp:.5g}   {100 * o:+.1f} %")
# ERRATA 16: the printed form, corner over 2 pi, gives Table III; DESIGN.md's reading cannot
assert np.all(np.abs(off) < 0.05) and np.max(np.abs(off)) < 0.026
assert worst(at(345.0, 0.8245, 0.4380)) > 0.5 and worst(load_parameters()) > 0.5
assert paper_preset.spectrum.Omega_c == paper_preset.spectrum.Omega_s == round(OC, 6)
corner_hz = paper_preset.V * OC / (2 * math.pi)
fra_hz = paper_preset.V * 0.8245 / (2 * math.pi)
print(f"temporal corner {corner_hz:.2f} Hz (FRA 6 read as DESIGN.md reads it: {fra_hz:.1f} Hz)")
assert 1.95 < corner_hz < 2.05 and 12 < fra_hz < 13

# %% [markdown]
# **The fit.** With the reading fixed, only the speed moves the ratios.  The least
# squares optimum is at 344 km/h; the preset rounds it to 345 and A_v to 2.34e-4 m·rad.
# Every number stays within 5 % from about 310 to 371 km/h, so the speed is not pinned.

# %%
fit = least_squares(lambda x: shape_misfit(at(x[0], OC))[0], [330.0], x_scale=[30.0])
v_best = float(fit.x[0])
_, av_best = shape_misfit(at(v_best, OC))
print(f"best speed {v_best:.1f} km/h, A_v {av_best:.4g} m rad, "
      f"worst {100 * worst(at(v_best, OC)):.2f} %")
assert 340 < v_best < 348 and abs(av_best / paper_preset.spectrum.Av - 1) < 0.01
band = [brentq(lambda v: worst(at(v, OC)) - 0.05, a, b, xtol=0.5) for a, b in
        ((250.0, v_best), (v_best, 450.0))]
print(f"within 5 %: {band[0]:.0f}-{band[1]:.0f} km/h (A_v refitted at each speed)")
assert 305 < band[0] < 315 and 365 < band[1] < 376
assert worst(at(320.0, OC)) < 0.05                     # the E6's top speed is inside

# %% [markdown]
# **What the four numbers pin down: the temporal corner.**  Freeing Ω_c as well (the
# printed form, Ω_s = Ω_c) and fitting it at each speed, the corner V·Ω_c/2π found stays
# at 2.0–2.1 Hz from 180 to 450 km/h, while the speed band widens (within 5 % over about
# 175–460 km/h, within 2 % over about 215–330 km/h).  The two-cut-off form of DESIGN.md
# with both FRA constants over 2π (Ω_s/Ω_c = 0.531) also fits at a corner of about 2.7 Hz,
# but with the FRA values themselves it would need about 465 km/h: at 345 km/h it is 11 % off.

# %%
print(" km/h  fitted corner (Hz)  worst")
corners = {}
for v in (180.0, 255.0, 345.0, 450.0):
    r = minimize_scalar(lambda lo: float(np.sum(shape_misfit(at(v, math.exp(lo)))[0] ** 2)),
                        bounds=(math.log(0.05), math.log(0.5)), method="bounded",
                        options={"xatol": 1e-4})
    corners[v] = (v / 3.6 * math.exp(r.x) / (2 * math.pi), worst(at(v, math.exp(r.x))))
    print(f"{v:5.0f}  {corners[v][0]:18.3f}  {100 * corners[v][1]:5.2f} %")
assert all(1.95 < c < 2.15 for c, _ in corners.values())
assert corners[255.0][1] < 0.01 and all(w < 0.05 for _, w in corners.values())
two_cut = worst(at(345.0, OC, 0.4380 / (2 * math.pi)))
print(f"two cut-offs, both FRA constants over 2 pi, 345 km/h: worst {100 * two_cut:.0f} %")
assert two_cut > 0.09

# %% [markdown]
# **The same reading on the judge.**  With the wheel delays exact the same input gives
# −3.6 %, −11.5 %, +1.6 %, −1.0 % of the paper's numbers: the pitch acceleration is where
# the paper's Padé-2 model errs (+10 % against exact here, +34 % at DESIGN.md's 300 km/h
# FRA 6, section 5).

# %%
exact_off = passive_rms(paper_preset, exact=True) / printed - 1
print("exact-delay plant: " + ", ".join(f"{k} {100 * o:+.1f} %" for k, o in zip(T3, exact_off)))
assert -0.13 < exact_off[1] < -0.10 and np.all(np.abs(exact_off[[0, 2, 3]]) < 0.05)

# %% [markdown]
# **The implied A_v against the FRA classes.**  As a coefficient, A_v = 2.34 cm²·rad/m is
# 1.9 × the roughest published class (FRA 1, 1.2107) and 69 × FRA 6.  The reading changes
# the spectrum's shape, though, so the classes are met at different levels at different
# frequencies: at 345 km/h the reading's PSD equals the FRA class whose A_v is its ratio to
# FRA 6 times 0.0339 cm²·rad/m.  It is far rougher than any class at the bounce frequency
# (1 Hz) and between classes 4 and 5 at the first bending mode (8.4 Hz); only well above
# the FRA corner (12.6 Hz; both spectra then ∝ Ω⁻⁴) does it settle at A_v/4π² = 0.059,
# between classes 5 and 6 (0.060 at 100 Hz).
# The paper's white-noise convention (E{γγᵀ} = 1 with a filter of unstated gain, ERRATA
# 15) leaves its own A_v unrecoverable; the class it used stays "6" only in name.

# %%
fra = {name: s.Av for name, s in track_spectra().items() if name.startswith("FRA")}
fra6_at_v = load_parameters(overrides=[f"speed_kmh={paper_preset.speed_kmh!r}"])
reading_trk, fra6_trk = systems(model, paper_preset).track, systems(model, fra6_at_v).track
equivalent = {}
for f_hz in (1.0, 8.4, 100.0):
    w_ = np.array([2 * math.pi * f_hz])
    ratio = float(reading_trk.psd(w_)[0] / fra6_trk.psd(w_)[0])
    equivalent[f_hz] = ratio * fra["FRA6"] / 1e-4                    # cm^2 rad/m
    print(f"{f_hz:6.1f} Hz: as FRA with A_v = {equivalent[f_hz]:.3g} cm^2 rad/m")
print("FRA classes (cm^2 rad/m): " + ", ".join(f"{k} {v / 1e-4:g}" for k, v in fra.items()))
assert paper_preset.spectrum.Av > 1.9 * fra["FRA1"]
assert equivalent[1.0] > 10 * fra["FRA1"] / 1e-4
assert fra["FRA5"] / 1e-4 < equivalent[8.4] < fra["FRA4"] / 1e-4
assert fra["FRA6"] / 1e-4 < equivalent[100.0] < fra["FRA5"] / 1e-4
