"""The controller as a document, ``flexrail-controller/1`` (DESIGN.md), and back.

Continuous: ẋc = A xc + B y, u = C xc + D y.  Discrete, every dt: u[k] = C xc[k] + D y[k]
is applied first, then y[k] is sampled (it sees u[k] through the accelerometers'
feed-through) and xc[k+1] = A xc[k] + B y[k] — the convention of ``flexrail_lqg_step``.
SI units; y and u in the listed order.  A user loads it in python-control as
``control.ss(A, B, C, D)`` and ``control.ss(A, B, C, D, dt)``, in Octave/MATLAB as
``ss(A, B, C, D)`` and ``ss(A, B, C, D, dt)`` (jsondecode).

Building the document and reading it back are pure; the file is written by
:func:`flexrail.emit.write` and read by the caller.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flexrail.errors import ModelError
from flexrail.runtime.plant.exact import LinearController

FORMAT = "flexrail-controller/1"

__all__ = ["FORMAT", "controller_document", "read_controller_document"]


def _rows(M) -> list[list[float]]:
    arr = np.atleast_2d(np.asarray(M, dtype=float))
    if not np.all(np.isfinite(arr)):
        raise ModelError("a controller matrix has non-finite entries")
    return [[float(v) for v in row] for row in arr]


def _block(c: LinearController) -> dict[str, Any]:
    out = {k: _rows(getattr(c, k)) for k in ("A", "B", "C", "D")}
    out["states"] = len(c.states)
    if c.is_discrete:
        out = {"dt": c.dt, **out}
    return out


def controller_document(continuous: LinearController, discrete: LinearController | None,
                        design: Mapping[str, Any]) -> dict[str, Any]:
    """The ``flexrail-controller/1`` document of a continuous controller and its discrete
    counterpart; ``design`` holds how it was made (model, weights, sensor noise,
    operating point, model content hash).  A ``design_hash`` over the numbers is added."""
    if discrete is not None and (discrete.sensors != continuous.sensors
                                 or discrete.actuators != continuous.actuators):
        raise ModelError("the continuous and the discrete controller have different signals")
    doc: dict[str, Any] = {
        "format": FORMAT,
        "sensors": list(continuous.sensors),
        "actuators": list(continuous.actuators),
        "continuous": _block(continuous),
    }
    if discrete is not None:
        doc["discrete"] = _block(discrete)
    numbers = json.dumps({k: doc[k] for k in ("sensors", "actuators", "continuous")}
                         | ({"discrete": doc["discrete"]} if discrete else {}),
                         sort_keys=True, separators=(",", ":"))
    doc["design"] = {**json.loads(json.dumps(dict(design), sort_keys=True)),
                     "design_hash": hashlib.sha256(numbers.encode()).hexdigest()[:16]}
    return doc


def _numbers(value, where: str, key: str) -> np.ndarray:
    """A list of equally long lists of JSON numbers (not booleans, not strings) as a 2-D
    array; anything else is one line naming the entry."""
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise ModelError(f"controller file: {where}.{key} is missing or not a matrix (a list "
                         f"of rows)")
    if len({len(r) for r in value}) > 1:
        raise ModelError(f"controller file: {where}.{key} is ragged (rows of "
                         f"{sorted({len(r) for r in value})} entries)")
    for i, r in enumerate(value):
        for j, v in enumerate(r):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ModelError(f"controller file: {where}.{key}[{i}][{j}] = {v!r:.40} is "
                                 f"not a number")
    try:
        return np.array(value, dtype=float).reshape(len(value), len(value[0]) if value else 0)
    except OverflowError:          # an integer beyond the float range
        raise ModelError(f"controller file: {where}.{key} has an entry beyond the float "
                         f"range") from None


def _matrix(doc, where: str, key: str, shape: tuple[int, int]) -> np.ndarray:
    arr = _numbers(doc.get(key), where, key)
    if arr.size == 0:
        arr = arr.reshape(shape)
    if arr.ndim != 2 or arr.shape != shape:
        raise ModelError(f"controller file: {where}.{key} has shape {arr.shape}, expected "
                         f"{shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"controller file: {where}.{key} has non-finite entries")
    return arr


def read_controller_document(doc: Any, source: str = "controller file"
                             ) -> tuple[LinearController, LinearController | None]:
    """(continuous, discrete or None) from a ``flexrail-controller/1`` document."""
    if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
        raise ModelError(f"{source}: format {got!r}, expected {FORMAT!r}")
    sensors, actuators = doc.get("sensors"), doc.get("actuators")
    for name, v in (("sensors", sensors), ("actuators", actuators)):
        if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
            raise ModelError(f"{source}: '{name}' must be a non-empty list of names")
    out = []
    for where in ("continuous", "discrete"):
        block = doc.get(where)
        if block is None:
            if where == "continuous":
                raise ModelError(f"{source}: no 'continuous' controller")
            out.append(None)
            continue
        if not isinstance(block, Mapping):
            raise ModelError(f"{source}: '{where}' must be a table")
        n = len(_numbers(block.get("A"), where, "A"))
        A = _matrix(block, where, "A", (n, n))
        B = _matrix(block, where, "B", (n, len(sensors)))
        C = _matrix(block, where, "C", (len(actuators), n))
        D = _matrix(block, where, "D", (len(actuators), len(sensors)))
        dt = None
        if where == "discrete":
            dt = block.get("dt")
            if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (
                    math.isfinite(dt) and 0 < dt <= 0.1):
                raise ModelError(f"{source}: discrete.dt = {dt!r}, expected a sample time "
                                 f"in (0, 0.1] s")
        out.append(LinearController(A, B, C, D, tuple(sensors), tuple(actuators), dt,
                                    f"{source} ({where})"))
    return out[0], out[1]
