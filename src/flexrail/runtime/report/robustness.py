"""Whether a controller can go on a vehicle: each controller of a run on the exact-delay
plant with the actuators of the parameter set, its disk margins at the actuator commands,
the actuator bandwidths it survives, and its own stability (issue 17, DESIGN.md
"Robustness of the default controller").

Table III reports the controllers with ideal actuators, as the paper does. This table
puts the same controllers, and the LQG/LTR design that carries the actuator in its design
model (:mod:`flexrail.runtime.control.robust`), behind first-order actuators of
``actuator_bandwidth_hz`` (default 20 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flexrail.errors import FlexrailError
from flexrail.runtime.control.margins import (BandwidthRange, DiskMargins, bandwidth_range,
                                              disk_gain_phase, disk_margins, input_loop)
from flexrail.runtime.control.tune import margins_of
from flexrail.runtime.plant.actuator import judged_rms
from flexrail.runtime.plant.blocks import LinearController

__all__ = ["REAL_ACTUATOR_HZ", "judged_bandwidth", "other_route", "RobustnessRow",
           "robustness_rows", "format_robustness", "robustness_document",
           "MarginPoint", "margin_trade_off", "LTR_Q_FAMILY"]


REAL_ACTUATOR_HZ = 20.0    # the table's actuators when the parameter set's are ideal


def judged_bandwidth(params) -> float:
    """The actuators this report puts every controller behind: the parameter set's, or
    real ones of :data:`REAL_ACTUATOR_HZ` where it has the paper's ideal ones."""
    bw = params.actuator_bandwidth_hz
    return bw if math.isfinite(bw) else REAL_ACTUATOR_HZ


def other_route(params, ltr: bool):
    """The shipped preset of one design route at the operating point, vehicle and sensors
    of ``params``: the LQG/LTR of the built-in preset (``ltr``) or the paper's LQG of
    ``presets/paper_lqg.toml``."""
    from dataclasses import replace

    from flexrail.params import load_parameters, preset_path
    other = load_parameters(None if ltr else preset_path("paper_lqg"))
    return replace(other, vehicle=params.vehicle, V=params.V, spectrum=params.spectrum,
                   lqg=replace(other.lqg, sensors=params.lqg.sensors,
                               sensor_noise=params.lqg.sensor_noise))


@dataclass(frozen=True)
class RobustnessRow:
    """One controller behind the actuators: None figures where its loop is unstable."""

    label: str
    states: int
    controller_stable: bool
    improvement: dict[str, float] | None      # % reduction of each output against passive
    forces: dict[str, float] | None           # RMS force of each actuator, N
    meets_targets: bool | None
    margins: DiskMargins
    bandwidth: BandwidthRange


def robustness_rows(sys, bandwidth_hz: float, controllers: dict[str, LinearController],
                    sensor_noise, others: dict[str, tuple] | None = None
                    ) -> list[RobustnessRow]:
    """A :class:`RobustnessRow` for each of ``controllers`` (label -> controller, on the
    vehicle measured by ``sys``'s sensors), then for each of ``others`` (label ->
    (controller, the vehicle measured by its sensors, their noise): the skyhook)."""
    veh, trk = sys.exact_vehicle(), sys.track
    passive = judged_rms(veh, trk, None, None, None).rms
    around = bandwidth_hz if math.isfinite(bandwidth_hz) else 20.0
    cases = [(label, ctrl, veh, sensor_noise) for label, ctrl in controllers.items()]
    cases += [(label, ctrl, v, noise) for label, (ctrl, v, noise) in (others or {}).items()]
    rows = []
    for label, ctrl, on, noise in cases:
        try:
            active = judged_rms(on, trk, ctrl, noise, bandwidth_hz).rms
        except FlexrailError:                 # an unstable loop has no stationary RMS
            active = None
        imp = forces = meets = None
        if active is not None:
            imp = {k: 100.0 * (1.0 - active[k] / passive[k]) for k in passive
                   if k in active and passive[k] > 0.0}
            forces = {u: active[u] for u in ctrl.actuators}
            meets = min(margins_of(passive, active)[0].values()) >= 0.0
        dm = disk_margins(input_loop(on, ctrl, bandwidth_hz))
        bw = bandwidth_range(on, ctrl, around_hz=around)
        rows.append(RobustnessRow(label, ctrl.n_states, ctrl.is_stable, imp, forces, meets,
                                  dm, bw))
    return rows


def _pct(row: RobustnessRow, key: str) -> str:
    return "unstable" if row.improvement is None else f"{row.improvement[key]:.1f}%"


def _range(bw: BandwidthRange) -> str:
    if math.isnan(bw.min_hz):
        worst = max(bw.unstable_hz, default=math.nan)
        return (f"unstable on the grid from {bw.floor_hz:g} to {worst:.3g} Hz"
                + ("; stable with ideal ones" if bw.ideal_stable else ""))
    lo = f"<= {bw.floor_hz:g}" if bw.min_hz <= bw.floor_hz else f"{bw.min_hz:.3g}"
    hi = "ideal" if math.isinf(bw.max_hz) else f"{bw.max_hz:.3g}"
    return f"{lo} Hz to {hi}" + ("" if math.isinf(bw.max_hz) or not bw.ideal_stable
                                 else " (and ideal)")


def format_robustness(rows: list[RobustnessRow], bandwidth_hz: float) -> str:
    """The robustness table of ``flexrail run``."""
    actuator = ("ideal actuators" if math.isinf(bandwidth_hz)
                else f"first-order actuators of {bandwidth_hz:g} Hz")
    lines = [f"Robustness on the EXACT-DELAY plant with {actuator} (disk margins at the "
             f"actuator commands, symmetric; alpha 1.0 guarantees +-9.5 dB and +-53 deg)",
             f"{'controller':<22}{'states':>5}{'az_center':>11}{'pitch_acc':>11}"
             f"{'travel f/r':>16}{'u1/u2 RMS N':>15}{'targets':>9}"
             f"{'disk u1':>9}{'u2':>7}{'both':>7}  stable for actuators of"]
    for r in rows:
        travel = ("" if r.improvement is None else
                  f"{-r.improvement['travel_front']:+.1f}/{-r.improvement['travel_rear']:+.1f}%")
        force = "" if r.forces is None else "/".join(f"{v:.0f}" for v in r.forces.values())
        meets = "-" if r.meets_targets is None else ("met" if r.meets_targets else "missed")
        dm = r.margins
        cells = [f"{dm.loop_at_a_time[0]:.2f}", f"{dm.loop_at_a_time[-1]:.2f}",
                 f"{dm.simultaneous:.2f}"] if dm.stable else ["-", "-", "-"]
        lines.append(f"{r.label:<22}{r.states:>5}{_pct(r, 'az_center'):>11}"
                     f"{_pct(r, 'pitch_acc'):>11}{travel:>16}{force:>15}{meets:>9}"
                     f"{cells[0]:>9}{cells[1]:>7}{cells[2]:>7}  {_range(r.bandwidth)}"
                     + ("" if r.controller_stable else "; the controller alone is UNSTABLE"))
    best = [r for r in rows if r.margins.stable]
    if best:
        r = max(best, key=lambda r: r.margins.simultaneous)
        g, p = disk_gain_phase(r.margins.simultaneous)
        lines.append(f"  {r.label}: both inputs at once tolerate +-{g:.1f} dB and "
                     f"+-{p:.0f} deg together (mu-based disk margin "
                     f"{r.margins.simultaneous:.2f}; the sigma-bar bound "
                     f"{r.margins.unstructured:.2f})")
    return "\n".join(lines)


def robustness_document(rows: list[RobustnessRow], bandwidth_hz: float) -> dict[str, Any]:
    """JSON-safe figures for ``flexrail run --json`` (NaN and inf as null and "inf")."""
    def num(x):
        return None if x is None or (isinstance(x, float) and math.isnan(x)) else (
            "inf" if isinstance(x, float) and math.isinf(x) else x)
    return {"actuator_bandwidth_hz": num(float(bandwidth_hz)),
            "controllers": {r.label: {
                "states": r.states, "controller_stable": r.controller_stable,
                "improvement_percent": r.improvement, "forces_rms": r.forces,
                "meets_targets": r.meets_targets,
                "disk_margins": {k: num(v) for k, v in r.margins.as_dict().items()},
                "stable_bandwidth_hz": [num(r.bandwidth.min_hz), num(r.bandwidth.max_hz)],
                "stable_with_ideal_actuator": r.bandwidth.ideal_stable}
                for r in rows}}


LTR_Q_FAMILY = (50.0, 100.0, 300.0, 600.0, 1138.0, 1800.0, 3000.0)   # N s^1/2


@dataclass(frozen=True)
class MarginPoint:
    """One LQG/LTR design of the family: its LTR noise and what it gives behind the
    actuators (None figures where its loop is unstable)."""

    ltr_q: float
    loop_at_a_time: float          # the smaller disk margin of the two commands
    simultaneous: float            # both commands at once (mu)
    az_center: float | None        # % reduction on the exact-delay plant
    pitch_acc: float | None


def margin_trade_off(params, sys, bandwidth_hz: float, family=LTR_Q_FAMILY
                     ) -> list[MarginPoint]:
    """Fig. 8's points: the LQG/LTR weights of ``params`` (or of the built-in preset
    where ``params`` has the paper's LQG) with the LTR noise q of ``family``, each judged
    behind actuators of ``bandwidth_hz``: how much performance each unit of guaranteed
    margin costs (the travel and force limits are not held along the family)."""
    from dataclasses import replace

    from flexrail.runtime.control.design import design_controller
    base = params if params.lqg.ltr_q > 0 else other_route(params, ltr=True)
    base = replace(base, actuator_bandwidth_hz=bandwidth_hz)
    veh, trk = sys.exact_vehicle(), sys.track
    passive = judged_rms(veh, trk, None, None, None).rms
    out = []
    for q in family:
        p = replace(base, lqg=replace(base.lqg, ltr_q=float(q)))
        try:
            ctrl = design_controller(p, sys, None).continuous
        except FlexrailError:
            continue
        dm = disk_margins(input_loop(veh, ctrl, bandwidth_hz))
        try:
            active = judged_rms(veh, trk, ctrl, p.lqg.sensor_noise, bandwidth_hz).rms
            az = 100.0 * (1.0 - active["az_center"] / passive["az_center"])
            pitch = 100.0 * (1.0 - active["pitch_acc"] / passive["pitch_acc"])
        except FlexrailError:
            az = pitch = None
        out.append(MarginPoint(float(q), dm.smallest_loop_at_a_time, dm.simultaneous, az,
                               pitch))
    return out
