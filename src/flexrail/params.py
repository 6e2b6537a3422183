"""The parameter schema: names, SI units, allowed ranges, presets, loading and validation.

This is the only module that parses parameters (TOML files and ``NAME=VALUE``
overrides).  The CLI, the generator and the runtime all take a validated
:class:`Parameters` from here.

Units: SI everywhere inside (DESIGN.md, "Physical conventions").  Two quantities
are given in the unit of their standard and converted at load time, visibly:

* ``speed_kmh`` (km/h) becomes ``V`` (m/s): ``V = speed_kmh / 3.6``;
* a spectrum's roughness ``Av`` in cm²·rad/m becomes m·rad: ``× 1e-4``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

from flexrail.errors import MISSING, NO_VALUE, FileError, ParameterError

__all__ = [
    "ParamSpec",
    "VEHICLE_SCHEMA",
    "TRACK_SCHEMA",
    "TrackSpectrum",
    "LQGSettings",
    "Parameters",
    "SIGNALS",
    "PERFORMANCE_OUTPUTS",
    "DEFAULT_MEASUREMENTS",
    "load_parameters",
    "default_parameters",
    "track_spectra",
    "parse_override",
    "parse_sample_time",
    "check_symbol_values",
    "SPEED_KMH",
]

MAX_MODES = 10
MAX_PADE_ORDER = 20
MAX_SAMPLE_TIME = 0.1   # s: the discrete LQG controller's sample time, at most

# The catalogue of output signals (DESIGN.md): performance outputs z and measurements y
# are both drawn from it.
SIGNALS: dict[str, tuple[str, str]] = {
    "az_center": ("m/s^2", "vertical acceleration of the car body at x = L/2, bending included"),
    "pitch_acc": ("rad/s^2", "pitch acceleration of the car body"),
    "travel_front": ("m", "car body at l1 (bending included) minus the centre of bogie 1"),
    "travel_rear": ("m", "car body at l2 (bending included) minus the centre of bogie 2"),
    "az_front": ("m/s^2", "vertical acceleration of the car body at l1, bending included"),
    "az_rear": ("m/s^2", "vertical acceleration of the car body at l2, bending included"),
}
PERFORMANCE_OUTPUTS: tuple[str, ...] = (
    "az_center", "pitch_acc", "travel_front", "travel_rear", "az_front", "az_rear",
)
DEFAULT_MEASUREMENTS: tuple[str, ...] = ("az_front", "az_rear", "travel_front", "travel_rear")


@dataclass(frozen=True)
class ParamSpec:
    """One scalar parameter of the schema: its symbol, SI unit, meaning and allowed range.

    ``low`` and ``high`` are inclusive, finite, positive bounds: the physical range of the
    quantity (below), which the generated C check (``flexrail_params_check``) enforces too.
    """

    name: str
    unit: str
    description: str
    low: float
    high: float

    @property
    def allowed(self) -> str:
        return f"must be a finite number in [{self.low:g}, {self.high:g}] ({self.unit})"

    def admits(self, value: float) -> bool:
        """Whether ``value`` (a float) is finite and within [low, high]."""
        return math.isfinite(value) and self.low <= value <= self.high


# Physical ranges.  Each spans every railway vehicle (and more): masses from a light
# trolley to a heavy freight unit (1e2-1e7 kg, the E6 car body 2.6e4 kg); inertias from
# a 100 kg, 1 m bogie to a 1e7 kg, 100 m body (M L^2 / 12); suspension stiffnesses of
# 1e3-1e10 N/m (E6: 3.6e5 secondary, 2.4e6 primary) and dampings of 10-1e8 N s/m; car
# bodies 1-100 m long (E6 24.5 m), half wheelbases 0.1-10 m, bogie centres 0.5-50 m from
# the body centre; bending stiffness 1e5-1e13 N m^2 (E6 2.2e9, an aluminium body) and
# Kelvin-Voigt damping 1-1e10 N m^2 s (E6 7.4e5).  No entry admits 0, so a subnormal,
# -0.0, 1e+-300 or a NaN is refused.
# Table II of the paper, in the schema's (and the generated C struct's) order.
VEHICLE_SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec("Mb", "kg", "car body mass", 1e2, 1e7),
    ParamSpec("Mt", "kg", "bogie mass", 1e2, 1e7),
    ParamSpec("Ib", "kg m^2", "car body pitch moment of inertia", 1.0, 1e10),
    ParamSpec("It", "kg m^2", "bogie pitch moment of inertia", 1.0, 1e9),
    ParamSpec("Cs", "N s/m", "secondary suspension damping, per bogie", 10.0, 1e8),
    ParamSpec("Cp", "N s/m", "primary suspension damping, per wheelset", 10.0, 1e8),
    ParamSpec("Ks", "N/m", "secondary suspension stiffness, per bogie", 1e3, 1e10),
    ParamSpec("Kp", "N/m", "primary suspension stiffness, per wheelset", 1e3, 1e10),
    ParamSpec("L", "m", "car body length", 1.0, 100.0),
    ParamSpec("Lw", "m", "half of the bogie wheelbase", 0.1, 10.0),
    ParamSpec("Lb", "m", "distance from the car body centre to a bogie centre", 0.5, 50.0),
    ParamSpec("EI", "N m^2", "car body bending stiffness", 1e5, 1e13),
    ParamSpec("muI", "N m^2 s", "car body internal (Kelvin-Voigt) damping", 1.0, 1e10),
)

# Speed 1-600 km/h (the rail speed record is 575 km/h).  Track: A_v within the published
# spectra (presets/track_spectra.toml: German low 4.032e-7 m rad to FRA class 1
# 1.2107e-4 m rad) divided and multiplied by 100, rounded outward; the cut-off
# wavenumbers within their published values (0.0206-0.8246 rad/m) divided and multiplied
# by 100, rounded outward: wavelengths of about 6 cm to 30 km.
SPEED_KMH = ParamSpec("speed_kmh", "km/h", "vehicle speed", 1.0, 600.0)

# Operating point and track (eqs 17-19).  V is derived from speed_kmh.
TRACK_SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec("V", "m/s", "vehicle speed (given as speed_kmh in km/h)",
              SPEED_KMH.low / 3.6, SPEED_KMH.high / 3.6),
    ParamSpec("Av", "m rad", "track roughness coefficient", 4e-9, 1.3e-2),
    ParamSpec("Omega_c", "rad/m", "track spectrum cut-off wavenumber", 2e-4, 100.0),
    ParamSpec("Omega_s", "rad/m", "track spectrum second cut-off wavenumber", 2e-4, 100.0),
)

# LQG weights and sensor noise are not physical quantities of the vehicle; their ranges
# keep the Riccati equations well inside double precision (the defaults are 3e-3-1.2e6
# for Q, 6e-9 for R, 1e-8-1e-6 for the noise intensities).
Q_RANGE = (0.0, 1e12)          # (output unit)^-2; 0 leaves an output unweighted
R_RANGE = (1e-16, 1.0)         # N^-2
NOISE_RANGE = (1e-16, 1.0)     # (sensor unit)^2 s

_VEHICLE = {s.name: s for s in VEHICLE_SCHEMA}
_TRACK = {s.name: s for s in TRACK_SCHEMA}
_AV_UNITS = {"m rad": 1.0, "cm^2 rad/m": 1e-4}


@dataclass(frozen=True)
class TrackSpectrum:
    """A named track irregularity spectrum (DESIGN.md, "Track excitation"), SI units."""

    name: str
    source: str
    Av: float
    Omega_c: float
    Omega_s: float


@dataclass(frozen=True)
class LQGSettings:
    """Weights, sensors and sensor noise of the LQG design (paper eq. 22, Section IV).

    ``Q`` weights each performance output (diagonal of Q, in output units⁻²), ``R``
    each actuator force (N⁻²); ``sensor_noise`` is the intensity of each sensor's white
    noise (the paper's ρI generalised to one value per sensor).
    """

    sensors: tuple[str, ...]
    Q: Mapping[str, float]
    R: tuple[float, float]
    sensor_noise: Mapping[str, float]
    # the design model: Padé order of the wheel delays inside the Kalman filter and the
    # regulator (the judge is always the exact-delay plant), and the controller's order
    # after balanced truncation (0: no reduction)
    design_pade_order: int = 2
    controller_states: int = 0
    # the Kalman filter is designed for kalman_noise_scale times the sensors' noise (a
    # design knob: a slower estimator; the figures always use the physical noise)
    kalman_noise_scale: float = 1.0


@dataclass(frozen=True)
class Parameters:
    """A validated parameter set: vehicle (SI), operating point, track and model structure."""

    name: str
    vehicle: Mapping[str, float]
    V: float
    spectrum: TrackSpectrum
    modes: int
    pade_order: int
    lqg: LQGSettings

    @property
    def speed_kmh(self) -> float:
        return self.V * 3.6

    def symbol_values(self) -> dict[str, float]:
        """Values of every symbol of the generated model (vehicle and track), SI."""
        values = dict(self.vehicle)
        values.update(V=self.V, Av=self.spectrum.Av, Omega_c=self.spectrum.Omega_c,
                      Omega_s=self.spectrum.Omega_s)
        return values

    def with_modes(self, modes: int) -> "Parameters":
        return replace(self, modes=_check_int("modes", modes, 1, MAX_MODES))


# ---------------------------------------------------------------- validation helpers
def _check_float(spec: ParamSpec, value: Any, name: str | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name or spec.name, value, spec.allowed)
    try:
        v = float(value)
    except OverflowError:          # an integer beyond any double
        raise ParameterError(name or spec.name, value, spec.allowed) from None
    if not spec.admits(v):
        raise ParameterError(name or spec.name, value, spec.allowed)
    return v


def _table(name: str, value: Any, what: str = "a table") -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ParameterError(name, value, f"must be {what} (a [{name}] section in TOML)")
    return value


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    allowed = f"must be an integer from {low} to {high}"
    if isinstance(value, bool):
        raise ParameterError(name, value, allowed)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int) or not (low <= value <= high):
        raise ParameterError(name, value, allowed)
    return value


def _check_vehicle(vehicle: Mapping[str, Any]) -> dict[str, float]:
    vehicle = _table("vehicle", vehicle, "a table of Table II's parameters")
    for key in vehicle:
        if key not in _VEHICLE:
            raise ParameterError(key, vehicle[key],
                                 f"unknown vehicle parameter; known: {', '.join(_VEHICLE)}")
    out = {}
    for spec in VEHICLE_SCHEMA:
        if spec.name not in vehicle:
            raise ParameterError(spec.name, MISSING, spec.allowed)
        out[spec.name] = _check_float(spec, vehicle[spec.name])
    _check_geometry(out)
    return out


def _check_geometry(values: Mapping[str, float]) -> None:
    """The rules between parameters (the generated C checks the same, in this order)."""
    if not values["Lb"] < values["L"] / 2:
        raise ParameterError("Lb", values["Lb"], f"must be < L/2 = {values['L'] / 2:g} m")
    if not values["Lw"] < values["Lb"]:
        raise ParameterError("Lw", values["Lw"],
                             f"must be < Lb = {values['Lb']:g} m (the bogies would overlap)")


def check_symbol_values(values: Mapping[str, Any]) -> None:
    """Check SI symbol values (as the generated model's functions take them): every field
    of :data:`VEHICLE_SCHEMA` in order, the geometry, then :data:`TRACK_SCHEMA` in order.

    The same rules, in the same order, as the generated C ``flexrail_params_check``; raises
    :class:`ParameterError` naming the first bad field.
    """
    for spec in VEHICLE_SCHEMA:
        if spec.name not in values:
            raise ParameterError(spec.name, MISSING, spec.allowed)
        _check_float(spec, values[spec.name])
    _check_geometry(values)
    for spec in TRACK_SCHEMA:
        if spec.name not in values:
            raise ParameterError(spec.name, MISSING, spec.allowed)
        _check_float(spec, values[spec.name])


def track_spectra() -> dict[str, TrackSpectrum]:
    """The track spectra shipped in ``presets/track_spectra.toml``, Av converted to m·rad."""
    text = resources.files("flexrail.presets").joinpath("track_spectra.toml").read_text()
    out = {}
    for name, entry in tomllib.loads(text).items():
        scale = _AV_UNITS[entry["Av_unit"]]
        out[name] = TrackSpectrum(name, entry["source"], entry["Av"] * scale,
                                  entry["Omega_c"], entry["Omega_s"])
    return out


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
             "kalman_noise_scale"}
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
    return LQGSettings(tuple(sensors), q, r, noise, design_order, states, scale)


def _weight(name: str, v: Any, bounds: tuple[float, float], unit: str) -> float:
    return _check_float(ParamSpec(name, unit, name, *bounds), v)


# ---------------------------------------------------------------- parsing
def parse_sample_time(value: Any, name: str = "dt") -> float:
    """The sample time of a discrete controller (``--dt``), seconds: finite, in (0, 0.1].

    A string is parsed as a number.  The bound is the schema's, not a stability
    guarantee: the sampled-data loop is checked for stability where the controller is
    made (:func:`flexrail.runtime.controller.export_controller`).
    """
    allowed = f"must be a sample time in seconds, a finite number in (0, {MAX_SAMPLE_TIME:g}]"
    raw = value
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise ParameterError(name, raw, allowed) from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, raw, allowed)
    v = float(value)
    if not math.isfinite(v) or not 0.0 < v <= MAX_SAMPLE_TIME:
        raise ParameterError(name, raw, allowed)
    return v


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
        elif name in ("spectrum", "Av", "Omega_c", "Omega_s"):
            data.setdefault("track", {})[name] = value
        elif name in ("modes", "pade_order"):
            data.setdefault("model", {})[name] = value
        elif name.startswith("lqg."):
            parts = name.split(".")
            section = data.setdefault("lqg", {})
            if len(parts) == 3 and parts[1] in ("Q", "sensor_noise"):
                section.setdefault(parts[1], {})[parts[2]] = value
            elif name in ("lqg.R1", "lqg.R2"):
                r = section.get("R", [1.0, 1.0])
                if isinstance(r, (list, tuple)) and len(r) == 2:   # else lqg.R is reported
                    r = list(r)
                    r[int(name[-1]) - 1] = value
                    section["R"] = r
            elif name in ("lqg.sensors", "lqg.design_pade_order", "lqg.controller_states",
                          "lqg.kalman_noise_scale"):
                section[parts[1]] = value
            else:
                raise ParameterError(name, value, "unknown LQG setting; use lqg.Q.<output>, "
                                     "lqg.R1, lqg.R2, lqg.sensor_noise.<sensor>, lqg.sensors, "
                                     "lqg.design_pade_order, lqg.controller_states, "
                                     "lqg.kalman_noise_scale")
        else:
            known = [s.name for s in VEHICLE_SCHEMA] + [
                "speed_kmh", "spectrum", "Av", "Omega_c", "Omega_s", "modes", "pade_order",
                "lqg.Q.<output>", "lqg.R1", "lqg.R2", "lqg.sensor_noise.<sensor>", "lqg.sensors",
                "lqg.design_pade_order", "lqg.controller_states", "lqg.kalman_noise_scale"]
            raise ParameterError(name, value, f"unknown parameter; known: {', '.join(known)}")


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``, tables merged recursively (so [lqg.Q] keeps other weights)."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    """A parameter file: any fault to read it is one line naming it (``--params``)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ParameterError("--params", str(path), "file not found") from None
    except IsADirectoryError:
        raise ParameterError("--params", str(path), "is a folder, not a TOML file") from None
    except OSError as exc:
        raise FileError(f"--params {path}", exc.strerror or str(exc)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError("--params", str(path), f"is not UTF-8 text (byte {exc.start}: "
                             f"{data[exc.start:exc.start + 1]!r})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--params", str(path), f"is not valid TOML ({exc})") from None


def _default_data() -> dict[str, Any]:
    text = resources.files("flexrail.presets").joinpath("e6_shinkansen.toml").read_text()
    return tomllib.loads(text)


def load_parameters(path: str | Path | None = None, overrides: Iterable[str] = (),
                    modes: int | None = None) -> Parameters:
    """Load and validate a parameter set.

    Without ``path`` the built-in E6 preset is used.  A TOML file given by ``path``
    describes the vehicle (``[vehicle]``, all of Table II) and the operating point
    (``[operation]``) completely, unless it says ``base = "e6_shinkansen"``, in which case
    its entries replace the preset's.  ``[track]``, ``[model]`` and ``[lqg]`` default to
    DESIGN's operating point.  Then each ``NAME=VALUE`` override applies, then ``modes``
    (the ``--modes`` option).  Raises :class:`flexrail.errors.ParameterError` naming the
    parameter, its value and what is allowed.
    """
    data = _default_data()
    if path is not None:
        user = _read_toml(Path(path))
        known = {"name", "source", "base", "vehicle", "operation", "track", "model", "lqg"}
        for key in user:
            if key not in known:
                raise ParameterError(key, user[key],
                                     f"unknown table; known: {', '.join(sorted(known))}")
        for key in ("name", "source", "base"):
            if key in user and not isinstance(user[key], str):
                raise ParameterError(key, user[key], "must be a string")
        for key in ("vehicle", "operation", "track", "model", "lqg"):
            if key in user:
                _table(key, user[key])
        base = user.get("base")
        if base is None:
            # a file without `base` describes its vehicle and operating point completely;
            # track, model and LQG settings default to the preset's
            data = {"vehicle": {}, "operation": {}, "track": data["track"],
                    "model": data["model"], "lqg": data["lqg"]}
        elif base != "e6_shinkansen":
            raise ParameterError("base", base, "must be 'e6_shinkansen' (the built-in preset)")
        for key, value in user.items():
            if key == "base":
                continue
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                if key == "track" and "spectrum" in value:
                    data[key] = {}
                data[key] = _merge(data[key], value)
            else:
                data[key] = value
    _apply_overrides(data, overrides)
    if modes is not None:
        data.setdefault("model", {})["modes"] = modes
    return _validate(data)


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
    return Parameters(str(data.get("name", "custom")), vehicle, V, spectrum, modes, pade, lqg)


def default_parameters() -> Parameters:
    """The paper's E6 Shinkansen at DESIGN's default operating point."""
    return load_parameters()
