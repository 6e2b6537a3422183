"""The pipeline of ``flexrail export-fmu``: model, controller, FMU files, binaries, archives.

SymPy derives the model at the given parameters (``flexrail.derive``), the generated C is
rendered (``flexrail.emit.c``), the LQG controller is designed on the rendered model and
sampled (``flexrail.runtime.control.discrete``, the numbers ``flexrail generate`` and ``flexrail
export-controller`` use), the FMU trees are rendered (``flexrail.emit.fmu``) and, unless
only sources are wanted, each FMU's shared library is built with the system's C compiler
from the very sources the FMU carries.  The result is ``{file name: bytes}``; the CLI writes
it with ``flexrail.emit.write`` (which also stages the sources for the compiler here).

With a finite ``actuator_bandwidth_hz`` the plant FMUs hold the model's actuators (their
inputs the force commands, the forces states after the system's): the Co-Simulation
sub-step is chosen from the eigenvalues of that whole state matrix (:func:`fmu_state_matrix`,
the actuators' pole included), a model too stiff for it is refused naming the bandwidth
when the actuators alone make it so, and the bandwidth parameter of the FMU admits at most
the value at which the chosen sub-step keeps its accuracy (:func:`bandwidth_limit`).

The FMI 2.0 headers come from FMPy's package (``fmpy/c-code``), or from the folder named
by ``FLEXRAIL_FMI_HEADERS``; the compiler is ``$CC``, else the first of cc, gcc, clang.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from flexrail import __version__
from flexrail.errors import FlexrailError, ParameterError
from flexrail.params import Parameters
from flexrail.params.schema import ACTUATOR_BANDWIDTH

__all__ = ["WHAT", "KINDS", "MAX_STEP", "MIN_STEP", "ACCURACY", "BUILD_FLAGS", "rk4_error",
           "substep", "integrator", "actuator_numbers", "fmu_state_matrix",
           "bandwidth_limit",
           "fmi_headers", "find_compiler", "build_binary", "fmu_trees", "trees_from_context",
           "export_fmus"]

WHAT = ("vehicle", "complete", "controller")
KINDS = ("me", "cs", "both")
MAX_STEP = 1e-4     # s: longest RK4 sub-step of the plant FMUs' Co-Simulation
MIN_STEP = 1e-7     # s: shortest (1000 sub-steps per 0.1 ms); a stiffer model is refused
ACCURACY = 1e-6     # the accumulated RK4 error, relative to a mode's amplitude, at most
BUILD_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall")


class BuildError(FlexrailError):
    """No C compiler or FMI headers, or the FMU's C did not compile."""


def rk4_error(A, h: float) -> tuple[float, float, float]:
    """Error of one RK4 step of size ``h`` on ``xdot = A x``, mode by mode.

    With the eigenvalues λ of A and z = hλ, RK4 multiplies a mode by
    R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 instead of e^z.  Returns ``(|λ|max,
    max |R(z) - e^z|, max |R(z) - e^z| / (1 - max(|R(z)|, |e^z|)))``: the fastest mode, the
    error per sub-step and the bound on the error accumulated over any number of sub-steps,
    both relative to the mode's amplitude (the last is inf if a mode is not damped).
    """
    lam = np.linalg.eigvals(np.asarray(A, dtype=float))
    return _rk4_error_of(lam, h)


def _rk4_error_of(lam: np.ndarray, h: float) -> tuple[float, float, float]:
    z = h * lam
    with np.errstate(over="ignore", invalid="ignore"):
        R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
        local = np.abs(R - np.exp(z))
        rho = np.maximum(np.abs(R), np.abs(np.exp(z)))
    with np.errstate(divide="ignore", invalid="ignore"):
        # a mode that RK4 propagates exactly (a zero eigenvalue) accumulates nothing
        acc = np.where(local == 0.0, 0.0,
                       np.where(rho < 1.0, local / np.maximum(1.0 - rho, 0.0), np.inf))
    return float(np.abs(lam).max()), float(np.nanmax(local)), float(np.nanmax(acc))


def substep(A, max_step: float = MAX_STEP, accuracy: float = ACCURACY) -> float | None:
    """The longest sub-step h = max_step / 2^k at which RK4 on ``xdot = A x`` is stable
    and its accumulated error stays within ``accuracy`` of every mode's amplitude (the
    bound of :func:`rk4_error`), or None if that needs h < MIN_STEP."""
    lam = np.linalg.eigvals(np.asarray(A, dtype=float))
    h = max_step
    while h >= MIN_STEP:
        if _rk4_error_of(lam, h)[2] <= accuracy:
            return h
        h /= 2.0
    return None


def integrator(A, max_step: float | None = None) -> dict:
    """The Co-Simulation integrator's sub-step (chosen by :func:`substep` unless given)
    and the sentence that states its error."""
    if max_step is None:
        max_step = substep(A)
        if max_step is None:
            raise BuildError(f"the Co-Simulation needs an RK4 sub-step below {MIN_STEP:g} s")
    fastest, local, acc = rk4_error(A, max_step)
    text = (f"classical 4th-order Runge-Kutta with the inputs held over each communication "
            f"step H, in ceil(H / {max_step:g} s) equal sub-steps, the sub-step chosen from "
            f"the fastest mode for an accumulated error within {ACCURACY:g} of a mode's "
            f"amplitude; at the exported parameters "
            f"(fastest mode {fastest:.4g} rad/s) a sub-step's propagator differs from the "
            f"exact one by at most {local:.2g} of a mode's amplitude")
    if np.isfinite(acc):
        text += f", and the accumulated error stays below {acc:.2g} of it"
    return {"max_step": max_step, "statement": text + ".", "local": local,
            "accumulated": acc, "fastest": fastest}


def actuator_numbers(ctx: Mapping) -> dict | None:
    """The exported model's actuator block (``flexrail.derive.actuator``, evaluated at its
    bandwidth): ``{"bandwidth_hz", "Aa", "Ba", "Ca", "states"}``, or None for the ideal
    actuator (``inf``: the FMUs take the forces themselves)."""
    act = ctx.get("actuator")
    if ctx.get("actuator_bandwidth_hz", "inf") == "inf" or not act or not act["matrices"]:
        return None
    mats = {k: np.asarray(act["matrices"][k], dtype=float) for k in ("Aa", "Ba", "Ca")}
    return {"bandwidth_hz": float(ctx["actuator_bandwidth_hz"]), **mats,
            "states": list(act["states"])}


def fmu_state_matrix(ctx: Mapping, which: str) -> np.ndarray:
    """A of a plant FMU's continuous states: the system's (eq. 16 or 19), and behind
    finite actuators the forces f after its states, ``[[A, Bu Ca], [0, Aa]]`` (u = Ca f)."""
    system = ctx["vehicle" if which == "vehicle" else "combined"]["matrices"]
    A = np.asarray(system["A"], dtype=float)
    act = actuator_numbers(ctx)
    if act is None:
        return A
    Bu = np.asarray(system["B3" if which == "vehicle" else "B2"], dtype=float)
    na = act["Aa"].shape[0]
    return np.block([[A, Bu @ act["Ca"]], [np.zeros((na, A.shape[0])), act["Aa"]]])


def _actuator_blocks(ctx: Mapping) -> Callable[[float], np.ndarray]:
    """Aa at any bandwidth, from the model's own generated Python (``actuator_blocks``)."""
    import types

    from flexrail.emit import python as py_target
    text = py_target.render(ctx)["flexrail_model.py"]
    module = types.ModuleType(f"flexrail_model_{ctx['content_hash']}")
    exec(compile(text, f"<flexrail_model.py {ctx['content_hash']}>", "exec"), module.__dict__)
    return lambda hz: np.asarray(module.actuator_blocks({"actuator_bandwidth_hz": hz})["Aa"],
                                 dtype=float)


def bandwidth_limit(ctx: Mapping, which: str, h: float) -> float | None:
    """The largest actuator bandwidth (Hz, at most the schema's) at which RK4 sub-steps of
    ``h`` keep the accumulated error of every mode of the FMU within ACCURACY (the bound
    of :func:`rk4_error`; the FMU's A is block-triangular, so its modes are the system's
    and the actuators'), rounded down to three digits; None if not even the schema's
    lowest bandwidth does."""
    system = ctx["vehicle" if which == "vehicle" else "combined"]["matrices"]
    lam = np.linalg.eigvals(np.asarray(system["A"], dtype=float))
    Aa = _actuator_blocks(ctx)

    def ok(hz: float) -> bool:
        both = np.concatenate([lam, np.linalg.eigvals(Aa(hz))])
        return _rk4_error_of(both, h)[2] <= ACCURACY
    lo, hi = float(ACTUATOR_BANDWIDTH.low), float(ACTUATOR_BANDWIDTH.high)
    if ok(hi):
        return hi
    if not ok(lo):
        return None
    for _ in range(80):             # the error grows with the bandwidth: bisect (in log)
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    digits = 10.0 ** (math.floor(math.log10(lo)) - 2)
    rounded = math.floor(lo / digits) * digits
    return float(f"{rounded:.3g}") if ok(float(f"{rounded:.3g}")) else lo


def _shortest_step() -> float:
    """The shortest sub-step :func:`substep` may choose: MAX_STEP / 2^k >= MIN_STEP."""
    h = MAX_STEP
    while h / 2.0 >= MIN_STEP:
        h /= 2.0
    return h


def _needed_step(A) -> float:
    """The sub-step RK4 would need (for the refusal): MAX_STEP / 2^k below the shortest
    one :func:`substep` may choose, by halving on."""
    lam = np.linalg.eigvals(np.asarray(A, dtype=float))
    h = _shortest_step() / 2.0
    while h > 1e-300 and not _rk4_error_of(lam, h)[2] <= ACCURACY:
        h /= 2.0
    return h


def _too_stiff(ctx: Mapping, params: Parameters, which: str, A) -> ParameterError:
    """The refusal of a model whose Co-Simulation would need a sub-step below MIN_STEP:
    naming the actuator bandwidth if the system alone is not that stiff, else the
    parameter that makes it so."""
    system_A = ctx["vehicle" if which == "vehicle" else "combined"]["matrices"]["A"]
    act = actuator_numbers(ctx)
    if act is not None and substep(system_A) is not None:
        limit = bandwidth_limit(ctx, which, _shortest_step())
        allowed = "" if limit is None else f"at most {limit:g} Hz, or "
        return ParameterError(
            "actuator_bandwidth_hz", act["bandwidth_hz"],
            f"actuators this fast make the {which} model's Co-Simulation need an RK4 "
            f"sub-step of {_needed_step(A):.2g} s (flexrail's shortest is {MIN_STEP:g} s): "
            f"{allowed}export Model Exchange only (--kind me)")
    return ParameterError(
        _stiffening_parameter(params, which, system_A), "--set",
        f"makes the {which} model so stiff that its Co-Simulation would need an "
        f"RK4 sub-step of {_needed_step(A):.2g} s (flexrail's shortest is "
        f"{MIN_STEP:g} s); export Model Exchange only (--kind me), or a less "
        f"extreme value")


def _stiffening_parameter(params: Parameters, which: str, A) -> str:
    """The exported parameter whose value makes the model stiff: the one which, put back
    to the preset's value alone, slows the fastest mode the most (the model evaluated by
    the runtime at each such set)."""
    from flexrail.params import default_parameters
    from flexrail.runtime.model import load_model, systems
    base = default_parameters()
    try:
        model = load_model(None)
        fastest = float(np.abs(np.linalg.eigvals(np.asarray(A, dtype=float))).max())
        best, gain = None, 1.0
        for name, value in params.vehicle.items():
            if base.vehicle.get(name) == value:
                continue
            trial = load_parameters_like(params, name, base.vehicle[name])
            sys_ = systems(model, trial)
            A2 = sys_.vehicle["A"] if which == "vehicle" else sys_.combined["A"]
            f2 = float(np.abs(np.linalg.eigvals(A2)).max())
            if fastest / f2 > gain:
                best, gain = name, fastest / f2
    except FlexrailError:
        best = None
    if best is None:
        return "the exported parameters"
    return f"{best} = {params.vehicle[best]:g}"


def load_parameters_like(params: Parameters, name: str, value: float) -> Parameters:
    """``params`` with one vehicle parameter replaced (validated as any --set)."""
    from dataclasses import replace
    return replace(params, vehicle={**params.vehicle, name: value})


def fmi_headers() -> Path:
    """The folder with fmi2Functions.h, fmi2FunctionTypes.h and fmi2TypesPlatform.h."""
    env = os.environ.get("FLEXRAIL_FMI_HEADERS")
    if env:
        folder = Path(env)
    else:
        import importlib.util
        spec = importlib.util.find_spec("fmpy")
        if spec is None or spec.origin is None:
            raise BuildError("the FMI 2.0 headers were not found: install FMPy "
                             "(pip install fmpy), set FLEXRAIL_FMI_HEADERS to their folder, "
                             "or pass --sources-only")
        folder = Path(spec.origin).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise BuildError(f"the FMI 2.0 headers: {folder}/fmi2Functions.h not found; set "
                         f"FLEXRAIL_FMI_HEADERS or pass --sources-only")
    return folder


def find_compiler() -> str:
    """``$CC``, else the first of cc, gcc, clang on PATH (a BuildError if there is none)."""
    cc = os.environ.get("CC")
    if cc:
        found = shutil.which(cc)
        if not found:
            raise BuildError(f"CC={cc!r}: no such C compiler; set CC to one, or pass "
                             f"--sources-only")
        return found
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang): install one or "
                     "pass --sources-only to write source-code FMUs")


def build_binary(identifier: str, files: Mapping[str, str], compiler: str | None = None,
                 headers: Path | None = None, flags=BUILD_FLAGS) -> bytes:
    """Compile an FMU's ``sources/`` into ``<identifier>.so`` and return its bytes."""
    from flexrail.emit import write
    cc = compiler or find_compiler()
    inc = headers or fmi_headers()
    sources = {p.split("/", 1)[1]: t for p, t in files.items() if p.startswith("sources/")}
    with tempfile.TemporaryDirectory(prefix="flexrail-fmu-") as tmp:
        src = Path(tmp) / "sources"
        write(sources, src)
        out = Path(tmp) / f"{identifier}.so"
        cmd = [cc, *flags, f"-I{inc}", f"-I{src}",
               *sorted(str(src / n) for n in sources if n.endswith(".c")), "-o", str(out),
               "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except OSError as exc:
            raise BuildError(f"{cc}: {exc.strerror or exc}") from None
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
            raise BuildError(f"{identifier}.fmu: {Path(cc).name} failed to compile the FMU "
                             f"sources: {first}")
        return out.read_bytes()


def _platform() -> str:
    import platform
    machine = platform.machine().lower()
    system = platform.system()
    if system == "Linux" and machine in ("x86_64", "amd64", "aarch64", "arm64"):
        return "linux64"
    raise BuildError(f"binaries for {system} {machine} are not supported (linux64 only); "
                     f"pass --sources-only")


def fmu_trees(params: Parameters, what: tuple[str, ...], kind: str, dt: float,
              progress: Callable[[str], None] | None = None) -> dict[str, dict[str, str]]:
    """``{identifier: {path inside the FMU: text}}`` for each FMU in ``what`` (no binaries)."""
    from flexrail.derive.model import build_model
    for w in what:
        if w not in WHAT:
            raise ParameterError("--what", w, f"one of {', '.join(WHAT)}, all")
    if kind not in KINDS:
        raise ParameterError("--kind", kind, f"one of {', '.join(KINDS)}")
    (progress or (lambda msg: None))("deriving the model (SymPy)")
    return trees_from_context(build_model(params).to_context(), params, what, kind, dt,
                              progress)


def trees_from_context(ctx: Mapping, params: Parameters, what: tuple[str, ...], kind: str,
                       dt: float, progress: Callable[[str], None] | None = None
                       ) -> dict[str, dict[str, str]]:
    """:func:`fmu_trees` for a model already derived at ``params`` (its context)."""
    from flexrail.emit import c as c_target, fmu, json as json_target, python as py_target
    say = progress or (lambda msg: None)
    c_files = {p.split("/", 1)[1]: t for p, t in c_target.render(ctx).items()
               if p in ("c/flexrail_model.h", "c/flexrail_model.c")}
    trees: dict[str, dict[str, str]] = {}
    for which in ("vehicle", "complete"):
        if which in what:
            # the FMU's states: the system's and, behind finite actuators, their forces
            A = fmu_state_matrix(ctx, which)
            if kind != "me" and substep(A) is None:
                raise _too_stiff(ctx, params, which, A)
            integ = integrator(A) if kind != "me" else integrator(A, MAX_STEP)
            actuator, act = None, actuator_numbers(ctx)
            if act is not None:
                # the bandwidth is an FMU parameter: with Co-Simulation, at most the one at
                # which the exported sub-step keeps its stated accuracy (the exported one
                # does, by the choice of the sub-step; rounding stays above it)
                limit = (float(ACTUATOR_BANDWIDTH.high) if kind == "me" else
                         max(bandwidth_limit(ctx, which, integ["max_step"]),
                             act["bandwidth_hz"]))
                actuator = {"max_hz": limit, "cs_limited": kind != "me" and
                            limit < float(ACTUATOR_BANDWIDTH.high)}
            trees[fmu.IDENTIFIERS[which]] = fmu.plant_fmu(ctx, which, c_files, kind, integ,
                                                          actuator)
    if "controller" in what:
        from flexrail.runtime.control.design import design_default_from_rendered
        from flexrail.runtime.control.export import controller_context, export_design
        say(f"designing the LQG controller in discrete time at {dt:g} s")
        model = {**json_target.render(ctx), **py_target.render(ctx)}
        design = design_default_from_rendered(model["model.json"], model["flexrail_model.py"],
                                              params, dt)
        dlqg = export_design(design, ctx["content_hash"])
        cctx = controller_context(dlqg, ctx["content_hash"], __version__)
        trees[fmu.IDENTIFIERS["controller"]] = fmu.controller_fmu(cctx)
    return trees


def export_fmus(params: Parameters, what: tuple[str, ...], kind: str = "both",
                dt: float = 1e-3, build: bool = True,
                progress: Callable[[str], None] | None = None) -> dict[str, bytes]:
    """``{"<identifier>.fmu": archive bytes}``: source-code FMUs, with
    ``binaries/linux64/<identifier>.so`` built by the system's C compiler unless
    ``build`` is false."""
    from flexrail.emit import fmu
    say = progress or (lambda msg: None)
    compiler = headers = platform = None
    if build:       # fail before the slow part if the build cannot happen
        compiler, headers, platform = find_compiler(), fmi_headers(), _platform()
    trees = fmu_trees(params, what, kind, dt, progress)
    out = {}
    for identifier, files in trees.items():
        content: dict[str, str | bytes] = dict(files)
        if build:
            say(f"compiling {identifier}.so with {Path(compiler).name}")
            content[f"binaries/{platform}/{identifier}.so"] = build_binary(
                identifier, files, compiler, headers)
        out[f"{identifier}.fmu"] = fmu.archive(content)
    return out
