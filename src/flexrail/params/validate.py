"""From the merged tables of a parameter file to a validated :class:`Parameters`: the
``[vehicle]``, ``[operation]``, ``[track]``, ``[model]`` and ``[lqg]`` tables checked
against the schema, each fault a :class:`flexrail.errors.ParameterError` naming the entry."""

from __future__ import annotations

import math

from dataclasses import replace
from typing import Any, Mapping

from flexrail.errors import MISSING, ParameterError
from flexrail.params.presets import track_spectra
from flexrail.params.schema import (MAX_MODES, MAX_PADE_ORDER, DEFAULT_MEASUREMENTS,
                                    NOISE_RANGE, PERFORMANCE_OUTPUTS, Q_RANGE, R_RANGE,
                                    SIGNALS, SPEED_KMH, _TRACK, LQGSettings, ParamSpec,
                                    Parameters, TrackSpectrum, _check_float, _check_int,
                                    _check_vehicle, _table, check_bandwidth)


def _spectrum(track: Mapping[str, Any]) -> TrackSpectrum:
    track = _table("track", track)
    spectra = track_spectra()
    known = {"spectrum", "Av", "Omega_c", "Omega_s"}
    for key in track:
        if key not in known:
            raise ParameterError(f"track.{key}", track[key],
                                 f"unknown track setting; known: {', '.join(sorted(known))}")
    name = track.get("spectrum", "FRA6")
    if not isinstance(name, str) or name not in spectra:
        raise ParameterError("spectrum", name, f"must be one of {', '.join(spectra)}")
    base = spectra[name]
    overrides = {k: _check_float(_TRACK[k], track[k]) for k in ("Av", "Omega_c", "Omega_s")
                 if k in track}
    if overrides:
        base = replace(base, name=f"{name} (modified)", **overrides)
    return base


def _lqg(section: Mapping[str, Any]) -> LQGSettings:
    """Validate the ``[lqg]`` table (already merged over the preset's)."""
    section = _table("lqg", section)
    known = {"sensors", "Q", "R", "sensor_noise", "design_pade_order", "controller_states",
             "kalman_noise_scale", "ltr_q", "ltr_q_discrete_factor", "bending_noise",
             "discrete_Q", "discrete_rolloff_hz"}
    for key in section:
        if key not in known:
            raise ParameterError(f"lqg.{key}", section[key],
                                 f"unknown LQG setting; known: {', '.join(sorted(known))}")
    sensors = section.get("sensors", list(DEFAULT_MEASUREMENTS))
    if (not isinstance(sensors, (list, tuple)) or not sensors
            or not all(isinstance(s, str) for s in sensors)):
        raise ParameterError("lqg.sensors", sensors, "must be a non-empty list of signal names")
    for s in sensors:
        if s not in SIGNALS:
            raise ParameterError("lqg.sensors", s, f"unknown sensor; known: {', '.join(SIGNALS)}")
    if len(set(sensors)) != len(sensors):
        raise ParameterError("lqg.sensors", sensors, "must not repeat a sensor")
    q = {name: 0.0 for name in PERFORMANCE_OUTPUTS}
    q_in = section.get("Q", {})
    if not isinstance(q_in, Mapping):
        raise ParameterError("lqg.Q", q_in, "must be a table of output name = weight")
    for k, v in q_in.items():
        if k not in PERFORMANCE_OUTPUTS:
            raise ParameterError(f"lqg.Q.{k}", v,
                                 f"unknown output; known: {', '.join(PERFORMANCE_OUTPUTS)}")
        q[k] = _weight(f"lqg.Q.{k}", v, Q_RANGE, f"({SIGNALS[k][0]})^-2")
    r = section.get("R")
    if (not isinstance(r, (list, tuple)) or len(r) != 2):
        raise ParameterError("lqg.R", r, f"must be a list of 2 weights (u1, u2), each a finite "
                             f"number in [{R_RANGE[0]:g}, {R_RANGE[1]:g}] N^-2")
    r = tuple(_weight(f"lqg.R{i + 1}", v, R_RANGE, "N^-2") for i, v in enumerate(r))
    noise_in = section.get("sensor_noise", {})
    if not isinstance(noise_in, Mapping):
        raise ParameterError("lqg.sensor_noise", noise_in, "must be a table of sensor = intensity")
    noise = {}
    for k, v in noise_in.items():
        if k not in SIGNALS:
            raise ParameterError(f"lqg.sensor_noise.{k}", v,
                                 f"unknown sensor; known: {', '.join(SIGNALS)}")
        noise[k] = _weight(f"lqg.sensor_noise.{k}", v, NOISE_RANGE, f"({SIGNALS[k][0]})^2 s")
    for s in sensors:
        if s not in noise:
            raise ParameterError(f"lqg.sensor_noise.{s}", MISSING,
                                 "every sensor needs a noise intensity")
    noise = {s: noise[s] for s in sensors}
    design_order = _check_int("lqg.design_pade_order", section.get("design_pade_order", 2), 1,
                              MAX_PADE_ORDER)
    states = _check_int("lqg.controller_states", section.get("controller_states", 0), 0, 200)
    scale = _weight("lqg.kalman_noise_scale", section.get("kalman_noise_scale", 1.0),
                    (1e-3, 1e3), "")
    ltr_q = _weight("lqg.ltr_q", section.get("ltr_q", 0.0), (0.0, 1e8), "N s^1/2")
    ltr_factor = _weight("lqg.ltr_q_discrete_factor", section.get("ltr_q_discrete_factor", 1.0),
                         (1e-3, 1e3), "")
    bending = _weight("lqg.bending_noise", section.get("bending_noise", 0.0), (0.0, 1.0),
                      "s^-3")
    dq_in = section.get("discrete_Q", {})
    if not isinstance(dq_in, Mapping):
        raise ParameterError("lqg.discrete_Q", dq_in,
                             "must be a table of output name = factor on its Q at 1 ms")
    dq = {}
    for k, v in dq_in.items():
        if k not in PERFORMANCE_OUTPUTS:
            raise ParameterError(f"lqg.discrete_Q.{k}", v,
                                 f"unknown output; known: {', '.join(PERFORMANCE_OUTPUTS)}")
        dq[k] = _weight(f"lqg.discrete_Q.{k}", v, (1e-3, 1e3), "")
    rolloff = _weight("lqg.discrete_rolloff_hz", section.get("discrete_rolloff_hz", 0.0),
                      (0.0, 1e4), "Hz")
    return LQGSettings(tuple(sensors), q, r, noise, design_order, states, scale, ltr_q,
                       ltr_factor, bending, dq, rolloff)


def _weight(name: str, v: Any, bounds: tuple[float, float], unit: str) -> float:
    return _check_float(ParamSpec(name, unit, name, *bounds), v)


def _validate(data: Mapping[str, Any]) -> Parameters:
    vehicle = _check_vehicle(data.get("vehicle", {}))
    operation = dict(_table("operation", data.get("operation", {})))
    for key in operation:
        if key != "speed_kmh":
            raise ParameterError(f"operation.{key}", operation[key],
                                 "unknown operation setting; known: speed_kmh")
    if "speed_kmh" not in operation:
        raise ParameterError("speed_kmh", MISSING, SPEED_KMH.allowed)
    V = _check_float(SPEED_KMH, operation["speed_kmh"]) / 3.6
    spectrum = _spectrum(data.get("track", {}))
    model = dict(_table("model", data.get("model", {})))
    for key in model:
        if key not in ("modes", "pade_order"):
            raise ParameterError(f"model.{key}", model[key],
                                 "unknown model setting; known: modes, pade_order")
    modes = _check_int("modes", model.get("modes", 1), 1, MAX_MODES)
    pade = _check_int("pade_order", model.get("pade_order", 2), 1, MAX_PADE_ORDER)
    lqg = _lqg(data.get("lqg", {}))
    actuator = dict(_table("actuator", data.get("actuator", {})))
    for key in actuator:
        if key != "bandwidth_hz":
            raise ParameterError(f"actuator.{key}", actuator[key],
                                 "unknown actuator setting; known: bandwidth_hz")
    bandwidth = check_bandwidth(actuator.get("bandwidth_hz", math.inf))
    return Parameters(str(data.get("name", "custom")), vehicle, V, spectrum, modes, pade, lqg,
                      bandwidth)
