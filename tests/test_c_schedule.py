"""The scheduled family in C (emit/c_schedule.py, ``NAME_lqg_schedule.{h,c}``), on the small
family of conftest: compiled with gcc -std=c99 -Wall -Wextra -Werror -pedantic (alone, and
linked with the shipped ``flexrail_lqg.c``), loaded with ctypes; the blended matrices it
puts into the state at random (speed, payload) points against a bilinear blend of the
nodes written out here (1e-12), a few steps against the Python family's 1 ms controller
in the A, B, C, D form (u = C x + D y, x+ = A x + B y) to 1e-12, a reschedule that keeps
the state, and the statuses for clamped, NaN/inf and unscheduled use."""

from __future__ import annotations

import ctypes
import math
import re
import shutil

import numpy as np
import pytest

import os

from cbuild import COMMITTED, GCC, SANITIZE, STRICT, run, write_sources
from flexrail import __version__
from flexrail.emit import c_schedule
from flexrail.runtime.control.export import schedule_context
from flexrail.runtime.control.schedule_file import family_document

pytestmark = pytest.mark.skipif(not GCC, reason="the C tests need gcc")
KEYS = ("Phi", "Gu", "C1", "K", "M")


def _files(fam, model, prefix="flexrail"):
    dh = family_document(fam, {})["design"]["design_hash"]
    files = c_schedule.render(schedule_context(fam, model.content_hash, __version__, dh),
                              prefix)
    return {rel.split("/", 1)[1]: text for rel, text in files.items()}


class CSchedule:
    def __init__(self, so, fam):
        self.lib = lib = ctypes.CDLL(str(so))
        nx, ny, nu = len(fam.states), len(fam.sensors), len(fam.actuators)
        self.nx, self.ny, self.nu = nx, ny, nu
        d = ctypes.c_double

        class State(ctypes.Structure):
            _fields_ = [("xhat", d * nx), ("uprev", d * nu), ("Phi", d * (nx * nx)),
                        ("Gu", d * (nx * nu)),
                        ("C1", d * (ny * nx)), ("K", d * (nu * nx)), ("M", d * (nx * ny)),
                        ("speed_kmh", d), ("payload", d), ("scheduled", ctypes.c_int)]
        self.State = State
        sp, dp = ctypes.POINTER(State), ctypes.POINTER(d)
        lib.flexrail_lqg_schedule_init.argtypes = [sp]
        lib.flexrail_lqg_schedule_init.restype = None
        lib.flexrail_lqg_schedule.argtypes = [sp, d, d]
        lib.flexrail_lqg_schedule.restype = ctypes.c_int
        lib.flexrail_lqg_schedule_step.argtypes = [sp, dp, dp]
        lib.flexrail_lqg_schedule_step.restype = ctypes.c_int
        self.shapes = {"Phi": (nx, nx), "Gu": (nx, nu), "C1": (ny, nx), "K": (nu, nx),
                       "M": (nx, ny)}

    def new(self):
        s = self.State()
        self.lib.flexrail_lqg_schedule_init(ctypes.byref(s))
        return s

    def schedule(self, s, speed_mps, payload) -> int:
        return self.lib.flexrail_lqg_schedule(ctypes.byref(s), speed_mps, payload)

    def matrices(self, s):
        return {k: np.array(getattr(s, k)).reshape(self.shapes[k]) for k in KEYS}

    def step(self, s, y):
        y = np.ascontiguousarray(y, dtype=float)
        u = np.zeros(self.nu)
        dp = ctypes.POINTER(ctypes.c_double)
        st = self.lib.flexrail_lqg_schedule_step(ctypes.byref(s), y.ctypes.data_as(dp),
                                                 u.ctypes.data_as(dp))
        return st, u


@pytest.fixture(scope="module")
def csched(small_family, tmp_path_factory):
    _, model, fam = small_family
    folder = write_sources(_files(fam, model), tmp_path_factory.mktemp("c_schedule"))
    run([GCC, *STRICT, "-O2", "-fPIC", "-shared", "flexrail_lqg_schedule.c", "-o",
         "libsched.so"], folder)
    return CSchedule(folder / "libsched.so", fam), folder


def _hand_blend(fam, v_kmh, p):
    """Bilinear weights written out here (clamped), summed over the nodes' matrices."""
    def axis_weights(axis, x):
        x = min(max(x, axis[0]), axis[-1])
        out = np.zeros(len(axis))
        for i in range(len(axis) - 1):
            if axis[i] <= x <= axis[i + 1]:
                t = (x - axis[i]) / (axis[i + 1] - axis[i])
                out[:] = 0.0
                out[i], out[i + 1] = 1.0 - t, t
        return out
    ws, wp = axis_weights(fam.speeds_kmh, v_kmh), axis_weights(fam.payloads, p)
    return {k: sum(ws[i] * wp[j] * getattr(fam.node(i, j).discrete, k)
                   for i in range(len(ws)) for j in range(len(wp))) for k in KEYS}


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_the_c_compiles_strictly_alone_and_beside_the_shipped_controller(csched, tmp_path):
    _, folder = csched
    for name in ("flexrail_lqg.c", "flexrail_lqg.h"):
        (folder / name).write_text((COMMITTED / name).read_text())
    run([GCC, *STRICT, "-O2", "-fPIC", "-c", "flexrail_lqg_schedule.c", "-o", "s.o"], folder)
    run([GCC, *STRICT, "-O2", "-fPIC", "-c", "flexrail_lqg.c", "-o", "f.o"], folder)
    run([GCC, "-shared", "s.o", "f.o", "-o", "both.so"], folder)
    objdump = shutil.which("objdump")
    if objdump:      # as test_c_controller: every global carries the prefix, nothing writable
        run([GCC, *STRICT, "-O2", "-c", "flexrail_lqg_schedule.c", "-o", "n.o"], folder)
        table = run([objdump, "-t", "n.o"], folder).stdout
        symbols = [line.split() for line in table.splitlines()
                   if re.match(r"^[0-9a-f]+ ", line) and " g " in line and "*UND*" not in line]
        assert symbols and all(x[-1].startswith("flexrail_lqg_schedule") for x in symbols)
        assert {x[-3] for x in symbols} <= {".text", ".rodata", ".data.rel.ro.local",
                                             ".data.rel.ro"}, symbols
        assert not re.search(r"\s\.(data|bss)\s", table), table
    if shutil.which("g++"):
        (folder / "user.cpp").write_text(
            '#include "flexrail_lqg_schedule.h"\nint main() {\n'
            "    static flexrail_lqg_schedule_state s;\n    double y[4] = {0.1}, u[2];\n"
            "    flexrail_lqg_schedule_init(&s);\n"
            "    if (flexrail_lqg_schedule(&s, 80.0, 0.5) != FLEXRAIL_LQG_SCHEDULE_OK) return 1;\n"
            "    return flexrail_lqg_schedule_step(&s, y, u);\n}\n")
        run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o", "user",
             "user.cpp", "n.o"], folder)
        run(["./user"], folder)
    text = (folder / "flexrail_lqg_schedule.h").read_text()
    assert "speed (km/h):   280, 320" in text and "payload" in text
    assert "current-estimator-bilinear" in text and "speed-major" in text
    assert "malloc" not in (folder / "flexrail_lqg_schedule.c").read_text()
    assert "static const double flexrail_lqg_schedule_Phi[" in (
        folder / "flexrail_lqg_schedule.c").read_text()


def test_c_blend_equals_the_hand_blend_at_random_points(csched, small_family):
    c, _ = csched
    fam = small_family[2]
    rng = np.random.default_rng(18)
    worst = 0.0
    pts = [(rng.uniform(270.0, 330.0) / 3.6, rng.uniform(-0.1, 1.1)) for _ in range(25)]
    pts += [(280.0 / 3.6, 0.0), (320.0 / 3.6, 1.0), (300.0 / 3.6, 0.5)]
    for v, p in pts:
        s = c.new()
        st = c.schedule(s, v, p)
        v_kmh = v * 3.6
        inside = 280.0 <= v_kmh <= 320.0 and 0.0 <= p <= 1.0
        assert st == (0 if inside else 1), (v_kmh, p)
        got, want = c.matrices(s), _hand_blend(fam, v_kmh, p)
        py = fam.discrete_matrices(v_kmh, p)
        for k in KEYS:
            worst = max(worst, _rel(got[k], want[k]))
            assert _rel(got[k], want[k]) <= 1e-12, (k, v_kmh, p)
            assert _rel(got[k], py[k]) <= 1e-12
    print(f"C blend vs hand blend: worst relative difference {worst:.2e}")


def test_c_steps_equal_the_python_scheduled_controller(csched, small_family):
    """Five steps at each of three random points, then a reschedule at another point with
    the state kept; Python: the family's discrete controller in A, B, C, D form (the
    80 Hz command roll-off of the preset's weights included: its two states are C's
    uprev)."""
    assert small_family[2].rolloff_hz == 80.0
    c, _ = csched
    fam = small_family[2]
    rng = np.random.default_rng(7)
    yscale = np.array([0.3, 0.3, 0.005, 0.005])
    worst = 0.0
    for _ in range(3):
        (v1, p1), (v2, p2) = [(rng.uniform(280.0, 320.0) / 3.6, rng.uniform(0.0, 1.0))
                              for _ in range(2)]
        s = c.new()
        assert c.step(s, np.zeros(4))[0] == -2            # not scheduled yet
        assert c.schedule(s, v1, p1) == 0
        x = np.zeros(c.nx + (c.nu if fam.rolloff_hz > 0.0 else 0))
        for k in range(10):
            if k == 5:
                assert c.schedule(s, v2, p2) == 0
            ctrl = fam.discrete_controller((v1 if k < 5 else v2) * 3.6, p1 if k < 5 else p2)
            y = rng.normal(size=4) * yscale
            st, u = c.step(s, y)
            assert st == 0
            u_py = ctrl.C @ x + ctrl.D @ y
            x = ctrl.A @ x + ctrl.B @ y
            xc = np.concatenate([np.array(s.xhat), np.array(s.uprev)])[:x.size]
            worst = max(worst, _rel(u, u_py), _rel(xc, x))
            assert _rel(u, u_py) <= 1e-12 and _rel(xc, x) <= 1e-12
    print(f"C steps vs Python: worst relative difference {worst:.2e}")


def test_c_statuses_nan_inf_clamped(csched, small_family):
    c, _ = csched
    fam = small_family[2]
    s = c.new()
    assert c.schedule(s, 300.0 / 3.6, 0.5) == 0
    before = bytes(s)
    for v, p in ((math.nan, 0.5), (80.0, math.nan), (math.inf, 0.5), (80.0, -math.inf)):
        assert c.schedule(s, v, p) == -1
        assert bytes(s) == before
    assert c.schedule(s, 500.0 / 3.6, 7.0) == 1
    got = c.matrices(s)
    for k in KEYS:
        assert np.array_equal(got[k], getattr(fam.node(1, 1).discrete, k))
    assert s.speed_kmh == 320.0 and s.payload == 1.0
    assert c.schedule(s, 0.0, -1.0) == 1
    assert np.array_equal(c.matrices(s)["Phi"], fam.node(0, 0).discrete.Phi)


def test_export_controller_schedule_writes_json_and_c_that_compiles(tmp_path):
    from flexrail.cli import main
    out, js = tmp_path / "ctrl", tmp_path / "family.json"
    assert main(["export-controller", "--preset", "ltr_20hz", "--schedule",
                 "--schedule-speeds", "280,320", "--schedule-payloads", "0,1",
                 "--schedule-evaluations", "0", "--json", str(js), "--out", str(out),
                 "--c-prefix", "train"]) == 0
    assert js.exists()
    assert sorted(p.name for p in out.iterdir()) == ["train_lqg_schedule.c",
                                                     "train_lqg_schedule.h"]
    run([GCC, *STRICT, "-c", "train_lqg_schedule.c", "-o", "t.o"], out)
    assert "int train_lqg_schedule(train_lqg_schedule_state *s, double speed_mps" in (
        out / "train_lqg_schedule.h").read_text()


SAN_DRIVER = r"""
#include <stdio.h>
#include "flexrail_lqg_schedule.h"
int main(void)
{
    static flexrail_lqg_schedule_state s;     /* ~29 KB: not on a small stack */
    double y[FLEXRAIL_LQG_SCHEDULE_NY] = {0.1, -0.1, 0.001, -0.002}, u[FLEXRAIL_LQG_SCHEDULE_NU];
    double zero = 0.0;
    int k, bad = 0;
    flexrail_lqg_schedule_init(&s);
    bad |= flexrail_lqg_schedule_step(&s, y, u) != FLEXRAIL_LQG_SCHEDULE_UNSCHEDULED;
    bad |= flexrail_lqg_schedule(NULL, 80.0, 0.5) != FLEXRAIL_LQG_SCHEDULE_NULL;
    bad |= flexrail_lqg_schedule(&s, zero / zero, 0.5) != FLEXRAIL_LQG_SCHEDULE_NONFINITE;
    bad |= flexrail_lqg_schedule(&s, 1e308 * 10.0, 0.5) != FLEXRAIL_LQG_SCHEDULE_NONFINITE;
    bad |= flexrail_lqg_schedule(&s, -5.0, 3.0) != FLEXRAIL_LQG_SCHEDULE_CLAMPED;
    for (k = 0; k < 2000; ++k) {
        int st = flexrail_lqg_schedule(&s, (270.0 + 0.03 * k) / 3.6, 0.0005 * k);
        bad |= st < 0;
        bad |= flexrail_lqg_schedule_step(&s, y, y) != FLEXRAIL_LQG_SCHEDULE_OK;  /* overlap */
        y[2] = 0.001; y[3] = -0.002;
    }
    bad |= flexrail_lqg_schedule_step(&s, NULL, u) != FLEXRAIL_LQG_SCHEDULE_NULL;
    printf("%s\n", bad ? "driver: FAILED" : "driver: ok");
    return bad;
}
"""


def test_sanitizer_build_runs_clean(small_family, tmp_path):
    """ASan and UBSan over init, every status, clamping, 2000 reschedules and steps with y
    and u overlapping."""
    _, model, fam = small_family
    folder = write_sources(_files(fam, model), tmp_path)
    (folder / "driver.c").write_text(SAN_DRIVER)
    run([GCC, *STRICT, *SANITIZE, "-o", "driver", "driver.c", "flexrail_lqg_schedule.c"],
        folder)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    assert "driver: ok" in run(["./driver"], folder, env=env).stdout
