"""The FMI 2.0 FMUs of ``flexrail export-fmu``, validated and run by FMPy.

References, each computed another way than the FMU does it:

* Model Exchange: python-control's ``forced_response`` (exact for inputs linear between
  samples, as FMPy interpolates them) on the generated ``state_space`` matrices that the
  runtime loads;
* Co-Simulation: the exact zero-order-hold discretisation of the same matrices
  (``scipy.linalg.expm``), within the error the FMU states, and the RK4 propagator written
  out as a matrix polynomial, which the FMU's integrator must equal to rounding;
* the closed loop: the runtime's ``SampledDataLoop`` (its exact stationary RMS, and its
  matrices driven by the same noise samples).

The FMUs are built once per session (one derivation, one controller design, three
compilations).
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

from flexrail.emit import fmu as fmu_emit  # noqa: E402
from flexrail.fmu_export import (MAX_STEP, build_binary, fmi_headers,  # noqa: E402
                                 integrator, trees_from_context)
from flexrail.params import default_parameters, load_parameters  # noqa: E402

DT = 1e-3
IDS = ("flexrail_vehicle", "flexrail_complete", "flexrail_lqg")


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """The three FMUs at the default parameters: files, archives on disk, context."""
    return _build(default_parameters(), ("vehicle", "complete", "controller"),
                  tmp_path_factory.mktemp("fmus"))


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
    presets/paper_lqg.toml): the FMUs do not hold the model's actuators yet, so the
    closed loop of two FMUs is the loop whose forces are the commands."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.model import load_model, systems
    params = load_parameters(preset_path("paper_lqg"))
    out = _build(params, ("complete", "controller"), tmp_path_factory.mktemp("fmus_paper"))
    return {**out, "systems": systems(load_model(), params)}


def _md(path):
    return fmpy.read_model_description(str(path))


def _vr(md, names):
    by = {v.name: v.valueReference for v in md.modelVariables}
    return [by[n] for n in names]


# ------------------------------------------------------------------ the archives
def test_every_fmu_passes_fmpy_validation(built):
    from fmpy.validation import validate_fmu
    for ident in IDS:
        assert validate_fmu(str(built["paths"][ident])) == [], ident


def test_model_description_lists_the_contract(built):
    md = _md(built["paths"]["flexrail_vehicle"])
    names = {v.name: v for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == [f"zw{k}" for k in range(1, 5)] + [f"zw{k}_dot" for k in range(1, 5)] \
        + ["u1", "u2"]
    assert [v.name for v in md.modelVariables if v.causality == "output"] == \
        ["az_center", "pitch_acc", "travel_front", "travel_rear", "az_front", "az_rear"]
    ks = names["Ks"]
    assert (ks.causality, ks.variability, ks.unit, float(ks.start)) == \
        ("parameter", "fixed", "N/m", 355900.0)
    assert names["az_center"].unit == "m/s^2" and names["u1"].unit == "N"
    assert len(md.derivatives) == 14 and md.numberOfContinuousStates == 14
    assert md.modelExchange is not None and md.coSimulation is not None
    # the output az_center reads the force u1 directly (an accelerometer), travel does not
    deps = {u.variable.name: {d.name for d in u.dependencies}
            for u in md.outputs}
    assert "u1" in deps["az_center"] and "u1" not in deps["travel_front"]
    complete = _md(built["paths"]["flexrail_complete"])
    assert [v.name for v in complete.modelVariables if v.causality == "input"] == \
        ["gamma", "u1", "u2"]
    assert {"V", "Av", "Omega_c", "Omega_s"} <= {v.name for v in complete.modelVariables
                                                 if v.causality == "parameter"}
    lqg = _md(built["paths"]["flexrail_lqg"])
    assert lqg.modelExchange is None and float(lqg.defaultExperiment.stepSize) == DT
    assert [v.name for v in lqg.modelVariables if v.causality == "input"] == \
        list(default_parameters().lqg.sensors)


def test_dependencies_match_the_numbers_of_the_matrices(built, runtime_systems):
    """ModelStructure lists exactly the non-zero entries of A, B and C2, D."""
    md = _md(built["paths"]["flexrail_vehicle"])
    v = runtime_systems.vehicle
    states = list(runtime_systems.states)
    inputs = [f"zw{k}_dot" for k in range(1, 5)] + [f"zw{k}" for k in range(1, 5)] + \
        ["u1", "u2"]
    B = np.hstack([v["B1"], v["B2"], v["B3"]])
    for i, unknown in enumerate(md.derivatives):
        want = {states[j] for j in np.flatnonzero(v["A"][i])} | \
            {inputs[j] for j in np.flatnonzero(B[i])}
        assert {d.name for d in unknown.dependencies} == want
    for i, unknown in enumerate(md.outputs):
        want = {states[j] for j in np.flatnonzero(v["C2"][i])} | \
            {("u1", "u2")[j] for j in np.flatnonzero(v["D"][i])}
        assert {d.name for d in unknown.dependencies} == want
    # initial unknowns: the same, and the parameters (all of the vehicle's)
    params = {p["name"] for p in built["ctx"]["parameters"] if p["group"] == "vehicle"}
    runtime = {u.variable.name: {d.name for d in u.dependencies}
               for u in md.outputs + md.derivatives}
    assert len(md.initialUnknowns) == 6 + 14
    for unknown in md.initialUnknowns:
        assert {d.name for d in unknown.dependencies} == runtime[unknown.variable.name] | params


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


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_model_exchange_equals_the_runtime_simulation(built, runtime_systems, case):
    """CVode (rtol 1e-12) on the FMU against python-control on the generated matrices:
    the inputs held between the 1 ms samples, so the exact reference is the zero-order
    hold, ``control.sample_system(..., 'zoh')`` and ``forced_response``."""
    import control
    name, t, table, U = case
    res = fmpy.simulate_fmu(str(built["paths"]["flexrail_vehicle"]),
                            fmi_type="ModelExchange", stop_time=T_END, input=_held(table),
                            output_interval=DT, relative_tolerance=1e-12, output=OUTPUTS)
    after = np.r_[res["time"][1:] != res["time"][:-1], True]   # the value after an event
    res = res[after]
    assert np.allclose(res["time"], t, rtol=0, atol=1e-12)
    sysv = runtime_systems.vehicle_statespace()
    ref = control.forced_response(control.sample_system(sysv, DT, "zoh"), t, U).outputs
    if name == "step_u1":       # a constant input: the continuous response is the same
        cont = control.forced_response(sysv, t, U).outputs
        assert np.abs(cont - ref).max() < 1e-12 * np.abs(ref).max()
    for i, out in enumerate(OUTPUTS):
        scale = np.abs(ref[i]).max()
        err = np.abs(res[out] - ref[i]).max() / scale
        assert err < 1e-8, (name, out, err)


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


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_co_simulation_within_the_stated_integrator_error(built, runtime_systems, case):
    name, t, table, U = case
    res = fmpy.simulate_fmu(str(built["paths"]["flexrail_vehicle"]), fmi_type="CoSimulation",
                            stop_time=T_END, input=table, output_interval=DT, output=OUTPUTS)
    v = runtime_systems.vehicle
    A, B = v["A"], np.hstack([v["B1"], v["B2"], v["B3"]])
    C, D = v["C2"], np.hstack([np.zeros((6, 8)), v["D"]])
    got = np.vstack([res[o] for o in OUTPUTS])
    # exact: the zero-order hold of the same matrices
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((B.shape[1], A.shape[0] + B.shape[1]))]])
                          * DT)
    n = A.shape[0]
    exact = _cs_reference(A, B, C, D, U, M[:n, :n], M[:n, n:])
    stated = integrator(A)["accumulated"]
    assert stated < 1e-8
    # the stated bound is per mode; the outputs mix modes through the eigenvectors
    kappa = np.linalg.cond(np.linalg.eig(A)[1])
    for i, out in enumerate(OUTPUTS):
        scale = np.abs(exact[i]).max()
        err = np.abs(got[i] - exact[i]).max() / scale
        assert err < max(stated * kappa, 1e-12), (name, out, err, stated * kappa)
    # and the integrator is the RK4 it says it is, sub-steps of at most MAX_STEP
    rk4 = _cs_reference(A, B, C, D, U, *_rk4_propagators(A, B, DT, MAX_STEP))
    wrong = _cs_reference(A, B, C, D, U, *_rk4_propagators(A, B, DT, 2 * MAX_STEP))
    for i in range(6):
        scale = np.abs(rk4[i]).max()
        assert np.abs(got[i] - rk4[i]).max() < 1e-11 * scale
        assert np.abs(got[i] - wrong[i]).max() > 10 * np.abs(got[i] - rk4[i]).max() or \
            np.abs(rk4[i] - wrong[i]).max() < 1e-13 * scale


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
    for name, value, words in (("Ks", -1.0, ["Ks", "-1"]), ("Lb", 13.0, ["Lb", "13", "L/2"]),
                               ("Mb", float("nan"), ["Mb", "nan"])):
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
    """Two instances of one loaded library, stepped in turn, each as its own reference."""
    import control

    from flexrail.runtime.model import load_model, systems
    path = built["paths"]["flexrail_vehicle"]
    unzipped = fmpy.extract(str(path), str(tmp_path / "x"))
    a, md = _slave(path, unzipped, "a")
    b, _ = _slave(path, unzipped, "b")
    b.setReal(_vr(md, ["Ks", "Cs"]), [420000.0, 90000.0])
    for s in (a, b):
        s.setReal(_vr(md, ["u1"]), [1e4])
        s.enterInitializationMode()
        s.exitInitializationMode()
    out_vr = _vr(md, OUTPUTS)
    n = 500
    ya, yb = np.empty((n, 6)), np.empty((n, 6))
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
    for y, over in ((ya, []), (yb, ["Ks=420000", "Cs=90000"])):
        sysv = systems(load_model(), load_parameters(overrides=over)).vehicle_statespace()
        ref = control.forced_response(sysv, t, U).outputs[:6, 1:].T
        assert np.abs(y - ref).max() < 1e-7 * np.abs(ref).max()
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
    autocovariance R(m) = c A^m P cᵀ; the RMS's is that over (2 rms)².
    """
    P = scipy.linalg.solve_discrete_lyapunov(loop.A, loop.B @ loop.noise_covariance
                                             @ loop.B.T)
    C = loop.C
    R0 = np.einsum("ij,jk,ik->i", C, P, C)
    acc = R0**2
    M = P @ C.T                       # A^m P C^T, column per output
    for m in range(1, 4000):
        M = loop.A @ M
        R = np.einsum("ij,ji->i", C, M)
        acc = acc + 2 * (1 - m / n) * R**2
    var_ms = 2.0 / n * acc
    return np.sqrt(var_ms) / (2 * np.sqrt(R0))


def test_closed_loop_of_two_fmus_reproduces_the_sampled_data_rms(built_paper, tmp_path):
    """Complete system + controller, co-simulated through FMPy's API at 1 ms.

    100 s recorded after 2 s settling: each RMS within 4 standard errors of the runtime's
    exact stationary RMS, and the record equal to the runtime's sampled-data loop driven by
    the same noise samples.
    """
    built = built_paper
    plant, dlqg, loop = _lqg_python(built["systems"], built["params"],
                                    built["ctx"]["content_hash"])
    lqg_md_text = built["trees"]["flexrail_lqg"]["modelDescription.xml"]
    assert dlqg.design_hash in lqg_md_text          # the same controller as the FMU's
    pp, cp = built["paths"]["flexrail_complete"], built["paths"]["flexrail_lqg"]
    p, pmd = _slave(pp, fmpy.extract(str(pp), str(tmp_path / "p")), "plant")
    c, cmd = _slave(cp, fmpy.extract(str(cp), str(tmp_path / "c")), "controller")
    for s in (p, c):
        s.enterInitializationMode()
        s.exitInitializationMode()
    sensors, actuators = list(dlqg.sensors), list(dlqg.actuators)
    z_vr = _vr(pmd, list(plant.performance))
    u_plant, gamma_vr = _vr(pmd, actuators), _vr(pmd, ["gamma"])
    y_ctrl, u_ctrl = _vr(cmd, sensors), _vr(cmd, actuators)
    rows = [list(plant.performance).index(s) for s in sensors]
    settle, record = 2000, 100000
    steps = settle + record
    rng = np.random.default_rng(12)
    W = float(plant.W[0, 0])
    V = np.array([dlqg.weights["V"][s] for s in sensors])
    gamma = rng.standard_normal(steps) * math.sqrt(W / DT)
    theta = rng.standard_normal((steps, len(sensors))) * np.sqrt(V / DT)
    Z = np.empty((steps, len(z_vr) + len(actuators)))
    getp, setp, getc, setc = p.getReal, p.setReal, c.getReal, c.setReal
    for k in range(steps):
        t = k * DT
        u = getc(u_ctrl)                 # u[k] first (from xc[k])
        setp(u_plant, u)
        z = getp(z_vr)                   # sensors see u[k] through D1
        setc(y_ctrl, [z[r] + theta[k, i] for i, r in enumerate(rows)])
        setp(gamma_vr, [gamma[k]])
        Z[k, :len(z)] = z
        Z[k, len(z):] = u
        p.doStep(t, DT)
        c.doStep(t, DT)
    for s in (p, c):
        s.terminate()
        s.freeInstance()
    # the runtime's loop, state [x; xhat], with the same noise samples
    noise = np.hstack([gamma[:, None], theta])
    x = np.zeros(loop.A.shape[0])
    ref = np.empty_like(Z)
    BN = noise @ loop.B.T
    for k in range(steps):
        ref[k] = loop.C @ x
        x = loop.A @ x + BN[k]
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(Z - ref).max(axis=0) < 1e-8 * scale)
    rms = np.sqrt(np.mean(Z[settle:] ** 2, axis=0))
    exact = loop.stationary_rms()
    se = _rms_standard_error(loop, record)
    for i, name in enumerate(loop.outputs):
        assert abs(rms[i] - exact[name]) < 4 * se[i], (name, rms[i], exact[name], se[i])
        assert se[i] < 0.05 * exact[name]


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
def test_fmu_sources_build_strictly_and_run_clean_under_sanitizers(built, compiler,
                                                                   tmp_path):
    """-Werror -pedantic builds of every FMU (shared library and a driver making the FMI
    calls, with ASan and UBSan): the driver's checks pass and the sanitizers stay quiet."""
    cc = GCC if compiler == "gcc" else CLANG
    headers = fmi_headers()
    for ident, files in built["trees"].items():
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
