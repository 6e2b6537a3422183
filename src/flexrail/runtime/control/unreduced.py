"""The plain LQG of the preset's weights on the generated complete system (19), continuous
and unreduced: not the shipped controller (:func:`flexrail.runtime.control.design.design_default`),
kept for the continuous-to-discrete tools (:mod:`flexrail.runtime.control.discrete`),
the comparison with the paper and their tests.

It takes the plant from a loaded model (:func:`design`, as ``flexrail export-controller``
does), from the texts of a model being generated (:func:`design_from_rendered`, as
``flexrail generate`` does: the same numbers), or from the generator's JSON-safe context
(:func:`design_from_context`).  numpy and scipy only (the runtime never imports SymPy).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from flexrail.params import Parameters
from flexrail.runtime.control.lqg import LQGDesign
from flexrail.runtime.model import VehicleSystems
from flexrail.runtime.plant.system import Plant

__all__ = ["design", "plant_from_context", "design_from_context", "design_from_rendered"]


def design(params: Parameters, sys: VehicleSystems):
    """(plant, LQGDesign): the LQG of ``params``'s weights on the generated complete system
    (the paper's design model, Padé order ``pade_order``), continuous, unreduced.  Not the
    shipped controller (:func:`flexrail.runtime.control.design.design_default`); kept for the
    continuous-to-discrete tools and their tests."""
    from flexrail.runtime.control.design import lqg_weights
    from flexrail.runtime.control.lqg import design_lqg
    plant = sys.plant()
    Q, R, V = lqg_weights(params, plant)
    return plant, design_lqg(plant, Q, R, V)


def plant_from_context(ctx: Mapping[str, Any], sensors: Sequence[str] | None = None) -> Plant:
    """The complete system (19) as a :class:`Plant`, from a model context's numbers.

    ``ctx`` is :meth:`flexrail.ir.ModelIR.to_context` (JSON-safe; ``combined`` holds the
    matrices at the preset and ``noise_intensity`` W).  Another choice of ``sensors``
    takes its rows from C2, which holds the whole catalogue (as
    :func:`flexrail.runtime.model.systems` does).
    """
    comb = ctx["combined"]
    mats = {k: np.asarray(comb["matrices"][k], dtype=float)
            for k in ("A", "B1", "B2", "C1", "D1", "C2", "D")}
    performance = tuple(comb["outputs"]["C2"])
    measured = tuple(comb["outputs"]["C1"])
    if sensors is not None and tuple(sensors) != measured:
        from flexrail.runtime.model import select_sensors
        mats = select_sensors(mats, performance, sensors)
        measured = tuple(sensors)
    return Plant(A=mats["A"], Bw=mats["B1"], Bu=mats["B2"], C1=mats["C1"], D1=mats["D1"],
                 C2=mats["C2"], D=mats["D"], W=np.array([[float(ctx["noise_intensity"])]]),
                 states=tuple(comb["states"]), noise_inputs=tuple(comb["inputs"]["B1"]),
                 control_inputs=tuple(comb["inputs"]["B2"]), measurements=measured,
                 performance=performance)


def design_from_context(ctx: Mapping[str, Any], params: Parameters) -> tuple[Plant, LQGDesign]:
    """The LQG design of ``params``'s weights for the model in ``ctx`` (no SymPy).

    The same design as :func:`design`, on the generator's
    numbers instead of the generated module's.
    """
    from flexrail.runtime.control.design import lqg_weights
    from flexrail.runtime.control.lqg import design_lqg
    plant = plant_from_context(ctx, params.lqg.sensors)
    Q, R, V = lqg_weights(params, plant)
    return plant, design_lqg(plant, Q, R, V)


def design_from_rendered(model_json: str, module_text: str,
                         params: Parameters) -> tuple[Plant, LQGDesign]:
    """The LQG design on a rendered model: the texts of model.json and flexrail_model.py.

    What :func:`design` computes once the model is written
    and loaded (:func:`flexrail.runtime.model.load_model`): the same generated code
    evaluated at ``params``, hence bit for bit the same numbers, so ``flexrail generate``
    and ``flexrail export-controller`` (and ``flexrail run``) design the same controller.
    The gains are sensitive (a relative change of 1e-15 in A moves L by ~6e-10 of its
    largest entry), so designing on the generator's own numbers instead
    (:func:`design_from_context`, equal to the module's to ~1e-15) gives coefficients
    that agree only to ~1e-9 of each table's scale, not in all 12 printed digits.
    """
    import types

    from flexrail.runtime.model import GeneratedModel, systems
    doc = json.loads(model_json)
    module = types.ModuleType(f"flexrail_model_{doc['generator']['content_hash']}")
    exec(compile(module_text, f"<flexrail_model.py {doc['generator']['content_hash']}>",
                 "exec"), module.__dict__)
    model = GeneratedModel("the model being generated", doc, module)
    return design(params, systems(model, params))
