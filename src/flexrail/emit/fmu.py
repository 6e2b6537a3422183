"""Target FMI 2.0: the vehicle, the complete system and the LQG controller as FMUs.

The shape follows the Modelica Reference-FMUs (STYLE.md): every FMU is one hand-written
FMI layer (``fmi/fmi2_layer.c`` with its contract ``fmi/fmu_model.h``, package data that
no model edits) on top of a generated model part -- ``fmu_config.h`` (identifier, GUID,
dimensions, value references, the model's working data) and ``fmu_model.c`` (the table
of variables and the callbacks, which call the generated C through its public header
``flexrail_model.h``) -- and a ``modelDescription.xml`` rendered from the same table of
variables, so the C and the XML cannot disagree on a value reference.

The plant FMUs hold the model's actuators (DESIGN.md, "Physical conventions"): with a
finite ``actuator_bandwidth_hz`` their inputs ``u1``, ``u2`` are the force commands, the
forces ``force_u1``, ``force_u2`` are continuous states after those of eq. (16) or (19),
advanced by the generated ``flexrail_actuator_derivatives`` (u = Ca f from
``flexrail_actuator_state_space``), and the bandwidth is a ``fixed`` parameter; with
``inf`` (the paper's ideal actuator) the inputs are the forces, as in (16) and (19).

Everything here is pure: :func:`plant_fmu` and :func:`controller_fmu` return
``{path inside the FMU: text}`` from JSON-safe contexts (the model's
:meth:`flexrail.ir.ModelIR.to_context`, the generated C files, the controller's
:func:`flexrail.runtime.control.export.controller_context`), and :func:`archive` turns such a
tree (plus any binaries) into the bytes of a deterministic zip.  Building the binaries
and writing the files are done elsewhere (:mod:`flexrail.fmu_export`, ``emit.write``).

The GUID is derived from the content: a UUID made from the sha256 of every rendered file
with the GUID left out, so the same model, parameters and flexrail version give the same
GUID and any change gives another.
"""

from __future__ import annotations

import hashlib
import io
import math
import uuid
import zipfile
from importlib import resources
from typing import Any, Mapping
from xml.sax.saxutils import quoteattr

from flexrail.emit.c import c_comment, c_string
from flexrail.emit.templating import render_template
from flexrail.errors import FlexrailError
from flexrail.params import SIGNALS
from flexrail.params.schema import ACTUATOR_BANDWIDTH

__all__ = ["IDENTIFIERS", "LAYER_FILES", "plant_fmu", "controller_fmu", "archive",
           "unit_definition"]

# --what -> model identifier (the archive is <identifier>.fmu, the binary <identifier>.so)
IDENTIFIERS = {"vehicle": "flexrail_vehicle", "complete": "flexrail_complete",
               "controller": "flexrail_lqg"}
LAYER_FILES = ("fmi2_layer.c", "fmu_model.h")
_GUID_MARK = "@@FLEXRAIL_FMU_GUID@@"
_KINDS = {"parameter": 1, "input": 2, "output": 3, "state": 4, "derivative": 5}
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
# Nominal magnitudes of the states (an integrator's absolute tolerance is relative
# tolerance x nominal): track irregularities and suspension motions are millimetres, their
# rates centimetres per second.
_NOMINAL = {"m": "0.001", "m/s": "0.01", "N": "1000.0"}

# SI base-unit exponents (kg, m, s, rad) of the unit words flexrail uses
_BASE = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1},
         "N": {"kg": 1, "m": 1, "s": -2}, "Hz": {"s": -1}}


def unit_definition(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit written as flexrail writes them (``N s/m``,
    ``kg m^2``, ``m/s^2``): words with optional ``^n``, one optional ``/``."""
    exps: dict[str, int] = {}
    num, _, den = unit.partition("/")
    for sign, part in ((1, num), (-1, den)):
        for word in part.split():
            base, _, power = word.partition("^")
            if base not in _BASE or (power and not power.lstrip("-").isdigit()):
                raise FlexrailError(f"unit {unit!r}: {word!r} is not a unit flexrail knows")
            for b, e in _BASE[base].items():
                exps[b] = exps.get(b, 0) + sign * e * int(power or 1)
    return {k: v for k, v in sorted(exps.items()) if v}


def _float(v: Any, what: str) -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FlexrailError(f"FMU {what}: {v!r} is not a finite number")
    return repr(float(v))


def _state_unit(name: str, group: str) -> str:
    """Unit of a state of eq. (16) or (19) (DESIGN.md): displacements m, rates m/s; an
    actuator's state is its force, N."""
    if group == "actuator":
        return "N"
    if group == "vehicle" or name in ("zw1", "zw1_dot"):
        return "m/s" if name.endswith("_dot") else "m"
    return ""       # states of a delay's all-pass sections: no physical unit of their own


def _state_description(name: str, group: str) -> str:
    if group == "actuator":
        k = name.removeprefix("force_u")
        return (f"force of actuator {k} (-f on the car body, +f on bogie {k}): the "
                f"first-order lag of its command u{k} at actuator_bandwidth_hz")
    if group == "vehicle":
        return f"vehicle state {name} (Table III)"
    if name in ("zw1", "zw1_dot"):
        return f"track shaping filter state {name} (eq. 18)"
    return f"state {name} of the Pade approximant of a wheel delay (eq. 19)"


def _structure(code: Mapping, name: str) -> set[tuple[int, int]]:
    """The (row, column) entries of a matrix that are not identically zero."""
    for m in code["matrices"]:
        if m["name"] == name:
            return {(e["i"], e["j"]) for e in m["entries"]}
    raise FlexrailError(f"the model's code has no matrix {name}")


def _variables_xml(variables: list[dict]) -> None:
    for v in variables:
        attrs = [("name", v["name"]), ("valueReference", str(v["vr"])),
                 ("description", v["description"]), ("causality", v["causality"]),
                 ("variability", v["variability"])]
        if v.get("initial"):
            attrs.append(("initial", v["initial"]))
        real = []
        if v.get("derivative"):
            real.append(("derivative", str(v["derivative"])))
        if v.get("unit"):
            real.append(("unit", v["unit"]))
        for key in ("nominal", "min", "max", "start"):
            if v.get(key) is not None:
                real.append((key, v[key]))
        v["xml_attrs"] = " ".join(f"{k}={quoteattr(val)}" for k, val in attrs)
        v["xml_real"] = " ".join(f"{k}={quoteattr(val)}" for k, val in real)


def _units(variables: list[dict]) -> list[dict]:
    units = sorted({v["unit"] for v in variables if v.get("unit")})
    return [{"name": quoteattr(u), "base": " ".join(f"{k}={quoteattr(str(e))}" for k, e in
                                                    unit_definition(u).items())}
            for u in units]


def _dependencies(deps: list[int]) -> str:
    return " ".join(str(d) for d in sorted(set(deps)))


def _finish(identifier: str, templates: dict[str, str], context: dict[str, Any],
            sources: Mapping[str, str]) -> dict[str, str]:
    """Render the files with a GUID mark, derive the GUID from them, put it in."""
    files = {f"sources/{name}": text for name, text in sources.items()}
    for name in LAYER_FILES:
        files[f"sources/{name}"] = resources.files("flexrail.emit").joinpath(
            "fmi", name).read_text(encoding="utf-8")
    for template, out in templates.items():
        files[out] = render_template(template, guid=_GUID_MARK, **context)
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.encode() + b"\0" + files[path].encode() + b"\0")
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    return {path: text.replace(_GUID_MARK, guid) for path, text in sorted(files.items())}


def _header(version: str, content_hash: str, extra: str = "") -> str:
    return (f"Generated by flexrail {version} from content hash {content_hash}{extra}; "
            f"do not edit. Regenerate with `flexrail export-fmu`.")


def plant_fmu(ctx: Mapping, which: str, c_files: Mapping[str, str], kind: str,
              integrator: Mapping[str, Any], actuator: Mapping[str, Any] | None = None
              ) -> dict[str, str]:
    """The text files of ``flexrail_vehicle.fmu`` (``which="vehicle"``, eq. 16) or
    ``flexrail_complete.fmu`` (``"complete"``, eq. 19).

    Parameters
    ----------
    ctx : the model's JSON-safe context (``ModelIR.to_context()``).
    which : ``"vehicle"`` or ``"complete"``.
    c_files : ``{"flexrail_model.h": text, "flexrail_model.c": text}``, the generated C.
    kind : ``"me"``, ``"cs"`` or ``"both"``.
    integrator : ``{"max_step": float, "statement": str}``, the Co-Simulation sub-step and
        the sentence that states its error (computed by :mod:`flexrail.fmu_export`).
    actuator : with a finite ``actuator_bandwidth_hz`` in ``ctx``, ``{"max_hz": float,
        "cs_limited": bool}``: the largest bandwidth the FMU's parameter admits (with
        Co-Simulation, the one at which the exported sub-step keeps its accuracy) and
        whether that is below the schema's.  The FMU then holds the actuators (DESIGN.md):
        its inputs ``u1``, ``u2`` are the force commands, the forces ``force_u1``,
        ``force_u2`` are continuous states after the system's (u = Ca f, f' = Aa f + Ba u_c,
        the generated ``flexrail_actuator_*`` C), and the bandwidth is a ``fixed``
        parameter.  None (required for ``inf``): the forces are the inputs, as in (16), (19).
    """
    if which not in ("vehicle", "complete"):
        raise FlexrailError(f"FMU {which!r}: expected 'vehicle' or 'complete'")
    if kind not in ("me", "cs", "both"):
        raise FlexrailError(f"FMU kind {kind!r}: expected me, cs or both")
    identifier = IDENTIFIERS[which]
    system = ctx["vehicle"] if which == "vehicle" else ctx["combined"]
    code = system["code"]["c"]
    states = list(system["states"])
    if which == "vehicle":
        groups = [("B2", "m", "profile of wheel {k} (z_w{k}), upward"),
                  ("B1", "m/s", "vertical rate of the profile of wheel {k}"),
                  ("B3", "N", "actuator force {k}: -u on the car body, +u on bogie {k}")]
        inputs = []
        for key, unit, text in groups:
            for k, name in enumerate(system["inputs"][key], start=1):
                inputs.append({"name": name, "unit": unit, "matrix": key, "col": k - 1,
                               "description": text.format(k=k)})
    else:
        inputs = [{"name": "gamma", "unit": "m", "matrix": "B1", "col": 0,
                   "description": "white noise gamma driving the track shaping filter, "
                                  f"intensity W = {ctx['noise_intensity']!r} (eq. 18)"}]
        inputs += [{"name": name, "unit": "N", "matrix": "B2", "col": k,
                    "description": f"actuator force {k + 1}: -u on the car body, "
                                   f"+u on bogie {k + 1}"}
                   for k, name in enumerate(system["inputs"]["B2"])]
    outputs = list(system["outputs"]["C2"])
    u_names = list(system["inputs"]["B3" if which == "vehicle" else "B2"])
    params = [p for p in ctx["parameters"]
              if which == "complete" or p["group"] == "vehicle"]
    finite = ctx.get("actuator_bandwidth_hz", "inf") != "inf"
    if finite != (actuator is not None):
        raise FlexrailError(f"FMU {identifier}: the model's actuator is "
                            f"{ctx.get('actuator_bandwidth_hz')!r} Hz but the exporter "
                            f"{'gave no' if finite else 'gave an'} actuator limit")
    act = ctx["actuator"] if finite else None
    bandwidth = float(ctx["actuator_bandwidth_hz"]) if finite else math.inf
    if act is not None:
        if list(act["inputs"]["Ba"]) != u_names:
            raise FlexrailError(f"FMU {identifier}: the actuators' commands "
                                f"{act['inputs']['Ba']} are not the forces {u_names}")
        for inp in inputs:
            if inp["name"] in u_names:
                k = u_names.index(inp["name"]) + 1
                inp["description"] = (f"force command {k} to actuator {k}, whose force "
                                      f"(the state force_{inp['name']}) follows it through a "
                                      f"first-order lag at actuator_bandwidth_hz")

    variables: list[dict] = []

    def add(**v) -> dict:
        v["vr"] = len(variables)
        v["index"] = v["vr"] + 1          # ScalarVariable index in ModelStructure
        variables.append(v)
        return v

    for inp in inputs:
        add(name=inp["name"], kind="input", causality="input", variability="continuous",
            unit=inp["unit"], description=inp["description"], start="0.0")
    out_vars = []
    for name in outputs:
        unit, text = SIGNALS.get(name, ("", name))
        out_vars.append(add(name=name, kind="output", causality="output",
                            variability="continuous", initial="calculated", unit=unit,
                            description=f"{text} (performance output, C2 x + D u)"))
    state_vars = []
    for name in states:
        state_vars.append(add(name=name, kind="state", causality="local",
                              variability="continuous", initial="exact",
                              unit=_state_unit(name, "vehicle" if name in ctx["vehicle"]
                                               ["states"] else "track"),
                              description=_state_description(
                                  name, "vehicle" if name in ctx["vehicle"]["states"]
                                  else "track"), start="0.0"))
        state_vars[-1]["nominal"] = _NOMINAL.get(state_vars[-1]["unit"], "0.001")
    force_vars = []
    for name in (act["states"] if act is not None else ()):
        force_vars.append(add(name=name, kind="state", causality="local",
                              variability="continuous", initial="exact", unit="N",
                              description=_state_description(name, "actuator"),
                              start="0.0", nominal=_NOMINAL["N"]))
    state_vars += force_vars
    der_vars = []
    for sv in state_vars:
        unit = f"{sv['unit']}/s" if sv["unit"] and "/" not in sv["unit"] else (
            "m/s^2" if sv["unit"] == "m/s" else "")
        der_vars.append(add(name=f"der({sv['name']})", kind="derivative", causality="local",
                            variability="continuous", initial="calculated", unit=unit,
                            description=f"time derivative of {sv['name']}",
                            derivative=sv["index"]))
    param_vars = []
    for p in params:
        low = float(p["low"])
        high = p["high"]
        rule = f"> {low:g}" + (f" and <= {float(high):g}" if high is not None else "")
        param_vars.append(add(
            name=p["name"], kind="parameter", causality="parameter", variability="fixed",
            initial="exact", unit=p["unit"], field=p["name"],
            description=f"{p['description']} (SI; must be {rule})",
            min=repr(math.nextafter(low, math.inf)),
            max=None if high is None else _float(high, f"range of {p['name']}"),
            start=_float(p["value"], f"value of {p['name']}")))
    bw_var = None
    if act is not None:
        low, high = float(ACTUATOR_BANDWIDTH.low), float(actuator["max_hz"])
        if not low <= bandwidth <= high:
            raise FlexrailError(f"FMU {identifier}: actuator_bandwidth_hz = {bandwidth:g} "
                                f"is outside the FMU's range [{low:g}, {high:g}] Hz")
        why = (f"; at most {high:g} Hz since the Co-Simulation's RK4 sub-step, chosen at "
               f"export for {bandwidth:g} Hz, keeps its stated accuracy up to there (export "
               f"again at a faster bandwidth, or --kind me)" if actuator["cs_limited"]
               else "")
        bw_var = add(name="actuator_bandwidth_hz", kind="parameter", causality="parameter",
                     variability="fixed", initial="exact", unit="Hz",
                     field="actuator_bandwidth_hz",
                     description=f"{ACTUATOR_BANDWIDTH.description.split(' (inf')[0]}: the "
                                 f"-3 dB corner of each force's lag behind its command "
                                 f"(SI; must be in [{low:g}, {high:g}]{why}; the ideal "
                                 f"actuator, inf, is its own export)",
                     min=_float(low, "lowest bandwidth"), max=_float(high, "highest bandwidth"),
                     start=_float(bandwidth, "actuator_bandwidth_hz"))

    # ModelStructure: which states and inputs each output and derivative reads
    c2, dmat, amat = (_structure(code, "C2"), _structure(code, "D"), _structure(code, "A"))
    input_index = {inp["name"]: variables[k]["index"] for k, inp in enumerate(inputs)}
    u_index = [input_index[n] for n in u_names]
    n_sys = len(states)
    force_of = [[u_index[k]] for k in range(len(u_names))]  # what each force u_k reads
    if act is not None:
        ca, aa, ba = (_structure(act["code"]["c"], m) for m in ("Ca", "Aa", "Ba"))
        force_of = [[force_vars[j]["index"] for (r, j) in ca if r == k]
                    for k in range(len(u_names))]
    for i, ov in enumerate(out_vars):
        ov["deps"] = _dependencies([state_vars[j]["index"] for (r, j) in c2 if r == i] +
                                   [d for (r, k) in dmat if r == i for d in force_of[k]])
    force_matrix = "B3" if which == "vehicle" else "B2"
    b_struct = {inp["matrix"]: _structure(code, inp["matrix"]) for inp in inputs}
    for i, dv in enumerate(der_vars[:n_sys]):
        deps = [state_vars[j]["index"] for (r, j) in amat if r == i]
        for inp in inputs:
            if (i, inp["col"]) in b_struct[inp["matrix"]]:
                deps += (force_of[inp["col"]] if inp["matrix"] == force_matrix
                         else [input_index[inp["name"]]])
        dv["deps"] = _dependencies(deps)
    for i, dv in enumerate(der_vars[n_sys:]):
        dv["deps"] = _dependencies([force_vars[j]["index"] for (r, j) in aa if r == i] +
                                   [u_index[j] for (r, j) in ba if r == i])
    # at initialisation they also read the parameters the system's matrices use (and
    # the bandwidth, whatever reads the actuators)
    used = [pv["index"] for pv in param_vars if pv["name"] in set(system["parameters"])]
    actuated = {v["index"] for v in force_vars} | set(u_index)
    for v in out_vars + der_vars:
        deps = [int(d) for d in v["deps"].split()]
        extra = [bw_var["index"]] if bw_var is not None and actuated & set(deps) else []
        v["init_deps"] = _dependencies(deps + used + extra)
    _variables_xml(variables)

    # the bad-parameter message: each status code of flexrail_params_check -> its field
    param_vr = {pv["name"]: pv["vr"] for pv in param_vars}
    codes = [{"macro": f"FLEXRAIL_E_{p['name'].upper()}", "vr": param_vr[p["name"]]}
             for p in params]
    for macro, name in (("FLEXRAIL_E_LB_GEOMETRY", "Lb"), ("FLEXRAIL_E_LW_GEOMETRY", "Lw")):
        if name in param_vr:
            codes.append({"macro": macro, "vr": param_vr[name]})
    if bw_var is not None:
        codes.append({"macro": "FLEXRAIL_E_ACTUATOR_BANDWIDTH_HZ", "vr": bw_var["vr"]})
    header = _header(ctx["version"], ctx["content_hash"])
    first = {"zw": input_index.get("zw1"), "zw_dot": input_index.get("zw1_dot"),
             "u": u_index[0], "gamma": input_index.get("gamma")}
    first = {k: (None if v is None else v - 1) for k, v in first.items()}
    model_description = (
        f"{'Vehicle, eq. (16)' if which == 'vehicle' else 'Complete system, eq. (19)'} of "
        f"the flexible-bodied railway vehicle (Khadanga and Lee), {ctx['n_modes']} bending "
        f"mode(s)" + (f", Pade order {ctx['pade_order']} for the wheel delays"
                      if which == "complete" else "")
        + f", preset {ctx['preset']!s}. " + (
            f"Actuators: a first-order lag per force at actuator_bandwidth_hz = "
            f"{bandwidth:g} Hz (the -3 dB corner; a parameter of this FMU) between each "
            f"force command {', '.join(u_names)} (the inputs) and its force "
            f"{', '.join(v['name'] for v in force_vars)} (continuous states, N). "
            if act is not None else
            f"Actuators: ideal (the paper's, actuator_bandwidth_hz = inf): the inputs "
            f"{', '.join(u_names)} are the forces themselves. ")
        + f"Co-Simulation: {integrator['statement']}")
    context = {
        "header": header, "identifier": identifier, "which": which,
        "version": ctx["version"], "content_hash": ctx["content_hash"],
        "variables": variables, "n_reals": len(variables),
        "n_states": len(state_vars), "state_vr": state_vars[0]["vr"],
        "derivative_vr": der_vars[0]["vr"], "output_vr": out_vars[0]["vr"],
        "n_outputs": len(out_vars), "first": first,
        "has_me": kind in ("me", "both"), "has_cs": kind in ("cs", "both"),
        "max_step": _float(integrator["max_step"], "max_step"),
        "statement": [c_comment(line) for line in _wrap(integrator["statement"], 84)],
        "sample_time": None,
        "names": [c_string(v["name"]) for v in variables],
        "comments": [c_comment(v["name"]) for v in variables],
        "kinds": [_KINDS[v["kind"]] for v in variables],
        "starts": [v.get("start") or "0.0" for v in variables],
        "nominals": [v["nominal"] for v in state_vars],
        "param_vars": param_vars, "codes": codes, "units": _units(variables),
        "outputs_xml": out_vars, "derivatives_xml": der_vars,
        "initial_unknowns": sorted(out_vars + der_vars, key=lambda v: v["index"]),
        "model_description": quoteattr(model_description),
        "sources": sorted(["fmu_model.c", "flexrail_model.c", "fmi2_layer.c"]),
        "default_step": "0.001", "stop_time": "10.0",
        "actuator": None if bw_var is None else {
            "vr": bw_var["vr"], "max_hz": bw_var["max"], "cs_limited": actuator["cs_limited"],
            "n_system": "FLEXRAIL_NX" if which == "vehicle" else "FLEXRAIL_NXC",
            "statement": [c_comment(line) for line in _wrap(
                f"actuator_bandwidth_hz is at most {float(actuator['max_hz']):g} Hz in this FMU"
                + (": above that the Co-Simulation's sub-step of "
                   f"{float(integrator['max_step']):g} s is beyond its stated accuracy."
                   if actuator["cs_limited"] else " (the schema's range)."), 84)]},
    }
    missing = {"flexrail_model.h", "flexrail_model.c"} - set(c_files)
    if missing:
        raise FlexrailError(f"FMU {identifier}: the generated C lacks {sorted(missing)}")
    sources = {name: c_files[name] for name in ("flexrail_model.h", "flexrail_model.c")}
    return _finish(identifier, {"fmu_config.h.j2": "sources/fmu_config.h",
                                "fmu_plant.c.j2": "sources/fmu_model.c",
                                "modelDescription.xml.j2": "modelDescription.xml"},
                   context, sources)


def controller_fmu(cctx: Mapping) -> dict[str, str]:
    """The text files of ``flexrail_lqg.fmu``: the discrete LQG controller, Co-Simulation.

    ``cctx`` is :func:`flexrail.runtime.control.export.controller_context`: any (Ad, Bd, Cd,
    Dd, dt, sensors, actuators), Dd not necessarily zero.  At a communication point the
    outputs are u[k] = Cd xc[k] + Dd y[k] with the inputs y[k] set there; ``fmi2DoStep``
    then makes xc[k+1] = Ad xc[k] + Bd y[k] at each sample instant in the step (DESIGN.md,
    ``flexrail-controller/1``).
    """
    sensors, actuators = list(cctx["sensors"]), list(cctx["actuators"])
    mats = cctx["matrices"]
    nx, ny, nu = len(cctx["states"]), len(sensors), len(actuators)
    shapes = {"Ad": (nx, nx), "Bd": (nx, ny), "Cd": (nu, nx), "Dd": (nu, ny)}
    tables = []
    for name, (rows, cols) in shapes.items():
        m = mats[name]
        if len(m) != rows or any(len(r) != cols for r in m):
            raise FlexrailError(f"controller matrix {name} is not {rows} x {cols}")
        values = [_float(v, f"{name}[{i}][{j}]") for i, r in enumerate(m)
                  for j, v in enumerate(r)]
        tables.append({"name": name, "size": max(len(values), 1),
                       "lines": _wrap(", ".join(values or ["0.0"]), 88)})
    dt = _float(cctx["dt"], "dt")
    if not float(dt) > 0:
        raise FlexrailError(f"controller sample time {dt} must be > 0")
    feed = [[j for j in range(ny) if mats["Dd"][i][j] != 0.0] for i in range(nu)]
    variables: list[dict] = []

    def add(**v) -> dict:
        v["vr"] = len(variables)
        v["index"] = v["vr"] + 1
        variables.append(v)
        return v

    for s in sensors:
        unit, text = SIGNALS.get(s, ("", s))
        add(name=s, kind="input", causality="input", variability="continuous", unit=unit,
            description=f"sensor: {text}", start="0.0")
    out_vars = []
    for i, a in enumerate(actuators):
        out_vars.append(add(name=a, kind="output", causality="output",
                            variability="discrete" if not feed[i] else "continuous",
                            initial="calculated", unit="N",
                            description=f"actuator force {a} (u = Cd xc + Dd y)",
                            deps=_dependencies([j + 1 for j in feed[i]])))
        out_vars[-1]["init_deps"] = out_vars[-1]["deps"]
    _variables_xml(variables)
    identifier = IDENTIFIERS["controller"]
    header = _header(cctx["version"], cctx["content_hash"],
                     f" (LQG design hash {cctx['design_hash']})")
    description = (f"Discrete LQG active secondary suspension controller sampled every "
                   f"{float(dt):g} s (design hash {cctx['design_hash']}, model "
                   f"{cctx['content_hash']}): at each sample u[k] = Cd xc[k] + Dd y[k] "
                   f"with the sensors y[k] set at that instant, then xc[k+1] = Ad xc[k] + "
                   f"Bd y[k]; inputs are held between samples. {cctx['method']}.")
    context = {
        "header": header, "identifier": identifier, "which": "controller",
        "version": cctx["version"], "content_hash": cctx["content_hash"],
        "variables": variables, "n_reals": len(variables), "n_states": 0,
        "state_vr": 0, "derivative_vr": 0, "output_vr": ny, "n_outputs": nu,
        "has_me": False, "has_cs": True, "max_step": "1.0", "statement": [],
        "sample_time": dt, "nxc": nx, "ny": ny, "nu": nu, "tables": tables,
        "names": [c_string(v["name"]) for v in variables],
        "comments": [c_comment(v["name"]) for v in variables],
        "kinds": [_KINDS[v["kind"]] for v in variables],
        "starts": [v.get("start") or "0.0" for v in variables], "nominals": ["1.0"],
        "units": _units(variables), "outputs_xml": out_vars, "derivatives_xml": [],
        "initial_unknowns": out_vars, "model_description": quoteattr(description),
        "sources": ["fmi2_layer.c", "fmu_model.c"],
        "default_step": dt, "stop_time": "10.0", "actuator": None,
    }
    return _finish(identifier, {"fmu_config.h.j2": "sources/fmu_config.h",
                                "fmu_lqg.c.j2": "sources/fmu_model.c",
                                "modelDescription.xml.j2": "modelDescription.xml"},
                   context, {})


def _wrap(text: str, width: int) -> list[str]:
    import textwrap
    return textwrap.wrap(text, width, break_long_words=False, break_on_hyphens=False) or [""]


def archive(files: Mapping[str, str | bytes]) -> bytes:
    """The bytes of a zip holding ``files``: sorted entries, fixed timestamps and modes,
    deflated, so the same files always give the same archive."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for path in sorted(files):
            data = files[path]
            info = zipfile.ZipInfo(path, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = (0o755 if path.endswith(".so") else 0o644) << 16
            zf.writestr(info, data.encode("utf-8") if isinstance(data, str) else data)
    return buf.getvalue()
