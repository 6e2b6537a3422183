"""One point of an operating-envelope sweep, on the exact-delay plant (DESIGN.md).

A sweep (``flexrail sweep``, :mod:`flexrail.runtime.sweep.run`) plans its points here and
evaluates each with :func:`evaluate_point`: the passive vehicle, a *fixed* controller (the
default design at the preset's operating point, or a ``flexrail-controller/1`` file) and
a controller *redesigned* at the point with the preset's weights, each judged by
:func:`flexrail.runtime.plant.exact.exact_rms` (wheel delays exact).  Everything is a
composition of existing blocks, no physics is restated:

* comfort: the ISO 2631-1 Wk and EN 12299 / ISO 2631-4 Wb weightings
  (:mod:`flexrail.runtime.report.comfort`) appended to the vehicle as two more performance
  outputs, driven by ``az_center``; their exact RMS is the weighted RMS acceleration
  :math:`a_w` (the integral of the weighted exact PSD, without a frequency grid);
* an actuator bandwidth: a first-order lag :math:`\\omega_a/(s + \\omega_a)` on each
  force, appended to the controller (:func:`flexrail.runtime.plant.actuator.
  with_actuator_lag`, re-exported here);
* margins at the actuator input, loop at a time (:func:`actuator_margins`): the plant
  from u to y has no delay (the delays act on the track input only), so the loop broken
  at actuator i is rational; its disk margin from
  :func:`flexrail.runtime.control.margins.disk_margins`.

Controllers are continuous (the sampled-data evaluation of a discrete controller costs
far more per point); the results say so.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from flexrail.errors import DesignError, FlexrailError, ParameterError
from flexrail.params import (FULL_PAYLOAD_KG, Parameters, SweepSpec, load_parameters,
                             sweep_point_parameters)
from flexrail.runtime.control.margins import disk_margins, input_loop
from flexrail.runtime.plant.actuator import with_actuator_lag
from flexrail.runtime.plant.exact import LinearController, Vehicle, exact_rms

__all__ = ["TARGETS", "CASES", "COMFORT", "SweepContext", "plan_points", "PointSet",
           "load_controller_json",
           "with_actuator_lag", "with_comfort_outputs", "actuator_margins", "target_margins",
           "evaluate_point", "make_context", "columns"]

# The targets of the default controller on the exact plant (DESIGN.md, "Track excitation"),
# as normalised margins (> 0 when met).  The design-level ones (at most 64 states, the 1 ms
# controller within 1 point) do not vary across the envelope and are not repeated here.
TARGETS: dict[str, tuple[str, float]] = {
    "az_center_reduction": ("az_center", 60.0),     # % reduction, at least
    "pitch_acc_reduction": ("pitch_acc", 50.0),
    "az_front_reduction": ("az_front", 0.0),
    "az_rear_reduction": ("az_rear", 0.0),
    "travel_front_increase": ("travel_front", 10.0),   # % increase, at most
    "travel_rear_increase": ("travel_rear", 10.0),
    "u1_rms": ("u1", 7892.0),                      # N, Table IV of the paper
    "u2_rms": ("u2", 19060.0),
}
CASES = ("passive", "fixed", "redesigned")
COMFORT = {"wk": "Wk", "wb": "Wb"}          # column suffix -> weighting of comfort.py
MARGIN_OMEGA = 2.0 * math.pi * np.geomspace(1e-2, 2e3, 600)   # rad/s, for the disk margins


# ---------------------------------------------------------------- planning
def plan_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every point of the sweep, in a fixed order: the grid (last axis fastest), each grid
    point combined with the same ``n_random`` draws (common random numbers).

    Draws: ``lhs`` (scipy.stats.qmc.LatinHypercube) or ``iid`` (numpy's default generator),
    seeded; a uniform u in (0, 1) goes through the inverse CDF of the distribution
    truncated to the allowed range, :math:`x = F^{-1}(F(lo) + u(F(hi) - F(lo)))`.
    A list of dicts: for a big sweep use :class:`PointSet`, which makes a point when asked.
    """
    return list(PointSet(spec))


class PointSet(Sequence):
    """The points of :func:`plan_points`, made on demand from their index (a grid index in
    mixed radix, last axis fastest, and a draw): ten million points cost the draws' array
    (8 bytes per draw and random parameter), not ten million dicts."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self._names = [n for n, _ in spec.axes]
        self._values = [v for _, v in spec.axes]
        self._draws: np.ndarray | None = None

    def __len__(self) -> int:
        return self.spec.n_points

    @property
    def draws(self) -> np.ndarray:
        """(n_random, number of random parameters), made once, when first needed."""
        if self._draws is None:
            self._draws = _random_draws(self.spec)
        return self._draws

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        i = int(i)
        if not 0 <= i < len(self):
            raise IndexError(i)
        nr = self.spec.n_random
        g, k = divmod(i, nr) if nr else (i, 0)
        picks = []
        for values in reversed(self._values):
            g, r = divmod(g, len(values))
            picks.append(values[r])
        point: dict[str, Any] = dict(zip(self._names, reversed(picks)))
        if nr:
            row = self.draws[k]
            point.update({d.name: float(row[j]) for j, d in enumerate(self.spec.distributions)})
        return point


def _random_draws(spec: SweepSpec) -> np.ndarray:
    import scipy.stats
    d = len(spec.distributions)
    if spec.method == "lhs":
        from scipy.stats import qmc
        U = qmc.LatinHypercube(d=d, seed=np.random.default_rng(spec.seed)).random(spec.n_random)
    else:
        U = np.random.default_rng(spec.seed).random((spec.n_random, d))
    for j, dist in enumerate(spec.distributions):      # in place: one (n, d) array
        a, b = dist.args
        if dist.kind == "uniform":
            U[:, j] = a + (b - a) * U[:, j]
            continue
        if dist.kind == "normal":
            law, lo, hi = scipy.stats.norm(a, b), dist.low, dist.high
        else:
            law, lo, hi = scipy.stats.norm(math.log(a), b), math.log(max(dist.low, 1e-300)), \
                math.log(dist.high)
        Flo, Fhi = law.cdf(lo), law.cdf(hi)
        if not Fhi > Flo:
            raise ParameterError(f"random.{dist.name}", dist.kind, "puts no probability "
                                 "inside the allowed range")
        x = law.ppf(Flo + U[:, j] * (Fhi - Flo))
        if dist.kind == "lognormal":
            x = np.exp(x)
        # the open lower bound of the schema: never exactly on it
        U[:, j] = np.clip(x, np.nextafter(dist.low, np.inf), dist.high)
    return U


# ---------------------------------------------------------------- controllers
def load_controller_json(path: str | Path):
    """The fixed controller of a controller file: the ``continuous`` block of a
    ``flexrail-controller/1`` file as a LinearController, or, of a
    ``flexrail-controller/2`` file, (the scheduled family, its design hash).

    DESIGN.md: ẋc = A xc + B y, u = C xc + D y, sensors and actuators listed at the top.
    Raises ParameterError naming the file and the entry that is wrong.
    """
    p = Path(path)
    where = f"compute.fixed ({p})"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError("compute.fixed", str(p), f"must be a readable file "
                             f"({exc.strerror or type(exc).__name__})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError("compute.fixed", str(p), f"is not a JSON file ({exc})") from None
    from flexrail.errors import ModelError
    from flexrail.runtime.control.controller_file import read_controller_document
    from flexrail.runtime.control.schedule_file import FORMAT as FAMILY, read_family_document
    try:
        if isinstance(doc, dict) and doc.get("format") == FAMILY:
            return read_family_document(doc, where), str(doc["design"]["design_hash"])
        continuous, _ = read_controller_document(doc, where)
    except ModelError as exc:
        raise ParameterError("compute.fixed", str(p), str(exc)) from None
    return continuous


def with_comfort_outputs(v: Vehicle, signal: str = "az_center") -> Vehicle:
    """The vehicle with the Wk and Wb weightings of ``signal`` as more performance outputs
    (``wk_<signal>``, ``wb_<signal>``): each weighting's states driven by z = C2 x + D u."""
    from flexrail.runtime.report.comfort import weighting_statespace
    i = v.performance.index(signal)
    A, B3, C2, D = v.A, v.B3, v.C2, v.D
    B1, B2, C1 = v.B1, v.B2, v.C1
    perf, states = list(v.performance), list(v.states)
    for col, name in COMFORT.items():
        Aw, Bw, Cw, _ = weighting_statespace(name)
        n, nw = A.shape[0], Aw.shape[0]
        drive = np.hstack([Bw @ v.C2[i:i + 1], np.zeros((nw, n - v.A.shape[0]))])
        A = np.block([[A, np.zeros((n, nw))], [drive, Aw]])
        B1 = np.vstack([B1, np.zeros((nw, 4))])
        B2 = np.vstack([B2, np.zeros((nw, 4))])
        B3 = np.vstack([B3, Bw @ v.D[i:i + 1]])
        C1 = np.hstack([C1, np.zeros((C1.shape[0], nw))])
        C2 = np.vstack([np.hstack([C2, np.zeros((C2.shape[0], nw))]),
                        np.hstack([np.zeros((1, n)), Cw])])
        D = np.vstack([D, np.zeros((1, D.shape[1]))])
        perf.append(f"{col}_{signal}")
        states += [f"{col}{k}" for k in range(nw)]
    return Vehicle(A, B1, B2, B3, C1, v.D1, C2, D, tuple(states), v.sensors, tuple(perf),
                   v.actuators)


def actuator_margins(v: Vehicle, ctrl: LinearController,
                     omega: np.ndarray = MARGIN_OMEGA) -> dict[str, float]:
    """Disk margins at the actuator input, one loop at a time (the others closed):
    ``disk_margin.<u>``, ``disk_gm_db.<u>`` and ``disk_pm_deg.<u>`` of
    :func:`flexrail.runtime.control.margins.disk_margins` on the loop broken at the forces
    (``ctrl`` produces them: an actuator lag is on its side, :func:`with_actuator_lag`).
    A closed loop that is not stable has no margins (NaN)."""
    dm = disk_margins(input_loop(v, ctrl), omega)
    flat = dm.as_dict()
    return {f"{k}.{u}": flat[f"{k}.{u}"] for u in ctrl.actuators
            for k in ("disk_margin", "disk_gm_db", "disk_pm_deg")}


def target_margins(passive: Mapping[str, float], active: Mapping[str, float]
                   ) -> dict[str, float]:
    """Each target of :data:`TARGETS` as a normalised margin (> 0 met; NaN: no figure)."""
    out = {}
    for key, (signal, limit) in TARGETS.items():
        a = active.get(signal, math.nan)
        if key.endswith("_rms"):
            out[key] = 1.0 - a / limit
            continue
        change = 100.0 * (a / passive[signal] - 1.0)
        out[key] = ((-change - limit) if key.endswith("_reduction") else (limit - change)) / 100.0
    return out


# ---------------------------------------------------------------- evaluation
@dataclass(frozen=True, eq=False)
class SweepContext:
    """All a worker needs to evaluate points (picklable, made once by the caller)."""

    spec: SweepSpec
    model_dir: str | None
    fixed: LinearController | None
    fixed_label: str
    # a flexrail-controller/2 file as the fixed controller: the scheduled family, frozen
    # at each point's speed and payload (then ``fixed`` is None)
    family: Any = None
    family_hash: str = ""


@lru_cache(maxsize=4)
def _model(model_dir: str | None):
    # one load per worker process (a generated module import and its freshness check)
    from flexrail.runtime.model import load_model
    return load_model(model_dir)


def make_context(spec: SweepSpec, model_dir: str | None = None) -> SweepContext:
    """The fixed controller (designed once here, or read from its file) and the spec."""
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.model import systems
    model = _model(model_dir)
    fixed, label = None, "none"
    base = load_parameters(spec.base)
    if spec.fixed == "default":
        try:
            fixed = design_controller(base, systems(model, base), dt=None).continuous
        except DesignError as exc:
            raise DesignError(f"the default controller at the base operating point: {exc}") \
                from None
        route = "LQG/LTR" if base.lqg.ltr_q > 0.0 else "LQG"
        act = ("ideal actuators" if math.isinf(base.actuator_bandwidth_hz)
               else f"{base.actuator_bandwidth_hz:g} Hz actuators")
        label = (f"continuous {route} designed at the base point ({base.speed_kmh:g} km/h, "
                 f"{base.spectrum.name}, {act}, {fixed.n_states} states)")
    elif spec.fixed is not None:
        fixed = load_controller_json(spec.fixed)
        family = fixed if isinstance(fixed, tuple) else None
        ctrl = family[0] if family else fixed
        sensors = tuple(base.lqg.sensors)
        if ctrl.sensors != sensors or ctrl.actuators != tuple(model.document["inputs"]["B3"]):
            raise ParameterError(f"compute.fixed ({spec.fixed}): sensors", list(ctrl.sensors),
                                 f"must be the base's sensors {list(sensors)} and actuators "
                                 f"{model.document['inputs']['B3']}")
        if family:
            fam, fam_hash = family
            label = (f"the scheduled family of {spec.fixed} (continuous, frozen at each "
                     f"point's speed and payload; {len(fam.speeds_kmh)} x {len(fam.payloads)} "
                     f"nodes, {len(fam.states)} states)")
            return SweepContext(spec, model_dir, None, label, fam, fam_hash)
        label = f"continuous block of {spec.fixed} ({fixed.n_states} states)"
    return SweepContext(spec, model_dir, fixed, label)


def columns(spec: SweepSpec, performance: Sequence[str], actuators: Sequence[str]
            ) -> list[str]:
    """The results' columns, in order (README, "Operating envelope")."""
    outs = list(performance) + list(actuators)
    cases = [c for c, on in zip(CASES, (spec.passive or spec.fixed is not None
                                        or spec.redesigned, spec.fixed is not None,
                                        spec.redesigned)) if on]
    cols = ["point", *spec.names]
    for c in cases:
        cols += [f"{c}.{o}" for o in outs]
    for c in cases[1:]:
        cols += [f"{c}.{o}.change_pct" for o in performance]
    for c in cases:
        cols += [f"{c}.{k}_{'az_center'}" for k in COMFORT]
        cols += [f"{c}.spectral_abscissa", f"{c}.rms_rel_error"]
    for c in cases[1:]:
        cols += [f"{c}.{k}" for u in actuators
                 for k in (f"disk_margin.{u}", f"disk_gm_db.{u}", f"disk_pm_deg.{u}")]
        cols += [f"{c}.target.{k}" for k in TARGETS] + [f"{c}.meets_targets"]
    return cols


def _rms_row(case: str, vehicle: Vehicle, sys, ctrl, noise, outs) -> dict[str, Any]:
    row: dict[str, Any] = {}
    try:
        r = exact_rms(vehicle, sys.track, ctrl, noise if ctrl is not None else None)
        rms = r.rms
        abscissa = r.spectral_abscissa
        error = r.max_error
    except DesignError:
        # the loop is unstable at this point: no stationary RMS
        from flexrail.runtime.plant.exact import close_loop
        rms = {}
        abscissa = close_loop(vehicle, ctrl).spectral_abscissa
        error = math.nan
    for o in outs:
        row[f"{case}.{o}"] = rms.get(o, math.nan)
    for k in COMFORT:
        row[f"{case}.{k}_az_center"] = rms.get(f"{k}_az_center", math.nan)
    row[f"{case}.spectral_abscissa"] = abscissa
    row[f"{case}.rms_rel_error"] = error      # the exact RMS's own estimate, the largest
    return row


def evaluate_point(ctx: SweepContext, index: int, point: Mapping[str, Any]) -> dict[str, Any]:
    """Every figure of one point, keyed by the column names of :func:`columns`."""
    from flexrail.runtime.model import systems
    spec = ctx.spec
    model = _model(ctx.model_dir)
    params: Parameters = sweep_point_parameters(spec, point)
    sys = systems(model, params)
    v = sys.exact_vehicle()
    vc = with_comfort_outputs(v)
    outs = list(v.performance) + list(v.actuators)
    # the true actuators: the axis where the sweep has one, else the base parameter set's
    bandwidth = point.get("actuator_bandwidth_hz", params.actuator_bandwidth_hz)
    noise = dict(params.lqg.sensor_noise)
    row: dict[str, Any] = {"point": index, **point}
    row.update(_rms_row("passive", vc, sys, None, None, outs))
    passive = {o: row[f"passive.{o}"] for o in outs}
    controllers = []
    if ctx.fixed is not None:
        controllers.append(("fixed", ctx.fixed))
    elif ctx.family is not None:        # the schedule at this point's speed and payload
        controllers.append(("fixed", ctx.family.controller(params.V * 3.6,
                                                           float(point.get("payload", 0.0)))))
    if spec.redesigned:
        from flexrail.runtime.control.design import design_controller
        try:
            controllers.append(("redesigned",
                                design_controller(params, sys, dt=None).continuous))
        except FlexrailError:
            controllers.append(("redesigned", None))
    for case, ctrl in controllers:
        if ctrl is None:         # the design failed at this point
            row.update({f"{case}.{o}": math.nan for o in outs})
            row.update({f"{case}.{k}_az_center": math.nan for k in COMFORT})
            row[f"{case}.spectral_abscissa"] = math.nan
            row[f"{case}.rms_rel_error"] = math.nan
            margins = {f"{k}.{u}": math.nan for u in v.actuators
                       for k in ("disk_margin", "disk_gm_db", "disk_pm_deg")}
        else:
            ctrl = with_actuator_lag(ctrl, bandwidth)
            row.update(_rms_row(case, vc, sys, ctrl, noise, outs))
            margins = actuator_margins(v, ctrl)
        active = {o: row[f"{case}.{o}"] for o in outs}
        for o in v.performance:
            row[f"{case}.{o}.change_pct"] = 100.0 * (active[o] / passive[o] - 1.0)
        row.update({f"{case}.{k}": x for k, x in margins.items()})
        t = target_margins(passive, active)
        row.update({f"{case}.target.{k}": x for k, x in t.items()})
        row[f"{case}.meets_targets"] = int(all(x > 0 for x in t.values()))
    return row


def describe(ctx: SweepContext) -> dict[str, Any]:
    """What the results mean (for sweep.json): controllers, payload, comfort, margins."""
    return {
        "plant": "exact wheel delays (flexrail.runtime.plant.exact, closed form)",
        "controllers": "continuous; fixed = " + ctx.fixed_label + "; redesigned = the "
                       "base's LQG weights designed at each point (continuous)",
        "payload": f"fraction of a full car of {FULL_PAYLOAD_KG:g} kg, added to Mb and, as a "
                   "uniform load along the body, dM L^2/12 to Ib",
        "actuator_bandwidth_hz": "first-order lag on each force after the controller; "
                                 "absent or inf = ideal actuators",
        "comfort": "wk_az_center: ISO 2631-1 Wk, wb_az_center: EN 12299 / ISO 2631-4 Wb "
                   "weighted RMS of az_center (m/s^2), exact",
        "margins": "disk margin (balanced) of each loop broken at the actuator input, "
                   "the other loop closed; gain (dB) and phase (deg) it guarantees",
        "change_pct": "100 (active / passive - 1): negative is a reduction",
        "rms_rel_error": "the largest estimated relative error of the exact RMS figures "
                         "(flexrail.runtime.plant.exact, residual refinement)",
        "targets": {k: list(v) for k, v in TARGETS.items()},
        "target_margin": "normalised margin, > 0 met: reduction targets (reduction - "
                         "target) / 100, increase targets (limit - increase) / 100, force "
                         "targets 1 - rms / limit",
    }
