"""The generation pipeline of ``flexrail generate``: the derived model and its controller.

SymPy derives the model (``flexrail.derive``); the runtime designs the default LQG
controller on the rendered model module (numpy/scipy, the numbers ``flexrail run`` uses);
the emitters render both.  Nothing is written here (``flexrail.emit.write`` does that).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from flexrail import __version__


class GeneratedFiles(NamedTuple):
    """What ``flexrail generate`` writes (``files``), with the model and the controller."""

    ir: Any                   # flexrail.ir.ModelIR
    controller: Any           # flexrail.runtime.control.discrete.DiscreteLQG, or None
    files: dict[str, str]
    note: str                 # why there is no controller ("" when there is one)


def generated_files(params, c_prefix: str = "flexrail") -> GeneratedFiles:
    """The model derived by SymPy and, beside it, the LQG controller sampled at 1 ms.

    The controller is designed on the rendered model module evaluated at ``params`` (no
    SymPy; the numbers ``flexrail run`` and ``flexrail export-controller`` use).  When
    that design fails, or its sampled-data loop at 1 ms is unstable (a structure with
    faster modes), the model is generated without the controller and ``note`` says why.
    ``c_prefix`` starts every exported C name and C file name.
    """
    from flexrail.derive.model import build_model
    from flexrail.emit import json as json_target, python as python_target, render_all
    from flexrail.errors import DesignError
    from flexrail.runtime.control.design import DEFAULT_DT, design_default_from_rendered
    from flexrail.runtime.control.export import controller_context, export_design
    ir = build_model(params)
    ctx = ir.to_context()
    model = {**json_target.render(ctx), **python_target.render(ctx)}
    try:
        design = design_default_from_rendered(model["model.json"], model["flexrail_model.py"],
                                              params, DEFAULT_DT)
        dlqg = export_design(design, ctx["content_hash"])
    except DesignError as exc:
        return GeneratedFiles(ir, None, render_all(ir, c_prefix=c_prefix), str(exc))
    controller = controller_context(dlqg, ctx["content_hash"], __version__)
    return GeneratedFiles(ir, dlqg, render_all(ir, controller, c_prefix), "")
