"""The actuators between the controller's commands and the suspension forces (DESIGN.md,
"Physical conventions"), derived once here and generated with the other blocks.

Each secondary-suspension actuator is modelled as a first-order lag: its force f_i obeys

.. math::

    \\tau\\,\\dot f_i + f_i = u_{c,i}, \\qquad \\tau = \\frac{1}{\\omega_a},\\quad
    \\omega_a = 2\\pi f_a,

with f_a (``actuator_bandwidth_hz``) the corner frequency: the frequency at which the
force's amplitude has fallen to 1/√2 of the command's.  This module does not assume the
block that follows; it derives it from that equation:

* the state-space block ``f' = Aa f + Ba u_c``, ``u = Ca f`` by solving the ODE for f';
* its transfer function Ca (sI − Aa)⁻¹ Ba by the Laplace transform, checked against the
  ODE's own transform;
* the corner: |F(j 2π f_a)|² = 1/2, checked symbolically (so f_a is the −3 dB bandwidth and
  not, say, a time constant in disguise);
* the unit-step response by variation of constants, 1 − e^{−ω_a t}, checked against the
  ODE, for derivation.md and the tests' hand solution.

The ideal actuator of the paper is the limit f_a → ∞ (F = 1): no states, u = u_c; the
runtime composes the block only for a finite bandwidth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from flexrail.derive.display import latex
from flexrail.derive.symbols import s, t
from flexrail.errors import DerivationError
from flexrail.ir import Equation

# the schema's name of the bandwidth (flexrail.params.ACTUATOR_BANDWIDTH)
BANDWIDTH = "actuator_bandwidth_hz"
fa = sp.Symbol(BANDWIDTH, positive=True)


@dataclass(frozen=True)
class ActuatorModel:
    """The derived block for ``m`` actuators, in the bandwidth symbol ``fa``."""

    Aa: sp.Matrix
    Ba: sp.Matrix
    Ca: sp.Matrix
    rate: sp.Expr                   # ω_a in terms of f_a
    transfer: sp.Expr               # F(s) of one actuator
    step: sp.Expr                   # its unit-step response f(t), f(0) = 0
    ode: sp.Eq


@lru_cache(maxsize=None)
def actuator_model(m: int) -> ActuatorModel:
    """Derive the block of ``m`` identical first-order actuators (see the module doc)."""
    wa = sp.Symbol("omega_a", positive=True)
    f = sp.Function("f")
    uc = sp.Function("u_c")
    ode = sp.Eq(f(t).diff(t) / wa + f(t), uc(t))
    # state equation: the ODE is linear in f', so f' = -(the rest) / (its coefficient)
    residual = sp.expand(ode.lhs - ode.rhs)
    D = f(t).diff(t)
    c = residual.coeff(D)
    fdot = sp.expand(-(residual - c * D) / c)
    a, b = fdot.coeff(f(t)), fdot.coeff(uc(t))
    if c == 0 or sp.expand(fdot - (a * f(t) + b * uc(t))) != 0:
        raise DerivationError("the actuator ODE is not linear in its force and command")
    # F(s) of the block, and of the ODE's Laplace transform from rest (s F / ω_a + F = U)
    Fs = sp.cancel(b / (s - a))
    F, U = sp.symbols("F U")
    lap = sp.expand(s * F / wa + F - U)
    if sp.cancel(-lap.subs(F, 0) / lap.coeff(F) / U - Fs) != 0:
        raise DerivationError("the actuator's state space and its ODE disagree")
    # the corner: |F(jω)|² falls through 1/2 at ω = ω_a (and falls everywhere), so
    # ω_a = 2π f_a makes f_a the -3 dB bandwidth
    w = sp.Symbol("omega", positive=True)
    gain2 = sp.cancel(Fs.subs(s, sp.I * w) * Fs.subs(s, -sp.I * w))
    if sp.cancel(gain2.subs(w, wa) - sp.Rational(1, 2)) != 0 \
            or not sp.cancel(gain2.diff(w)).is_negative:
        raise DerivationError(f"the actuator's -3 dB corner is not omega_a: |F|^2 = {gain2}")
    rate = 2 * sp.pi * fa                      # ω_a at the corner frequency f_a (Hz)
    # unit step from rest, by variation of constants: f(t) = ∫₀ᵗ e^{a(t-τ)} b dτ, whose
    # antiderivative in τ is -e^{a(t-τ)} b / a (checked by differentiating it)
    tau = sp.Symbol("tau", positive=True)
    primitive = -sp.exp(a * (t - tau)) * b / a
    if sp.expand(primitive.diff(tau) - sp.exp(a * (t - tau)) * b) != 0:
        raise DerivationError("the actuator's variation-of-constants integral is wrong")
    sol = sp.expand(primitive.subs(tau, t) - primitive.subs(tau, 0))
    if sp.expand(sol.diff(t) - (a * sol + b)) != 0 or sol.subs(t, 0) != 0:
        raise DerivationError("the actuator's step response does not solve its ODE")
    eye = sp.eye(m)
    sub = {wa: rate}
    return ActuatorModel((a * eye).subs(sub), (b * eye).subs(sub), eye,
                         rate, sp.cancel(Fs.subs(sub)), sol.subs(sub),
                         ode.subs(sub))


def actuator_equation(model: ActuatorModel) -> Equation:
    """The actuator's lines of derivation.md: the ODE, the block, F(s) and the step."""
    shown = {fa: sp.Symbol("f_a", positive=True)}

    def tex(expr) -> str:
        return latex(expr.xreplace(shown))
    return Equation("A", "actuator: first-order lag at the bandwidth f_a (corner, -3 dB)", (
        tex(model.ode),
        r"\dot f = " + tex(model.Aa[0, 0]) + r"\, f + " + tex(model.Ba[0, 0])
        + r"\, u_c, \qquad u = f",
        "F(s) = " + tex(model.transfer),
        "f(t) = " + tex(model.step) + r"\quad (\text{unit step from rest})",
    ))


__all__ = ["ActuatorModel", "actuator_model", "actuator_equation", "BANDWIDTH", "fa"]
