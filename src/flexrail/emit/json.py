"""Target ``generated/model.json`` (format ``flexrail-model/1``, DESIGN.md)."""

from __future__ import annotations

import json
import re
from typing import Any, Mapping

from flexrail.emit.templating import header

_ROW = re.compile(r"\[\s*((?:-?[0-9][0-9eE.+-]*|-?Infinity|NaN)(?:,\s*(?:-?[0-9][0-9eE.+-]*))*)\s*\]")
_STR_LIST = re.compile(r"\[\s*((?:\"[^\"]*\")(?:,\s*\"[^\"]*\")*)\s*\]")


def _compact(text: str) -> str:
    """Put each matrix row and each list of names on one line (stable, diff-friendly)."""
    text = _ROW.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]",
                    text)
    return _STR_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(","))
                         + "]", text)


def model_document(ctx: Mapping) -> dict[str, Any]:
    """The model.json document, keys in DESIGN's order."""
    veh, comb = ctx["vehicle"], ctx["combined"]
    doc = {
        "_generated": header(ctx),
        "format": ctx["format"],
        "generator": {"version": ctx["version"], "content_hash": ctx["content_hash"]},
        "structure": {"n_modes": ctx["n_modes"], "pade_order": ctx["pade_order"],
                      "preset": ctx["preset"], "spectrum": ctx["spectrum"]},
        "parameters": {p["name"]: {"value": p["value"], "unit": p["unit"]}
                       for p in ctx["parameters"]},
        "modes": [{"name": m["name"], "lambda": float(m["lam"]), "omega": m["omega"],
                   "zeta": m["zeta"]} for m in ctx["modes"]],
        "states": veh["states"],
        "inputs": veh["inputs"],
        "outputs": {"C2": veh["outputs"]["C2"], "C1": veh["outputs"]["C1"]},
        "matrices": {k: veh["matrices"][k] for k in ("A", "B1", "B2", "B3", "C1", "D1", "C2", "D")},
        "combined": {
            "states": comb["states"],
            "inputs": comb["inputs"],
            "outputs": {"C2": comb["outputs"]["C2"], "C1": comb["outputs"]["C1"]},
            "noise_intensity": ctx["noise_intensity"],
            "matrices": {k: comb["matrices"][k] for k in ("A", "B1", "B2", "C1", "D1", "C2", "D")},
        },
    }
    act = ctx.get("actuator")
    if act:
        # between the commands and the forces (DESIGN.md): f' = Aa f + Ba u_c, u = Ca f
        doc["actuator"] = {
            "bandwidth_hz": ctx["actuator_bandwidth_hz"],
            "states": act["states"], "inputs": act["inputs"], "outputs": act["outputs"],
            "matrices": {k: act["matrices"][k] for k in ("Aa", "Ba", "Ca")
                         if k in act["matrices"]},
        }
    return doc


def render(ctx: Mapping) -> dict[str, str]:
    return {"model.json": _compact(json.dumps(model_document(ctx), indent=1)) + "\n"}
