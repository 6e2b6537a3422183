"""The shipped design is the same on every machine to the digits it claims (DESIGN.md,
"Generated files"): designed in subprocesses under other OpenBLAS kernels and thread
counts, its tables agree within 1e-9 of each table's largest entry, and so does the
continuous controller's frequency response."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

DESIGN = r"""
import json, numpy as np, threadpoolctl
from flexrail.params import load_parameters
from flexrail.runtime.model import load_model, systems
from flexrail.runtime.control.design import design_default
p = load_parameters()
d = design_default(p, systems(load_model(), p))
c, k = d.continuous, d.discrete
w = np.logspace(-1, 3, 40) * 2 * np.pi
fr = [np.abs(c.C @ np.linalg.solve(1j * x * np.eye(c.n_states) - c.A, c.B)).tolist() for x in w]
kernels = sorted({i.get("architecture") for i in threadpoolctl.threadpool_info()} - {None})
print(json.dumps({"kernels": kernels, "fr": fr,
                  **{f"c{n}": getattr(c, n).tolist() for n in "ABC"},
                  **{f"d{n}": getattr(k, n).tolist() for n in "ABC"}}))
"""

X86 = platform.machine().lower() in ("x86_64", "amd64")
KERNELS = ("Prescott", "SandyBridge", "Haswell") if X86 else ("ARMV8",)


def _design(**env) -> dict:
    full = {**os.environ, **env}
    done = subprocess.run([sys.executable, "-c", DESIGN], capture_output=True, text=True,
                          env=full, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _spread(a: dict, b: dict) -> dict[str, float]:
    out = {}
    for key in a:
        if key == "kernels":
            continue
        x, y = np.asarray(a[key]), np.asarray(b[key])
        out[key] = float(np.max(np.abs(x - y)) / np.max(np.abs(x)))
    return out


@pytest.fixture(scope="module")
def designs() -> dict[str, dict]:
    found = {"default": _design()}
    for name in KERNELS:
        found[name] = _design(OPENBLAS_CORETYPE=name)
    found["2 threads"] = _design(OPENBLAS_NUM_THREADS="2", OMP_NUM_THREADS="2")
    return found


def test_the_kernels_really_differ(designs):
    # the test means something only if the BLAS really ran other kernels
    seen = {tuple(d["kernels"]) for d in designs.values()}
    if len(seen) < 2:
        pytest.skip(f"this BLAS ignores OPENBLAS_CORETYPE (kernels {seen})")
    assert len(seen) >= 2


def test_the_design_agrees_across_kernels_and_thread_counts_within_1e_9(designs):
    ref = designs["default"]
    for name, d in designs.items():
        spread = _spread(ref, d)
        assert max(spread.values()) <= 1e-9, (name, spread)


def test_the_check_tolerance_is_above_the_measured_spread_and_below_a_real_change(designs):
    from flexrail.emit.check import CONTROLLER_TOL
    ref = designs["default"]
    worst = max(max(_spread(ref, d).values()) for d in designs.values())
    assert worst < CONTROLLER_TOL <= 1e-9
    # a change of design (2 % on one weight) moves the tables far beyond the tolerance
    from flexrail.params import load_parameters
    from flexrail.runtime.control.design import design_controller
    from flexrail.runtime.model import load_model, systems
    base = load_parameters()
    moved = load_parameters(None, [f"lqg.R1={base.lqg.R[0] * 1.02!r}"])
    a = design_controller(base, systems(load_model(), base)).discrete
    b = design_controller(moved, systems(load_model(), moved)).discrete
    assert np.max(np.abs(a.C - b.C)) / np.max(np.abs(a.C)) > 1e3 * CONTROLLER_TOL
