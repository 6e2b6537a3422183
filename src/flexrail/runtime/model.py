"""Load a generated model and give it as numbers and as named python-control systems.

Two sources, never SymPy:

* a model folder (``generated/`` or any ``flexrail generate --out DIR``) with
  ``model.json`` and ``flexrail_model.py``; the default is the copy shipped inside the
  package (``flexrail.generated``);
* the folder's parametric module evaluated at new parameters, so ``--set Ks=400000``
  needs no regeneration.  Only the structure (modes, Padé order, sensors) is fixed by
  the generated code; changing it needs ``flexrail generate``.

A folder is checked before use: every file must match the folder's manifest
(``flexrail-manifest.json``, :mod:`flexrail.manifest`: the sha256 of every generated
file), ``model.json`` must have the format ``flexrail-model/1`` and the module the same
content hash, and the module evaluated at the parameters recorded in ``model.json`` must
reproduce its matrices.  Matrices evaluated at new parameters are checked finite.
"""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from flexrail import manifest
from flexrail.errors import ModelError, ParameterError
from flexrail.params import Parameters

if TYPE_CHECKING:  # imported where used: python-control loads slowly
    import control

FORMAT = "flexrail-model/1"


@dataclass(frozen=True, eq=False)
class GeneratedModel:
    """A checked model folder: its document (model.json) and its parametric module."""

    source: str
    document: Mapping[str, Any]
    module: ModuleType

    @property
    def content_hash(self) -> str:
        return self.document["generator"]["content_hash"]

    @property
    def n_modes(self) -> int:
        return int(self.document["structure"]["n_modes"])

    @property
    def pade_order(self) -> int:
        return int(self.document["structure"]["pade_order"])

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(self.document["outputs"]["C1"])

    @property
    def parameter_values(self) -> dict[str, float]:
        return {k: v["value"] for k, v in self.document["parameters"].items()}


@dataclass(frozen=True, eq=False)
class VehicleSystems:
    """The vehicle (16) and the complete system (19) at one parameter set, with names."""

    vehicle: dict[str, np.ndarray]
    combined: dict[str, np.ndarray]
    states: tuple[str, ...]
    combined_states: tuple[str, ...]
    sensors: tuple[str, ...]
    performance: tuple[str, ...]
    actuators: tuple[str, ...]
    W: float
    values: dict[str, float]
    track: Any = None            # flexrail.runtime.plant.exact.TrackBlocks at these values

    def exact_vehicle(self):
        """The vehicle (16) as :class:`flexrail.runtime.plant.exact.Vehicle` (named blocks)."""
        from flexrail.runtime.plant.exact import Vehicle
        return Vehicle.of(self.vehicle, self.states, self.sensors, self.performance,
                          self.actuators)

    def vehicle_statespace(self) -> control.StateSpace:
        """Vehicle (16) with inputs [ż_w, z_w, u] and outputs [z (C2), y (C1)]."""
        import control
        v = self.vehicle
        B = np.hstack([v["B1"], v["B2"], v["B3"]])
        C = np.vstack([v["C2"], v["C1"]])
        nw = v["B1"].shape[1]
        D = np.vstack([np.hstack([np.zeros((v["C2"].shape[0], 2 * nw)), v["D"]]),
                       np.hstack([np.zeros((v["C1"].shape[0], 2 * nw)), v["D1"]])])
        inputs = [f"zw{k}_dot" for k in range(1, nw + 1)] + [f"zw{k}" for k in range(1, nw + 1)]
        return control.StateSpace(v["A"], B, C, D, inputs=inputs + list(self.actuators),
                                  outputs=list(self.performance) + [f"y_{s}" for s in self.sensors],
                                  states=list(self.states), name="vehicle")

    def combined_statespace(self) -> control.StateSpace:
        """Complete system (19) with inputs [γ, u] and outputs [z (C̃2), y (C̃1)]."""
        import control
        c = self.combined
        B = np.hstack([c["B1"], c["B2"]])
        C = np.vstack([c["C2"], c["C1"]])
        D = np.vstack([np.hstack([np.zeros((c["C2"].shape[0], 1)), c["D"]]),
                       np.hstack([np.zeros((c["C1"].shape[0], 1)), c["D1"]])])
        return control.StateSpace(c["A"], B, C, D, inputs=["gamma", *self.actuators],
                                  outputs=list(self.performance) + [f"y_{s}" for s in self.sensors],
                                  states=list(self.combined_states), name="complete_system")

    def plant(self):
        """The complete system as the LQG design's :class:`~flexrail.runtime.plant.system.Plant`."""
        from flexrail.runtime.plant.system import Plant
        c = self.combined
        return Plant(A=c["A"], Bw=c["B1"], Bu=c["B2"], C1=c["C1"], D1=c["D1"], C2=c["C2"],
                     D=c["D"], W=np.array([[self.W]]), states=self.combined_states,
                     noise_inputs=("gamma",), control_inputs=self.actuators,
                     measurements=self.sensors, performance=self.performance)


def _import_module(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise ModelError(f"model module {path} cannot be imported")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_model(model_dir: str | Path | None = None) -> GeneratedModel:
    """Load and check a model folder; ``None`` is the default model shipped with flexrail.

    Every file the folder's manifest lists must match its sha256 (:func:`
    flexrail.manifest.verify`) before anything is read or imported, so an interrupted
    generation, an edited file or a mix of two generations is refused in one line naming
    the file.
    """
    if model_dir is None:
        folder = resources.files("flexrail.generated")
        source = "the built-in default model"
        listed = manifest.verify(folder, source)
        from flexrail.generated import flexrail_model
        module = flexrail_model
        text = folder.joinpath("model.json").read_text(encoding="utf-8")
    else:
        folder = Path(model_dir)
        source = str(folder)
        if not folder.is_dir():
            raise ParameterError("--model", source, "must be a folder made by "
                                 "`flexrail generate` (no such folder)")
        listed = manifest.verify(folder, source)
        for name in ("model.json", "flexrail_model.py"):
            if name not in listed.files:
                raise ModelError(f"{source}/{manifest.NAME}: lists no {name}; not a model "
                                 f"folder made by `flexrail generate`")
        text = (folder / "model.json").read_text(encoding="utf-8")
        try:
            module = _import_module(folder / "flexrail_model.py",
                                    f"flexrail_model_{listed.content_hash}")
        except Exception as exc:  # noqa: BLE001 - any failure means a broken folder
            raise ModelError(f"{source}/flexrail_model.py does not load ({exc})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{source}/model.json is not valid JSON ({exc})") from None
    _check_document(doc, f"{source}/model.json")
    if doc["generator"]["content_hash"] != listed.content_hash:
        raise ModelError(f"{source}/model.json has content hash "
                         f"{doc['generator']['content_hash']}, its manifest "
                         f"{listed.content_hash}")
    model = GeneratedModel(source, doc, module)
    _check_fresh(model)
    return model


def _check_document(doc: Any, where: str) -> None:
    """model.json has the shape this loader reads (else one line naming the key)."""
    def need(obj: Any, key: str, kind: type | tuple[type, ...], path: str) -> Any:
        value = obj.get(key) if isinstance(obj, dict) else None
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ModelError(f"{where}: {path or 'the document'} must hold {key!r} "
                             f"({kind.__name__ if isinstance(kind, type) else 'a value'})")
        return value

    if not isinstance(doc, dict):
        raise ModelError(f"{where}: must be a JSON object, not {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise ModelError(f"{where}: format {doc.get('format')!r}, expected {FORMAT!r}")
    need(need(doc, "generator", dict, ""), "content_hash", str, "generator")
    structure = need(doc, "structure", dict, "")
    for key in ("n_modes", "pade_order"):
        need(structure, key, int, "structure")
    parameters = need(doc, "parameters", dict, "")
    for name in parameters:
        value = need(parameters, name, dict, "parameters")
        need(value, "value", (int, float), f"parameters.{name}")
    need(doc, "states", list, "")
    need(need(doc, "inputs", dict, ""), "B3", list, "inputs")
    outputs = need(doc, "outputs", dict, "")
    for key in ("C1", "C2"):
        need(outputs, key, list, "outputs")
    matrices = need(doc, "matrices", dict, "")
    for key in matrices:
        need(matrices, key, list, "matrices")
    need(need(doc, "combined", dict, ""), "states", list, "combined")


def _check_fresh(model: GeneratedModel) -> None:
    """The module and model.json agree: same hash, same matrices at the recorded values."""
    doc_hash = model.content_hash
    mod_hash = getattr(model.module, "CONTENT_HASH", None)
    hint = "regenerate it with `flexrail generate --out DIR`"
    if doc_hash != mod_hash:
        raise ModelError(f"{model.source} is stale: model.json has content hash {doc_hash}, "
                         f"flexrail_model.py {mod_hash}; {hint}")
    values = model.parameter_values
    got = model.module.state_space(values)
    for key, rows in model.document["matrices"].items():
        try:
            want = np.asarray(rows, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"{model.source}/model.json: matrix {key} is not a matrix of "
                             f"numbers") from None
        scale = max(np.abs(want).max(initial=0.0), 1e-300)
        if key not in got or got[key].shape != want.shape \
                or np.abs(got[key] - want).max(initial=0.0) > 1e-9 * scale:
            raise ModelError(f"{model.source} is stale: matrix {key} in model.json does not "
                             f"match its parameters (content hash {doc_hash}); {hint}")


def _finite(mats: dict[str, Any], what: str, model: GeneratedModel,
            values: Mapping[str, float], evaluate) -> None:
    """Every evaluated matrix is finite; if not, name the parameters that cause it."""
    bad = [k for k, m in mats.items() if not np.all(np.isfinite(m))]
    if not bad:
        return
    # which parameters, set back to the model's recorded values, make it finite again
    recorded = model.parameter_values
    culprits = []
    for name in values:
        if name in recorded and values[name] != recorded[name]:
            trial = evaluate(dict(values, **{name: recorded[name]}))
            if all(np.all(np.isfinite(np.asarray(trial[k], dtype=float))) for k in bad):
                culprits.append(name)
    if not culprits:
        raise ModelError(f"the {what} matrix {bad[0]} of {model.source} is not finite at "
                         "these parameters: " + ", ".join(f"{k} = {v!r}"
                                                          for k, v in values.items()))
    name = culprits[0]
    others = f" (with {', '.join(culprits[1:])})" if culprits[1:] else ""
    raise ParameterError(name, values[name], f"the {what} matrix {bad[0]} is not finite "
                         f"with this value{others}; {model.source} is finite with {name} = "
                         f"{recorded[name]!r}")


def select_sensors(matrices: dict, performance, sensors) -> dict:
    """The one place sensors are selected: C1, D1 as the rows of C2, D (which hold the
    whole signal catalogue) for ``sensors``; a copy of ``matrices``, others unchanged."""
    performance = tuple(performance)
    for s in sensors:
        if s not in performance:
            raise ParameterError("lqg.sensors", s, f"one of {', '.join(performance)}")
    rows = [performance.index(s) for s in sensors]
    out = dict(matrices)
    out["C1"] = np.array(matrices["C2"], dtype=float)[rows]
    out["D1"] = np.array(matrices["D"], dtype=float)[rows]
    return out


def systems(model: GeneratedModel, params: Parameters) -> VehicleSystems:
    """Evaluate the model's parametric module at ``params`` (no regeneration, no SymPy)."""
    for name, want, have in (("modes", params.modes, model.n_modes),
                             ("pade_order", params.pade_order, model.pade_order)):
        if want != have:
            raise ParameterError(name, want, f"{model.source} was generated with {name} = "
                                 f"{have}; run `flexrail generate --set {name}={want} "
                                 f"--out DIR` and pass --model DIR")
    values = params.symbol_values()
    veh = model.module.state_space(values)
    _finite(veh, "vehicle", model, values, model.module.state_space)
    comb = model.module.complete_system(values)
    _finite(comb, "complete-system", model, values, model.module.complete_system)
    W = float(comb.pop("W"))
    doc = model.document
    performance = tuple(doc["outputs"]["C2"])
    sensors = tuple(params.lqg.sensors)
    if sensors != tuple(doc["outputs"]["C1"]):
        # every sensor is a signal of the catalogue, and C2 holds the whole catalogue:
        # another choice of sensors needs no regeneration
        veh = select_sensors(veh, performance, sensors)
        comb = select_sensors(comb, performance, sensors)
    from flexrail.runtime.plant.exact import TrackBlocks
    return VehicleSystems(
        vehicle=veh, combined=comb, states=tuple(doc["states"]),
        combined_states=tuple(doc["combined"]["states"]), sensors=sensors,
        performance=performance, actuators=tuple(doc["inputs"]["B3"]), W=W, values=values,
        track=TrackBlocks.of(model.module, values))
