"""The track report: what replacing the exact wheel delays by Padé approximants costs.

The vehicle (16) meets one track profile at its four wheels, wheel k seeing
:math:`z_{w1}(t - \\zeta_k)` (17).  The paper's complete system (19) replaces each
:math:`e^{-s\\zeta_k}` by an [n/n] Padé approximant.  At one speed and track this report
gives the delays, the phase error of each order at the first bending frequency, the
passive RMS with the delays exact (with its error), the RMS error of each Padé order and
the order needed for a tolerance on every output.

It composes blocks and restates no formula (DESIGN.md, "The physics exists once"):

* the model comes through :func:`flexrail.runtime.model.load_model` (manifest and stale
  checks) and :func:`~flexrail.runtime.model.systems`; the track blocks (shaping filter,
  W, ζ, the derived Padé coefficients) are the generated ``track_blocks``
  (:class:`~flexrail.runtime.plant.exact.TrackBlocks`);
* a Padé model of order n is :func:`flexrail.runtime.plant.blocks.complete_system`, its RMS one
  Lyapunov solve (:func:`flexrail.runtime.plant.simulate.stationary_rms`);
* the exact RMS is :func:`flexrail.runtime.plant.exact.exact_rms` (passive);
* the phase error is that of the Padé delay the models use
  (:func:`flexrail.runtime.plant.blocks.pade_delay`) against :math:`e^{-j\\omega\\tau}`;
* the coupled bending frequency is :func:`flexrail.runtime.report.comparison.bending_frequency`;
  the uncoupled one the same measure on the generated vehicle with the secondary
  suspension (K_s, C_s) removed, which leaves the body's free-free bending mode alone.

References
----------
.. [1] Khadanga & Lee, "Active LQG secondary suspension control of flexible bodied
   railway vehicle", eqs (16)-(19) (``paper.txt``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from flexrail.errors import ModelError, OptionError
from flexrail.params import MAX_PADE_ORDER, SIGNALS, Parameters
from flexrail.runtime.plant.blocks import complete_system, pade_delay
from flexrail.runtime.report.comparison import bending_frequency
from flexrail.runtime.plant.exact import TrackBlocks, exact_rms
from flexrail.runtime.model import GeneratedModel, VehicleSystems, load_model, systems
from flexrail.runtime.plant.simulate import stationary_rms

__all__ = ["pade_phase_error", "pade_rms", "uncoupled_bending_frequency", "TrackReport",
           "track_report", "format_track_report"]

# the parameters that connect the car body to its bogies (the secondary suspension)
_SECONDARY = ("Ks", "Cs")
# the generated complete system and the runtime's composition of the same order must agree
_GENERATED_TOLERANCE = 1e-9


def pade_phase_error(track: TrackBlocks, tau: float, order: int, omega) -> np.ndarray:
    """Phase of the [n/n] Padé delay minus the exact phase -ωτ, wrapped to (-180°, 180°].

    The delay is :func:`flexrail.runtime.plant.blocks.pade_delay` (the generated coefficients,
    realised as the models use them); ``omega`` in rad/s, the result in degrees.
    """
    A, B, C, D = pade_delay(track, tau, order)
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    if w.ndim != 1 or not np.all(np.isfinite(w)):
        raise OptionError("omega", f"array of shape {w.shape}", "a finite 1-D array (rad/s)")
    n = A.shape[0]
    X = np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (w.size, n, 1)))
    pade = X[:, :, 0] @ C[0] + D
    deg = np.degrees(np.angle(pade * np.exp(1j * w * tau)))
    return np.where(deg <= -180.0, deg + 360.0, deg)


def pade_rms(sys: VehicleSystems, combined) -> dict[str, float]:
    """Passive stationary RMS of the performance outputs of a complete system (19)
    (``blocks.complete_system`` or the generated one): one Lyapunov solve."""
    C2 = np.asarray(combined["C2"], dtype=float)
    zero = np.zeros((C2.shape[0], 1))
    rms = stationary_rms((combined["A"], combined["B1"], C2, zero), float(combined["W"]))
    return {name: rms[f"y[{i}]"] for i, name in enumerate(sys.performance)}


def uncoupled_bending_frequency(model: GeneratedModel, sys: VehicleSystems) -> float:
    """First bending frequency (Hz) of the car body alone: the generated vehicle evaluated
    with the secondary suspension removed (K_s = C_s = 0), the body's bending mode then
    being its free-free mode, measured as :func:`comparison.bending_frequency` does."""
    names = {name for name, _ in getattr(model.module, "PARAMETERS", ())}
    if not set(_SECONDARY) <= names:
        raise ModelError(f"{model.source} has no parameters {', '.join(_SECONDARY)}: the "
                         f"body cannot be freed from its bogies")
    free = model.module.state_space(dict(sys.values, **{k: 0.0 for k in _SECONDARY}))
    return bending_frequency(replace(sys, vehicle=free))


@dataclass(frozen=True)
class TrackReport:
    """What replacing the exact wheel delays by Padé approximants costs, at one speed.

    ``phase_error_deg[n]`` is the Padé phase error at the coupled first bending frequency
    for ζ₂, ζ₃, ζ₄; ``exact_rms_error`` the relative error estimate of each exact RMS;
    ``relative_error[n][output]`` is (RMS_Padé - RMS_exact)/RMS_exact; ``required_order``
    the smallest order n such that every order from n to ``max_order_searched`` has every
    |relative error| < ``tolerance`` (None if even the highest does not),
    ``required_order_error`` the largest |relative error| from there on;
    ``generated_check`` the largest relative difference between the RMS of the generated
    ``complete_system`` and of the composed one at the generated order.
    """

    name: str
    model: str
    speed_kmh: float
    spectrum: str
    delays: tuple[float, float, float]
    bending_frequency_hz: float
    uncoupled_bending_frequency_hz: float
    orders: tuple[int, ...]
    outputs: tuple[str, ...]
    phase_error_deg: dict[int, tuple[float, float, float]]
    exact_method: str
    exact_rms: dict[str, float]
    exact_rms_error: dict[str, float]
    pade_rms: dict[int, dict[str, float]]
    relative_error: dict[int, dict[str, float]]
    tolerance: float
    required_order: int | None
    required_order_error: float | None
    max_order_searched: int
    configured_order: int
    generated_order: int
    generated_check: float


def _orders(orders: Iterable[int]) -> tuple[int, ...]:
    allowed = f"integers from 1 to {MAX_PADE_ORDER}, at least one"
    try:
        out = tuple(orders)
    except TypeError:
        raise OptionError("orders", orders, allowed) from None
    if not out or any(isinstance(n, bool) or not isinstance(n, (int, np.integer))
                      or not 1 <= n <= MAX_PADE_ORDER for n in out):
        raise OptionError("orders", out, allowed)
    return tuple(int(n) for n in out)


def track_report(params: Parameters, model: GeneratedModel | None = None,
                 orders: Iterable[int] = range(1, 7), tolerance: float = 0.01,
                 max_order: int = MAX_PADE_ORDER) -> TrackReport:
    """Delays, Padé phase errors and RMS errors for ``params`` (its speed and track).

    ``model`` is a loaded model folder (default: the built-in one, :func:`load_model`).
    The order needed for ``tolerance`` is searched up to ``max(max_order, max(orders))``
    (at most ``MAX_PADE_ORDER``).  Raises :class:`ModelError` if the generated complete
    system disagrees with the composed one at the generated order.
    """
    orders = _orders(orders)
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
            and 0.0 < tolerance < 1.0):
        raise OptionError("tolerance", tolerance, "must be a number in (0, 1)")
    if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)) \
            or max_order < 1:
        raise OptionError("max_order", max_order, "must be an integer >= 1")
    model = model or load_model()
    sys = systems(model, params)
    track, outputs = sys.track, tuple(sys.performance)

    exact = exact_rms(sys.exact_vehicle(), track)
    top = min(max(int(max_order), max(orders)), MAX_PADE_ORDER)
    pade: dict[int, dict[str, float]] = {}
    rel: dict[int, dict[str, float]] = {}
    for n in sorted(set(orders) | set(range(1, top + 1))):
        pade[n] = pade_rms(sys, complete_system(sys.vehicle, track, n))
        rel[n] = {o: (pade[n][o] - exact.rms[o]) / exact.rms[o] for o in outputs}
    worst = {n: max(abs(e) for e in rel[n].values()) for n in rel}
    # "Needed": from this order on every order searched stays within the tolerance (the
    # errors are not monotone in n, so the first order that happens to meet it is not).
    required = None
    for n in range(top, 0, -1):
        if worst[n] >= tolerance:
            break
        required = n

    generated = pade_rms(sys, dict(sys.combined, W=sys.W))
    composed = pade.get(model.pade_order) or pade_rms(
        sys, complete_system(sys.vehicle, track, model.pade_order))
    check = max(abs(generated[o] - composed[o]) / abs(composed[o]) for o in outputs)
    if not check <= _GENERATED_TOLERANCE:
        raise ModelError(f"{model.source}: the generated complete_system disagrees with the "
                         f"composed one at Padé order {model.pade_order} by {check:.3g} "
                         f"(relative RMS)")

    f_bend = bending_frequency(sys)
    delays = tuple(float(t) for t in track.delays[1:])
    phase = {n: tuple(float(pade_phase_error(track, tau, n, 2.0 * math.pi * f_bend)[0])
                      for tau in delays) for n in orders}
    return TrackReport(
        name=params.name, model=model.source, speed_kmh=params.speed_kmh,
        spectrum=params.spectrum.name, delays=delays, bending_frequency_hz=f_bend,
        uncoupled_bending_frequency_hz=uncoupled_bending_frequency(model, sys),
        orders=orders, outputs=outputs, phase_error_deg=phase, exact_method=exact.method,
        exact_rms={o: exact.rms[o] for o in outputs},
        exact_rms_error={o: exact.error[o] for o in outputs},
        pade_rms={n: pade[n] for n in orders}, relative_error={n: rel[n] for n in orders},
        tolerance=tolerance, required_order=required,
        required_order_error=None if required is None else max(
            worst[n] for n in range(required, top + 1)),
        max_order_searched=top, configured_order=params.pade_order,
        generated_order=model.pade_order, generated_check=check)


def format_track_report(report: TrackReport) -> str:
    """The report as aligned plain text (what ``flexrail track-report`` prints)."""
    r = report
    lines = [f"Track excitation and wheel delays: {r.name}, {r.speed_kmh:g} km/h, "
             f"track {r.spectrum} (model: {r.model})",
             "delays (17): " + ", ".join(f"zeta{k} = {1e3 * t:.3f} ms"
                                         for k, t in enumerate(r.delays, start=2)),
             f"first bending: {r.bending_frequency_hz:.4f} Hz coupled "
             f"({r.uncoupled_bending_frequency_hz:.4f} Hz uncoupled body)",
             "",
             f"Pade phase error at {r.bending_frequency_hz:.4f} Hz (deg, wrapped to (-180, 180]):",
             f"  {'order':>5}" + "".join(f"{f'zeta{k}':>12}" for k in (2, 3, 4))]
    for n in r.orders:
        mark = "*" if n == r.configured_order else " "
        lines.append(f" {mark}{n:>5}" + "".join(f"{e:>12.4f}" for e in r.phase_error_deg[n]))
    width = max(12, max(len(o) for o in r.outputs) + 2)
    lines += ["",
              f"stationary RMS ({r.exact_method}) and Pade-Lyapunov relative error (%):",
              f"  {'':>12}" + "".join(f"{o:>{width}}" for o in r.outputs),
              f"  {'unit':>12}" + "".join(f"{SIGNALS.get(o, ('',))[0]:>{width}}"
                                          for o in r.outputs),
              f"  {'exact':>12}" + "".join(f"{r.exact_rms[o]:>{width}.6g}" for o in r.outputs),
              f"  {'+/- (rel)':>12}" + "".join(f"{r.exact_rms_error[o]:>{width}.1e}"
                                               for o in r.outputs)]
    for n in r.orders:
        mark = "*" if n == r.configured_order else " "
        lines.append(f" {mark}{'order ' + str(n):>12}"
                     + "".join(f"{100 * r.relative_error[n][o]:>{width}.3f}" for o in r.outputs))
    lines.append("")
    if r.required_order is None:
        lines.append(f"no Pade order up to {r.max_order_searched} is within "
                     f"{100 * r.tolerance:g} % on every output")
    else:
        lines.append(f"order needed for {100 * r.tolerance:g} % on every output: "
                     f"{r.required_order} (orders {r.required_order}-{r.max_order_searched}: "
                     f"at most {100 * r.required_order_error:.2f} %)")
    lines.append(f"(* configured order {r.configured_order}; the generated complete_system "
                 f"(order {r.generated_order}) agrees with the composed one to "
                 f"{r.generated_check:.1e})")
    return "\n".join(lines)
