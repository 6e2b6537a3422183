"""The controller the generated C holds: discretised or designed in discrete time, rounded to
:data:`~flexrail.runtime.control.discrete.EMIT_DIGITS` digits, its sampled-data loop checked
stable, and the JSON-safe context the C emitter (:mod:`flexrail.emit.c_controller`) renders.

Byte-identical regeneration rests on designing from the same numbers with the same
libraries (:mod:`flexrail.runtime.control.discrete`, module docstring).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from flexrail.errors import DesignError, ParameterError
from flexrail.runtime.control.discrete import (EMIT_DIGITS, DiscreteLQG, discretise_controller,
                                               sampled_data_loop)
from flexrail.runtime.control.lqg import LQGDesign
from flexrail.runtime.plant.system import Plant

__all__ = ["DISCRETE_DESIGN", "export_controller", "export_design", "controller_context",
           "schedule_context"]

DISCRETE_DESIGN = ("LQG designed in discrete time: the Pade design model, its cost and its "
                   "noises discretised exactly with a zero-order hold on u; regulator and "
                   "one-step Kalman predictor from the discrete Riccati equations")


def export_controller(plant: Plant, design: LQGDesign, dt: float,
                      model_content_hash: str) -> DiscreteLQG:
    """The controller as the generated C holds it: discretised, rounded, loop checked.

    Raises
    ------
    ParameterError
        ``dt`` is not a sample time in (0, 0.1] s.
    DesignError
        The sampled-data loop of ``plant`` and the rounded controller is not stable at
        ``dt`` (the message gives the spectral radius): use a shorter sample time.
    """
    dlqg = discretise_controller(design, dt, model_content_hash=model_content_hash,
                                 performance=plant.performance).rounded(EMIT_DIGITS)
    rho = sampled_data_loop(plant, dlqg).spectral_radius
    if not rho < 1.0:
        raise DesignError(f"the LQG controller sampled at dt = {dlqg.dt:g} s does not "
                          f"stabilise the vehicle (closed-loop spectral radius {rho:.6g} >= 1); "
                          f"use a shorter --dt")
    return dlqg


def export_design(design, model_content_hash: str) -> DiscreteLQG:
    """The discrete controller of a :class:`flexrail.runtime.control.design.ControllerDesign` as the
    generated C holds it: rounded to :data:`EMIT_DIGITS` digits, its sampled loop on the
    design model checked stable (the exact-plant figures are the runtime's job)."""
    from threadpoolctl import threadpool_limits
    c = design.discrete
    if c is None:
        raise DesignError("the design has no discrete controller (dt None)")
    with threadpool_limits(limits=1):
        return _export_design(design, c, model_content_hash)


def _export_design(design, c, model_content_hash: str) -> DiscreteLQG:
    dlqg = DiscreteLQG(c.A, c.B, c.C, c.D, c.dt, c.sensors, c.actuators, c.states,
                       model_content_hash, design.weights, DISCRETE_DESIGN).rounded(EMIT_DIGITS)
    rho = sampled_data_loop(design.plant, dlqg).spectral_radius
    if not rho < 1.0:
        raise DesignError(f"the discrete LQG at dt = {dlqg.dt:g} s does not stabilise the "
                          f"design model (closed-loop spectral radius {rho:.6g} >= 1)")
    return dlqg


def _json_float(v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError("coefficient", v, "must be finite")
    return v


def controller_context(dlqg: DiscreteLQG, model_content_hash: str,
                       version: str) -> dict[str, Any]:
    """The JSON-safe context the C emitter (:mod:`flexrail.emit.c_controller`) renders.

    The coefficients are those of ``dlqg`` rounded to :data:`EMIT_DIGITS` digits (a
    no-op for a controller from :func:`export_controller`).  ``model_content_hash``
    must be the one the controller was designed for.
    """
    if dlqg.model_content_hash != model_content_hash:
        raise ParameterError("model_content_hash", model_content_hash,
                             f"the controller {dlqg.design_hash} was designed for the model "
                             f"{dlqg.model_content_hash!r}")
    d = dlqg.rounded(EMIT_DIGITS)
    noise = d.weights.get("V", {})
    missing = [s for s in d.sensors if s not in noise]
    if missing:
        raise ParameterError("weights['V']", sorted(noise),
                             f"a sensor noise intensity for every sensor (missing {missing})")
    ctx = {
        "version": str(version),
        "content_hash": model_content_hash,
        "design_hash": d.design_hash,
        "dt": d.dt,
        "method": d.method,
        "digits": EMIT_DIGITS,
        "sensors": list(d.sensors),
        "actuators": list(d.actuators),
        "states": list(d.states),
        "matrices": {k: [[_json_float(v) for v in row] for row in getattr(d, k)]
                     for k in ("Ad", "Bd", "Cd", "Dd")},
        "weights": {k: [{"name": n, "value": _json_float(v)} for n, v in w.items()]
                    for k, w in d.weights.items()},
        "sensor_noise": [_json_float(noise[s]) for s in d.sensors],
    }
    return json.loads(json.dumps(ctx, sort_keys=True))


def schedule_context(fam, model_content_hash: str, version: str,
                     design_hash: str) -> dict[str, Any]:
    """The JSON-safe context of :mod:`flexrail.emit.c_schedule`: the family's grid, rules
    and names, and per node (speed-major) its discrete Phi, Gu, C1, K, M as they are (a
    :class:`flexrail.runtime.control.schedule.ControllerFamily` with a sample time).
    ``design_hash`` is its ``flexrail-controller/2`` document's."""
    if fam.dt is None:
        raise DesignError("the scheduled family has no sample time: design it with dt")
    ctx = {
        "version": str(version), "content_hash": model_content_hash,
        "design_hash": design_hash, "dt": float(fam.dt), "rule": fam.rule,
        "rolloff_hz": float(fam.rolloff_hz),
        # p of robust.command_rolloff, the same expression
        "rolloff_p": float(np.exp(-2.0 * np.pi * fam.rolloff_hz * fam.dt))
        if fam.rolloff_hz > 0.0 else 0.0,
        "discrete_rule": fam.discrete_rule, "coordinates": fam.coordinates,
        "actuator_bandwidth_hz": float(fam.actuator_bandwidth_hz),
        "sensors": list(fam.sensors), "actuators": list(fam.actuators),
        "states": [f"xs_{s}" for s in fam.states],
        "speed_kmh": list(fam.speeds_kmh), "payload": list(fam.payloads),
        "nodes": [{"speed_kmh": n.speed_kmh, "payload": n.payload,
                   **{k: [[_json_float(v) for v in row] for row in getattr(n.discrete, k)]
                      for k in ("Phi", "Gu", "C1", "K", "M")}} for n in fam.nodes],
    }
    return json.loads(json.dumps(ctx))
