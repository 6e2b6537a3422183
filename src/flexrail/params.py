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

import copy
import math
import tomllib
from dataclasses import dataclass, replace
from functools import lru_cache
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
    "preset_path",
    "default_parameters",
    "track_spectra",
    "parse_override",
    "parse_sample_time",
    "check_symbol_values",
    "SPEED_KMH",
    "FULL_PAYLOAD_KG",
    "Distribution",
    "SweepSpec",
    "load_sweep_spec",
    "sweep_point_parameters",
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
    return dict(_shipped_spectra())


@lru_cache(maxsize=1)
def _shipped_spectra() -> dict[str, TrackSpectrum]:
    # read once per process: a sweep validates thousands of parameter sets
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
    return copy.deepcopy(_preset_data())   # the caller merges into it


@lru_cache(maxsize=1)
def _preset_data() -> dict[str, Any]:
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


def preset_path(name: str) -> Path:
    """The parameter file of a preset shipped in ``presets/`` (``--preset NAME``), for
    :func:`load_parameters`; raises :class:`ParameterError` naming the shipped ones."""
    folder = resources.files("flexrail.presets")
    shipped = sorted(f.name[:-len(".toml")] for f in folder.iterdir()
                     if f.name.endswith(".toml") and f.name != "track_spectra.toml")
    if name not in shipped:
        raise ParameterError("--preset", name, f"must be one of {', '.join(shipped)}")
    return Path(str(folder.joinpath(f"{name}.toml")))


def default_parameters() -> Parameters:
    """The paper's E6 Shinkansen at DESIGN's default operating point."""
    return load_parameters()


# ---------------------------------------------------------------- sweep specifications
# `flexrail sweep SPEC.toml` (README, "Operating envelope"): a grid of axes, optional Monte
# Carlo on top of it, and what to compute at each point.  Parsed and validated here, as
# every other parameter input; the runtime (flexrail.runtime.sweep) plans and evaluates.

# A full car's payload: 60 seated passengers at 80 kg each (an assumption: an E6 ordinary
# car seats about 60; 80 kg is a passenger with hand luggage).  It is spread evenly along
# the body, so it adds dM to Mb and the inertia of a uniform rod, dM L^2 / 12, to Ib.
FULL_PAYLOAD_KG = 60 * 80.0
SWEEP_EXTRA_AXES: dict[str, str] = {
    "payload": "passenger load as a fraction of a full car (0 empty .. 1 full, "
               f"{FULL_PAYLOAD_KG:g} kg spread along the body)",
    "actuator_bandwidth_hz": "first-order lag on each actuator force, corner frequency (Hz; "
                             "inf = ideal)",
}
_SWEEP_RANGES: dict[str, tuple[float, float, bool]] = {   # low, high, low inclusive
    "payload": (0.0, 2.0, True),
    "actuator_bandwidth_hz": (0.0, math.inf, False),      # inf: ideal actuators
    "speed_kmh": (0.0, 1000.0, False),
}
SWEEP_METHODS = ("lhs", "iid")
SWEEP_DISTRIBUTIONS = ("uniform", "normal", "lognormal")
MAX_SWEEP_POINTS = 10_000_000


@dataclass(frozen=True)
class Distribution:
    """One random parameter: ``uniform [low, high]``, ``normal [mean, std]`` or
    ``lognormal [median, sigma of ln]``, truncated to the parameter's allowed range."""

    name: str
    kind: str
    args: tuple[float, float]
    low: float
    high: float


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep specification (TOML), see :func:`load_sweep_spec`."""

    source: str
    base: str | None                       # None: the built-in preset; else a parameter file
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    n_random: int
    seed: int | None
    method: str
    distributions: tuple[Distribution, ...]
    passive: bool
    fixed: str | None                      # "default", a controller file, or None
    redesigned: bool
    map_axes: tuple[str, ...]
    document: Mapping[str, Any]            # the canonical spec (JSON-safe), as hashed

    @property
    def names(self) -> tuple[str, ...]:
        """Every swept name, axes first, in the order of the results' columns."""
        return tuple(n for n, _ in self.axes) + tuple(d.name for d in self.distributions)

    @property
    def n_grid(self) -> int:
        n = 1
        for _, values in self.axes:
            n *= len(values)
        return n

    @property
    def n_points(self) -> int:
        return self.n_grid * max(1, self.n_random)

    @property
    def hash(self) -> str:
        import hashlib
        import json
        text = json.dumps(self.document, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _sweep_range(name: str) -> tuple[float, float, bool]:
    if name in _SWEEP_RANGES:
        return _SWEEP_RANGES[name]
    spec = _VEHICLE.get(name) or _TRACK.get(name)
    return spec.low, spec.high, False


def _sweep_allowed(name: str) -> str:
    low, high, incl = _sweep_range(name)
    lo = f"[{low:g}" if incl else f"({low:g}"
    if name == "actuator_bandwidth_hz":
        return f"must be a number in {lo}, inf] (inf: ideal actuators)"
    hi = "inf)" if math.isinf(high) else f"{high:g}]"
    return f"must be a finite number in {lo}, {hi}"


def _sweep_number(name: str, value: Any, where: str) -> float:
    low, high, incl = _sweep_range(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(where, value, _sweep_allowed(name))
    v = float(value)
    finite = math.isfinite(v) or (v == math.inf and high == math.inf)
    if not finite or not ((low <= v) if incl else (low < v)) or v > high:
        raise ParameterError(where, value, _sweep_allowed(name))
    return v


def _sweepable() -> list[str]:
    return ([s.name for s in VEHICLE_SCHEMA] + ["speed_kmh", "spectrum", "Av", "Omega_c",
            "Omega_s"] + list(SWEEP_EXTRA_AXES))


def _check_sweep_name(name: str, where: str, value: Any) -> None:
    if name not in _sweepable():
        raise ParameterError(where, value, f"unknown parameter; a sweep can vary "
                             f"{', '.join(_sweepable())}")


def _base_value(base: Parameters, name: str) -> float:
    if name in base.vehicle:
        return base.vehicle[name]
    if name == "speed_kmh":
        return base.speed_kmh
    if name in ("Av", "Omega_c", "Omega_s"):
        return getattr(base.spectrum, name)
    raise ParameterError(f"axes.{name}", "relative", "a relative axis needs a base value; "
                         f"{name} has none (give its values)")


def _axis(name: str, raw: Any, base: Parameters) -> tuple[Any, ...]:
    where = f"axes.{name}"
    _check_sweep_name(name, where, raw)
    if name == "spectrum":
        spectra = track_spectra()
        if not isinstance(raw, list) or not raw:
            raise ParameterError(where, raw, "must be a non-empty list of track spectra "
                                 f"({', '.join(spectra)})")
        for v in raw:
            if v not in spectra:
                raise ParameterError(where, v, f"must be one of {', '.join(spectra)}")
        values: tuple[Any, ...] = tuple(raw)
    elif isinstance(raw, list):
        if not raw:
            raise ParameterError(where, raw, "an axis needs at least one value")
        values = tuple(_sweep_number(name, v, where) for v in raw)
    elif isinstance(raw, Mapping):
        keys = set(raw)
        kinds = keys & {"range", "relative"}
        if len(kinds) != 1 or keys != kinds | {"n"}:
            raise ParameterError(where, dict(raw), "must be a list of values, "
                                 "{range = [low, high], n = N} or {relative = [low, high], "
                                 "n = N} (factors of the base value)")
        kind = kinds.pop()
        n = _check_int(f"{where}.n", raw["n"], 1, 100_000)
        ends = raw[kind]
        if (not isinstance(ends, list) or len(ends) != 2
                or any(isinstance(e, bool) or not isinstance(e, (int, float)) or
                       not math.isfinite(e) for e in ends)):
            raise ParameterError(f"{where}.{kind}", ends, "must be two finite numbers")
        a, b = (float(e) for e in ends)
        if kind == "relative":
            ref = _base_value(base, name)
            a, b = a * ref, b * ref
        if n == 1 and a != b:
            raise ParameterError(f"{where}.n", n, "must be >= 2 for a range with two ends")
        values = tuple(a + (b - a) * i / (n - 1) if n > 1 else a for i in range(n))
        values = tuple(_sweep_number(name, v, where) for v in values)
    else:
        raise ParameterError(where, raw, "must be a list of values or {range = [low, high], "
                             "n = N}")
    if len(set(values)) != len(values):
        raise ParameterError(where, list(values), "must not repeat a value")
    return values


def _distribution(name: str, raw: Any) -> Distribution:
    where = f"random.{name}"
    _check_sweep_name(name, where, raw)
    if name == "spectrum":
        raise ParameterError(where, raw, "the track spectrum is a list axis, not random")
    if not isinstance(raw, Mapping) or len(raw) != 1 or next(iter(raw)) not in \
            SWEEP_DISTRIBUTIONS:
        raise ParameterError(where, raw, "must be one of {uniform = [low, high]}, "
                             "{normal = [mean, std]}, {lognormal = [median, sigma_ln]}")
    kind, args = next(iter(raw.items()))
    if (not isinstance(args, list) or len(args) != 2
            or any(isinstance(a, bool) or not isinstance(a, (int, float)) or
                   not math.isfinite(a) for a in args)):
        raise ParameterError(f"{where}.{kind}", args, "must be two finite numbers")
    a, b = (float(x) for x in args)
    low, high, _ = _sweep_range(name)
    if kind == "uniform":
        _sweep_number(name, a, f"{where}.uniform[0]")
        _sweep_number(name, b, f"{where}.uniform[1]")
        if not a < b:
            raise ParameterError(f"{where}.uniform", args, "must be [low, high] with low < high")
        low, high = a, b
    elif kind == "normal":
        _sweep_number(name, a, f"{where}.normal[0]")
        if not b > 0:
            raise ParameterError(f"{where}.normal[1]", b, "the standard deviation must be > 0")
    else:
        _sweep_number(name, a, f"{where}.lognormal[0]")
        if not a > 0:
            raise ParameterError(f"{where}.lognormal[0]", a, "the median must be > 0")
        if not b > 0:
            raise ParameterError(f"{where}.lognormal[1]", b, "sigma (of ln) must be > 0")
    high = min(high, 1e300)
    return Distribution(name, kind, (a, b), low, high)


def _read_spec(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ParameterError("SPEC", str(path), f"must be a readable UTF-8 TOML file "
                             f"({type(exc).__name__})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("SPEC", str(path), f"is not valid TOML ({exc})") from None


def _file_digest(path: Path, name: str) -> str:
    import hashlib
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise ParameterError(name, str(path), f"must be a readable file "
                             f"({exc.strerror or type(exc).__name__})") from None


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Load and validate a sweep specification; raises ParameterError naming the entry.

    ``path`` is a file, or the name of a spec shipped in ``presets/sweeps/``.  Tables:
    ``base`` (``"e6_shinkansen"`` or a parameter file, relative to the spec),
    ``[axes]`` (the grid: each a list, ``{range = [a, b], n = N}`` or
    ``{relative = [a, b], n = N}``), ``[random]`` (``n``, ``seed``, ``method`` = lhs | iid,
    one distribution per parameter), ``[compute]`` (``passive``, ``fixed`` = "default",
    false or a ``flexrail-controller/1`` file, ``redesigned``) and ``[figures]``
    (``map = [x, y]``, the axes of the feasibility map).  Every point's parameter set is
    checked by :func:`sweep_point_parameters` before any work (the runtime does that).
    """
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.name == str(path):
        # a shipped spec by name (presets/sweeps/<name>.toml), e.g. `flexrail sweep robustness`
        shipped = resources.files("flexrail.presets").joinpath("sweeps", f"{p.name}.toml")
        if shipped.is_file():
            p = Path(str(shipped))
    data = _read_spec(p)
    known = {"base", "axes", "random", "compute", "figures"}
    for key in data:
        if key not in known:
            raise ParameterError(key, data[key], f"unknown sweep table; known: "
                                 f"{', '.join(sorted(known))}")
    base = data.get("base", "e6_shinkansen")
    if not isinstance(base, str) or not base:
        raise ParameterError("base", base, "must be 'e6_shinkansen' or a parameter file")
    base_path: str | None = None
    base_digest = "e6_shinkansen"
    if base != "e6_shinkansen":
        bp = Path(base) if Path(base).is_absolute() else p.parent / base
        if not bp.is_file():
            raise ParameterError("base", base, "must be 'e6_shinkansen' or an existing "
                                 f"parameter file (looked for {bp})")
        base_path, base_digest = str(bp), _file_digest(bp, "base")
    base_params = load_parameters(base_path)
    axes_in = data.get("axes", {})
    if not isinstance(axes_in, Mapping):
        raise ParameterError("axes", axes_in, "must be a table of name = values")
    axes = tuple((name, _axis(name, raw, base_params)) for name, raw in axes_in.items())
    rnd = data.get("random", {})
    if not isinstance(rnd, Mapping):
        raise ParameterError("random", rnd, "must be a table")
    n_random, seed, method, dists = 0, None, "lhs", ()
    if rnd:
        n_random = _check_int("random.n", rnd.get("n"), 1, MAX_SWEEP_POINTS)
        if "seed" not in rnd:
            raise ParameterError("random.seed", None, "missing: Monte Carlo needs a seed "
                                 "(an integer >= 0) so that the sweep can be repeated")
        seed = _check_int("random.seed", rnd["seed"], 0, 2**63 - 1)
        method = rnd.get("method", "lhs")
        if method not in SWEEP_METHODS:
            raise ParameterError("random.method", method, f"must be one of "
                                 f"{', '.join(SWEEP_METHODS)}")
        dists = tuple(_distribution(k, v) for k, v in rnd.items()
                      if k not in ("n", "seed", "method"))
        if not dists:
            raise ParameterError("random", dict(rnd), "names no random parameter")
        for d in dists:
            if d.name in axes_in:
                raise ParameterError(f"random.{d.name}", d.kind, "is already an axis")
    comp = data.get("compute", {})
    if not isinstance(comp, Mapping):
        raise ParameterError("compute", comp, "must be a table")
    for key in comp:
        if key not in ("passive", "fixed", "redesigned"):
            raise ParameterError(f"compute.{key}", comp[key], "unknown; known: passive, "
                                 "fixed, redesigned")
    flags = {}
    for key, default in (("passive", True), ("redesigned", False)):
        flags[key] = comp.get(key, default)
        if not isinstance(flags[key], bool):
            raise ParameterError(f"compute.{key}", flags[key], "must be true or false")
    fixed = comp.get("fixed", "default")
    fixed_digest: str | None = None
    if fixed is False:
        fixed = None
    elif fixed != "default":
        if not isinstance(fixed, str) or not fixed:
            raise ParameterError("compute.fixed", fixed, "must be \"default\", false or the "
                                 "path of a flexrail-controller/1 JSON file")
        fp = Path(fixed) if Path(fixed).is_absolute() else p.parent / fixed
        fixed_digest = _file_digest(fp, "compute.fixed")
        fixed = str(fp)
    if not (flags["passive"] or fixed or flags["redesigned"]):
        raise ParameterError("compute", dict(comp), "computes nothing: set passive, fixed "
                             "or redesigned")
    figs = data.get("figures", {})
    if not isinstance(figs, Mapping) or set(figs) - {"map"}:
        raise ParameterError("figures", figs, "must be a table with map = [x, y]")
    names = [n for n, _ in axes]
    map_axes = figs.get("map")
    if map_axes is None:
        map_axes = [n for n, v in axes if len(v) > 1][:2]
        map_axes = map_axes if len(map_axes) == 2 else []
    if (not isinstance(map_axes, list) or len(map_axes) not in (0, 2)
            or any(m not in names for m in map_axes) or len(set(map_axes)) != len(map_axes)):
        raise ParameterError("figures.map", map_axes, f"must be two different axes of "
                             f"[axes] ({', '.join(names)})")
    n_points = max(1, n_random) * math.prod(len(v) for _, v in axes)
    if n_points > MAX_SWEEP_POINTS:
        raise ParameterError("axes", n_points, f"a sweep of at most {MAX_SWEEP_POINTS} points")
    document = {
        "base": base, "base_digest": base_digest,
        # JSON has no infinity: an ideal actuator bandwidth is written "inf"
        "axes": {n: [x if not (isinstance(x, float) and math.isinf(x)) else "inf" for x in v]
                 for n, v in axes},
        "random": ({"n": n_random, "seed": seed, "method": method,
                    "distributions": {d.name: {d.kind: list(d.args)} for d in dists}}
                   if n_random else None),
        "compute": {"passive": flags["passive"], "fixed": "default" if fixed == "default"
                    else (None if fixed is None else fixed_digest),
                    "redesigned": flags["redesigned"]},
        "figures": {"map": list(map_axes)},
    }
    return SweepSpec(str(p), base_path, axes, n_random, seed, method, dists,
                     flags["passive"], fixed, flags["redesigned"], tuple(map_axes), document)


def sweep_point_parameters(spec: SweepSpec, point: Mapping[str, Any]) -> Parameters:
    """The parameter set of one sweep point (``payload`` applied, the actuator bandwidth
    left to the runtime): the base, then each swept value as a ``NAME=VALUE`` override."""
    overrides = [f"{k}={v!r}" if not isinstance(v, str) else f"{k}={v}"
                 for k, v in point.items() if k not in SWEEP_EXTRA_AXES]
    params = load_parameters(spec.base, overrides)
    payload = point.get("payload", 0.0)
    if payload:
        dM = float(payload) * FULL_PAYLOAD_KG
        v = params.vehicle
        params = load_parameters(spec.base, overrides + [
            f"Mb={v['Mb'] + dM!r}", f"Ib={v['Ib'] + dM * v['L'] ** 2 / 12.0!r}"])
    return params
