"""The FMI 2.0 FMUs of ``flexrail export-fmu``, validated and run by FMPy.

References, each computed another way than the FMU does it:

* Model Exchange: python-control's ``forced_response`` (exact for inputs linear between
  samples, as FMPy interpolates them) on the generated ``state_space`` matrices that the
  runtime loads -- for the FMUs with the default 20 Hz actuators, those matrices behind
  the first-order lags written out by hand (``reference.actuated``, w = 2 pi f), and the
  forces against the closed form f(t) = U (1 - exp(-2 pi f t)) of a step in command;
* Co-Simulation: the exact zero-order-hold discretisation of the same matrices
  (``scipy.linalg.expm``), within the error the FMU states, and the RK4 propagator written
  out as a matrix polynomial, which the FMU's integrator must equal to rounding;
* the closed loop: the runtime's ``SampledDataLoop`` (its exact stationary RMS, and its
  matrices driven by the same noise samples) on the complete system, with the 20 Hz
  actuators composed by hand for the default LQG/LTR controller.

The FMUs are built once per session (one derivation, one controller design, three
compilations; the ideal-actuator vehicle and the paper's loop once more).
"""

from __future__ import annotations

import math
import re
import subprocess
import zipfile

import numpy as np
import pytest
import scipy.linalg

fmpy = pytest.importorskip("fmpy", reason="FMPy is in the test extra")

from cbuild import CLANG, COMPILERS, GCC, SANITIZE, STRICT, run  # noqa: E402
from conftest import ROOT  # noqa: E402

from reference import actuated  # noqa: E402

from flexrail.emit import fmu as fmu_emit  # noqa: E402
from flexrail.fmu_export import (MAX_STEP, build_binary, fmi_headers,  # noqa: E402
                                 integrator, trees_from_context)
from flexrail.params import default_parameters, load_parameters  # noqa: E402

DT = 1e-3
BW = 20.0           # Hz: the preset's actuators (DESIGN.md)
IDS = ("flexrail_vehicle", "flexrail_complete", "flexrail_lqg")
FLAVOURS = ("actuated", "ideal")     # the vehicle FMU behind 20 Hz actuators, and at inf


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """The three FMUs at the default parameters (20 Hz actuators): files, archives on
    disk, context."""
    assert default_parameters().actuator_bandwidth_hz == BW
    return _build(default_parameters(), ("vehicle", "complete", "controller"),
                  tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def built_ideal(tmp_path_factory):
    """The vehicle FMU of the paper's ideal actuator (``actuator_bandwidth_hz = inf``)."""
    return _build(load_parameters(overrides=["actuator_bandwidth_hz=inf"]), ("vehicle",),
                  tmp_path_factory.mktemp("fmus_ideal"))


@pytest.fixture(scope="session")
def vehicles(built, built_ideal):
    """{flavour: the vehicle FMU's path}."""
    return {"actuated": built["paths"]["flexrail_vehicle"],
            "ideal": built_ideal["paths"]["flexrail_vehicle"]}


def _build(params, what, folder):
    """The FMUs ``what`` of ``params``, built and archived into ``folder``."""
    from flexrail.derive.model import build_model
    ctx = build_model(params).to_context()
    trees = trees_from_context(ctx, params, what, "both", DT)
    paths = {}
    for ident, files in trees.items():
        so = build_binary(ident, files)
        path = folder / f"{ident}.fmu"
        path.write_bytes(fmu_emit.archive({**files, f"binaries/linux64/{ident}.so": so}))
        paths[ident] = path
    return {"ctx": ctx, "params": params, "trees": trees, "paths": paths}


@pytest.fixture(scope="session")
def runtime_systems():
    from flexrail.runtime.model import load_model, systems
    return systems(load_model(), default_parameters())


@pytest.fixture(scope="session")
def built_paper(tmp_path_factory):
    """The complete system and the controller FMUs of the paper's LQG (ideal actuators,
    presets/paper_lqg.toml): the closed loop of two FMUs whose forces are the commands."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.model import load_model, systems
    params = load_parameters(preset_path("paper_lqg"))
    out = _build(params, ("complete", "controller"), tmp_path_factory.mktemp("fmus_paper"))
    return {**out, "systems": systems(load_model(), params)}


def _md(path):
    return fmpy.read_model_description(str(path))


def _reference(runtime_systems, flavour, bw=BW):
    """(A, B, C, D) of the vehicle FMU from the runtime's generated matrices: inputs
    [zw_dot, zw, u] (the FMUs' order differs: it is by name below), outputs the six
    performance outputs; ``actuated``: behind w/(s + w) lags written out by hand (states
    [x; f], u the commands), the forces as the last two outputs."""
    v = runtime_systems.exact_vehicle()
    if flavour == "actuated":
        v = actuated(v, bw)
    B = np.hstack([v.B1, v.B2, v.B3])
    D = np.hstack([np.zeros((v.C2.shape[0], 8)), v.D])
    return v.A, B, v.C2, D


def _vr(md, names):
    by = {v.name: v.valueReference for v in md.modelVariables}
    return [by[n] for n in names]


# ------------------------------------------------------------------ the archives
def test_every_fmu_passes_fmpy_validation(built):
    from fmpy.validation import validate_fmu
    for ident in IDS:
        assert validate_fmu(str(built["paths"][ident])) == [], ident


def test_every_fmu_passes_fmpy_validation_at_inf_too(built_ideal):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(built_ideal["paths"]["flexrail_vehicle"])) == []


def test_model_description_lists_the_contract(vehicles, built):
    """The force commands in, the forces as states (N) after the vehicle's, the bandwidth
    a fixed parameter (Hz) whose range stops where the exported sub-step does."""
    md = _md(vehicles["actuated"])
    names = {v.name: v for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == [f"zw{k}" for k in range(1, 5)] + [f"zw{k}_dot" for k in range(1, 5)] \
        + ["u1", "u2"]
    assert "force command" in names["u1"].description and names["u1"].unit == "N"
    assert [v.name for v in md.modelVariables if v.causality == "output"] == OUTPUTS
    ks = names["Ks"]
    assert (ks.causality, ks.variability, ks.unit, float(ks.start)) == \
        ("parameter", "fixed", "N/m", 355900.0)
    bw = names["actuator_bandwidth_hz"]
    assert (bw.causality, bw.variability, bw.unit, float(bw.start)) == \
        ("parameter", "fixed", "Hz", BW)
    # RK4 at the exported 0.1 ms: (2 pi f h)^4 / 120 <= 1e-6 up to ~167 Hz
    assert float(bw.min) == 0.1 and 150.0 < float(bw.max) <= 167.0
    assert names["az_center"].unit == "m/s^2"
    states = [d.variable.derivative.name for d in md.derivatives]
    assert states[-2:] == ["force_u1", "force_u2"] and len(states) == 16
    assert md.numberOfContinuousStates == 16
    assert names["force_u1"].unit == "N" and names["der(force_u1)"].unit == "N/s"
    assert "20 Hz" in md.description and "force command" in md.description
    assert md.modelExchange is not None and md.coSimulation is not None
    # no output reads a command directly: the accelerometers read the force state
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert "force_u1" in deps["az_center"] and not {"u1", "u2"} & set().union(*deps.values())
    assert "force_u1" not in deps["travel_front"]
    der = {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives}
    assert der["der(force_u1)"] == {"force_u1", "u1"}
    complete = _md(built["paths"]["flexrail_complete"])
    assert [v.name for v in complete.modelVariables if v.causality == "input"] == \
        ["gamma", "u1", "u2"]
    assert {"V", "Av", "Omega_c", "Omega_s", "actuator_bandwidth_hz"} <= \
        {v.name for v in complete.modelVariables if v.causality == "parameter"}
    assert [d.variable.derivative.name for d in complete.derivatives][-2:] == \
        ["force_u1", "force_u2"]
    lqg = _md(built["paths"]["flexrail_lqg"])
    assert lqg.modelExchange is None and float(lqg.defaultExperiment.stepSize) == DT
    assert [v.name for v in lqg.modelVariables if v.causality == "input"] == \
        list(default_parameters().lqg.sensors)


def test_at_inf_the_vehicle_fmu_is_the_one_of_the_forces(vehicles):
    """The paper's ideal actuator: the forces in, the 14 states of Table III, no
    bandwidth parameter; the description says which actuator it is."""
    md = _md(vehicles["ideal"])
    names = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == \
        [f"zw{k}" for k in range(1, 5)] + [f"zw{k}_dot" for k in range(1, 5)] + ["u1", "u2"]
    assert names["u1"].unit == "N" and "actuator force" in names["u1"].description
    assert len(md.derivatives) == 14 and md.numberOfContinuousStates == 14
    assert "actuator_bandwidth_hz" not in names and "force_u1" not in names
    assert "ideal" in md.description
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert "u1" in deps["az_center"] and "u1" not in deps["travel_front"]


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_dependencies_match_the_numbers_of_the_matrices(vehicles, built, runtime_systems,
                                                        flavour):
    """ModelStructure lists exactly the non-zero entries of A, B and C2, D (behind the
    actuators, of the hand-composed system)."""
    md = _md(vehicles[flavour])
    A, B, C, D = _reference(runtime_systems, flavour)
    states = list(runtime_systems.states) + (["force_u1", "force_u2"]
                                             if flavour == "actuated" else [])
    inputs = [f"zw{k}_dot" for k in range(1, 5)] + [f"zw{k}" for k in range(1, 5)] + \
        ["u1", "u2"]
    assert len(md.derivatives) == len(states)
    for i, unknown in enumerate(md.derivatives):
        want = {states[j] for j in np.flatnonzero(A[i])} | \
            {inputs[j] for j in np.flatnonzero(B[i])}
        assert {d.name for d in unknown.dependencies} == want
    for i, unknown in enumerate(md.outputs):
        want = {states[j] for j in np.flatnonzero(C[i])} | \
            {inputs[j] for j in np.flatnonzero(D[i])}
        assert {d.name for d in unknown.dependencies} == want
    # initial unknowns: the same, and the parameters (all of the vehicle's; the
    # bandwidth wherever an actuator is read)
    params = {p["name"] for p in built["ctx"]["parameters"] if p["group"] == "vehicle"}
    runtime = {u.variable.name: {d.name for d in u.dependencies}
               for u in md.outputs + md.derivatives}
    assert len(md.initialUnknowns) == 6 + len(states)
    for unknown in md.initialUnknowns:
        deps = runtime[unknown.variable.name]
        extra = {"actuator_bandwidth_hz"} if flavour == "actuated" and \
            deps & {"force_u1", "force_u2", "u1", "u2"} else set()
        assert {d.name for d in unknown.dependencies} == deps | params | extra


def test_archives_are_deterministic_and_the_guid_follows_the_content(built):
    ctx, params = built["ctx"], built["params"]
    again = trees_from_context(ctx, params, ("vehicle",), "both", DT)["flexrail_vehicle"]
    assert fmu_emit.archive(again) == fmu_emit.archive(built["trees"]["flexrail_vehicle"])
    guid = re.search(r'guid="(\{[0-9a-f-]{36}\})"', again["modelDescription.xml"]).group(1)
    assert f'#define FMU_GUID "{guid}"' in again["sources/fmu_config.h"]
    changed = {**ctx, "parameters": [dict(p, value=p["value"] * 1.5) if p["name"] == "Ks"
                                     else p for p in ctx["parameters"]]}
    other = trees_from_context(changed, params, ("vehicle",), "both", DT)["flexrail_vehicle"]
    assert guid not in other["modelDescription.xml"]
    with zipfile.ZipFile(built["paths"]["flexrail_vehicle"]) as zf:
        names = zf.namelist()
        assert names == sorted(names)
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    assert "binaries/linux64/flexrail_vehicle.so" in names
    assert {"sources/fmi2_layer.c", "sources/flexrail_model.c", "sources/fmu_model.c"} \
        <= set(names)


def test_unit_definitions_are_the_si_exponents():
    assert fmu_emit.unit_definition("N s/m") == {"kg": 1, "s": -1}
    assert fmu_emit.unit_definition("N m^2 s") == {"kg": 1, "m": 3, "s": -1}
    assert fmu_emit.unit_definition("rad/s^2") == {"rad": 1, "s": -2}
    with pytest.raises(Exception, match="furlong"):
        fmu_emit.unit_definition("furlong/s")


# ------------------------------------------------------------------ the vehicle, ME and CS
T_END = 2.0


def _inputs():
    """(name of the case, FMPy input table, input matrix U (10, N) on the time grid)."""
    t = np.round(np.arange(0.0, T_END + 0.5 * DT, DT), 12)
    n = len(t)
    order = [f"zw{k}_dot" for k in range(1, 5)] + [f"zw{k}" for k in range(1, 5)] + \
        ["u1", "u2"]
    cases = []
    U = np.zeros((10, n))
    U[8] = 1.0e4                                   # a 10 kN step on u1 from t = 0
    cases.append(("step_u1", U))
    f0, f1 = 0.5, 15.0                             # Hz: a linear sweep over the bending mode
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / T_END * t**2)
    U = np.zeros((10, n))
    U[4] = 1e-3 * np.sin(phase)                                       # zw1, m
    U[0] = 1e-3 * np.cos(phase) * 2 * np.pi * (f0 + (f1 - f0) * t / T_END)  # its rate
    cases.append(("sweep_zw1", U))
    out = []
    for name, U in cases:
        table = np.zeros(n, dtype=[("time", float)] + [(s, float) for s in order])
        table["time"] = t
        for k, s in enumerate(order):
            table[s] = U[k]
        out.append((name, t, table, U))
    return out


CASES = _inputs()
OUTPUTS = ["az_center", "pitch_acc", "travel_front", "travel_rear", "az_front", "az_rear"]


def _held(table):
    """The table as a staircase: each value held until the next sample, where it jumps.

    FMPy's Model Exchange loop sets the inputs at its output points and at input events
    only (not inside CVode's steps), so a table is only followed exactly where it is
    piecewise constant with its jumps marked as events (a repeated time).
    """
    n = len(table)
    out = np.empty(2 * n - 1, dtype=table.dtype)
    out[0::2] = table
    out[1::2] = table[:-1]
    out["time"][1::2] = table["time"][1:]
    return out


def _names(flavour):
    """The FMU's variables a test reads: the outputs, and behind actuators the forces."""
    return OUTPUTS + (["force_u1", "force_u2"] if flavour == "actuated" else [])


def _step_force(t, bw=BW, U=1.0e4):
    """The closed form of a first-order lag's force after a step U in its command at 0."""
    return U * (1.0 - np.exp(-2.0 * math.pi * bw * t))


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_model_exchange_equals_the_runtime_simulation(vehicles, runtime_systems, case,
                                                      flavour):
    """CVode (rtol 1e-12) on the FMU against python-control on the generated matrices
    (behind the hand-written 20 Hz lags, or as they are at inf): the inputs held between
    the 1 ms samples, so the exact reference is the zero-order hold,
    ``control.sample_system(..., 'zoh')`` and ``forced_response``; a step in the command
    u1 gives the force of the closed form."""
    import control
    name, t, table, U = case
    names = _names(flavour)
    res = fmpy.simulate_fmu(str(vehicles[flavour]),
                            fmi_type="ModelExchange", stop_time=T_END, input=_held(table),
                            output_interval=DT, relative_tolerance=1e-12, output=names)
    after = np.r_[res["time"][1:] != res["time"][:-1], True]   # the value after an event
    res = res[after]
    assert np.allclose(res["time"], t, rtol=0, atol=1e-12)
    sysv = control.StateSpace(*_reference(runtime_systems, flavour))
    ref = control.forced_response(control.sample_system(sysv, DT, "zoh"), t, U).outputs
    if name == "step_u1":       # a constant input: the continuous response is the same
        cont = control.forced_response(sysv, t, U).outputs
        assert np.abs(cont - ref).max() < 1e-12 * np.abs(ref).max()
    for i, out in enumerate(names):
        scale = np.abs(ref[i]).max()
        err = np.abs(res[out] - ref[i]).max() / scale if scale else np.abs(res[out]).max()
        assert err < 1e-8, (name, out, err)
    if flavour == "actuated" and name == "step_u1":
        err = np.abs(res["force_u1"] - _step_force(t)).max() / 1.0e4
        assert err < 1e-9 and np.all(res["force_u2"] == 0.0), err


def _rk4_propagators(A, B, H, h_max):
    """One communication step of n RK4 sub-steps on xdot = A x + B u, u held."""
    n = math.ceil(H / h_max * (1 - 1e-12))
    h = H / n
    hA = h * A
    I = np.eye(A.shape[0])
    R = I + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    P = h * (I + hA / 2 + hA @ hA / 6 + hA @ hA @ hA / 24) @ B
    Phi, Gam = I, np.zeros_like(B)
    for _ in range(n):
        Phi, Gam = R @ Phi, R @ Gam + P
    return Phi, Gam


def _cs_reference(A, B, C, D, U, Phi, Gam):
    """FMPy's CS loop: inputs at t_k held over the step, outputs sampled after it."""
    x = np.zeros(A.shape[0])
    Y = np.empty((C.shape[0], U.shape[1]))
    Y[:, 0] = C @ x + D @ U[:, 0]
    for k in range(U.shape[1] - 1):
        x = Phi @ x + Gam @ U[:, k]
        Y[:, k + 1] = C @ x + D @ U[:, k]
    return Y


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_co_simulation_within_the_stated_integrator_error(vehicles, runtime_systems, case,
                                                          flavour):
    name, t, table, U = case
    names = _names(flavour)
    res = fmpy.simulate_fmu(str(vehicles[flavour]), fmi_type="CoSimulation",
                            stop_time=T_END, input=table, output_interval=DT, output=names)
    A, B, C, D = _reference(runtime_systems, flavour)
    got = np.vstack([res[o] for o in names])
    # exact: the zero-order hold of the same matrices
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((B.shape[1], A.shape[0] + B.shape[1]))]])
                          * DT)
    n = A.shape[0]
    exact = _cs_reference(A, B, C, D, U, M[:n, :n], M[:n, n:])
    stated = integrator(A)["accumulated"]
    assert stated < 1e-8
    # the stated bound is per mode; the outputs mix modes through the eigenvectors
    kappa = np.linalg.cond(np.linalg.eig(A)[1])
    for i, out in enumerate(names):
        scale = np.abs(exact[i]).max()
        if scale == 0.0:                    # the force of the idle actuator
            assert np.all(got[i] == 0.0), out
            continue
        err = np.abs(got[i] - exact[i]).max() / scale
        assert err < max(stated * kappa, 1e-12), (name, out, err, stated * kappa)
    if flavour == "actuated" and name == "step_u1":   # one real mode: the bound itself
        assert np.abs(res["force_u1"] - _step_force(t)).max() / 1.0e4 <= stated
    # and the integrator is the RK4 it says it is, sub-steps of at most MAX_STEP
    rk4 = _cs_reference(A, B, C, D, U, *_rk4_propagators(A, B, DT, MAX_STEP))
    wrong = _cs_reference(A, B, C, D, U, *_rk4_propagators(A, B, DT, 2 * MAX_STEP))
    for i in range(len(names)):
        scale = np.abs(rk4[i]).max()
        assert np.abs(got[i] - rk4[i]).max() <= 1e-11 * scale
        assert np.abs(got[i] - wrong[i]).max() > 10 * np.abs(got[i] - rk4[i]).max() or \
            np.abs(rk4[i] - wrong[i]).max() <= 1e-13 * scale


# ------------------------------------------------------------------ instances, errors
class _Log:
    """FMPy callbacks whose logger keeps the (formatted) messages."""

    def __init__(self):
        from fmpy.fmi2 import (fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                               defaultCallbacks)
        from fmpy.logging import addLoggerProxy
        self.messages: list[tuple[int, str]] = []

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode()))

        self._fn = fmi2CallbackLoggerTYPE(logger)
        cb = fmi2CallbackFunctions()
        cb.logger = self._fn
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        from ctypes import byref
        addLoggerProxy(byref(cb))
        self.callbacks = cb


def _slave(path, unzipped, name, log=None):
    from fmpy.fmi2 import FMU2Slave
    md = _md(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate(callbacks=log.callbacks if log else None)
    s.setupExperiment(startTime=0.0)
    return s, md


def test_a_bad_parameter_fails_initialisation_and_the_log_names_it(built, tmp_path):
    from fmpy.fmi1 import FMICallException
    path = built["paths"]["flexrail_vehicle"]
    unzipped = fmpy.extract(str(path), str(tmp_path / "x"))
    bad = (("Ks", -1.0, ["Ks", "-1"]), ("Lb", 13.0, ["Lb", "13", "L/2"]),
           ("Mb", float("nan"), ["Mb", "nan"]),
           # the schema's range, and the exported sub-step's: at most ~165 Hz here
           ("actuator_bandwidth_hz", 0.01, ["actuator_bandwidth_hz", "0.01", "[0.1, 100000]"]),
           ("actuator_bandwidth_hz", float("inf"), ["actuator_bandwidth_hz", "inf"]),
           ("actuator_bandwidth_hz", 500.0, ["actuator_bandwidth_hz = 500", "at most 1",
                                             "Co-Simulation sub-step of 0.0001 s",
                                             "--set actuator_bandwidth_hz=500"]))
    for name, value, words in bad:
        log = _Log()
        s, md = _slave(path, unzipped, f"bad_{name}", log)
        s.setReal(_vr(md, [name]), [value])
        s.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            s.exitInitializationMode()
        assert info.value.status == 3          # fmi2Error
        errors = [m for st, m in log.messages if st == 3]
        assert len(errors) == 1 and all(w in errors[0] for w in words), errors
        s.freeInstance()


def test_two_instances_with_different_parameters_give_their_own_results(built, tmp_path):
    """Two instances of one loaded library, stepped in turn, each as its own reference;
    the second with other suspension parameters and 10 Hz actuators (the bandwidth is a
    parameter of the FMU): a 10 kN step in the command u1, against the generated
    matrices at those parameters behind hand-written lags, and the force against the
    closed form at each one's bandwidth."""
    import control

    from flexrail.runtime.model import load_model, systems
    path = built["paths"]["flexrail_vehicle"]
    unzipped = fmpy.extract(str(path), str(tmp_path / "x"))
    a, md = _slave(path, unzipped, "a")
    b, _ = _slave(path, unzipped, "b")
    b.setReal(_vr(md, ["Ks", "Cs", "actuator_bandwidth_hz"]), [420000.0, 90000.0, 10.0])
    for s in (a, b):
        s.setReal(_vr(md, ["u1"]), [1e4])
        s.enterInitializationMode()
        s.exitInitializationMode()
    out_vr = _vr(md, _names("actuated"))
    n = 500
    ya, yb = np.empty((n, 8)), np.empty((n, 8))
    for k in range(n):
        a.doStep(k * DT, DT)
        b.doStep(k * DT, DT)
        ya[k], yb[k] = a.getReal(out_vr), b.getReal(out_vr)
    for s in (a, b):
        s.terminate()
        s.freeInstance()
    t = np.arange(n + 1) * DT
    U = np.zeros((10, n + 1))
    U[8] = 1e4
    for y, over, bw in ((ya, [], BW), (yb, ["Ks=420000", "Cs=90000"], 10.0)):
        sys_ = systems(load_model(), load_parameters(overrides=over))
        ref = control.forced_response(control.StateSpace(*_reference(sys_, "actuated", bw)),
                                      t, U).outputs[:, 1:].T
        assert np.abs(y - ref).max(axis=0).max() < 1e-7 * np.abs(ref).max()
        assert np.abs(y[:, 6] - _step_force(t[1:], bw)).max() < 1e-9 * 1e4
    assert np.abs(ya - yb).max() > 1e-2 * np.abs(ya).max()


# ------------------------------------------------------------------ the closed loop
def _lqg_python(runtime_systems, params=None, content_hash=None):
    """The controller of ``params`` (default: the shipped one, as `generate` makes it) and
    its sampled-data loop on the complete system the FMU holds (the generated Padé
    order)."""
    from flexrail.runtime.control.design import design_default
    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.control.export import export_design
    from flexrail.runtime.model import load_model
    model = load_model()
    dlqg = export_design(design_default(params or default_parameters(), runtime_systems, DT),
                         content_hash or model.content_hash)
    plant = runtime_systems.plant()
    return plant, dlqg, sampled_data_loop(plant, dlqg)


def _rms_standard_error(loop, n):
    """Standard error of each output's RMS from n samples of the stationary loop.

    Var(mean of z²) = (2 / n) Σ_|m|<n (1 - |m|/n) R(m)² for a Gaussian process with
    autocovariance R(m); the RMS's is that over (2 rms)².  With the outputs
    c x[k] + d n[k] (a controller with feed-through passes the sensor noise n[k] on),
    R(0) = c P cᵀ + d Σ dᵀ and R(m) = c A^m P cᵀ + c A^(m-1) B Σ dᵀ.
    """
    P = scipy.linalg.solve_discrete_lyapunov(loop.A, loop.B @ loop.noise_covariance
                                             @ loop.B.T)
    C, S = loop.C, loop.noise_covariance
    Dn = loop.D_noise if loop.D_noise is not None else np.zeros((C.shape[0], S.shape[0]))
    R0 = np.einsum("ij,jk,ik->i", C, P, C) + np.einsum("ij,jk,ik->i", Dn, S, Dn)
    acc = R0**2
    M = P @ C.T                       # A^m P C^T, column per output
    G = loop.B @ S @ Dn.T             # A^(m-1) B S D^T
    for m in range(1, 4000):
        M = loop.A @ M
        R = np.einsum("ij,ji->i", C, M + G)
        G = loop.A @ G
        acc = acc + 2 * (1 - m / n) * R**2
    var_ms = 2.0 / n * acc
    return np.sqrt(var_ms) / (2 * np.sqrt(R0))


def _lagged_plant(plant, bw):
    """The complete system (19) behind w/(s + w) lags, w = 2 pi bw, written out by hand:
    states [x; f], inputs the commands, the forces f acting through Bu, D1 and D."""
    from dataclasses import replace
    w, n, m = 2.0 * math.pi * bw, plant.A.shape[0], plant.Bu.shape[1]
    zeros = np.zeros((m, n))
    return replace(plant, A=np.block([[plant.A, plant.Bu], [zeros, -w * np.eye(m)]]),
                   Bw=np.vstack([plant.Bw, np.zeros((m, plant.Bw.shape[1]))]),
                   Bu=np.vstack([np.zeros((n, m)), w * np.eye(m)]),
                   C1=np.hstack([plant.C1, plant.D1]), D1=np.zeros_like(plant.D1),
                   C2=np.hstack([plant.C2, plant.D]), D=np.zeros_like(plant.D),
                   states=plant.states + tuple(f"f_{u}" for u in plant.control_inputs))


def _co_simulate(built, tmp_path, plant, dlqg, loop, forces):
    """Complete system + controller FMUs through FMPy's API at 1 ms, 2 s settling and
    100 s recorded, against ``loop`` driven by the same noise samples.  Behind the
    actuators (``forces``: the FMU's force states, checked against the loop's) the
    sensors see no command, so the master reads y[k], sets it on the controller, then
    takes u[k] (with its feed-through) to the plant; with ideal actuators u[k] goes
    first, the accelerometers reading the force."""
    pp, cp = built["paths"]["flexrail_complete"], built["paths"]["flexrail_lqg"]
    p, pmd = _slave(pp, fmpy.extract(str(pp), str(tmp_path / "p")), "plant")
    c, cmd = _slave(cp, fmpy.extract(str(cp), str(tmp_path / "c")), "controller")
    for s in (p, c):
        s.enterInitializationMode()
        s.exitInitializationMode()
    sensors, actuators = list(dlqg.sensors), list(dlqg.actuators)
    z_vr = _vr(pmd, list(plant.performance))
    u_plant, gamma_vr = _vr(pmd, actuators), _vr(pmd, ["gamma"])
    f_vr = _vr(pmd, [f"force_{u}" for u in actuators]) if forces else []
    y_ctrl, u_ctrl = _vr(cmd, sensors), _vr(cmd, actuators)
    rows = [list(plant.performance).index(s) for s in sensors]
    settle, record = 2000, 100000
    steps = settle + record
    rng = np.random.default_rng(12)
    W = float(plant.W[0, 0])
    V = np.array([dlqg.weights["V"][s] for s in sensors])
    gamma = rng.standard_normal(steps) * math.sqrt(W / DT)
    theta = rng.standard_normal((steps, len(sensors))) * np.sqrt(V / DT)
    nz, nu = len(z_vr), len(actuators)
    Z = np.empty((steps, nz + nu))
    F = np.empty((steps, len(f_vr)))
    getp, setp, getc, setc = p.getReal, p.setReal, c.getReal, c.setReal
    for k in range(steps):
        t = k * DT
        if forces:
            z = getp(z_vr)               # y[k] sees the forces (states), not u[k]
            setc(y_ctrl, [z[r] + theta[k, i] for i, r in enumerate(rows)])
            u = getc(u_ctrl)             # u[k] = Cd xc[k] + Dd y[k]
            setp(u_plant, u)
            F[k] = getp(f_vr)
        else:
            u = getc(u_ctrl)             # u[k] first (from xc[k])
            setp(u_plant, u)
            z = getp(z_vr)               # sensors see u[k] through D1
            setc(y_ctrl, [z[r] + theta[k, i] for i, r in enumerate(rows)])
        setp(gamma_vr, [gamma[k]])
        Z[k, :nz] = z
        Z[k, nz:] = u
        p.doStep(t, DT)
        c.doStep(t, DT)
    for s in (p, c):
        s.terminate()
        s.freeInstance()
    # the runtime's loop, state [x; xhat], with the same noise samples
    noise = np.hstack([gamma[:, None], theta])
    x = np.zeros(loop.A.shape[0])
    ref = np.empty_like(Z)
    ref_f = np.empty_like(F)
    n_plant = plant.A.shape[0]
    BN = noise @ loop.B.T
    for k in range(steps):
        ref[k] = loop.C @ x
        ref_f[k] = x[n_plant - len(f_vr):n_plant]
        x = loop.A @ x + BN[k]
    if loop.D_noise is not None:
        ref += noise @ loop.D_noise.T
    scale = np.abs(ref).max(axis=0)
    err = np.abs(Z - ref).max(axis=0) / scale
    assert np.all(err < 1e-8), err
    if forces:
        err_f = np.abs(F - ref_f).max(axis=0) / np.abs(ref_f).max(axis=0)
        assert np.all(err_f < 1e-8), err_f
    rms = np.sqrt(np.mean(Z[settle:] ** 2, axis=0))
    exact = loop.stationary_rms()
    se = _rms_standard_error(loop, record)
    for i, name in enumerate(loop.outputs):
        assert abs(rms[i] - exact[name]) < 4 * se[i], (name, rms[i], exact[name], se[i])
        assert se[i] < 0.05 * exact[name]
    return err, rms, exact


def test_closed_loop_of_two_fmus_reproduces_the_sampled_data_rms(built_paper, tmp_path):
    """The paper's LQG (ideal actuators): complete system + controller, co-simulated
    through FMPy's API at 1 ms.

    100 s recorded after 2 s settling: each RMS within 4 standard errors of the runtime's
    exact stationary RMS, and the record equal to the runtime's sampled-data loop driven by
    the same noise samples.
    """
    built = built_paper
    plant, dlqg, loop = _lqg_python(built["systems"], built["params"],
                                    built["ctx"]["content_hash"])
    lqg_md_text = built["trees"]["flexrail_lqg"]["modelDescription.xml"]
    assert dlqg.design_hash in lqg_md_text          # the same controller as the FMU's
    _co_simulate(built, tmp_path, plant, dlqg, loop, forces=False)


def test_closed_loop_of_two_fmus_behind_20_hz_actuators_is_the_python_loop(
        built, runtime_systems, tmp_path):
    """The default: the LQG/LTR sampled at 1 ms (current estimator, Dd != 0) on the
    complete FMU with its 20 Hz actuators inside.  The reference loop is the complete
    system behind hand-written lags (w = 2 pi 20), closed with the same controller; the
    runtime's own composition (``actuator_design_model``) gives the same stationary RMS,
    and the same record, force states included, comes out of the two FMUs."""
    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.control.robust import actuator_design_model
    plant0, dlqg, _ = _lqg_python(runtime_systems)
    assert dlqg.design_hash in built["trees"]["flexrail_lqg"]["modelDescription.xml"]
    assert np.any(dlqg.Dd)                      # u[k] reads y[k]: the order above matters
    plant = _lagged_plant(plant0, BW)
    loop = sampled_data_loop(plant, dlqg)
    runtime = sampled_data_loop(actuator_design_model(plant0, len(runtime_systems.states),
                                                      BW), dlqg).stationary_rms()
    exact = loop.stationary_rms()
    for name in loop.outputs:
        assert abs(runtime[name] - exact[name]) <= 1e-9 * exact[name], name
    _co_simulate(built, tmp_path, plant, dlqg, loop, forces=True)


def test_controller_fmu_takes_any_discrete_controller(tmp_path):
    """A random controller with feed-through (Dd != 0), 3 states, 2 sensors, 1 force,
    dt = 2 ms, against :meth:`DiscreteLQG.run`; communication steps of dt and of 3 dt
    (three samples with the sensors held)."""
    from fmpy.validation import validate_fmu

    from flexrail.runtime.control.discrete import DiscreteLQG
    from flexrail.runtime.control.export import controller_context
    rng = np.random.default_rng(3)
    Ad = 0.5 * rng.standard_normal((3, 3)) / 3
    ctrl = DiscreteLQG(Ad, rng.standard_normal((3, 2)), rng.standard_normal((1, 3)),
                       np.array([[0.7, 0.0]]), 0.002, ("az_front", "travel_rear"), ("u1",),
                       ("a", "b", "c"), "0123456789abcdef",
                       {"V": {"az_front": 1e-6, "travel_rear": 1e-8}}).rounded()
    files = fmu_emit.controller_fmu(controller_context(ctrl, "0123456789abcdef", "0.1.0"))
    path = tmp_path / "c.fmu"
    path.write_bytes(fmu_emit.archive(
        {**files, "binaries/linux64/flexrail_lqg.so": build_binary("flexrail_lqg", files)}))
    assert validate_fmu(str(path)) == []
    md = _md(path)
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps == {"u1": ["az_front"]} and md.modelVariables[2].variability == "continuous"
    unzipped = fmpy.extract(str(path), str(tmp_path / "x"))
    Y = rng.standard_normal((60, 2))
    for hold in (1, 3):
        c, _ = _slave(path, unzipped, f"c{hold}")
        c.enterInitializationMode()
        c.exitInitializationMode()
        U = []
        for k in range(0, len(Y), hold):
            c.setReal([0, 1], list(Y[k]))
            U.append(c.getReal([2])[0])
            c.doStep(k * ctrl.dt, hold * ctrl.dt)
        c.terminate()
        c.freeInstance()
        ref = ctrl.run(np.repeat(Y[::hold], hold, axis=0))[::hold, 0]
        assert np.abs(np.array(U) - ref).max() < 1e-12 * np.abs(ref).max()


# ------------------------------------------------------------------ strict C builds
@pytest.mark.parametrize("compiler", COMPILERS)
def test_fmu_sources_build_strictly_and_run_clean_under_sanitizers(built, built_ideal,
                                                                   compiler, tmp_path):
    """-Werror -pedantic builds of every FMU, the ideal-actuator vehicle's too (shared
    library and a driver making the FMI calls, with ASan and UBSan): the driver's checks
    pass and the sanitizers stay quiet."""
    cc = GCC if compiler == "gcc" else CLANG
    headers = fmi_headers()
    trees = {**built["trees"],
             "ideal": built_ideal["trees"]["flexrail_vehicle"]}
    for ident, files in trees.items():
        src = tmp_path / ident
        src.mkdir()
        for rel, text in files.items():
            if rel.startswith("sources/"):
                (src / rel.split("/", 1)[1]).write_text(text)
        sources = sorted(str(f) for f in src.glob("*.c"))
        run([cc, *STRICT, "-fPIC", "-shared", "-fvisibility=hidden", f"-I{headers}",
             f"-I{src}", *sources, "-o", src / f"{ident}.so", "-lm"], cwd=src)
        exported = subprocess.run(["nm", "-D", "--defined-only", str(src / f"{ident}.so")],
                                  capture_output=True, text=True).stdout.split()
        symbols = [w for w in exported if re.fullmatch(r"[A-Za-z_]\w+", w) and len(w) > 1]
        assert symbols and all(s.startswith("fmi2") for s in symbols), symbols
        drv = src / "driver"
        run([cc, *STRICT, *SANITIZE, f"-I{headers}", f"-I{src}", *sources,
             ROOT / "tests" / "fmu_driver.c", "-o", drv, "-lm"], cwd=src)
        proc = run([drv], cwd=src)
        assert proc.stdout.strip().endswith("ok"), proc.stdout
        if ident != "flexrail_lqg":
            assert "parameter Mb = -1" in proc.stdout


# ------------------------------------------------------------------ the command
def test_cli_without_a_compiler_says_so_in_one_line(monkeypatch, capsys, tmp_path):
    from flexrail.cli import main
    monkeypatch.setenv("CC", "no-such-cc-here")
    assert main(["export-fmu", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-cc-here" in err[0] and "--sources-only" in err[0]
    assert not (tmp_path / "f").exists()


def test_cli_bad_parameter_exits_2(capsys, tmp_path):
    from flexrail.cli import main
    assert main(["export-fmu", "--sources-only", "--set", "Ks=-5",
                 "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flexrail: error: parameter 'Ks' = -5.0: ")


def test_cli_sources_only_writes_source_code_fmus(capsys, tmp_path):
    from flexrail.cli import main
    out = tmp_path / "f"
    assert main(["export-fmu", "--what", "vehicle", "--kind", "cs", "--sources-only",
                 "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["flexrail_vehicle.fmu"]
    with zipfile.ZipFile(out / "flexrail_vehicle.fmu") as zf:
        names = zf.namelist()
        md = zf.read("modelDescription.xml").decode()
    assert not any(n.startswith("binaries/") for n in names)
    assert "<CoSimulation" in md and "<ModelExchange" not in md


# ------------------------------------------------------------------ fast actuators
def test_a_fast_actuator_gets_a_sub_step_as_accurate_as_stated(tmp_path):
    """20 kHz actuators (pole 1.3e5 rad/s, RK4 at the default 0.1 ms would diverge): the
    chosen sub-step is shorter, and the Co-Simulation of a step in the command u1 follows
    the closed form of the force within the stated accumulated error, and the exact
    zero-order hold of the hand-composed system within it times the eigenvector
    condition number."""
    from flexrail.runtime.model import load_model, systems
    bw = 2.0e4
    params = load_parameters(overrides=[f"actuator_bandwidth_hz={bw:g}"])
    out = _build(params, ("vehicle",), tmp_path)
    path = out["paths"]["flexrail_vehicle"]
    A, B, C, D = _reference(systems(load_model(), params), "actuated", bw)
    h = integrator(A)["max_step"]
    assert h < MAX_STEP / 16
    assert f"#define FMU_MAX_STEP {h!r}" in out["trees"]["flexrail_vehicle"][
        "sources/fmu_config.h"]
    stated = integrator(A)["accumulated"]
    assert stated <= 1e-6
    t_end = 0.05
    t = np.round(np.arange(0.0, t_end + 0.5 * DT, DT), 12)
    table = np.zeros(len(t), dtype=[("time", float), ("u1", float)])
    table["time"], table["u1"] = t, 1.0e4
    names = _names("actuated")
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=t_end,
                            input=table, output_interval=DT, output=names)
    assert np.abs(res["force_u1"] - _step_force(t, bw)).max() / 1.0e4 <= stated
    U = np.zeros((10, len(t)))
    U[8] = 1.0e4
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((10, A.shape[0] + 10))]]) * DT)
    n = A.shape[0]
    exact = _cs_reference(A, B, C, D, U, M[:n, :n], M[:n, n:])
    kappa = np.linalg.cond(np.linalg.eig(A)[1])
    for i, name in enumerate(names[:7]):
        err = np.abs(res[name] - exact[i]).max() / np.abs(exact[i]).max()
        assert err < max(stated * kappa, 1e-12), (name, err)


def test_the_schema_s_fastest_actuator_is_refused_in_one_line(capsys, tmp_path):
    """actuator_bandwidth_hz = 1e5 (the schema's limit) would need a sub-step below
    flexrail's shortest: one line naming the parameter, its value, the bandwidth that
    would do and --kind me, exit 2, nothing written; the bandwidth it names is exported,
    and Model Exchange takes 1e5."""
    from flexrail.cli import main
    assert main(["export-fmu", "--what", "vehicle", "--sources-only", "--set",
                 "actuator_bandwidth_hz=100000", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith("...")]       # progress lines
    assert len(err) == 1, err
    assert err[0].startswith("flexrail: error: parameter 'actuator_bandwidth_hz' = 100000.0")
    assert "--kind me" in err[0] and "sub-step of" in err[0]
    limit = float(re.search(r"at most ([0-9.e+]+) Hz", err[0]).group(1))
    assert 5e4 < limit < 1e5
    assert not (tmp_path / "f").exists()
    assert main(["export-fmu", "--what", "vehicle", "--kind", "cs", "--sources-only", "--set",
                 f"actuator_bandwidth_hz={limit:g}", "--out", str(tmp_path / "g")]) == 0
    assert main(["export-fmu", "--what", "vehicle", "--kind", "me", "--sources-only", "--set",
                 "actuator_bandwidth_hz=100000", "--out", str(tmp_path / "h")]) == 0
    with zipfile.ZipFile(tmp_path / "h" / "flexrail_vehicle.fmu") as zf:
        md = zf.read("modelDescription.xml").decode()
    assert re.search(r'name="actuator_bandwidth_hz"[^>]*>\s*<Real [^>]*max="100000.0"', md)


def test_cli_says_what_the_plant_fmus_take(capsys, tmp_path):
    from flexrail.cli import main
    assert main(["export-fmu", "--what", "complete", "--sources-only",
                 "--out", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "force commands, through 20 Hz first-order actuators" in out
    assert "note:" not in out
    assert main(["export-fmu", "--what", "complete", "--sources-only", "--set",
                 "actuator_bandwidth_hz=inf", "--out", str(tmp_path / "g")]) == 0
    assert "inputs the forces (ideal actuators)" in capsys.readouterr().out


def test_the_sub_step_chooser_sees_the_actuator_pole(built, runtime_systems):
    """The matrix the chooser reads is the vehicle behind the hand-written 20 Hz lags;
    from 0.1 Hz to the fastest exportable bandwidth the chosen RK4 sub-step keeps the
    actuator's own mode z = -2 pi f h within the 1e-6 bound (written out here), and is
    the longest of 0.1 ms / 2^k that does."""
    from flexrail.fmu_export import ACCURACY, fmu_state_matrix, substep

    def bound(z):
        R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
        rho = max(abs(R), math.exp(z))
        return math.inf if rho >= 1 else abs(R - math.exp(z)) / (1 - rho)
    A20 = _reference(runtime_systems, "actuated")[0]
    got = fmu_state_matrix(built["ctx"], "vehicle")
    assert np.abs(got - A20).max() <= 1e-13 * np.abs(A20).max()
    for bw in (0.1, 20.0, 200.0, 5.0e3, 8.0e4):
        A = _reference(runtime_systems, "actuated", bw)[0]
        h = substep(A)
        z = -2 * math.pi * bw * h
        assert bound(z) <= ACCURACY, (bw, h)
        assert h == MAX_STEP or bound(2 * z) > ACCURACY or \
            substep(_reference(runtime_systems, "ideal")[0]) < 2 * h, (bw, h)
