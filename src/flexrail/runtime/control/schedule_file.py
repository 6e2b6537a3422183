"""The scheduled family as a document, ``flexrail-controller/2`` (DESIGN.md), and back.

``/1`` (:mod:`flexrail.runtime.control.controller_file`) holds one controller; ``/2`` holds
a family (:class:`flexrail.runtime.control.schedule.ControllerFamily`): the grid, the rule,
the coordinates, the names, and per node the arrays from which the scheduled controller
is built at any (speed, payload) — continuous (A, Bu, C1, K, L; the observer of their
blend) and, when the family has a sample time, at dt (Phi, Gu, C1, K, M; the current
estimator of their blend).  Every number is a double written with ``repr`` precision, so
the family read back is the family written, bit for bit.

Building the document and reading it back are pure; the file is written by
:func:`flexrail.emit.write_file` and read by the caller.  The reader checks every name,
shape and value and says in one line which entry is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flexrail.errors import FlexrailError, ModelError
from flexrail.params import MAX_SAMPLE_TIME
from flexrail.params.schema import MIN_SAMPLE_TIME
from flexrail.runtime.control.controller_file import _matrix   # /1's checked matrices
from flexrail.runtime.control.robust import RobustWeights
from flexrail.runtime.control.schedule import (ADJUSTED, COORDINATES, RULE, ControllerFamily,
                                               NodeDesign)
from flexrail.runtime.control.schedule_discrete import (DISCRETE_KEYS, DISCRETE_RULE,
                                                        DiscreteNode)

FORMAT = "flexrail-controller/2"
CONTINUOUS_KEYS = ("A", "Bu", "C1", "K", "L")

__all__ = ["FORMAT", "family_document", "read_family_document"]


def _rows(M) -> list[list[float]]:
    arr = np.atleast_2d(np.asarray(M, dtype=float))
    if not np.all(np.isfinite(arr)):
        raise ModelError("a controller family matrix has non-finite entries")
    return [[float(v) for v in row] for row in arr]


def _number(v: float) -> float | str:
    v = float(v)
    return "inf" if v == math.inf else v


def _weights(w: RobustWeights) -> dict[str, Any]:
    return {"Q": {k: float(q) for k, q in w.Q}, "R": [float(r) for r in w.R],
            "kalman_noise_scale": float(w.kalman_noise_scale), "ltr_q": float(w.ltr_q),
            "ltr_q_discrete_factor": float(w.ltr_q_discrete_factor),
            "bending_noise": float(w.bending_noise),
            "actuator_bandwidth_hz": _number(w.actuator_bandwidth_hz),
            "design_pade_order": int(w.design_pade_order),
            "discrete_Q": {k: float(f) for k, f in w.discrete_Q},
            "discrete_rolloff_hz": float(w.discrete_rolloff_hz)}


def _node(n: NodeDesign) -> dict[str, Any]:
    out: dict[str, Any] = {
        "speed_kmh": n.speed_kmh, "payload": n.payload,
        "delays": [float(d) for d in n.delays], "scale": [float(t) for t in n.scale],
        "passive_rms": {k: float(v) for k, v in n.passive},
        "weights": _weights(n.weights),
        "adjust": {k: float(a) for k, a in zip(ADJUSTED, n.adjust)},
        "continuous": {k: _rows(getattr(n, k)) for k in CONTINUOUS_KEYS}}
    if n.discrete is not None:
        out["discrete"] = {k: _rows(getattr(n.discrete, k)) for k in DISCRETE_KEYS}
    return out


def _hash(doc: Mapping) -> str:
    text = json.dumps({k: v for k, v in doc.items() if k != "design"}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def family_document(fam: ControllerFamily, design: Mapping[str, Any]) -> dict[str, Any]:
    """The ``flexrail-controller/2`` document of ``fam``; ``design`` holds how it was made
    (parameter set, model content hash, ...).  A ``design_hash`` over the numbers is
    added."""
    doc: dict[str, Any] = {
        "format": FORMAT,
        "sensors": list(fam.sensors), "actuators": list(fam.actuators),
        "states": list(fam.states),
        "schedule": {
            "speed_kmh": list(fam.speeds_kmh), "payload": list(fam.payloads),
            "nodes": "speed-major: node (i, j) is nodes[i * len(payload) + j]",
            "outside": "speed and payload clamped to the grid; non-finite refused",
            "weights": "bilinear: (1 - a)(1 - b), (1 - a) b, a (1 - b), a b on the nodes "
                       "(i, j), (i, j+1), (i+1, j), (i+1, j+1) around the point, "
                       "a = (v - v_i)/(v_i+1 - v_i), b = (p - p_j)/(p_j+1 - p_j)"},
        "rule": {"continuous": fam.rule, "discrete": fam.discrete_rule if fam.dt else None},
        "coordinates": fam.coordinates,
        "actuator_bandwidth_hz": _number(fam.actuator_bandwidth_hz),
        "design_pade_order": int(fam.design_pade_order),
        "weight_rule": fam.weight_rule,
        "dt": fam.dt,
        "discrete_rolloff_hz": float(fam.rolloff_hz),
        "nodes": [_node(n) for n in fam.nodes],
    }
    doc = json.loads(json.dumps(doc))
    doc["design"] = {**json.loads(json.dumps(dict(design), sort_keys=True)),
                     "design_hash": _hash(doc)}
    return doc


# ---------------------------------------------------------------- reading
class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, text: str):
        raise ModelError(f"{self.source}: {text}")

    def names(self, value, where: str, n: int | None = None) -> tuple[str, ...]:
        if not isinstance(value, list) or not value or not all(
                isinstance(s, str) and s for s in value):
            self.fail(f"{where} = {value!r:.60} must be a non-empty list of names")
        if len(set(value)) != len(value):
            self.fail(f"{where} has repeated names")
        if n is not None and len(value) != n:
            self.fail(f"{where} has {len(value)} names, expected {n}")
        return tuple(value)

    def number(self, value, where: str, low: float = -math.inf, high: float = math.inf,
               allowed: str = "a finite number", inf_ok: bool = False) -> float:
        if inf_ok and value == "inf":
            return math.inf
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and low <= value <= high):
            self.fail(f"{where} = {value!r:.40}, expected {allowed}")
        return float(value)

    def vector(self, value, where: str, n: int, positive: bool = False) -> np.ndarray:
        """n finite numbers, each >= 0 (``positive``: > 0)."""
        if not isinstance(value, list) or len(value) != n:
            self.fail(f"{where} must be a list of {n} numbers")
        out = np.array([self.number(v, f"{where}[{k}]", 0.0, allowed="a finite number "
                                    f"{'> 0' if positive else '>= 0'}")
                        for k, v in enumerate(value)])
        if positive and not np.all(out > 0.0):
            k = int(np.argmin(out > 0.0))
            self.fail(f"{where}[{k}] = {value[k]!r}, expected a finite number > 0")
        return out

    def table(self, value, where: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(f"{where} must be a table")
        return value

    def matrix(self, block, where: str, key: str, shape) -> np.ndarray:
        try:
            return _matrix(block, where, key, shape)
        except ModelError as exc:
            self.fail(str(exc).removeprefix("controller file: "))

    def axis(self, value, where: str, low: float, high: float) -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            self.fail(f"{where} must be a non-empty list of numbers")
        axis = tuple(self.number(v, f"{where}[{k}]", low, high,
                                 f"a number in [{low:g}, {high:g}]")
                     for k, v in enumerate(value))
        if any(b <= a for a, b in zip(axis, axis[1:])):
            self.fail(f"{where} = {list(axis)} must be strictly increasing")
        return axis


def _read_weights(r: _Reader, w, where: str) -> RobustWeights:
    w = r.table(w, where)
    Q = r.table(w.get("Q"), f"{where}.Q")
    R = w.get("R")
    if not isinstance(R, list) or not R:
        r.fail(f"{where}.R must be a non-empty list of numbers")
    dq = r.table(w.get("discrete_Q", {}), f"{where}.discrete_Q")
    order = w.get("design_pade_order")
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        r.fail(f"{where}.design_pade_order = {order!r:.20}, expected an integer >= 1")
    try:
        return RobustWeights(
            Q=tuple((str(k), r.number(v, f"{where}.Q.{k}", 0.0, allowed="a number >= 0"))
                    for k, v in Q.items()),
            R=tuple(r.number(v, f"{where}.R[{k}]", 0.0, allowed="a number > 0")
                    for k, v in enumerate(R)),
            kalman_noise_scale=r.number(w.get("kalman_noise_scale"),
                                        f"{where}.kalman_noise_scale", 0.0),
            ltr_q=r.number(w.get("ltr_q"), f"{where}.ltr_q", 0.0),
            ltr_q_discrete_factor=r.number(w.get("ltr_q_discrete_factor"),
                                           f"{where}.ltr_q_discrete_factor", 0.0),
            bending_noise=r.number(w.get("bending_noise"), f"{where}.bending_noise", 0.0),
            actuator_bandwidth_hz=r.number(w.get("actuator_bandwidth_hz"),
                                           f"{where}.actuator_bandwidth_hz", 0.0,
                                           allowed="a number > 0 or \"inf\"", inf_ok=True),
            design_pade_order=order,
            discrete_Q=tuple((str(k), r.number(v, f"{where}.discrete_Q.{k}", 0.0))
                             for k, v in dq.items()),
            discrete_rolloff_hz=r.number(w.get("discrete_rolloff_hz"),
                                         f"{where}.discrete_rolloff_hz", 0.0,
                                         allowed="a frequency >= 0 Hz (0: none)"))
    except FlexrailError as exc:
        r.fail(f"{where}: {exc}")


def read_family_document(doc: Any, source: str = "controller file") -> ControllerFamily:
    """The :class:`ControllerFamily` of a ``flexrail-controller/2`` document."""
    r = _Reader(source)
    if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
        r.fail(f"format {got!r}, expected {FORMAT!r}")
    sensors = r.names(doc.get("sensors"), "sensors")
    actuators = r.names(doc.get("actuators"), "actuators")
    states = r.names(doc.get("states"), "states")
    ny, nu, n = len(sensors), len(actuators), len(states)
    sch = r.table(doc.get("schedule"), "schedule")
    speeds = r.axis(sch.get("speed_kmh"), "schedule.speed_kmh", 1e-9, 1000.0)
    payloads = r.axis(sch.get("payload"), "schedule.payload", 0.0, 1.0)
    rule = r.table(doc.get("rule"), "rule")
    dt = doc.get("dt")
    if dt is not None:
        dt = r.number(dt, "dt", MIN_SAMPLE_TIME, MAX_SAMPLE_TIME,
                      f"null or a sample time in [{MIN_SAMPLE_TIME:g}, {MAX_SAMPLE_TIME:g}] s")
    if rule.get("continuous") != RULE:
        r.fail(f"rule.continuous = {rule.get('continuous')!r:.40}, expected {RULE!r}")
    want = DISCRETE_RULE if dt is not None else None
    if rule.get("discrete") != want:
        r.fail(f"rule.discrete = {rule.get('discrete')!r:.40}, expected {want!r}")
    if doc.get("coordinates") != COORDINATES:
        r.fail(f"coordinates = {doc.get('coordinates')!r:.40}, expected {COORDINATES!r}")
    rolloff = r.number(doc.get("discrete_rolloff_hz"), "discrete_rolloff_hz", 0.0,
                       allowed="a frequency >= 0 Hz (0: none)")
    if dt is None and rolloff != 0.0:
        r.fail(f"discrete_rolloff_hz = {rolloff!r} but dt is null: expected 0")
    bw = r.number(doc.get("actuator_bandwidth_hz"), "actuator_bandwidth_hz", 0.0,
                  allowed="a number > 0 or \"inf\"", inf_ok=True)
    order = doc.get("design_pade_order")
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        r.fail(f"design_pade_order = {order!r:.20}, expected an integer >= 1")
    weight_rule = doc.get("weight_rule")
    if not isinstance(weight_rule, str):
        r.fail("weight_rule must be a text")
    nodes_doc = doc.get("nodes")
    if not isinstance(nodes_doc, list) or len(nodes_doc) != len(speeds) * len(payloads):
        r.fail(f"nodes must be a list of {len(speeds) * len(payloads)} nodes "
               f"({len(speeds)} speeds x {len(payloads)} payloads)")
    shapes = {"A": (n, n), "Bu": (n, nu), "C1": (ny, n), "K": (nu, n), "L": (n, ny),
              "Phi": (n, n), "Gu": (n, nu), "M": (n, ny)}
    nodes = []
    for k, nd in enumerate(nodes_doc):
        where = f"nodes[{k}]"
        nd = r.table(nd, where)
        i, j = divmod(k, len(payloads))
        for key, grid in (("speed_kmh", speeds[i]), ("payload", payloads[j])):
            if nd.get(key) != grid:
                r.fail(f"{where}.{key} = {nd.get(key)!r:.30}, expected {grid!r} (speed-major "
                       f"order)")
        delays = r.vector(nd.get("delays"), f"{where}.delays", 4)
        scale = r.vector(nd.get("scale"), f"{where}.scale", n, positive=True)
        passive = r.table(nd.get("passive_rms"), f"{where}.passive_rms")
        passive = tuple((str(key), r.number(v, f"{where}.passive_rms.{key}", 0.0))
                        for key, v in passive.items())
        weights = _read_weights(r, nd.get("weights"), f"{where}.weights")
        adj = r.table(nd.get("adjust"), f"{where}.adjust")
        if list(adj) != list(ADJUSTED):
            r.fail(f"{where}.adjust must name the knobs {list(ADJUSTED)} in that order")
        adjust = tuple(r.number(adj[key], f"{where}.adjust.{key}") for key in ADJUSTED)
        cont = r.table(nd.get("continuous"), f"{where}.continuous")
        c = {key: r.matrix(cont, f"{where}.continuous", key, shapes[key])
             for key in CONTINUOUS_KEYS}
        disc = None
        if dt is not None:
            dd = r.table(nd.get("discrete"), f"{where}.discrete")
            disc = DiscreteNode(dt, **{key: r.matrix(dd, f"{where}.discrete", key, shapes[
                key]) for key in DISCRETE_KEYS})
        elif "discrete" in nd:
            r.fail(f"{where}.discrete is given but dt is null")
        nodes.append(NodeDesign(speeds[i], payloads[j], weights, adjust, c["A"], c["Bu"],
                                c["C1"], c["K"], c["L"], scale, tuple(delays), passive,
                                disc))
    try:
        fam = ControllerFamily(speeds, payloads, tuple(nodes), states, sensors, actuators,
                               bw, order, weight_rule, dt=dt, rolloff_hz=rolloff)
    except FlexrailError as exc:
        r.fail(str(exc))
    design = r.table(doc.get("design"), "design")
    if design.get("design_hash") != _hash(doc):
        r.fail(f"design.design_hash = {design.get('design_hash')!r:.20} does not match the "
               f"numbers ({_hash(doc)}): the file was changed after it was written")
    return fam
