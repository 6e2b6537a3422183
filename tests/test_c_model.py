"""The generated C (generated/c/): it compiles cleanly, is memory-safe, and equals the Python.

The C is built in temporary folders from ``flexrail.emit.render_all`` (and from the committed
``generated/c`` where it exists): strict warnings as errors with gcc (and clang when
installed), a sanitizer build run through a small C driver, and a shared library that
ctypes loads to compare every matrix and derivative with the generated Python module.
"""

from __future__ import annotations

import copy
import ctypes
import math
import os
import re
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy import linalg

from cbuild import COMMITTED, COMPILERS, GCC, GXX, SANITIZE, STRICT, run, write_sources
from conftest import generated, generated_with_controller, same_generated_file
from test_model_vs_reference import vehicle_parameters

RTOL = 1e-12

pytestmark = pytest.mark.skipif(not GCC, reason="the C tests need gcc")


# ---------------------------------------------------------------- sources and builds
def c_sources(modes: int = 1, pade_order: int = 2) -> dict[str, str]:
    """The ``c/`` files that render_all makes for this structure, by file name."""
    files = generated(modes, pade_order)[2]
    return {rel[2:]: text for rel, text in files.items() if rel.startswith("c/")}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("c_model")


def status_codes(header_text: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in
            re.finditer(r"^#define (FLEXRAIL_OK|FLEXRAIL_E_\w+) (\d+)$", header_text, re.M)}


# ---------------------------------------------------------------- ctypes wrapper
def _ptr(a):
    return None if a is None else a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class CModel:
    """The generated C loaded with ctypes; numpy in, numpy out (row-major)."""

    def __init__(self, so: Path, module, header_text: str):
        self.lib = lib = ctypes.CDLL(str(so))
        self.module = module
        self.names = [n for n, _ in module.PARAMETERS]

        class Params(ctypes.Structure):
            _fields_ = [(n, ctypes.c_double) for n in self.names]

        self.Params = Params
        self.codes = status_codes(header_text)
        nx, nxc = len(module.STATES), len(module.COMBINED_STATES)
        nw, nu = len(module.INPUTS["B1"]), len(module.INPUTS["B3"])
        ny, nz = len(module.OUTPUTS["C1"]), len(module.OUTPUTS["C2"])
        self.nx, self.nxc, self.nw, self.nu = nx, nxc, nw, nu
        self.shapes = {
            "state_space": {"A": (nx, nx), "B1": (nx, nw), "B2": (nx, nw), "B3": (nx, nu)},
            "outputs": {"C1": (ny, nx), "D1": (ny, nu), "C2": (nz, nx), "D": (nz, nu)},
            "complete_state_space": {"A": (nxc, nxc), "B1": (nxc, 1), "B2": (nxc, nu),
                                     "W": (1,)},
            "complete_outputs": {"C1": (ny, nxc), "D1": (ny, nu), "C2": (nz, nxc),
                                 "D": (nz, nu)},
        }
        dp = ctypes.POINTER(ctypes.c_double)
        pp = ctypes.POINTER(Params)
        for name, shapes in self.shapes.items():
            fn = getattr(lib, f"flexrail_{name}")
            fn.argtypes = [pp] + [dp] * len(shapes)
            fn.restype = ctypes.c_int
        lib.flexrail_derivatives.argtypes = [pp, dp, dp, dp, dp, dp]
        lib.flexrail_derivatives.restype = ctypes.c_int
        lib.flexrail_complete_derivatives.argtypes = [pp, dp, ctypes.c_double, dp, dp]
        lib.flexrail_complete_derivatives.restype = ctypes.c_int
        lib.flexrail_params_check.argtypes = [pp]
        lib.flexrail_params_check.restype = ctypes.c_int
        lib.flexrail_params_default.argtypes = [pp]
        lib.flexrail_params_default.restype = None
        lib.flexrail_strerror.argtypes = [ctypes.c_int]
        lib.flexrail_strerror.restype = ctypes.c_char_p

    def params(self, values=None) -> "ctypes.Structure":
        p = self.Params()
        self.lib.flexrail_params_default(ctypes.byref(p))
        for k, v in (values or {}).items():
            setattr(p, k, v)
        return p

    def default_values(self) -> dict[str, float]:
        p = self.params()
        return {n: getattr(p, n) for n in self.names}

    def check(self, values) -> int:
        return self.lib.flexrail_params_check(ctypes.byref(self.params(values)))

    def strerror(self, code: int) -> str:
        return self.lib.flexrail_strerror(code).decode()

    def matrices(self, function: str, values, fill=np.nan):
        """(status, {name: array}); arrays start as ``fill`` to show what was written."""
        out = {k: np.full(s, fill) for k, s in self.shapes[function].items()}
        rc = getattr(self.lib, f"flexrail_{function}")(
            ctypes.byref(self.params(values)), *(_ptr(a) for a in out.values()))
        return rc, out

    def derivatives(self, values, x, zw, zw_dot, u, out=None):
        xdot = np.full(self.nx, np.nan) if out is None else out
        rc = self.lib.flexrail_derivatives(ctypes.byref(self.params(values)), _ptr(x),
                                           _ptr(zw), _ptr(zw_dot), _ptr(u), _ptr(xdot))
        return rc, xdot

    def complete_derivatives(self, values, x, gamma, u, out=None):
        xdot = np.full(self.nxc, np.nan) if out is None else out
        rc = self.lib.flexrail_complete_derivatives(ctypes.byref(self.params(values)), _ptr(x),
                                                    gamma, _ptr(u), _ptr(xdot))
        return rc, xdot


@lru_cache(maxsize=None)
def _shared_library(folder: str, modes: int, pade_order: int, source: str) -> CModel:
    module = generated(modes, pade_order)[0]
    build = Path(folder) / f"so_{source}_{modes}_{pade_order}"
    if source == "committed":
        build.mkdir(parents=True, exist_ok=True)
        for f in COMMITTED.iterdir():
            shutil.copy(f, build / f.name)
    else:
        write_sources(c_sources(modes, pade_order), build)
    run([GCC, *STRICT, "-O2", "-fPIC", "-shared", "-o", "libflexrail_model.so",
         "flexrail_model.c", "-lm"], build)
    return CModel(build / "libflexrail_model.so", module,
                  (build / "flexrail_model.h").read_text())


@pytest.fixture(scope="module")
def cmodel(workdir):
    """CModel for a structure (and source: the in-process render or the committed files)."""
    def get(modes: int = 1, pade_order: int = 2, source: str = "render") -> CModel:
        if source == "committed" and not (COMMITTED / "flexrail_model.c").exists():
            pytest.skip("generated/c is not committed yet (run `flexrail generate`)")
        return _shared_library(str(workdir), modes, pade_order, source)
    return get


# ---------------------------------------------------------------- comparisons
def assert_close(name, got, want, tol=RTOL):
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert got.shape == want.shape, f"{name}: shape {got.shape} != {want.shape}"
    assert np.all(np.isfinite(got)), f"{name}: an entry was not written (NaN left)"
    scale = max(float(np.max(np.abs(want))), 1e-300)
    err = float(np.max(np.abs(got - want))) / scale
    assert err <= tol, f"{name}: max error {err:.3e} relative to the largest entry"


def assert_sum_close(name, got, want, magnitude, tol=RTOL):
    """Elementwise, relative to the sum of |terms| (rounding of a sum, not of its result)."""
    err = np.abs(np.asarray(got) - np.asarray(want))
    bound = tol * (np.asarray(magnitude) + 1e-300)
    bad = np.flatnonzero(err > bound)
    assert bad.size == 0, (f"{name}: rows {bad.tolist()} differ: "
                           f"{(err[bad] / np.asarray(magnitude)[bad]).tolist()}")


def compare_all(m: CModel, values, label: str, rng: np.random.Generator):
    """Every matrix and both derivatives of the C against the generated Python."""
    py = m.module.state_space(values)
    for fn in ("state_space", "outputs"):
        rc, got = m.matrices(fn, values)
        assert rc == 0, f"{label}: flexrail_{fn} returned {rc}: {m.strerror(rc)}"
        for key, arr in got.items():
            assert_close(f"{label} {fn} {key}", arr, py[key])
    pc = m.module.complete_system(values)
    for fn in ("complete_state_space", "complete_outputs"):
        rc, got = m.matrices(fn, values)
        assert rc == 0, f"{label}: flexrail_{fn} returned {rc}: {m.strerror(rc)}"
        for key, arr in got.items():
            want = [pc["W"]] if key == "W" else pc[key]
            assert_close(f"{label} {fn} {key}", arr, want)

    x = rng.normal(size=m.nx) * 1e-2
    zw, zwd = rng.normal(size=m.nw) * 1e-3, rng.normal(size=m.nw) * 1e-2
    u = rng.normal(size=m.nu) * 1e4
    rc, xdot = m.derivatives(values, x, zw, zwd, u)
    assert rc == 0
    A, B1, B2, B3 = (py[k] for k in ("A", "B1", "B2", "B3"))
    want = A @ x + B1 @ zwd + B2 @ zw + B3 @ u
    mag = np.abs(A) @ np.abs(x) + np.abs(B1) @ np.abs(zwd) + np.abs(B2) @ np.abs(zw) \
        + np.abs(B3) @ np.abs(u)
    assert_sum_close(f"{label} derivatives", xdot, want, mag)

    xc = rng.normal(size=m.nxc) * 1e-2
    gamma = float(rng.normal()) * 1e-2
    rc, xcdot = m.complete_derivatives(values, xc, gamma, u)
    assert rc == 0
    A, B1, B2 = (pc[k] for k in ("A", "B1", "B2"))
    want = A @ xc + B1[:, 0] * gamma + B2 @ u
    mag = np.abs(A) @ np.abs(xc) + np.abs(B1[:, 0]) * abs(gamma) + np.abs(B2) @ np.abs(u)
    assert_sum_close(f"{label} complete derivatives", xcdot, want, mag)


# ---------------------------------------------------------------- compiling
@pytest.mark.parametrize("compiler", COMPILERS)
def test_generated_c_compiles_with_strict_warnings_as_errors(compiler, workdir):
    cc = shutil.which(compiler)
    build = write_sources(c_sources(), workdir / f"strict_{compiler}")
    (build / "driver.c").write_text(DRIVER)
    for src in ("flexrail_model.c", "example_main.c", "driver.c"):
        run([cc, *STRICT, "-O2", "-c", src, "-o", src.replace(".c", ".o")], build)
    # the internal real type can be changed without a warning
    run([cc, *STRICT, "-Wshadow", '-DFLEXRAIL_REAL=long double', "-c", "flexrail_model.c",
         "-o", "flexrail_model_ld.o"], build)
    # the default (GNU) dialect declares more of <math.h>: no shadowing there either
    run([cc, "-Wall", "-Wextra", "-Wshadow", "-Werror", "-c", "flexrail_model.c",
         "-o", "flexrail_model_gnu.o"], build)


@pytest.mark.skipif(not GXX, reason="no g++")
def test_header_compiles_as_cxx_with_c_linkage(workdir):
    build = write_sources(c_sources(), workdir / "cxx")
    (build / "use.cpp").write_text(
        '#include "flexrail_model.h"\n'
        "int main() { flexrail_params p; flexrail_params_default(&p);\n"
        "  double A[FLEXRAIL_NX * FLEXRAIL_NX];\n"
        "  return flexrail_state_space(&p, A, 0, 0, 0) == FLEXRAIL_OK ? 0 : 1; }\n")
    run([GCC, *STRICT, "-O1", "-c", "flexrail_model.c"], build)
    run([GXX, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "use.cpp",
         "flexrail_model.o", "-o", "use", "-lm"], build)
    run(["./use"], build)


def test_sanitized_driver_runs_clean_and_matches_python(workdir):
    """ASan + UBSan: every function, NULL handling, aliasing, errors that write nothing."""
    build = write_sources(c_sources(), workdir / "sanitize")
    (build / "driver.c").write_text(DRIVER)
    run([GCC, *STRICT, *SANITIZE, "-o", "driver", "driver.c", "flexrail_model.c", "-lm"], build)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    proc = run(["./driver"], build, env=env)
    assert proc.stdout.rstrip().endswith("driver: ok"), proc.stdout[-2000:]
    assert "runtime error" not in proc.stderr, proc.stderr

    module, _, _ = generated(1, 2)
    values = {n: v["value"] for n, v in generated(1, 2)[1]["parameters"].items()}
    py = module.state_space(values)
    pc = module.complete_system(values)
    seen = set()
    for line in proc.stdout.splitlines():
        parts = line.split()
        if parts[0] in ("vehicle", "complete"):
            system, key, rows, cols = parts[0], parts[1], int(parts[2]), int(parts[3])
            got = np.array([float(v) for v in parts[4:]]).reshape(rows, cols)
            want = (py if system == "vehicle" else pc)[key]
            if key == "W":
                want = [[pc["W"]]]
            assert_close(f"sanitized {system} {key}", got, want)
            seen.add((system, key))
        elif parts[0] == "names":
            table, names = parts[1], parts[2:]
            expected = {"state_names": module.STATES, "z_names": module.OUTPUTS["C2"],
                        "y_names": module.OUTPUTS["C1"], "u_names": module.INPUTS["B3"],
                        "zw_names": module.INPUTS["B2"], "zw_dot_names": module.INPUTS["B1"],
                        "complete_state_names": module.COMBINED_STATES,
                        "param_names": tuple(n for n, _ in module.PARAMETERS),
                        "param_units": tuple(u.replace(" ", "_") for _, u in module.PARAMETERS)}
            assert tuple(names) == tuple(expected[table]), table
            seen.add(("names", table))
    assert len(seen) == 8 + 8 + 9, sorted(seen)


# ---------------------------------------------------------------- numbers
@pytest.mark.parametrize("source", ["render", "committed"])
def test_c_matrices_and_derivatives_equal_python_at_the_defaults(cmodel, source):
    m = cmodel(1, 2, source)
    defaults = m.default_values()
    _, doc, _ = generated(1, 2)
    assert defaults == {k: v["value"] for k, v in doc["parameters"].items()}
    assert m.check(defaults) == 0
    compare_all(m, defaults, f"defaults ({source})", np.random.default_rng(1))


@pytest.mark.parametrize("modes,pade_order", [(2, 3), (1, 1)])
def test_c_equals_python_for_other_structures(cmodel, modes, pade_order):
    m = cmodel(modes, pade_order)
    assert m.nx == 12 + 2 * modes
    compare_all(m, m.default_values(), f"N={modes}, pade={pade_order}",
                np.random.default_rng(modes))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vehicle_parameters(), st.integers(0, 2**32 - 1))
def test_c_equals_python_for_random_valid_parameters(cmodel, p, seed):
    m = cmodel(1, 2)
    assert m.check(p) == 0, m.strerror(m.check(p))
    compare_all(m, p, "random", np.random.default_rng(seed))


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vehicle_parameters(), st.integers(0, 2**32 - 1))
def test_c_equals_python_for_random_parameters_two_modes(cmodel, p, seed):
    m = cmodel(2, 3)
    compare_all(m, p, "random N=2", np.random.default_rng(seed))


def test_derivatives_allow_in_place_output_and_null_u(cmodel):
    m = cmodel()
    values = m.default_values()
    rng = np.random.default_rng(7)
    x, zw, zwd = rng.normal(size=m.nx), rng.normal(size=m.nw), rng.normal(size=m.nw)
    _, want = m.derivatives(values, x, zw, zwd, np.zeros(m.nu))
    _, got = m.derivatives(values, x, zw, zwd, None)
    np.testing.assert_array_equal(got, want)
    buf = x.copy()
    m.derivatives(values, buf, zw, zwd, None, out=buf)
    np.testing.assert_array_equal(buf, want)
    xc = rng.normal(size=m.nxc)
    _, want = m.complete_derivatives(values, xc, 0.3, None)
    buf = xc.copy()
    m.complete_derivatives(values, buf, 0.3, None, out=buf)
    np.testing.assert_array_equal(buf, want)


# ---------------------------------------------------------------- parameter checks
def _bad_values(spec_low: float, spec_high: float):
    return [math.nan, math.inf, -math.inf, -0.0, 0.0, -spec_low,
            math.nextafter(spec_low, -math.inf), math.nextafter(spec_high, math.inf)]


def test_params_check_names_each_bad_field_with_its_own_code(cmodel):
    """DESIGN.md "Errors": NaN, non-positive mass/stiffness/length, speed <= 0, ..."""
    from flexrail.errors import ParameterError
    from flexrail.params import _check_vehicle, check_symbol_values

    m = cmodel()
    specs = {p["name"]: p for p in _context_parameters()}
    defaults = m.default_values()
    seen_codes = set()
    for name in m.names:
        code = m.codes[f"FLEXRAIL_E_{name.upper()}"]
        assert code not in seen_codes
        seen_codes.add(code)
        message = m.strerror(code)
        assert f"'{name}'" in message and "must be" in message, message
        for bad in _bad_values(specs[name]["low"], specs[name]["high"]):
            values = dict(defaults, **{name: bad})
            assert m.check(values) == code, f"{name} = {bad}: got {m.check(values)}"
            if specs[name]["group"] == "vehicle":
                with pytest.raises(ParameterError) as err:
                    _check_vehicle({k: values[k] for k in defaults if specs[k]["group"] ==
                                    "vehicle"})
                assert err.value.name == name
        for bound in ("low", "high"):       # both bounds are inclusive
            values = dict(defaults, **{name: specs[name][bound]})
            try:
                check_symbol_values(values)
                python_ok = True
            except ParameterError as exc:    # a bound of L, Lb, Lw may break the geometry
                python_ok = False
                assert exc.name in ("Lb", "Lw"), (name, bound, exc)
            assert (m.check(values) == 0) == python_ok, (name, bound)
    vehicle = {k: v for k, v in defaults.items() if specs[k]["group"] == "vehicle"}
    for field, values, code in (
            ("Lb", dict(defaults, Lb=defaults["L"] / 2), "FLEXRAIL_E_LB_GEOMETRY"),
            ("Lb", dict(defaults, Lb=defaults["L"]), "FLEXRAIL_E_LB_GEOMETRY"),
            ("Lw", dict(defaults, Lw=defaults["Lb"]), "FLEXRAIL_E_LW_GEOMETRY"),
            ("Lw", dict(defaults, Lb=5.0, Lw=6.0), "FLEXRAIL_E_LW_GEOMETRY")):
        assert m.check(values) == m.codes[code], (field, values[field])
        assert f"'{field}'" in m.strerror(m.codes[code])
        with pytest.raises(ParameterError) as err:
            _check_vehicle({k: values[k] for k in vehicle})
        assert err.value.name == field
    ok = dict(defaults, Lb=math.nextafter(defaults["L"] / 2, 0.0))
    assert m.check(ok) == 0
    assert len(set(m.codes.values())) == len(m.codes)
    assert m.strerror(0) and m.strerror(-1) == m.strerror(10_000) == "unknown flexrail status code"


def test_functions_return_the_check_code_and_write_nothing(cmodel):
    m = cmodel()
    defaults = m.default_values()
    bad = dict(defaults, Ks=-1.0)
    for fn in m.shapes:
        rc, out = m.matrices(fn, bad, fill=42.0)
        assert rc == m.codes["FLEXRAIL_E_KS"], fn
        assert all(np.all(a == 42.0) for a in out.values()), f"{fn} wrote on error"
    x = np.ones(m.nx)
    xdot = np.full(m.nx, 42.0)
    rc, _ = m.derivatives(bad, x, np.ones(m.nw), np.ones(m.nw), None, out=xdot)
    assert rc == m.codes["FLEXRAIL_E_KS"] and np.all(xdot == 42.0)
    # the vehicle functions read no track parameter; the complete system checks them
    no_track = dict(defaults, V=math.nan)
    assert m.matrices("state_space", no_track)[0] == 0
    assert m.matrices("outputs", no_track)[0] == 0
    assert m.matrices("complete_state_space", no_track)[0] == m.codes["FLEXRAIL_E_V"]
    assert m.matrices("complete_outputs", no_track)[0] == m.codes["FLEXRAIL_E_V"]


# ---------------------------------------------------------------- the example
def _lyapunov_rms():
    module, doc, _ = generated(1, 2)
    values = {n: v["value"] for n, v in doc["parameters"].items()}
    cs = module.complete_system(values)
    P = linalg.solve_continuous_lyapunov(cs["A"], -cs["W"] * cs["B1"] @ cs["B1"].T)
    return dict(zip(module.OUTPUTS["C2"], np.sqrt(np.diag(cs["C2"] @ P @ cs["C2"].T))))


def _parse_example(stdout: str) -> dict[str, dict[str, float]]:
    """The example's lines ``case signal rms`` as {case: {signal: rms}} (in print order)."""
    rows = [line.split() for line in stdout.splitlines() if line and not line.startswith("#")]
    assert all(len(r) == 3 for r in rows), stdout
    out: dict[str, dict[str, float]] = {}
    for case, name, value in rows:
        out.setdefault(case, {})[name] = float(value)
    return out


@pytest.mark.parametrize("compiler", COMPILERS)
def test_example_builds_with_make_and_its_passive_rms_matches_lyapunov(compiler, workdir):
    build = write_sources(c_sources(), workdir / f"make_{compiler}")
    run(["make", f"CC={compiler}", "CFLAGS=-O2 -Wall -Wextra -Werror -pedantic"], build)
    assert (build / "libflexrail_model.a").exists()
    got = _parse_example(run(["./example"], build).stdout)["passive"]
    want = _lyapunov_rms()
    assert list(got) == list(want) + list(generated(1, 2)[0].INPUTS["B3"])
    for name in want:
        assert got[name] == pytest.approx(want[name], rel=0.05), name


@pytest.mark.skipif(not shutil.which("cmake"), reason="no cmake")
def test_example_builds_with_cmake(workdir):
    src = write_sources(c_sources(), workdir / "cmake_src")
    build = workdir / "cmake_build"
    run(["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"], workdir)
    run(["cmake", "--build", str(build)], workdir)
    got = _parse_example(run([str(build / "example"), "2", "3"], build).stdout)["passive"]
    module = generated(1, 2)[0]
    assert list(got) == list(module.OUTPUTS["C2"]) + list(module.INPUTS["B3"])


# ---------------------------------------------------------------- generation
@lru_cache(maxsize=None)
def _default_context():
    from flexrail.derive.model import build_model
    from flexrail.params import load_parameters
    return build_model(load_parameters()).to_context()


def _context_parameters():
    return _default_context()["parameters"]


def test_c_regeneration_is_byte_identical():
    from flexrail.emit import c
    ctx = _default_context()
    first, second = c.render(copy.deepcopy(ctx)), c.render(copy.deepcopy(ctx))
    assert first == second
    assert {f"c/{k}": v for k, v in c_sources().items()} == first   # a second derivation
    assert set(first) == {"c/flexrail_model.h", "c/flexrail_model.c", "c/CMakeLists.txt",
                          "c/Makefile", "c/example_main.c"}


def test_committed_generated_c_is_current():
    if not (COMMITTED / "flexrail_model.c").exists():
        pytest.skip("generated/c is not committed yet (run `flexrail generate`)")
    files = generated_with_controller()[1]      # what `flexrail generate` writes
    for name, text in {rel[2:]: v for rel, v in files.items() if rel.startswith("c/")}.items():
        assert same_generated_file(f"c/{name}", (COMMITTED / name).read_text(encoding="utf-8"),
                                   text), \
            f"generated/c/{name} differs from a fresh render: run `flexrail generate`"


def test_every_c_file_starts_with_the_generated_header():
    from flexrail.emit import header
    ctx = _default_context()
    for name, text in c_sources().items():
        comment = "# " if name in ("Makefile", "CMakeLists.txt") else "// "
        assert text.splitlines()[0] == header(ctx, comment=comment), name
        assert "MIT" in text, f"{name} does not state its licence"
        assert "/work" not in text and "/tmp" not in text, f"{name} has an absolute path"


def test_model_library_uses_only_math_h_and_stddef_h():
    for name in ("flexrail_model.h", "flexrail_model.c"):
        includes = re.findall(r"^#include\s*[<\"]([^>\"]+)", c_sources()[name], re.M)
        assert set(includes) <= {"math.h", "stddef.h", "flexrail_model.h"}, (name, includes)
        assert "malloc" not in c_sources()[name]


def test_emitter_rejects_undeclared_and_colliding_names():
    from flexrail.emit import c
    from flexrail.errors import FlexrailError
    ctx = copy.deepcopy(_default_context())
    ctx["vehicle"]["code"]["c"]["temporaries"].append({"name": "t_extra", "code": "Mb*zeta9"})
    with pytest.raises(FlexrailError, match="zeta9"):
        c.render(ctx)
    ctx = copy.deepcopy(_default_context())
    ctx["vehicle"]["code"]["c"]["temporaries"].insert(0, {"name": "gamma", "code": "Mb"})
    with pytest.raises(FlexrailError, match="gamma"):
        c.render(ctx)


def test_derivatives_touch_only_non_zero_entries():
    from flexrail.emit import c
    model = c.c_model(_default_context())
    rows = model["functions"]["derivatives"]["rows"]
    n_terms = sum(r["expr"].count("[") for r in rows)
    n_entries = sum(len(m["entries"]) for m in _default_context()["vehicle"]["code"]["c"]
                    ["matrices"] if m["name"] in ("A", "B1", "B2", "B3"))
    assert n_terms == n_entries


# ---------------------------------------------------------------- the C test driver
DRIVER = r"""
/* Test driver for the sanitizer build: runs every function of flexrail_model.h. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "flexrail_model.h"

#define CHECK(cond) do { if (!(cond)) { \
    fprintf(stderr, "driver: check failed: %s (line %d)\n", #cond, __LINE__); \
    return 1; } } while (0)

static void print_matrix(const char *sys, const char *name, const double *m, int rows,
                         int cols)
{
    int k;
    printf("%s %s %d %d", sys, name, rows, cols);
    for (k = 0; k < rows * cols; ++k) {
        printf(" %.17g", m[k]);
    }
    printf("\n");
}

static void print_names(const char *table, const char *const *names, int n)
{
    int k, c;
    printf("names %s", table);
    for (k = 0; k < n; ++k) {
        printf(" ");
        for (c = 0; names[k][c] != '\0'; ++c) {
            putchar(names[k][c] == ' ' ? '_' : names[k][c]);
        }
    }
    printf("\n");
}

static void fill(double *a, int n, double v)
{
    int k;
    for (k = 0; k < n; ++k) {
        a[k] = v;
    }
}

static int all_equal(const double *a, int n, double v)
{
    int k;
    for (k = 0; k < n; ++k) {
        if (a[k] != v) {
            return 0;
        }
    }
    return 1;
}

enum { NX = FLEXRAIL_NX, NXC = FLEXRAIL_NXC, NU = FLEXRAIL_NU, NW = FLEXRAIL_NW,
       NY = FLEXRAIL_NY, NZ = FLEXRAIL_NZ, NG = FLEXRAIL_NGAMMA };

int main(void)
{
    flexrail_params p, bad;
    double A[NX * NX], B1[NX * NW], B2[NX * NW], B3[NX * NU];
    double C1[NY * NX], D1[NY * NU], C2[NZ * NX], D[NZ * NU];
    double Ac[NXC * NXC], B1c[NXC * NG], B2c[NXC * NU];
    double C1c[NY * NXC], D1c[NY * NU], C2c[NZ * NXC], Dc[NZ * NU], W = NAN;
    double x[NX], zw[NW], zwd[NW], u[NU], u0[NU] = {0.0}, xdot[NX], buf[NXC];
    double xc[NXC], xcdot[NXC], xcdot0[NXC];
    int k;

    CHECK(sizeof(flexrail_params) == FLEXRAIL_N_PARAMS * sizeof(double));
    flexrail_params_default(&p);
    CHECK(flexrail_params_check(&p) == FLEXRAIL_OK);

    fill(A, NX * NX, NAN); fill(B1, NX * NW, NAN); fill(B2, NX * NW, NAN);
    fill(B3, NX * NU, NAN);
    CHECK(flexrail_state_space(&p, A, B1, B2, B3) == FLEXRAIL_OK);
    CHECK(flexrail_outputs(&p, C1, D1, C2, D) == FLEXRAIL_OK);
    CHECK(flexrail_complete_state_space(&p, Ac, B1c, B2c, &W) == FLEXRAIL_OK);
    CHECK(flexrail_complete_outputs(&p, C1c, D1c, C2c, Dc) == FLEXRAIL_OK);
    print_matrix("vehicle", "A", A, NX, NX);
    print_matrix("vehicle", "B1", B1, NX, NW);
    print_matrix("vehicle", "B2", B2, NX, NW);
    print_matrix("vehicle", "B3", B3, NX, NU);
    print_matrix("vehicle", "C1", C1, NY, NX);
    print_matrix("vehicle", "D1", D1, NY, NU);
    print_matrix("vehicle", "C2", C2, NZ, NX);
    print_matrix("vehicle", "D", D, NZ, NU);
    print_matrix("complete", "A", Ac, NXC, NXC);
    print_matrix("complete", "B1", B1c, NXC, NG);
    print_matrix("complete", "B2", B2c, NXC, NU);
    print_matrix("complete", "W", &W, 1, 1);
    print_matrix("complete", "C1", C1c, NY, NXC);
    print_matrix("complete", "D1", D1c, NY, NU);
    print_matrix("complete", "C2", C2c, NZ, NXC);
    print_matrix("complete", "D", Dc, NZ, NU);
    print_names("param_names", flexrail_param_names, FLEXRAIL_N_PARAMS);
    print_names("param_units", flexrail_param_units, FLEXRAIL_N_PARAMS);
    print_names("state_names", flexrail_state_names, NX);
    print_names("zw_dot_names", flexrail_zw_dot_names, NW);
    print_names("zw_names", flexrail_zw_names, NW);
    print_names("u_names", flexrail_u_names, NU);
    print_names("y_names", flexrail_y_names, NY);
    print_names("z_names", flexrail_z_names, NZ);
    print_names("complete_state_names", flexrail_complete_state_names, NXC);

    /* derivatives: in place, and u == NULL is u = 0 */
    for (k = 0; k < NX; ++k) x[k] = 1e-2 * sin(1.0 + k);
    for (k = 0; k < NW; ++k) { zw[k] = 1e-3 * cos((double)k); zwd[k] = 1e-2 * sin(2.0 * k); }
    for (k = 0; k < NU; ++k) u[k] = 1e3 * (k + 1);
    for (k = 0; k < NXC; ++k) xc[k] = 1e-2 * cos(0.5 * k);
    CHECK(flexrail_derivatives(&p, x, zw, zwd, u, xdot) == FLEXRAIL_OK);
    memcpy(buf, x, sizeof x);
    CHECK(flexrail_derivatives(&p, buf, zw, zwd, u, buf) == FLEXRAIL_OK);
    CHECK(memcmp(buf, xdot, sizeof xdot) == 0);
    CHECK(flexrail_derivatives(&p, x, zw, zwd, u0, xdot) == FLEXRAIL_OK);
    CHECK(flexrail_derivatives(&p, x, zw, zwd, NULL, buf) == FLEXRAIL_OK);
    CHECK(memcmp(buf, xdot, sizeof xdot) == 0);
    CHECK(flexrail_complete_derivatives(&p, xc, 0.25, u, xcdot) == FLEXRAIL_OK);
    memcpy(buf, xc, sizeof xc);
    CHECK(flexrail_complete_derivatives(&p, buf, 0.25, u, buf) == FLEXRAIL_OK);
    CHECK(memcmp(buf, xcdot, sizeof xcdot) == 0);
    CHECK(flexrail_complete_derivatives(&p, xc, 0.25, NULL, xcdot0) == FLEXRAIL_OK);
    CHECK(flexrail_complete_derivatives(&p, xc, 0.25, u0, xcdot) == FLEXRAIL_OK);
    CHECK(memcmp(xcdot0, xcdot, sizeof xcdot) == 0);

    /* NULL: p and inputs are required, matrix outputs may be skipped */
    CHECK(flexrail_params_check(NULL) == FLEXRAIL_E_NULL);
    CHECK(flexrail_state_space(NULL, A, B1, B2, B3) == FLEXRAIL_E_NULL);
    CHECK(flexrail_complete_outputs(NULL, C1c, D1c, C2c, Dc) == FLEXRAIL_E_NULL);
    CHECK(flexrail_state_space(&p, NULL, NULL, NULL, NULL) == FLEXRAIL_OK);
    CHECK(flexrail_complete_state_space(&p, NULL, NULL, NULL, NULL) == FLEXRAIL_OK);
    CHECK(flexrail_derivatives(&p, NULL, zw, zwd, u, xdot) == FLEXRAIL_E_NULL);
    CHECK(flexrail_derivatives(&p, x, zw, zwd, u, NULL) == FLEXRAIL_E_NULL);
    CHECK(flexrail_complete_derivatives(&p, NULL, 0.0, u, xcdot) == FLEXRAIL_E_NULL);
    flexrail_params_default(NULL);

    /* a bad parameter: its code, and nothing written */
    bad = p;
    bad.Mb = NAN;
    fill(A, NX * NX, 42.0);
    fill(xdot, NX, 42.0);
    CHECK(flexrail_state_space(&bad, A, NULL, NULL, NULL) == FLEXRAIL_E_MB);
    CHECK(all_equal(A, NX * NX, 42.0));
    CHECK(flexrail_derivatives(&bad, x, zw, zwd, u, xdot) == FLEXRAIL_E_MB);
    CHECK(all_equal(xdot, NX, 42.0));
    bad = p;
    bad.Lb = p.L / 2.0;
    CHECK(flexrail_params_check(&bad) == FLEXRAIL_E_LB_GEOMETRY);
    bad = p;
    bad.V = 0.0;
    CHECK(flexrail_state_space(&bad, A, B1, B2, B3) == FLEXRAIL_OK);
    CHECK(flexrail_complete_derivatives(&bad, xc, 0.0, u, xcdot) == FLEXRAIL_E_V);
    for (k = 0; k < FLEXRAIL_N_STATUS; ++k) {
        CHECK(flexrail_strerror(k) != NULL && flexrail_strerror(k)[0] != '\0');
    }
    CHECK(strcmp(flexrail_strerror(-1), "unknown flexrail status code") == 0);
    CHECK(strcmp(flexrail_strerror(FLEXRAIL_N_STATUS), "unknown flexrail status code") == 0);
    printf("driver: ok\n");
    return 0;
}
"""
