"""The parameter schema: names, SI units, allowed ranges, the parameter set and its checks.

Units: SI everywhere inside (DESIGN.md, "Physical conventions").  Two quantities
are given in the unit of their standard and converted at load time, visibly:

* ``speed_kmh`` (km/h) becomes ``V`` (m/s): ``V = speed_kmh / 3.6``;
* a spectrum's roughness ``Av`` in cm²·rad/m becomes m·rad: ``× 1e-4``.

The checks of single values (:func:`_check_float`, :func:`_check_int`, the vehicle's
geometry, :func:`parse_sample_time`) live here beside the ranges they enforce.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from flexrail.errors import MISSING, ParameterError

MAX_MODES = 10
MAX_PADE_ORDER = 20
MAX_SAMPLE_TIME = 0.1   # s: the discrete LQG controller's sample time, at most
MIN_SAMPLE_TIME = 1e-6  # s: and at least (below it the discrete Riccati equations lose
                        # every digit to exp(A dt) - I; 5e-324 overflows them)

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

# The actuators (DESIGN.md, "Physical conventions"): each force follows its command
# through a first-order lag of this bandwidth.  Secondary-suspension actuators have
# 10-30 Hz; 0.1 Hz-100 kHz spans every real one; inf is the paper's ideal actuator.
ACTUATOR_BANDWIDTH = ParamSpec("actuator_bandwidth_hz", "Hz", "bandwidth of each actuator's "
                               "first-order lag (inf: the paper's ideal actuator)", 0.1, 1e5)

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
    # loop-transfer recovery (Doyle-Stein): ltr_q > 0 designs the LQG/LTR route, with the
    # actuators in the design model, fictitious noise ltr_q^2 Bu Bu' at the commands in
    # the Kalman filter (times ltr_q_discrete_factor at 1 ms) and bending_noise on each
    # bending rate (flexrail.runtime.control.robust); 0: the paper's LQG
    ltr_q: float = 0.0
    ltr_q_discrete_factor: float = 1.0
    bending_noise: float = 0.0
    # multipliers of Q for the 1 ms design only (output -> factor; absent: 1): the discrete
    # LQG/LTR's own trim, so that it stays within a point of the continuous one
    discrete_Q: Mapping[str, float] = field(default_factory=dict)
    # a first-order digital roll-off on each command of the 1 ms controller (Hz; 0: none):
    # without it a 1 ms LQG/LTR that overdrives its 20 Hz actuators is unstable with
    # faster ones (flexrail.runtime.control.robust, DESIGN.md)
    discrete_rolloff_hz: float = 0.0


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
    actuator_bandwidth_hz: float = math.inf     # the preset gives 20 Hz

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


def check_bandwidth(value: Any, name: str = "actuator_bandwidth_hz") -> float:
    """An actuator bandwidth in Hz: a number in the schema's range, or inf (ideal)."""
    allowed = (f"must be a number in [{ACTUATOR_BANDWIDTH.low:g}, "
               f"{ACTUATOR_BANDWIDTH.high:g}] Hz, or inf (the ideal actuator)")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, allowed)
    try:
        v = float(value)
    except OverflowError:
        raise ParameterError(name, value, allowed) from None
    if v == math.inf or ACTUATOR_BANDWIDTH.admits(v):
        return v
    raise ParameterError(name, value, allowed)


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


def parse_sample_time(value: Any, name: str = "dt") -> float:
    """The sample time of a discrete controller (``--dt``), seconds: finite, in [1e-6, 0.1].

    A string is parsed as a number.  The bound is the schema's, not a stability
    guarantee: the sampled-data loop is checked for stability where the controller is
    made (:func:`flexrail.runtime.control.export.export_controller`).
    """
    allowed = (f"must be a sample time in seconds, a finite number in [{MIN_SAMPLE_TIME:g}, "
               f"{MAX_SAMPLE_TIME:g}]")
    raw = value
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise ParameterError(name, raw, allowed) from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, raw, allowed)
    v = float(value)
    if not math.isfinite(v) or not MIN_SAMPLE_TIME <= v <= MAX_SAMPLE_TIME:
        raise ParameterError(name, raw, allowed)
    return v


def parse_axis(text: Any, name: str, low: float, high: float, unit: str = "") -> tuple[float, ...]:
    """A grid axis given as ``a,b,c`` (``--schedule-speeds 200,280,360``): finite numbers in
    [low, high], strictly increasing, at least one."""
    unit_text = f" {unit}" if unit else ""
    allowed = (f"must be comma-separated numbers in [{low:g}, {high:g}]{unit_text}, strictly "
               f"increasing")
    if not isinstance(text, str):
        raise ParameterError(name, text, allowed)
    pieces = [p.strip() for p in text.split(",")]
    try:
        axis = tuple(float(p) for p in pieces)
    except ValueError:
        raise ParameterError(name, text, allowed) from None
    if not axis or not all(math.isfinite(v) and low <= v <= high for v in axis) or any(
            b <= a for a, b in zip(axis, axis[1:])):
        raise ParameterError(name, text, allowed)
    return axis
