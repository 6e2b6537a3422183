"""Target ``generated/c/``: embeddable C99 that needs only ``<math.h>`` and ``<stddef.h>``.

What the generated C takes from acados and CasADi (STYLE.md): the caller owns every array,
nothing is allocated, there is no mutable global or static state (so every function is
reentrant), every exported name (function, type, table, macro) and file name carries the
prefix (``--c-prefix``, default ``flexrail``: ``flexrail_state_space``, ``FLEXRAIL_NX``,
``flexrail_model.h``, after acados), so models of several structures link into one program; the
header has ``extern "C"`` guards, and the files say which licence applies to them (MIT, as
the project).

This module only reshapes the JSON-safe context of :meth:`flexrail.ir.ModelIR.to_context`
into what the templates print: for each C function it keeps just the temporaries and
parameters that function needs (so nothing unused is computed or declared), and it turns
the non-zero entries of A, B1, B2, B3 straight into the rows of the derivative
``xdot = A x + B1 zw_dot + B2 zw + B3 u`` (eq. 16) and ``xdot = A x + B1 gamma + B2 u``
(eq. 19), so a derivative does no work on zeros and never builds a matrix.  Like PyDy's
code generator it first checks that every identifier the code uses is declared, and that
no declared name collides with a C keyword, a ``<math.h>`` name or a function argument.
"""

from __future__ import annotations

import re
from typing import Any, Mapping

from flexrail.emit.templating import header, render_template
from flexrail.errors import FlexrailError, OptionError
from flexrail.params.schema import ACTUATOR_BANDWIDTH

# (template, output relative to generated/, comment leader of the header line)
# (``{prefix}`` is the C prefix)
FILES: tuple[tuple[str, str, str], ...] = (
    ("flexrail_model.h.j2", "c/{prefix}_model.h", "// "),
    ("flexrail_model.c.j2", "c/{prefix}_model.c", "// "),
    ("example_main.c.j2", "c/example_main.c", "// "),
    ("CMakeLists.txt.j2", "c/CMakeLists.txt", "# "),
    ("Makefile.j2", "c/Makefile", "# "),
)

MATH_NAMES = frozenset("""
    exp expm1 log log1p log10 log2 pow sqrt cbrt hypot sin cos tan asin acos atan atan2
    sinh cosh tanh asinh acosh atanh fabs floor ceil fmod fmin fmax copysign M_PI M_E
    """.split())
# <math.h> names that a parameter or temporary must not take (POSIX/BSD extras included,
# since a compiler in its default GNU mode declares them).
_MATH_RESERVED = MATH_NAMES | frozenset("""
    gamma lgamma tgamma j0 j1 jn y0 y1 yn erf erfc round trunc remainder nan isnan isinf
    isfinite signbit rint lrint nearbyint scalbn ldexp frexp modf exp2 fma
    """.split())
_C_KEYWORDS = frozenset("""
    auto break case char const continue default do double else enum extern float for goto
    if inline int long register restrict return short signed sizeof static struct switch
    typedef union unsigned void volatile while _Bool _Complex _Imaginary
    """.split())
# local names the templates use beside the parameters and temporaries
_LOCALS = frozenset("""
    p x zw zw_dot u gamma_noise xdot A B1 B2 B3 C1 D1 C2 D W rc k
    xv zwv zwdv uv f uc fdot fv ucv Aa Ba Ca
    """.split())

# Which argument of the derivative multiplies which input matrix (eqs 16 and 19).
_VEHICLE_VECTORS = {"A": "xv", "B1": "zwdv", "B2": "zwv", "B3": "uv"}
_COMPLETE_VECTORS = {"A": "xv", "B1": "gamma_noise", "B2": "uv"}

DEFAULT_PREFIX = "flexrail"
_PREFIX = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,31}")

# Geometric rules between parameters, mirroring flexrail.params._check_vehicle.  Macro
# names here and below go without the C prefix: the templates print ``<PREFIX>_<macro>``.
GEOMETRY = (
    {"macro": "E_LB_GEOMETRY", "name": "Lb", "test": "p->Lb < p->L / 2.0",
     "message": "parameter 'Lb' must be < L/2 (each bogie centre must lie on the car body)"},
    {"macro": "E_LW_GEOMETRY", "name": "Lw", "test": "p->Lw < p->Lb",
     "message": "parameter 'Lw' must be < Lb (the bogies would overlap)"},
)

_IDENT = re.compile(r"(?<![\w.])[A-Za-z_]\w*")
_NUMBER = re.compile(r"(?<![\w.])(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_FOLDED = re.compile(r"\(N/N\)|\(\(N/N\)\)")
_CALL = re.compile(r"(?<![\w.])([A-Za-z_]\w*)\(")
_PRODUCT = re.compile(r"^-?[\w.]+(?:[*/][\w.]+)*$")


def c_prefix(name: str) -> str:
    """``name`` if it may start every exported C name (``<name>_model.h``, ``<NAME>_NX``).

    A letter, then letters, digits or ``_``, at most 32 characters, not ending in ``_``
    and not a C keyword; otherwise :class:`~flexrail.errors.OptionError` names the rule.
    """
    if not isinstance(name, str) or not _PREFIX.fullmatch(name) or name.endswith("_") \
            or name in _C_KEYWORDS or name.upper() in _C_KEYWORDS:
        raise OptionError("--c-prefix", name, "must be a C identifier: a letter, then up to "
                          "31 letters, digits or '_', not ending in '_' and not a C keyword")
    return name


def prefixes(prefix: str) -> dict[str, str]:
    """The template variables of a C prefix: ``prefix`` (names) and ``PREFIX`` (macros)."""
    prefix = c_prefix(prefix)
    return {"prefix": prefix, "PREFIX": prefix.upper()}


def render(ctx: Mapping, controller: Mapping | None = None,
           prefix: str = DEFAULT_PREFIX) -> dict[str, str]:
    """The model's files of ``generated/c/``: ``{relative path: text}``, nothing written.

    With a ``controller`` context (:mod:`flexrail.emit.c_controller` renders its own
    files) the build files and the example include the LQG controller.  ``prefix``
    starts every exported C name and file name (:func:`c_prefix`).
    """
    names = prefixes(prefix)
    model = c_model(ctx, prefix)
    lqg = None if controller is None else {
        "design_hash": controller["design_hash"], "dt": f"{float(controller['dt']):g}",
        "feedthrough": any(v != 0.0 for row in controller["matrices"]["Dd"] for v in row)}
    act = model.get("actuator")
    if lqg is not None and lqg["feedthrough"] and not (act and act["bandwidth"]):
        raise FlexrailError("a controller with feed-through (Dd != 0) needs actuators with a "
                            "finite bandwidth in the model: with the ideal actuator its "
                            "loop through D1 would be algebraic")
    return {out.format(prefix=prefix): render_template(
                template, header=header(ctx, comment=comment), lqg=lqg, **names, **model)
            for template, out, comment in FILES}


# ---------------------------------------------------------------- the model as C sees it
def c_model(ctx: Mapping, prefix: str = DEFAULT_PREFIX) -> dict[str, Any]:
    """Everything the C templates print, derived from the context alone (JSON-safe).

    ``prefix`` is only checked against: no parameter or temporary may start with it.
    """
    veh, comb = ctx["vehicle"], ctx["combined"]
    params = [_parameter(p) for p in ctx["parameters"]]
    macros = [p["macro"] for p in params] + [g["macro"] for g in GEOMETRY]
    if len(set(macros)) != len(macros):
        raise FlexrailError(f"two parameters give the same C error code name: {macros}")
    declared = {p["name"] for p in params}
    for g in GEOMETRY:
        for needed in ("L", "Lb", "Lw"):
            if needed not in declared:
                raise FlexrailError(f"the C check of {g['name']} needs parameter '{needed}'")

    dims = {
        "NX": len(veh["states"]), "NU": len(veh["inputs"]["B3"]),
        "NW": len(veh["inputs"]["B1"]), "NZ": len(veh["outputs"]["C2"]),
        "NY": len(veh["outputs"]["C1"]), "NXC": len(comb["states"]),
        "NGAMMA": len(comb["inputs"]["B1"]), "N_PARAMS": len(params),
    }
    dim_lines = [{"macro": k, "value": dims[k], "comment": c} for k, c in (
        ("NX", "vehicle states x (eq. 16)"), ("NU", "actuator forces u"),
        ("NW", "wheels: track inputs zw and zw_dot"),
        ("NZ", "performance outputs z = C2 x + D u"), ("NY", "sensors y = C1 x + D1 u"),
        ("NXC", "states of the complete system (eq. 19)"),
        ("NGAMMA", "white-noise inputs gamma of the track"),
        ("N_PARAMS", f"fields of {prefix}_params"))]
    shapes = {
        "vehicle": {"A": ("NX", "NX"), "B1": ("NX", "NW"), "B2": ("NX", "NW"),
                    "B3": ("NX", "NU"), "C1": ("NY", "NX"), "D1": ("NY", "NU"),
                    "C2": ("NZ", "NX"), "D": ("NZ", "NU")},
        "combined": {"A": ("NXC", "NXC"), "B1": ("NXC", "NGAMMA"), "B2": ("NXC", "NU"),
                     "C1": ("NY", "NXC"), "D1": ("NY", "NU"), "C2": ("NZ", "NXC"),
                     "D": ("NZ", "NU")},
    }
    groups = {p["name"]: p["group"] for p in params}
    programs = {}
    for key, system in (("vehicle", veh), ("combined", comb)):
        code = system["code"]["c"]
        _check_program(code, key, prefix, extra=(ctx["noise_intensity_code"]["c"],)
                       if key == "combined" else ())
        mats = {m["name"]: m for m in code["matrices"]}
        for name, (r, c) in shapes[key].items():
            if name not in mats:
                raise FlexrailError(f"{key} program has no matrix {name}")
            if (mats[name]["rows"], mats[name]["cols"]) != (dims[r], dims[c]):
                raise FlexrailError(
                    f"{key} matrix {name} is {mats[name]['rows']}x{mats[name]['cols']}, "
                    f"expected {r} x {c} = {dims[r]}x{dims[c]}")
        programs[key] = (code, mats)

    vcode, vmats = programs["vehicle"]
    ccode, cmats = programs["combined"]
    noise = {"code": ctx["noise_intensity_code"]["c"]}
    functions = {
        "state_space": _matrix_function(vcode, vmats, ("A", "B1", "B2", "B3"),
                                        shapes["vehicle"], groups, False),
        "outputs": _matrix_function(vcode, vmats, ("C1", "D1", "C2", "D"),
                                    shapes["vehicle"], groups, False),
        "complete_state_space": _matrix_function(ccode, cmats, ("A", "B1", "B2"),
                                                 shapes["combined"], groups, True, noise),
        "complete_outputs": _matrix_function(ccode, cmats, ("C1", "D1", "C2", "D"),
                                             shapes["combined"], groups, True),
        "derivatives": _derivative_function(vcode, vmats, _VEHICLE_VECTORS, dims["NX"],
                                            groups, False),
        "complete_derivatives": _derivative_function(ccode, cmats, _COMPLETE_VECTORS,
                                                     dims["NXC"], groups, True),
    }
    actuator = _actuator(ctx, dims, prefix)
    if actuator is not None:
        functions.update(actuator["functions"])
        dims["NA"] = actuator["dims"]
        dim_lines.append({"macro": "NA", "value": dims["NA"],
                          "comment": "actuator states (the forces f; u = Ca f)"})
    errors = ([{"macro": "OK", "message": "flexrail: no error"}]
              + [{"macro": p["macro"], "message": p["message"]} for p in params]
              + [{"macro": g["macro"], "message": g["message"]} for g in GEOMETRY]
              + [{"macro": "E_NULL",
                  "message": "a required pointer argument is NULL"}]
              + ([] if actuator is None else [actuator["error"]]))
    for code, e in enumerate(errors):
        e["code"] = code
        e["message"] = c_string(e["message"])
    tables = {
        "param_names": ("N_PARAMS", [p["name"] for p in params]),
        "param_units": ("N_PARAMS", [p["unit"] for p in params]),
        "state_names": ("NX", veh["states"]),
        "zw_dot_names": ("NW", veh["inputs"]["B1"]),
        "zw_names": ("NW", veh["inputs"]["B2"]),
        "u_names": ("NU", veh["inputs"]["B3"]),
        "y_names": ("NY", veh["outputs"]["C1"]),
        "z_names": ("NZ", veh["outputs"]["C2"]),
        "complete_state_names": ("NXC", comb["states"]),
    }
    name_tables = [{"name": k, "dim": d, "strings": [c_string(v) for v in vals]}
                   for k, (d, vals) in tables.items()]
    return {
        "version": ctx["version"], "content_hash": ctx["content_hash"],
        "n_modes": ctx["n_modes"], "pade_order": ctx["pade_order"],
        "preset": ctx["preset"], "spectrum": ctx["spectrum"],
        "dims": dims, "dim_lines": dim_lines, "params": params,
        "vehicle_params": [p for p in params if p["group"] == "vehicle"],
        "track_params": [p for p in params if p["group"] == "track"],
        "geometry": list(GEOMETRY), "errors": errors, "name_tables": name_tables,
        "functions": functions, "actuator": actuator,
    }


def _actuator(ctx: Mapping, dims: Mapping[str, int], prefix: str) -> dict[str, Any] | None:
    """The C of the actuator block (flexrail.derive.actuator): its two functions, its
    dimension, its status code and the preset's bandwidth (None: the ideal actuator)."""
    act = ctx.get("actuator")
    if not act:
        return None
    code = act["code"]["c"]
    if code["parameters"] != ["actuator_bandwidth_hz"]:
        raise FlexrailError(f"the actuator program reads {code['parameters']}, expected "
                            "actuator_bandwidth_hz alone")
    mats = {m["name"]: m for m in code["matrices"]}
    na = len(act["states"])
    shapes = {"Aa": ("NA", "NA"), "Ba": ("NA", "NU"), "Ca": ("NU", "NA")}
    sizes = {"NA": na, "NU": dims["NU"]}
    for name, (r, c) in shapes.items():
        if (mats[name]["rows"], mats[name]["cols"]) != (sizes[r], sizes[c]):
            raise FlexrailError(f"actuator matrix {name} is {mats[name]['rows']}x"
                                f"{mats[name]['cols']}, expected {r} x {c}")
    _check_program(code, "actuator", prefix)
    # the schema's range (flexrail.params), the same rule flexrail applies to the parameter
    spec_low, spec_high = float(ACTUATOR_BANDWIDTH.low), float(ACTUATOR_BANDWIDTH.high)
    bw = ctx.get("actuator_bandwidth_hz", "inf")
    return {
        "dims": na,
        "bandwidth": None if bw == "inf" else _literal(float(bw)),
        "test": (f"isfinite(actuator_bandwidth_hz) && actuator_bandwidth_hz >= "
                 f"{_literal(spec_low)} && actuator_bandwidth_hz <= {_literal(spec_high)}"),
        "low": f"{spec_low:g}", "high": f"{spec_high:g}",
        "error": {"macro": "E_ACTUATOR_BANDWIDTH_HZ",
                  "message": f"parameter 'actuator_bandwidth_hz' (bandwidth of each "
                             f"actuator's first-order lag) must be a finite number in "
                             f"[{spec_low:g}, {spec_high:g}] (Hz); the ideal actuator "
                             f"(inf) has no actuator block"},
        "functions": {
            "actuator_state_space": _matrix_function(code, mats, ("Aa", "Ba", "Ca"), shapes,
                                                     {}, False),
            "actuator_derivatives": _derivative_function(code, mats, {"Aa": "fv", "Ba": "ucv"},
                                                         na, {}, False),
        },
    }


def _parameter(p: Mapping) -> dict[str, Any]:
    name = p["name"]
    if not re.fullmatch(r"[A-Za-z_]\w*", name):
        raise FlexrailError(f"parameter '{name}' is not a C identifier")
    low, high = float(p["low"]), float(p["high"])
    # the same rule and wording as flexrail.params.ParamSpec (admits, allowed)
    allowed = f"must be a finite number in [{low:g}, {high:g}] ({p['unit']})"
    test = (f"isfinite(p->{name}) && p->{name} >= {_literal(low)} "
            f"&& p->{name} <= {_literal(high)}")
    return {
        "name": name, "unit": p["unit"], "description": p["description"],
        "comment": c_comment(f"{p['unit']}: {p['description']}, in [{low:g}, {high:g}]"),
        "value": _literal(float(p["value"])), "test": test, "group": p["group"],
        "macro": f"E_{name.upper()}",
        "message": f"parameter '{name}' ({p['description']}) {allowed}",
    }


def _literal(v: float) -> str:
    text = repr(float(v))
    if text in ("inf", "-inf", "nan"):
        raise FlexrailError(f"cannot print {text} as a C constant")
    return text


def c_string(text: str) -> str:
    """A C string literal (with its quotes) for ``text``."""
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{out}"'


def c_comment(text: str) -> str:
    """``text`` made safe inside a ``/* */`` comment."""
    return text.replace("*/", "* /").replace("/*", "/ *")


# ---------------------------------------------------------------- checks and pruning
def identifiers(code: str) -> list[str]:
    """Identifiers an expression reads (numbers such as ``1e-05`` are not mistaken)."""
    return _IDENT.findall(code)


def _check_program(code: Mapping, what: str, prefix: str,
                   extra: tuple[str, ...] = ()) -> None:
    declared = set(code["parameters"])
    for name in code["parameters"]:
        _check_name(name, what, "parameter", prefix)
    for t in code["temporaries"]:
        for ident in identifiers(t["code"]):
            if ident not in declared and ident not in MATH_NAMES:
                raise FlexrailError(f"{what} C code: temporary {t['name']} reads undeclared "
                                    f"'{ident}'")
        _check_name(t["name"], what, "temporary", prefix)
        declared.add(t["name"])
    codes = [e["code"] for m in code["matrices"] for e in m["entries"]] + list(extra)
    for text in codes:
        for ident in identifiers(text):
            if ident not in declared and ident not in MATH_NAMES:
                raise FlexrailError(f"{what} C code: a matrix entry reads undeclared '{ident}'")


def _check_name(name: str, what: str, kind: str, prefix: str) -> None:
    if name in _C_KEYWORDS or name in _MATH_RESERVED or name in _LOCALS \
            or name.startswith((prefix, prefix.upper())):
        raise FlexrailError(f"{what} C code: {kind} name '{name}' collides with a C keyword, "
                            "a <math.h> name or a name of the generated function")


def _needed(code: Mapping, texts: list[str]) -> tuple[list[str], list[dict]]:
    """Parameters and temporaries (in program order) that ``texts`` need, transitively."""
    temps = {t["name"]: t for t in code["temporaries"]}
    want = {i for text in texts for i in identifiers(text)}
    for t in reversed(code["temporaries"]):
        if t["name"] in want:
            want.update(identifiers(t["code"]))
    params = [p for p in code["parameters"] if p in want]
    return params, [temps[t["name"]] for t in code["temporaries"] if t["name"] in want]


def _checks_for(params: list[str], groups: Mapping[str, str], complete: bool) -> str:
    """``all`` for the complete system (or any function reading a track parameter)."""
    return "all" if complete or any(groups.get(p) == "track" for p in params) else "vehicle"


def _matrix_function(code, mats, names, shapes, groups, complete, noise=None) -> dict[str, Any]:
    out = []
    for name in names:
        m = mats[name]
        out.append({"name": name, "rows": m["rows"], "cols": m["cols"],
                    "rows_macro": shapes[name][0], "cols_macro": shapes[name][1],
                    "entries": [{"index": f"{e['i']}*{m['cols']} + {e['j']}",
                                 "code": e["code"]} for e in m["entries"]]})
    texts = [e["code"] for m in out for e in m["entries"]]
    if noise is not None:
        texts.append(noise["code"])
    params, temps = _needed(code, texts)
    cost = operation_count([t["code"] for t in temps] + texts)
    return {"matrices": out, "parameters": params, "temporaries": temps, "noise": noise,
            "checks": _checks_for(params, groups, complete), "cost": cost}


def _derivative_function(code, mats, vectors, n, groups, complete) -> dict[str, Any]:
    """Rows of xdot = sum over input matrices M of M v, from the non-zero entries only."""
    terms: list[list[str]] = [[] for _ in range(n)]
    coefficients = []
    for name, vector in vectors.items():
        m = mats[name]
        for e in m["entries"]:
            operand = vector if vector == "gamma_noise" else f"{vector}[{e['j']}]"
            terms[e["i"]].append(_term(e["code"], operand))
            coefficients.append(e["code"])
    params, temps = _needed(code, coefficients)
    rows = [{"i": i, "expr": _sum(t)} for i, t in enumerate(terms)]
    cost = operation_count([t["code"] for t in temps] + [r["expr"] for r in rows])
    return {"rows": rows, "parameters": params, "temporaries": temps,
            "checks": _checks_for(params, groups, complete), "cost": cost}


def _term(coefficient: str, operand: str) -> str:
    c = coefficient.strip()
    if c == "1.0":
        return operand
    if c == "-1.0":
        return f"-{operand}"
    if _PRODUCT.match(c):
        return f"{c}*{operand}"
    return f"({c})*{operand}"


def wrap_pieces(pieces: list[str], width: int) -> list[str]:
    """Pieces joined by spaces onto lines of at most ``width`` characters, never inside one."""
    lines, line = [], ""
    for piece in pieces:
        if line and len(line) + 1 + len(piece) > width:
            lines.append(line)
            line = piece
        else:
            line = f"{line} {piece}" if line else piece
    lines.append(line)
    return lines


def _sum(terms: list[str], width: int = 92) -> str:
    """``a + b - c ...`` wrapped onto continuation lines; ``0.0`` for an empty row."""
    if not terms:
        return "0.0"
    pieces = [terms[0]] + [f"- {t[1:]}" if t.startswith("-") else f"+ {t}" for t in terms[1:]]
    return "\n            ".join(wrap_pieces(pieces, width))


def operation_count(codes: list[str]) -> dict[str, int]:
    """Floating-point operations of expressions: ``+ - * /`` (constants folded), and calls.

    A rough count, as printed: a unary minus counts as one operation, a division by a
    literal too; ``(1.0/2.0)`` is folded by any compiler and does not count.
    """
    flops = calls = 0
    for code in codes:
        calls += len(_CALL.findall(code))
        text = _FOLDED.sub("N", _NUMBER.sub("N", code))
        flops += sum(text.count(op) for op in "+-*/")
    return {"flops": flops, "calls": calls}
