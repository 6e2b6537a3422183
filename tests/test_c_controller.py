"""The discrete LQG controller: its Python form, its generated C, the example, the command.

What is shown: the Python controller is the exact zero-order hold of the continuous one
(against ``control.c2d``); its sampled-data loop with the vehicle is stable and close to the
continuous design at 1 ms; the generated C holds exactly the Python's (rounded) numbers,
compiles cleanly (gcc, clang, C++), is memory-safe under ASan/UBSan, and steps like the
Python; the example's controlled vehicle equals a Python replica of its loop and matches
the exact stationary RMS of that loop; regeneration is byte-identical; and
``flexrail export-controller`` writes the same files and refuses a bad ``--dt`` in one line.
"""

from __future__ import annotations

import copy
import ctypes
import json
import math
import os
import re
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import control
import numpy as np
import pytest

from cbuild import COMMITTED, COMPILERS, GCC, GXX, SANITIZE, STRICT, run, write_sources
from conftest import generated, generated_with_controller, same_generated_file

OBJDUMP = shutil.which("objdump")
TABLE_III = ("az_center", "pitch_acc", "travel_front", "travel_rear")

needs_gcc = pytest.mark.skipif(not GCC, reason="the C tests need gcc")


# ---------------------------------------------------------------- shared objects
@lru_cache(maxsize=None)
def default_design():
    """(params, model, plant, continuous design) of the paper's LQG route (the
    continuous-to-discrete export tools), built-in model: presets/paper_lqg.toml."""
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.control.unreduced import design
    from flexrail.runtime.model import load_model, systems
    params, model = load_parameters(preset_path("paper_lqg")), load_model()
    plant, lqg = design(params, systems(model, params))
    return params, model, plant, lqg


def example_plant():
    """The plant of the generated example: the complete system (19) with the generated
    Padé-2 delays, behind the preset's actuators (commands in, forces as states)."""
    from flexrail.params import load_parameters
    from flexrail.runtime.control.robust import actuator_design_model
    from flexrail.runtime.model import load_model, systems
    params = load_parameters()
    sys_ = systems(load_model(), params)
    return actuator_design_model(sys_.plant(), len(sys_.states), params.actuator_bandwidth_hz)


def c_files(modes: int = 1, pade_order: int = 2) -> dict[str, str]:
    """The ``c/`` files `flexrail generate` writes, by file name."""
    files = generated_with_controller(modes, pade_order)[1]
    return {rel[2:]: text for rel, text in files.items() if rel.startswith("c/")}


def emitted():
    """The DiscreteLQG that the generated C holds (rounded, 1 ms)."""
    return generated_with_controller()[0]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("c_controller")


class CController:
    """flexrail_lqg loaded with ctypes: the tables as numpy arrays, init/output/step."""

    def __init__(self, so: Path, dlqg):
        self.lib = lib = ctypes.CDLL(str(so))
        self.ny, self.nu, self.nx = len(dlqg.sensors), len(dlqg.actuators), dlqg.n_states

        class State(ctypes.Structure):
            _fields_ = [("xhat", ctypes.c_double * self.nx)]

        self.State = State
        dp = ctypes.POINTER(ctypes.c_double)
        sp = ctypes.POINTER(State)
        lib.flexrail_lqg_init.argtypes = [sp]
        lib.flexrail_lqg_output.argtypes = [sp, dp]
        lib.flexrail_lqg_step.argtypes = [sp, dp, dp]
        for fn in (lib.flexrail_lqg_init, lib.flexrail_lqg_output, lib.flexrail_lqg_step):
            fn.restype = None

    def table(self, name: str, shape) -> np.ndarray:
        n = int(np.prod(shape))
        return np.array((ctypes.c_double * n).in_dll(self.lib, f"flexrail_lqg_{name}"),
                        dtype=float).reshape(shape)

    def names(self, name: str, n: int) -> list[str]:
        return [s.decode() for s in (ctypes.c_char_p * n).in_dll(self.lib,
                                                                  f"flexrail_lqg_{name}")]

    def run(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces for each row of Y from a fresh state; and the last state."""
        s = self.State()
        self.lib.flexrail_lqg_init(ctypes.byref(s))
        Y = np.ascontiguousarray(Y, dtype=float)
        U = np.empty((Y.shape[0], self.nu))
        dp = ctypes.POINTER(ctypes.c_double)
        for k in range(Y.shape[0]):
            self.lib.flexrail_lqg_step(ctypes.byref(s), Y[k].ctypes.data_as(dp),
                                       U[k].ctypes.data_as(dp))
        return U, np.array(s.xhat)


@pytest.fixture(scope="module")
def ccontroller(workdir):
    if not GCC:
        pytest.skip("no gcc")
    build = write_sources(c_files(), workdir / "so")
    run([GCC, *STRICT, "-O2", "-fPIC", "-shared", "-o", "libflexrail_lqg.so",
         "flexrail_lqg.c"], build)
    return CController(build / "libflexrail_lqg.so", emitted())


# ---------------------------------------------------------------- the Python controller
def test_python_controller_is_the_zoh_of_the_continuous_controller():
    """Before rounding, to 1e-9 of each matrix's scale, against python-control's c2d."""
    from flexrail.runtime.control.discrete import discretise_controller
    _, model, plant, lqg = default_design()
    for dt in (1e-4, 1e-3, 2e-3):
        exact = discretise_controller(lqg, dt, model_content_hash=model.content_hash,
                                      performance=plant.performance)
        ref = control.c2d(lqg.controller, dt, "zoh")
        for got, want in ((exact.Ad, ref.A), (exact.Bd, ref.B), (exact.Cd, ref.C)):
            assert np.abs(got - want).max() <= 1e-9 * np.abs(want).max()
        assert not np.any(exact.Dd) and not np.any(ref.D)
        np.testing.assert_array_equal(exact.Cd, -lqg.K)
        assert exact.sensors == plant.measurements and exact.actuators == plant.control_inputs
        assert exact.states == tuple(f"xhat_{s}" for s in plant.states)


def test_rounding_keeps_12_digits_and_the_design_hash():
    from flexrail.runtime.control.discrete import discretise_controller
    _, model, plant, lqg = default_design()
    exact = discretise_controller(lqg, 1e-3, model_content_hash=model.content_hash)
    r = exact.rounded(12)
    for name in ("Ad", "Bd", "Cd"):
        a, b = getattr(exact, name), getattr(r, name)
        assert np.all(np.abs(a - b) <= 5.0000001e-12 * np.abs(a))
        assert all(float(f"{v:.12g}") == v for v in b.ravel())
    assert r.rounded(12).Ad.tobytes() == r.Ad.tobytes()          # idempotent
    assert r.design_hash == exact.design_hash and re.fullmatch(r"[0-9a-f]{16}", r.design_hash)
    from dataclasses import replace
    for changed in (replace(r, dt=2e-3), replace(r, model_content_hash="0" * 16),
                    replace(r, sensors=tuple(reversed(r.sensors))),
                    replace(r, Cd=r.Cd * (1 + 1e-9))):
        assert changed.design_hash != r.design_hash


def test_step_and_run_are_the_discrete_system_python_control_simulates():
    """u[k] = Cd x[k] + Dd y[k], x[k+1] = Ad x[k] + Bd y[k]: python-control's discrete
    state space driven by the same y gives the same u, step by step and as a run."""
    dl = emitted()
    rng = np.random.default_rng(3)
    Y = rng.normal(size=(500, len(dl.sensors))) * np.array([0.4, 0.4, 2e-3, 2e-3])
    ss = control.ss(dl.Ad, dl.Bd, dl.Cd, dl.Dd, dl.dt)
    want = np.atleast_2d(control.forced_response(ss, T=np.arange(len(Y)) * dl.dt,
                                                 U=Y.T).outputs).T
    tol = 1e-12 * np.abs(want).max()
    np.testing.assert_allclose(dl.run(Y), want, rtol=0, atol=tol)
    x = dl.initial_state()
    feedthrough = bool(np.any(dl.Dd))
    for k, y in enumerate(Y):
        if not feedthrough:                   # with Dd != 0, u[k] needs y[k]: step() only
            np.testing.assert_allclose(dl.output(x), want[k], rtol=0, atol=tol)
        u, x = dl.step(x, y)
        np.testing.assert_allclose(u, want[k], rtol=0, atol=tol)


def test_sampled_data_loop_is_stable_and_close_to_the_continuous_design():
    """At 1 ms the Table III outputs are within 3 % of the continuous design's RMS.

    The force and the accelerations above the bogies (weighted 3e-3 only) are within 12 %:
    the zero-order hold of a controller with poles up to ~6000 rad/s costs that much at
    1 kHz. At 0.1 ms every output is within 1 %, so the difference is the sampling.
    """
    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.control.export import export_controller
    from flexrail.runtime.control.lqg import closed_loop
    from flexrail.runtime.plant.simulate import stationary_rms
    _, model, plant, lqg = default_design()
    cont = stationary_rms(closed_loop(plant, lqg), lqg.noise_intensity)
    for dt, tol_main, tol_all in ((1e-3, 0.03, 0.12), (1e-4, 0.01, 0.01)):
        loop = sampled_data_loop(plant, export_controller(plant, lqg, dt, model.content_hash))
        assert loop.spectral_radius < 1.0
        got = loop.stationary_rms()
        assert set(got) == set(cont)
        for name in got:
            tol = tol_main if name in TABLE_III else tol_all
            assert got[name] == pytest.approx(cont[name], rel=tol), (dt, name)


def test_export_controller_refuses_a_sample_time_that_destabilises_the_loop():
    from flexrail.errors import DesignError
    from flexrail.runtime.control.export import export_controller
    _, model, plant, lqg = default_design()
    with pytest.raises(DesignError, match=r"dt = 0\.01 s .*spectral radius"):
        export_controller(plant, lqg, 0.01, model.content_hash)


def test_generate_and_export_controller_design_the_same_controller():
    """``flexrail generate`` and the runtime design on the same numbers (the same design
    hash); on model.json's numbers instead (equal to ~1e-15) the coefficients move by less
    than 1e-7 of each table's scale.  (The discrete design itself is checked against
    python-control in test_design.py.)"""
    from flexrail.derive.model import build_model
    from flexrail.params import load_parameters
    from flexrail.runtime.control.design import design_default
    from flexrail.runtime.control.export import export_design
    from flexrail.runtime.control.unreduced import plant_from_context
    from flexrail.runtime.model import load_model, systems
    params, model = load_parameters(), load_model()
    exported = export_design(design_default(params, systems(model, params)), model.content_hash)
    assert emitted().design_hash == exported.design_hash
    # the generator's own numbers (model.json's) instead of the module's
    ctx = build_model(load_parameters()).to_context()
    sys = systems(model, params)
    comb = plant_from_context(ctx, params.lqg.sensors)
    import dataclasses
    vehicle = {k: np.asarray(ctx["vehicle"]["matrices"][k]) for k in sys.vehicle}
    sys2 = dataclasses.replace(sys, vehicle=vehicle)
    assert comb.A.shape[0] == len(sys.combined_states)
    other = export_design(design_default(params, sys2), model.content_hash)
    for name in ("Ad", "Bd", "Cd"):
        a, b = getattr(exported, name), getattr(other, name)
        assert np.abs(a - b).max() <= 1e-7 * np.abs(a).max(), name


def test_controller_context_is_json_safe_and_names_its_model():
    from flexrail.errors import ParameterError
    from flexrail.runtime.control.export import controller_context
    dl = emitted()
    ctx = controller_context(dl, dl.model_content_hash, "9.9")
    assert json.loads(json.dumps(ctx)) == ctx
    assert ctx["design_hash"] == dl.design_hash and ctx["dt"] == 1e-3
    assert np.array_equal(np.array(ctx["matrices"]["Ad"]), dl.Ad)
    with pytest.raises(ParameterError, match="designed for"):
        controller_context(dl, "f" * 16, "9.9")


# ---------------------------------------------------------------- the emitter
def _controller_ctx():
    from flexrail.runtime.control.export import controller_context
    dl = emitted()
    return controller_context(dl, dl.model_content_hash, "0.1.0")


def test_emitter_rejects_bad_contexts():
    from flexrail.emit import c_controller
    from flexrail.errors import FlexrailError
    good = _controller_ctx()
    c_controller.render(copy.deepcopy(good))
    bad = []
    ctx = copy.deepcopy(good)
    ctx["matrices"]["Ad"][3][4] = math.nan
    bad.append((ctx, "Ad"))
    ctx = copy.deepcopy(good)
    ctx["matrices"]["Bd"].pop()
    bad.append((ctx, "Bd"))
    ctx = copy.deepcopy(good)
    ctx["design_hash"] = "*/ #include <stdlib.h>"
    bad.append((ctx, "design_hash"))
    ctx = copy.deepcopy(good)
    ctx["sensors"][1] = ctx["sensors"][0]
    bad.append((ctx, "repeat"))
    for ctx, what in bad:
        with pytest.raises(FlexrailError, match=what):
            c_controller.render(ctx)


def test_render_all_refuses_a_controller_for_another_model():
    from flexrail.derive.model import build_model
    from flexrail.emit import render_all
    from flexrail.errors import FlexrailError
    from flexrail.params import load_parameters
    ctx = _controller_ctx()
    ctx["content_hash"] = "0123456789abcdef"
    with pytest.raises(FlexrailError, match="designed for the model 0123456789abcdef"):
        render_all(build_model(load_parameters()), controller=ctx)


def test_regeneration_is_byte_identical():
    """The same context renders the same bytes; a second design (another process, one BLAS
    thread) gives the same design hash; generate and export-controller agree."""
    from flexrail.emit import c_controller
    ctx = _controller_ctx()
    first = c_controller.render(copy.deepcopy(ctx))
    assert first == c_controller.render(copy.deepcopy(ctx))
    assert first == {f"c/{k}": v for k, v in c_files().items() if k.startswith("flexrail_lqg")}
    code = ("from flexrail.params import load_parameters\n"
            "from flexrail.runtime.control.design import design_default\n"
            "from flexrail.runtime.control.export import export_design\n"
            "from flexrail.runtime.model import load_model, systems\n"
            "p, m = load_parameters(), load_model()\n"
            "d = design_default(p, systems(m, p))\n"
            "print(export_design(d, m.content_hash).design_hash)\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
               PYTHONHASHSEED="123")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == emitted().design_hash


def test_committed_controller_files_are_current():
    if not (COMMITTED / "flexrail_lqg.c").exists():
        pytest.skip("generated/c/flexrail_lqg.c is not committed yet (run `flexrail generate`)")
    for name in ("flexrail_lqg.h", "flexrail_lqg.c"):
        assert same_generated_file(f"c/{name}", (COMMITTED / name).read_text(encoding="utf-8"),
                                   c_files()[name]), \
            f"generated/c/{name} differs from a fresh render: run `flexrail generate`"


def test_controller_files_say_what_they_are_and_need_only_stddef():
    from flexrail.emit.c_controller import header
    ctx = _controller_ctx()
    dl = emitted()
    for name in ("flexrail_lqg.h", "flexrail_lqg.c"):
        text = c_files()[name]
        assert text.splitlines()[0] == header(ctx, comment="// ")
        assert dl.design_hash in text.splitlines()[0] and dl.model_content_hash in text
        assert "SPDX-License-Identifier: MIT" in text and "/work" not in text
        includes = re.findall(r"^#include\s*[<\"]([^>\"]+)", text, re.M)
        assert set(includes) <= {"stddef.h", "flexrail_lqg.h"}, (name, includes)
        assert "malloc" not in text
    h = c_files()["flexrail_lqg.h"]
    for macro, value in (("NY", len(dl.sensors)), ("NU", len(dl.actuators)),
                         ("NXHAT", dl.n_states), ("DT", "0.001")):
        assert re.search(rf"^#define FLEXRAIL_LQG_{macro} {value}\b", h, re.M), macro
    assert f'#define FLEXRAIL_LQG_DESIGN_HASH "{dl.design_hash}"' in h
    assert 'extern "C"' in h and "designed in discrete time" in h
    for s in dl.sensors:
        assert s in h                                 # weights and noise name each sensor
    # file-scope data is const: no mutable static or global state
    body = c_files()["flexrail_lqg.c"]
    top = [line for line in body.splitlines() if re.match(r"^(static\s+)?(double|int|float|"
                                                          r"char|long|flexrail_lqg_real)\b", line)]
    assert top == [], top


@needs_gcc
@pytest.mark.skipif(not OBJDUMP, reason="no objdump")
def test_every_exported_symbol_carries_the_prefix_and_no_data_is_writable(workdir):
    build = write_sources(c_files(), workdir / "symbols")
    run([GCC, *STRICT, "-O2", "-c", "flexrail_lqg.c"], build)
    table = run([OBJDUMP, "-t", "flexrail_lqg.o"], build).stdout
    # "<address> <flags> <section> <size> <name>"; g = global, l = local
    symbols = [line.split() for line in table.splitlines()
               if re.match(r"^[0-9a-f]+ ", line) and " g " in line and "*UND*" not in line]
    assert symbols, table
    assert all(s[-1].startswith("flexrail_lqg_") for s in symbols), symbols
    sections = {s[-3] for s in symbols}
    # code, constants, and the name tables (const pointers: read-only after relocation)
    assert sections <= {".text", ".rodata", ".data.rel.ro.local", ".data.rel.ro"}, sections
    assert not re.search(r"\s\.(data|bss)\s", table), table


# ---------------------------------------------------------------- the generated C
@pytest.mark.parametrize("compiler", COMPILERS)
def test_c_compiles_cleanly_with_strict_warnings(compiler, workdir):
    build = write_sources(c_files(), workdir / f"strict_{compiler}")
    for src in ("flexrail_lqg.c", "flexrail_model.c", "example_main.c"):
        run([compiler, *STRICT, "-O2", "-c", src], build)
    run([compiler, *STRICT, "-O2", "-DFLEXRAIL_LQG_REAL=long double", "-c", "flexrail_lqg.c",
         "-o", "lqg_ld.o"], build)


@pytest.mark.skipif(not GXX, reason="no g++")
def test_headers_work_from_cplusplus(workdir):
    build = write_sources(c_files(), workdir / "cxx")
    (build / "user.cpp").write_text(
        '#include "flexrail_model.h"\n#include "flexrail_lqg.h"\n'
        "int main() {\n    flexrail_lqg_state s;\n    double y[FLEXRAIL_LQG_NY] = {0.1};\n"
        "    double u[FLEXRAIL_LQG_NU];\n    flexrail_lqg_init(&s);\n"
        "    flexrail_lqg_step(&s, y, u);\n    flexrail_lqg_step(&s, y, u);\n"
        "    return u[0] != 0.0 ? 0 : 1;\n}\n")
    run([GCC, *STRICT, "-O2", "-c", "flexrail_lqg.c"], build)
    run([GXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o", "user",
         "user.cpp", "flexrail_lqg.o"], build)
    run(["./user"], build)


@needs_gcc
def test_lqg_header_refuses_a_model_of_other_dimensions(workdir):
    build = write_sources(c_files(), workdir / "mismatch")
    (build / "other.c").write_text("#define FLEXRAIL_NY 3\n#define FLEXRAIL_NU 2\n"
                                   "#define FLEXRAIL_NXC 22\n#include \"flexrail_lqg.h\"\n"
                                   "int main(void) { return 0; }\n")
    proc = run([GCC, *STRICT, "-c", "other.c"], build, ok=False)
    assert proc.returncode != 0 and "designed for another model" in proc.stderr
    (build / "same.c").write_text('#include "flexrail_model.h"\n#include "flexrail_lqg.h"\n'
                                  "int main(void) { return 0; }\n")
    run([GCC, *STRICT, "-c", "same.c"], build)


def test_c_tables_hold_exactly_the_python_numbers(ccontroller):
    dl = emitted()
    m = ccontroller
    for name, shape in (("Ad", (m.nx, m.nx)), ("Bd", (m.nx, m.ny)), ("Cd", (m.nu, m.nx)),
                        ("Dd", (m.nu, m.ny))):
        assert m.table(name, shape).tobytes() == getattr(dl, name).tobytes(), name
    assert m.names("sensor_names", m.ny) == list(dl.sensors)
    assert m.names("actuator_names", m.nu) == list(dl.actuators)
    assert m.names("state_names", m.nx) == list(dl.states)
    assert list(m.table("sensor_noise", (m.ny,))) == [dl.weights["V"][s] for s in dl.sensors]


def test_c_and_python_controllers_give_the_same_u_over_1e4_steps(ccontroller):
    dl = emitted()
    rng = np.random.default_rng(2026)
    scale = np.array([0.45, 0.45, 2.3e-3, 2.3e-3])[:len(dl.sensors)]
    Y = rng.normal(size=(10_000, len(dl.sensors))) * scale
    U_c, x_c = ccontroller.run(Y)
    U_py = dl.run(Y)
    assert np.all(np.isfinite(U_c))
    assert np.abs(U_c - U_py).max() <= 1e-12 * np.abs(U_py).max()
    x_py = dl.initial_state()
    for y in Y:
        _, x_py = dl.step(x_py, y)
    assert np.abs(x_c - x_py).max() <= 1e-12 * np.abs(x_py).max()


def test_a_current_estimator_controller_steps_in_c_as_in_python(workdir):
    """Dd != 0 (the LQG/LTR 1 ms controller, u[k] = Cd xhat + Dd y[k]): the C step reads the
    sample just taken, as DiscreteLQG.step does, over 1e4 steps."""
    if not GCC:
        pytest.skip("no gcc")
    from flexrail import __version__
    from flexrail.emit import c_controller
    from flexrail.params import load_parameters, preset_path
    from flexrail.runtime.control.design import design_default
    from flexrail.runtime.control.export import controller_context, export_design
    from flexrail.runtime.model import load_model, systems
    params, model = load_parameters(preset_path("ltr_20hz")), load_model()
    dl = export_design(design_default(params, systems(model, params)), model.content_hash)
    assert np.any(dl.Dd)
    files = c_controller.render(controller_context(dl, model.content_hash, __version__),
                                "flexrail")
    build = write_sources({rel.split("/", 1)[1]: t for rel, t in files.items()},
                          workdir / "ltr")
    run([GCC, *STRICT, "-O2", "-fPIC", "-shared", "-o", "libflexrail_lqg.so",
         "flexrail_lqg.c"], build)
    c = CController(build / "libflexrail_lqg.so", dl)
    rng = np.random.default_rng(7)
    Y = rng.normal(size=(10_000, len(dl.sensors))) * np.array([0.45, 0.45, 2.3e-3, 2.3e-3])
    U_c, _ = c.run(Y)
    U_py = dl.run(Y)
    assert np.abs(U_c - U_py).max() <= 1e-12 * np.abs(U_py).max()
    # the feedthrough matters: without Dd y the forces differ
    assert np.abs(U_py - (U_py - Y @ dl.Dd.T)).max() > 1e-3 * np.abs(U_py).max()


DRIVER = r"""
/* Sanitizer driver for flexrail_lqg: init, output, step, NULL, overlap, reentrancy, names. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "flexrail_model.h"
#include "flexrail_lqg.h"

#define CHECK(cond) do { if (!(cond)) { \
    fprintf(stderr, "driver: check failed: %s (line %d)\n", #cond, __LINE__); \
    return 1; } } while (0)

enum { NY = FLEXRAIL_LQG_NY, NU = FLEXRAIL_LQG_NU, NX = FLEXRAIL_LQG_NXHAT };

int main(void)
{
    flexrail_lqg_state a, b, c, a2, saved;
    double y[NY], yc[NY], ua[NU], ub[NU], uc[NU], u0[NU], buf[NY + NU];
    char name[64];
    long k;
    int i, feedthrough = 0;

    for (i = 0; i < NU * NY; ++i) {
        if (flexrail_lqg_Dd[i] != 0.0) feedthrough = 1;
    }
    CHECK(sizeof(flexrail_lqg_state) == NX * sizeof(double));
    CHECK(NY == FLEXRAIL_NY && NU == FLEXRAIL_NU && NX > 0);
    CHECK(strcmp(FLEXRAIL_LQG_MODEL_HASH, FLEXRAIL_CONTENT_HASH) == 0);
    CHECK(strlen(FLEXRAIL_LQG_DESIGN_HASH) == 16);
    CHECK(FLEXRAIL_LQG_DT > 0.0);
    memset(&a, 0x7f, sizeof a);
    flexrail_lqg_init(&a);
    for (i = 0; i < NX; ++i) CHECK(a.xhat[i] == 0.0);
    flexrail_lqg_init(&b);
    flexrail_lqg_init(&c);
    /* a and b see the same y; c, stepped in between, another: a == b (no hidden state) */
    for (k = 0; k < 20000; ++k) {
        for (i = 0; i < NY; ++i) {
            y[i] = 1e-2 * sin(0.01 * (double)(k * (i + 1)) + (double)i);
            yc[i] = -3.0 * y[i] + 1e-3;
        }
        flexrail_lqg_output(&a, u0);
        flexrail_lqg_step(&a, y, ua);
        /* without feed-through the output is the u the step returns */
        if (!feedthrough) CHECK(memcmp(u0, ua, sizeof ua) == 0);
        flexrail_lqg_step(&c, yc, uc);
        flexrail_lqg_step(&b, y, ub);
        CHECK(memcmp(ua, ub, sizeof ua) == 0);
        for (i = 0; i < NU; ++i) CHECK(isfinite(ua[i]));
    }
    CHECK(memcmp(&a, &b, sizeof a) == 0);
    CHECK(memcmp(&a, &c, sizeof a) != 0);
    /* y and u in the same array */
    a2 = a;
    memcpy(buf, y, sizeof y);
    flexrail_lqg_step(&a, y, ua);
    flexrail_lqg_step(&a2, buf, buf);
    CHECK(memcmp(ua, buf, sizeof ua) == 0);
    CHECK(memcmp(&a, &a2, sizeof a) == 0);
    /* NULL: nothing happens */
    saved = a;
    memcpy(u0, ua, sizeof ua);
    flexrail_lqg_init(NULL);
    flexrail_lqg_step(NULL, y, ua);
    flexrail_lqg_step(&a, NULL, ua);
    flexrail_lqg_step(&a, y, NULL);
    flexrail_lqg_output(NULL, ua);
    flexrail_lqg_output(&a, NULL);
    CHECK(memcmp(&a, &saved, sizeof a) == 0);
    CHECK(memcmp(u0, ua, sizeof ua) == 0);
    /* the names are the model's */
    for (i = 0; i < NY; ++i) {
        CHECK(strcmp(flexrail_lqg_sensor_names[i], flexrail_y_names[i]) == 0);
        CHECK(flexrail_lqg_sensor_noise[i] > 0.0);
    }
    for (i = 0; i < NU; ++i) {
        CHECK(strcmp(flexrail_lqg_actuator_names[i], flexrail_u_names[i]) == 0);
    }
    /* the estimator's states are those of its design model: the vehicle's come first */
    for (i = 0; i < FLEXRAIL_NX; ++i) {
        CHECK(strlen(flexrail_complete_state_names[i]) < sizeof name - 6);
        strcpy(name, "xhat_");
        strcat(name, flexrail_complete_state_names[i]);
        CHECK(strcmp(flexrail_lqg_state_names[i], name) == 0);
    }
    printf("driver: ok\n");
    return 0;
}
"""


@needs_gcc
def test_sanitizer_build_runs_clean(workdir):
    build = write_sources(c_files(), workdir / "asan")
    (build / "driver.c").write_text(DRIVER)
    run([GCC, *STRICT, *SANITIZE, "-o", "driver", "driver.c", "flexrail_lqg.c",
         "flexrail_model.c", "-lm"], build)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    proc = run(["./driver"], build, env=env)
    assert "driver: ok" in proc.stdout
    # and the example, the controlled vehicle included, for a few seconds
    run([GCC, *STRICT, *SANITIZE, "-o", "example", "example_main.c", "flexrail_lqg.c",
         "flexrail_model.c", "-lm"], build)
    out = run(["./example", "3", "5"], build, env=env).stdout
    assert "controlled az_center" in out


# ---------------------------------------------------------------- the example
def _parse_example(stdout: str) -> dict[str, dict[str, float]]:
    rows = [line.split() for line in stdout.splitlines() if line and not line.startswith("#")]
    assert all(len(r) == 3 for r in rows), stdout
    out: dict[str, dict[str, float]] = {}
    for case, name, value in rows:
        out.setdefault(case, {})[name] = float(value)
    return out


@pytest.fixture(scope="module")
def example(workdir):
    """The example built with make (gcc) from the files `flexrail generate` writes."""
    if not GCC:
        pytest.skip("no gcc")
    build = write_sources(c_files(), workdir / "make_gcc")
    run(["make", "CC=gcc", "CFLAGS=-O2 -Wall -Wextra -Werror -pedantic"], build)
    return build / "example"


@pytest.mark.parametrize("compiler", COMPILERS)
def test_example_builds_with_make_and_runs_both_vehicles(compiler, workdir):
    build = write_sources(c_files(), workdir / f"make2_{compiler}")
    proc = run(["make", f"CC={compiler}", "CFLAGS=-O2 -Wall -Wextra -Werror -pedantic"], build)
    assert "flexrail_lqg.c" in proc.stdout
    out = _parse_example(run(["./example", "2", "3"], build).stdout)
    module = generated(1, 2)[0]
    names = list(module.OUTPUTS["C2"]) + list(module.INPUTS["B3"])
    assert list(out) == ["passive", "controlled"]
    assert list(out["passive"]) == names and list(out["controlled"]) == names
    assert all(out["passive"][u] == 0.0 for u in module.INPUTS["B3"])
    assert all(out["controlled"][u] > 0.0 for u in module.INPUTS["B3"])


@pytest.mark.skipif(not shutil.which("cmake"), reason="no cmake")
def test_example_builds_with_cmake(workdir):
    src = write_sources(c_files(), workdir / "cmake_src")
    build = workdir / "cmake_build"
    run(["cmake", "-S", src, "-B", build, "-DCMAKE_BUILD_TYPE=Release"], workdir)
    run(["cmake", "--build", build], workdir)
    out = _parse_example(run([build / "example", "2", "3"], build).stdout)
    assert set(out) == {"passive", "controlled"}


M64 = (1 << 64) - 1


class ExampleRng:
    """The example's random numbers (splitmix64 seeding, xorshift64*, Box-Muller) in Python."""

    def __init__(self, seed: int):
        z = (seed + 0x9E3779B97F4A7C15) & M64
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
        z ^= z >> 31
        self.state = z or 0x9E3779B97F4A7C15
        self.spare = None

    def _next(self) -> int:
        s = self.state
        s ^= s >> 12
        s ^= (s << 25) & M64
        s ^= s >> 27
        self.state = s
        return (s * 0x2545F4914F6CDD1D) & M64

    def _uniform(self) -> float:
        return ((self._next() >> 11) + 1.0) * (1.0 / 9007199254740992.0)

    def normal(self) -> float:
        if self.spare is not None:
            v, self.spare = self.spare, None
            return v
        radius = math.sqrt(-2.0 * math.log(self._uniform()))
        angle = 6.283185307179586 * self._uniform()
        self.spare = radius * math.sin(angle)
        return radius * math.cos(angle)


def example_replica(duration: float, seed: int, dt: float = 1e-3) -> dict[str, float]:
    """The example's controlled loop in Python: same noise samples, same order, RK4."""
    dl = emitted()
    module, doc, _ = generated(1, 2)
    cs = module.complete_system({n: v["value"] for n, v in doc["parameters"].items()})
    A, B1, B2 = cs["A"], cs["B1"][:, 0], cs["B2"]
    C1, D1, C2, D = cs["C1"], cs["D1"], cs["C2"], cs["D"]
    bw = doc["actuator"]["bandwidth_hz"]
    if bw != "inf":         # the actuators' states after the plant's: x = [x; f], u = Ca f
        act = module.actuator_blocks({"actuator_bandwidth_hz": float(bw)})
        Aa, Ba, Ca = act["Aa"], act["Ba"], act["Ca"]
        n0, na = A.shape[0], Aa.shape[0]
        A = np.block([[A, B2 @ Ca], [np.zeros((na, n0)), Aa]])
        B1 = np.concatenate([B1, np.zeros(na)])
        B2 = np.vstack([np.zeros((n0, B2.shape[1])), Ba])
        force = np.hstack([np.zeros((Ca.shape[0], n0)), Ca])
        C1, C2 = np.hstack([C1, np.zeros((C1.shape[0], na))]), np.hstack([C2, np.zeros((C2.shape[0], na))])
    else:
        force = None
    n = int(duration / dt + 0.5)
    hold = int(round(dl.dt / dt))
    track, sensors = ExampleRng(seed), ExampleRng(seed ^ 0xD1B54A32D192ED03)
    sigma = math.sqrt(float(cs["W"]) / dt)
    sigma_theta = [math.sqrt(dl.weights["V"][s] / dl.dt) for s in dl.sensors]
    x, uc, xhat = np.zeros(A.shape[0]), np.zeros(B2.shape[1]), dl.initial_state()
    sum_z, sum_u = np.zeros(C2.shape[0]), np.zeros(B2.shape[1])
    feedthrough = bool(np.any(dl.Dd))

    def f(x, g, u):
        return A @ x + B1 * g + B2 @ u

    for k in range(n):
        g = sigma * track.normal()
        u = uc if force is None else force @ x              # the force acting now
        if k % hold == 0:
            if not feedthrough:
                uc = dl.output(xhat)
                if force is None:
                    u = uc
            y = C1 @ x + D1 @ u
            for i in range(len(y)):
                y[i] += sigma_theta[i] * sensors.normal()
            uc, xhat = dl.step(xhat, y)
            if force is None:
                u = uc
        z = C2 @ x + D @ u
        sum_z += z * z
        sum_u += u * u
        k1 = f(x, g, uc)
        k2 = f(x + 0.5 * dt * k1, g, uc)
        k3 = f(x + 0.5 * dt * k2, g, uc)
        k4 = f(x + dt * k3, g, uc)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    rms = np.sqrt(np.concatenate([sum_z, sum_u]) / n)
    return dict(zip(list(module.OUTPUTS["C2"]) + list(module.INPUTS["B3"]), rms))


def test_example_controlled_vehicle_equals_a_python_replica_of_its_loop(example):
    """Same track and sensor noise samples, same sample-and-hold order: to print precision."""
    got = _parse_example(run([example, "10", "7"], example.parent).stdout)["controlled"]
    want = example_replica(10.0, 7)
    assert list(got) == list(want)
    for name in want:
        assert got[name] == pytest.approx(want[name], rel=2e-6), name


def test_example_rms_matches_the_exact_stationary_rms(example):
    """300 s: controlled within 5 % of the sampled-data loop's Lyapunov RMS, passive of the
    continuous passive vehicle's."""
    from flexrail.runtime.control.discrete import sampled_data_loop
    from flexrail.runtime.plant.simulate import stationary_rms
    plant = example_plant()
    out = _parse_example(run([example, "300", "1"], example.parent).stdout)
    controlled = sampled_data_loop(plant, emitted()).stationary_rms()
    passive = stationary_rms(plant.passive_system(), plant.W)
    for name, want in controlled.items():
        if name in plant.performance:       # (its u1, u2 are the commands, the example's
            assert out["controlled"][name] == pytest.approx(want, rel=0.05), name  # forces)
    for name in plant.performance:
        assert out["passive"][name] == pytest.approx(passive[name], rel=0.05), name
    # the example's plant has the generated Padé-2 delays, not the exact ones the
    # controller was tuned for (test_exact.py judges it there): it still helps here
    assert out["controlled"]["az_center"] < out["passive"]["az_center"]
    assert out["controlled"]["pitch_acc"] < out["passive"]["pitch_acc"]


@needs_gcc
def test_a_two_mode_model_gets_its_discrete_controller_and_builds(workdir):
    """N = 2, Padé 3: a continuous design sampled at 1 ms was unstable here; designed in
    discrete time the controller stabilises its design model at 1 ms, so `generate` ships it
    and the example runs both vehicles; export-controller at 0.5 ms fits the same model."""
    from flexrail.cli import main
    dl = generated_with_controller(2, 3)[0]
    assert dl is not None and dl.dt == 1e-3
    out = workdir / "two_modes"
    assert main(["generate", "--modes", "2", "--set", "pade_order=3", "--out", str(out)]) == 0
    run(["make", "CC=gcc", "CFLAGS=-O2 -Wall -Wextra -Werror -pedantic"], out / "c")
    assert list(_parse_example(run(["./example", "1"], out / "c").stdout)) == [
        "passive", "controlled"]
    ctl = workdir / "two_modes_ctl"
    assert main(["export-controller", "--model", str(out), "--set", "modes=2", "--set",
                 "pade_order=3", "--dt", "0.0005", "--out", str(ctl)]) == 0
    shutil.copy(out / "c" / "flexrail_model.h", ctl)
    (ctl / "fits.c").write_text('#include "flexrail_model.h"\n#include "flexrail_lqg.h"\n'
                                "int main(void) { return FLEXRAIL_LQG_NY == FLEXRAIL_NY "
                                "? 0 : 1; }\n")
    run([GCC, *STRICT, "-o", "fits", "fits.c", "flexrail_lqg.c"], ctl)
    run(["./fits"], ctl)


# ---------------------------------------------------------------- the command
def test_export_controller_writes_the_files(tmp_path, capsys):
    from flexrail.cli import main
    out = tmp_path / "ctl"
    assert main(["export-controller", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert emitted().design_hash in text and "spectral radius" in text
    assert sorted(p.name for p in out.iterdir()) == ["flexrail_lqg.c", "flexrail_lqg.h"]
    for name in ("flexrail_lqg.h", "flexrail_lqg.c"):   # the same bytes as `generate` writes
        assert (out / name).read_text(encoding="utf-8") == c_files()[name]
    assert main(["export-controller", "--dt", "0.002", "--set", "lqg.R1=1e-8",
                 "--out", str(out), "--force"]) == 0
    h = (out / "flexrail_lqg.h").read_text()
    assert "#define FLEXRAIL_LQG_DT 0.002 " in h and emitted().design_hash not in h
    assert "u1 1e-08" in h


@pytest.mark.parametrize("dt", ["0", "-0.001", "nan", "inf", "abc", "0.2", ""])
def test_export_controller_bad_dt_is_one_line_and_exit_2(dt, tmp_path, capsys):
    from flexrail.cli import main
    out = tmp_path / "ctl"
    assert main(["export-controller", f"--dt={dt}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flexrail: error: parameter '--dt'"), err
    assert "[1e-06, 0.1]" in err and not out.exists()


def test_export_controller_at_20_ms_is_designed_in_discrete_time(tmp_path, capsys):
    """A continuous design sampled at 20 ms does not stabilise the vehicle (the old
    exporter refused it); designed in discrete time at 20 ms it does."""
    from flexrail.cli import main
    from flexrail.runtime.control.discrete import discretise_controller, sampled_data_loop
    _, model, plant, lqg = default_design()
    sampled = discretise_controller(lqg, 0.02, model_content_hash=model.content_hash)
    assert sampled_data_loop(plant, sampled).spectral_radius > 1.0
    out = tmp_path / "ctl"
    assert main(["export-controller", "--dt", "0.02", "--out", str(out)]) == 2
    assert "refused" in capsys.readouterr().err and not out.exists()   # (issue 19)
    assert main(["export-controller", "--dt", "0.02", "--out", str(out), "--force"]) == 0
    text = capsys.readouterr().out
    rho = float(text.split("spectral radius ")[1].split(";")[0])
    assert rho < 1.0 and (out / "flexrail_lqg.h").exists()


def test_export_controller_bad_parameter_is_one_line_and_exit_2(tmp_path, capsys):
    from flexrail.cli import main
    assert main(["export-controller", "--set", "Ks=-1", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'Ks'" in err


def test_parse_sample_time():
    from flexrail.errors import ParameterError
    from flexrail.params import parse_sample_time
    assert parse_sample_time("0.001") == 1e-3 and parse_sample_time(0.1) == 0.1
    for bad in (0, -1e-3, math.nan, math.inf, 0.1000001, True, None, "x", "1e-3s"):
        with pytest.raises(ParameterError):
            parse_sample_time(bad)


def test_controller_json_in_python_control_reproduces_the_c_controller(ccontroller, tmp_path):
    """`export-controller --json`'s discrete block, loaded as a python-control system
    (ss(A, B, C, D, dt)), gives the C controller's forces over 1e4 steps to 1e-12."""
    import control
    from flexrail.cli import main
    path = tmp_path / "c.json"
    assert main(["export-controller", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    d = doc["discrete"]
    sysd = control.ss(d["A"], d["B"], d["C"], d["D"], d["dt"])
    assert doc["sensors"] == list(emitted().sensors) and d["states"] == emitted().n_states
    rng = np.random.default_rng(2027)
    Y = rng.normal(size=(10_000, len(doc["sensors"]))) * np.array([0.45, 0.45, 2.3e-3, 2.3e-3])
    U_c, _ = ccontroller.run(Y)
    res = control.forced_response(sysd, T=np.arange(Y.shape[0]) * d["dt"], U=Y.T)
    U_pc = np.asarray(res.outputs).T
    assert np.abs(U_c - U_pc).max() <= 1e-12 * np.abs(U_pc).max()
