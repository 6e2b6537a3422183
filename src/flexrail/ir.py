"""ModelIR: the one contract between the derivation and the emitters.

Frozen dataclasses that hold what the derivation produced, already printed to the target
languages (SymPy stays in ``derive/``) and evaluated at the preset.  :meth:`ModelIR.to_context`
gives the sorted, JSON-safe data that templates see, with a content hash over it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

FORMAT = "flexrail-model/1"


@dataclass(frozen=True)
class ParameterInfo:
    name: str
    unit: str
    description: str
    value: float            # at the preset the model was generated from
    low: float              # inclusive lower bound (the schema's physical range)
    high: float             # inclusive upper bound
    group: str              # "vehicle" or "track"


@dataclass(frozen=True)
class ModeInfo:
    name: str
    lam: str                # λ_m to 30 digits, as a decimal string
    sigma: str
    omega: float            # rad/s at the preset
    zeta: float


@dataclass(frozen=True)
class SystemIR:
    """One state-space system: names, numeric matrices at the preset, printed code."""

    states: tuple[str, ...]
    inputs: dict[str, tuple[str, ...]]      # matrix name -> input names
    outputs: dict[str, tuple[str, ...]]     # matrix name -> output names
    matrices: dict[str, tuple[tuple[float, ...], ...]]
    code: dict[str, dict[str, Any]]         # language -> printed program
    parameters: tuple[str, ...]             # names the program reads


@dataclass(frozen=True)
class Equation:
    number: str
    title: str
    latex: tuple[str, ...]


@dataclass(frozen=True)
class ModelIR:
    version: str
    preset: str
    n_modes: int
    pade_order: int
    spectrum: dict[str, Any]
    parameters: tuple[ParameterInfo, ...]
    modes: tuple[ModeInfo, ...]
    vehicle: SystemIR
    combined: SystemIR
    noise_intensity: float
    noise_intensity_code: dict[str, str]
    equations: tuple[Equation, ...] = field(default=())
    # the track blocks of (17)-(18) on their own (shaping filter, its intensity, the wheel
    # delays), and the [n/n] Padé coefficients of e^{-p} for every order the runtime may
    # compose: (numerator, denominator), p^0 first.  The runtime builds exact-delay and
    # any-order Padé models from these, so the physics is derived once (DESIGN.md).
    track: SystemIR | None = None
    pade_coefficients: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = ()
    # the actuators between the commands u_c and the forces u (flexrail.derive.actuator):
    # f' = Aa f + Ba u_c, u = Ca f, numbers at the preset's bandwidth (none when it is the
    # ideal actuator, inf)
    actuator: SystemIR | None = None
    actuator_bandwidth_hz: float = float("inf")

    def to_context(self) -> dict[str, Any]:
        """Sorted, JSON-safe context for the templates, with ``content_hash``.

        The hash covers everything but itself and the generator version, so a model is
        recognised as the same physics across releases that print it identically.
        """
        def system(sys: SystemIR) -> dict[str, Any]:
            return {"states": list(sys.states),
                    "inputs": {k: list(v) for k, v in sys.inputs.items()},
                    "outputs": {k: list(v) for k, v in sys.outputs.items()},
                    "matrices": {k: [list(r) for r in v] for k, v in sys.matrices.items()},
                    "code": sys.code, "parameters": list(sys.parameters)}

        ctx: dict[str, Any] = {
            "format": FORMAT,
            "preset": self.preset,
            "n_modes": self.n_modes,
            "pade_order": self.pade_order,
            "spectrum": self.spectrum,
            "parameters": [p.__dict__.copy() for p in self.parameters],
            "modes": [m.__dict__.copy() for m in self.modes],
            "vehicle": system(self.vehicle),
            "combined": system(self.combined),
            "noise_intensity": self.noise_intensity,
            "noise_intensity_code": self.noise_intensity_code,
            "equations": [{"number": e.number, "title": e.title, "latex": list(e.latex)}
                          for e in self.equations],
            "track": None if self.track is None else system(self.track),
            "pade_coefficients": [{"order": n, "num": list(num), "den": list(den)}
                                  for n, (num, den) in enumerate(self.pade_coefficients,
                                                                 start=1)],
            "actuator": None if self.actuator is None else system(self.actuator),
            # JSON has no infinity: the ideal actuator is the string "inf"
            "actuator_bandwidth_hz": ("inf" if self.actuator_bandwidth_hz == float("inf")
                                      else self.actuator_bandwidth_hz),
        }
        ctx = json.loads(json.dumps(ctx, sort_keys=True))
        ctx["content_hash"] = content_hash(ctx)
        ctx["version"] = self.version
        return ctx


def content_hash(ctx: dict[str, Any]) -> str:
    """sha256 (first 16 hex digits) of the canonical JSON of a context without its hash."""
    data = {k: v for k, v in ctx.items() if k not in ("content_hash", "version")}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
