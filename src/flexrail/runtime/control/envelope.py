"""A controller frozen at one point of the operating envelope (speed, payload): the
parameter set there and its judge on the exact-delay plant with the actuators, against
issue 18's acceptance (:data:`MUST`, :data:`AIM`).

Used by the schedule (:mod:`flexrail.runtime.control.schedule`), whose controllers are
judged at and between their nodes, and by any fixed controller for comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from flexrail.errors import ParameterError
from flexrail.params import FULL_PAYLOAD_KG, Parameters
from flexrail.runtime.control.margins import DiskMargins, disk_margins, input_loop
from flexrail.runtime.control.tune import PAPER_ACTUATOR_RMS, margins_of
from flexrail.runtime.model import GeneratedModel, systems
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.plant.blocks import LinearController
from flexrail.runtime.plant.exact import close_loop, exact_rms

__all__ = ["MUST", "AIM", "operating_point", "PointResult", "judge_point"]

# issue 18's acceptance: reductions in %, travel increase in %, margins (loop at a time,
# both at once); "aim" raises the reductions to today's targets
MUST = {"az_center": 50.0, "pitch_acc": 40.0, "travel": 10.0, "ends": 0.0,
        "disk_each": 1.0, "disk_both": 0.8}
AIM = dict(MUST, az_center=60.0, pitch_acc=50.0)


def operating_point(params: Parameters, speed_kmh: float, payload: float) -> Parameters:
    """``params`` at ``speed_kmh`` with ``payload`` (fraction of a full car) added as the
    sweep adds it: ΔM = payload × FULL_PAYLOAD_KG to Mb and ΔM L²/12 to Ib."""
    speed, load = float(speed_kmh), float(payload)
    if not (math.isfinite(speed) and 1.0 <= speed <= 600.0):
        raise ParameterError("speed_kmh", speed_kmh, "a speed in [1, 600] km/h")
    if not (math.isfinite(load) and 0.0 <= load <= 2.0):
        raise ParameterError("payload", payload, "a fraction of a full car in [0, 2]")
    v = dict(params.vehicle)
    dM = load * FULL_PAYLOAD_KG
    v["Mb"] += dM
    v["Ib"] += dM * v["L"] ** 2 / 12.0
    return replace(params, V=speed / 3.6, vehicle=v)


@dataclass(frozen=True, eq=False)
class PointResult:
    """A controller frozen at one point on the exact plant there, with the actuators:
    the loop's spectral abscissa (< 0: stable), % reductions, RMS forces (N) and the disk
    margins; None figures where the loop is not stable."""

    speed_kmh: float
    payload: float
    spectral_abscissa: float
    improvement: dict[str, float] | None
    forces: dict[str, float] | None
    margins: DiskMargins | None

    @property
    def stable(self) -> bool:
        return self.spectral_abscissa < 0.0

    def shortfall(self, targets=AIM) -> float:
        """The worst target's shortfall in points (%, margins × 100); <= 0: all met."""
        if not self.stable or self.improvement is None:
            return math.inf
        imp = self.improvement
        gaps = [targets["az_center"] - imp["az_center"],
                targets["pitch_acc"] - imp["pitch_acc"],
                -imp["travel_front"] - targets["travel"],
                -imp["travel_rear"] - targets["travel"],
                targets["ends"] - imp["az_front"], targets["ends"] - imp["az_rear"]]
        gaps += [100.0 * (self.forces[u] / PAPER_ACTUATOR_RMS[u] - 1.0) for u in self.forces]
        if self.margins is not None:
            gaps += [100.0 * (targets["disk_each"] - self.margins.smallest_loop_at_a_time),
                     100.0 * (targets["disk_both"] - self.margins.simultaneous)]
        return max(gaps)

    def meets(self, targets=AIM) -> bool:
        return self.shortfall(targets) <= 0.0


def judge_point(controller: LinearController, params: Parameters, model: GeneratedModel,
                speed_kmh: float, payload: float, margins: bool = True,
                omega=None) -> PointResult:
    """``controller`` on the exact-delay plant at the point with the parameter set's
    actuators (the judge of DESIGN.md): stability, reductions, forces, disk margins."""
    p = operating_point(params, speed_kmh, payload)
    s = systems(model, p)
    v, bw = s.exact_vehicle(), p.actuator_bandwidth_hz
    lagged = with_actuator_lag(controller, bw)
    abscissa = close_loop(v, lagged).spectral_abscissa
    if not abscissa < 0.0:
        return PointResult(float(speed_kmh), float(payload), abscissa, None, None, None)
    passive = exact_rms(v, s.track).rms
    act = exact_rms(v, s.track, lagged, p.lqg.sensor_noise, estimate_error=False).rms
    imp = margins_of(passive, act)[1]
    dm = disk_margins(input_loop(v, controller, bw), omega) if margins else None
    return PointResult(float(speed_kmh), float(payload), abscissa, imp,
                       {u: act[u] for u in controller.actuators}, dm)
