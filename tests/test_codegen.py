"""The language-neutral code generator: free-symbol check, printers, determinism."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from flexrail.derive import codegen
from flexrail.errors import FlexrailError

a, b, c = sp.symbols("a b c", positive=True)


def test_undeclared_symbol_is_named_before_emitting():
    M = sp.Matrix([[a + b, c]])
    with pytest.raises(FlexrailError, match="symbol 'c' in matrix M is not a declared parameter"):
        codegen.matrix_program(("a", "b"), (), {"M": M})
    Y = sp.Symbol("Y")
    with pytest.raises(FlexrailError, match="'c' in the definition of Y"):
        codegen.matrix_program(("a",), ((Y, a * c),), {"M": sp.Matrix([[Y]])})


EXPRS = [a**2 / b**3 + 1 / a, sp.sqrt(a * b) - sp.Rational(1, 3) * c, sp.exp(-a / b) * sp.cos(c),
         (a + b) ** -1 + a ** sp.Rational(-1, 2), sp.Float("0.982502214576238067839304055294") * a,
         sp.sinh(a) * sp.Rational(1, 2) - b**5]


def test_python_printer_evaluates_as_sympy_does():
    prog = codegen.matrix_program(("a", "b", "c"), (), {"M": sp.Matrix([EXPRS])})
    code = codegen.print_program(prog, "python")
    env = {"np": np, "a": 1.3, "b": 0.7, "c": 2.1}
    for t in code["temporaries"]:
        env[t["name"]] = eval(t["code"], env)
    got = [eval(e["code"], env) for e in code["matrices"][0]["entries"]]
    want = [float(e.subs({a: 1.3, b: 0.7, c: 2.1})) for e in EXPRS]
    np.testing.assert_allclose(got, want, rtol=1e-14)


def test_c_printer_uses_double_literals_and_no_integer_division():
    prog = codegen.matrix_program(("a", "b", "c"), (), {"M": sp.Matrix([EXPRS])})
    code = codegen.print_program(prog, "c")
    text = " ".join(t["code"] for t in code["temporaries"]) + " ".join(
        e["code"] for e in code["matrices"][0]["entries"])
    assert "1/3" not in text and "(1.0/3.0)" in text
    assert "pow(b, 5.0)" in text and "(1.0/t0)" in text and "(a*a)/(b*b*b)" in text


def test_cse_keeps_only_nonzero_entries_in_order():
    M = sp.Matrix([[0, a * b], [a * b + c, 0]])
    prog = codegen.matrix_program(("a", "b", "c"), (), {"M": M})
    (_, shape, cells), = prog.matrices
    assert shape == (2, 2) and [(i, j) for i, j, _ in cells] == [(0, 1), (1, 0)]


def test_generated_files_identical_across_hash_seeds(tmp_path):
    outs = []
    for seed in ("0", "12345"):
        out = tmp_path / f"g{seed}"
        subprocess.run([sys.executable, "-m", "flexrail", "generate", "--out", str(out)],
                       check=True, capture_output=True, env={"PYTHONHASHSEED": seed,
                                                             "PATH": "/usr/bin:/bin"})
        outs.append({p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*"))
                     if p.is_file()})
    assert outs[0] == outs[1] and len(outs[0]) >= 4


@pytest.mark.parametrize("n_modes, mirrored", [(1, True), (2, True), (1, False)])
def test_evaluate_is_lambdify_with_cse_bit_for_bit(n_modes, mirrored, monkeypatch):
    """``evaluate`` does the arithmetic of the program's own CSE as its numpy code would
    (or, ``mirrored=False``, hands that CSE to ``lambdify``): the floats are those of
    ``lambdify(..., cse=True)`` over the matrices, to the last bit."""
    if not mirrored:
        def refuse(*args):
            raise codegen._NotMirrored("forced")
        monkeypatch.setattr(codegen, "_evaluate_as_printed", refuse)
    from flexrail.derive import track
    from flexrail.derive.vehicle import VehicleModel
    from flexrail.params import TRACK_SCHEMA, VEHICLE_SCHEMA, load_parameters
    params = load_parameters(None, ["Ks=410000", "EI=4.1e9"], n_modes)
    values = params.symbol_values()
    vm = VehicleModel(n_modes)
    mats = track.complete_system(vm.matrices(params.lqg.sensors),
                                 track.track_model(params.pade_order))
    names = tuple(s.name for s in VEHICLE_SCHEMA + TRACK_SCHEMA)
    prog = codegen.matrix_program(names, vm.shape_definitions, mats)
    got = codegen.evaluate(prog, len(vm.shape_definitions), values)
    subs = {sp.Symbol(k, positive=True): v for k, v in values.items()}
    defs = {s: float(e.xreplace(subs).evalf(20)) for s, e in vm.shape_definitions}
    f = sp.lambdify(list(defs) + list(subs), list(mats.values()), "numpy", cse=True)
    want = {k: tuple(tuple(float(v) for v in row) for row in np.asarray(arr, dtype=float))
            for k, arr in zip(mats, f(*defs.values(), *subs.values()))}
    assert got == want


def test_printed_value_is_the_printed_numpy_code():
    """Each construct ``_PrintedValue`` mirrors gives the float of ``lambdify``'s code."""
    x, y, z = sp.symbols("x y z", positive=True)
    exprs = [sp.Rational(2, 3) * x * y / (z**2 * a) - sp.Rational(7, 5) * b + 3,
             -x / (y * z) + sp.sqrt(x) / sp.sqrt(y * c) - 1 / sp.sqrt(z),
             sp.Float("0.982502214576238067839304055294") * x**3 - x ** sp.Rational(3, 2),
             -(x + y) ** 2 / (a + b) + 2 * c ** -3, x**-1 - y**-2 * z,
             -sp.Float("1.5") * a * b / c + sp.Rational(-1, 7) / (x * y) ** 2]
    vals = {x: 0.37, y: 1.9, z: 2.3e3, a: 7.1e-4, b: 1.3, c: 33.0}
    want = sp.lambdify(list(vals), exprs, "numpy")(*vals.values())
    value = codegen._PrintedValue(dict(vals))
    assert [float(value(e)) for e in exprs] == [float(w) for w in want]
