"""``--set NAME=VALUE`` overrides: one parsed (:func:`parse_override`), and each put into
the table of a parameter file where it belongs."""

from __future__ import annotations

from typing import Any, Iterable

from flexrail.errors import NO_VALUE, ParameterError
from flexrail.params.schema import _VEHICLE, VEHICLE_SCHEMA


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``--set NAME=VALUE`` override: a number, or a string for ``spectrum``."""
    if "=" not in text or not text.split("=", 1)[0].strip():
        name = text.split("=", 1)[0].strip() or text
        raise ParameterError(name, NO_VALUE, f"an override must be written --set "
                             f"{name if name.isidentifier() else 'NAME'}=VALUE")
    name, raw = (s.strip() for s in text.split("=", 1))
    if name in ("spectrum",) or name.startswith("lqg.sensors"):
        if name == "lqg.sensors":
            return name, [s.strip() for s in raw.split(",") if s.strip()]
        return name, raw
    try:
        value: Any = int(raw) if name in ("modes", "pade_order", "lqg.design_pade_order",
                                          "lqg.controller_states") else float(raw)
    except ValueError:
        try:
            value = float(raw)
        except ValueError:
            raise ParameterError(name, raw, "must be a number") from None
    return name, value


def _apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> None:
    for text in overrides:
        name, value = parse_override(text)
        if name in _VEHICLE:
            data.setdefault("vehicle", {})[name] = value
        elif name == "speed_kmh":
            data.setdefault("operation", {})["speed_kmh"] = value
        elif name == "actuator_bandwidth_hz":
            data.setdefault("actuator", {})["bandwidth_hz"] = value
        elif name in ("spectrum", "Av", "Omega_c", "Omega_s"):
            data.setdefault("track", {})[name] = value
        elif name in ("modes", "pade_order"):
            data.setdefault("model", {})[name] = value
        elif name.startswith("lqg."):
            parts = name.split(".")
            section = data.setdefault("lqg", {})
            if len(parts) == 3 and parts[1] in ("Q", "sensor_noise", "discrete_Q"):
                section.setdefault(parts[1], {})[parts[2]] = value
            elif name in ("lqg.R1", "lqg.R2"):
                r = section.get("R", [1.0, 1.0])
                if isinstance(r, (list, tuple)) and len(r) == 2:   # else lqg.R is reported
                    r = list(r)
                    r[int(name[-1]) - 1] = value
                    section["R"] = r
            elif name in ("lqg.sensors", "lqg.design_pade_order", "lqg.controller_states",
                          "lqg.kalman_noise_scale", "lqg.ltr_q", "lqg.ltr_q_discrete_factor",
                          "lqg.bending_noise", "lqg.discrete_rolloff_hz"):
                section[parts[1]] = value
            else:
                raise ParameterError(name, value, "unknown LQG setting; use lqg.Q.<output>, "
                                     "lqg.R1, lqg.R2, lqg.sensor_noise.<sensor>, lqg.sensors, "
                                     "lqg.design_pade_order, lqg.controller_states, "
                                     "lqg.kalman_noise_scale, lqg.ltr_q, "
                                     "lqg.ltr_q_discrete_factor, lqg.bending_noise, "
                                     "lqg.discrete_Q.<output>, lqg.discrete_rolloff_hz")
        else:
            known = [s.name for s in VEHICLE_SCHEMA] + [
                "speed_kmh", "actuator_bandwidth_hz", "spectrum", "Av", "Omega_c", "Omega_s",
                "modes", "pade_order", "lqg.Q.<output>", "lqg.R1", "lqg.R2", "lqg.sensor_noise.<sensor>", "lqg.sensors",
                "lqg.design_pade_order", "lqg.controller_states", "lqg.kalman_noise_scale",
                "lqg.ltr_q", "lqg.ltr_q_discrete_factor", "lqg.bending_noise",
                "lqg.discrete_Q.<output>", "lqg.discrete_rolloff_hz"]
            raise ParameterError(name, value, f"unknown parameter; known: {', '.join(known)}")
