"""``--c-prefix``: two structures and two controllers linked into one C program.

What is shown: with prefixes ``one`` (1 bending mode) and ``two`` (2 bending modes) every
exported C name and C file name carries its prefix, so both models and both LQG
controllers compile and link into one program (gcc, -Werror, no duplicate symbol); that
program's matrices equal the hand-coded reference (``tests/reference.py``) of each
structure, and each controller's outputs equal the recurrence of its coefficients run by
python-control; a bad prefix is refused in one line with exit status 2.
"""

from __future__ import annotations

import re
import subprocess
import sys
from functools import lru_cache

import control
import numpy as np
import pytest

import reference as ref
from cbuild import GCC, STRICT, run, write_sources

needs_gcc = pytest.mark.skipif(not GCC, reason="the C tests need gcc")
PREFIXES = {"one": 1, "two": 2}
STEPS = 40


@lru_cache(maxsize=None)
def generated(prefix: str):
    """(controller, files) of `flexrail generate --c-prefix PREFIX` for its structure."""
    from flexrail.generation import generated_files
    from flexrail.params import load_parameters
    result = generated_files(load_parameters(overrides=[f"modes={PREFIXES[prefix]}"]), prefix)
    assert result.controller is not None, result.note
    return result.controller, result.files


def test_every_c_file_and_exported_name_carries_the_prefix():
    _, files = generated("two")
    c_files = sorted(rel for rel in files if rel.startswith("c/"))
    assert c_files == ["c/CMakeLists.txt", "c/Makefile", "c/example_main.c", "c/two_lqg.c",
                       "c/two_lqg.h", "c/two_model.c", "c/two_model.h"]
    for rel in c_files:
        text = files[rel]
        # the default prefix survives only in prose ("like flexrail itself", commands)
        assert not re.search(r"\b(flexrail|FLEXRAIL)_", text), rel
    header = files["c/two_model.h"] + files["c/two_lqg.h"]
    for name in re.findall(r"^#define (\w+)", header, flags=re.M):
        assert name.startswith("TWO_"), name
    code = re.sub(r"//[^\n]*|/\*.*?\*/|\"[^\"\n]*\"", "", header, flags=re.S)
    declared = re.findall(r"\b([A-Za-z_]\w*)\s*\(", code)
    assert len(set(declared)) > 10
    for name in set(declared) - {"defined", "sizeof"}:
        assert name.startswith(("two_", "TWO_")), name


def _program() -> str:
    """A C program that prints A of both models and the forces of both controllers."""
    lines = ['#include <stdio.h>', '#include "one_model.h"', '#include "one_lqg.h"',
             '#include "two_model.h"', '#include "two_lqg.h"', "",
             "static void print(const char *tag, const double *v, size_t n) {",
             "    size_t i;", '    printf("%s", tag);',
             '    for (i = 0; i < n; ++i) printf(" %.17g", v[i]);', '    printf("\\n");', "}",
             "", "int main(void) {"]
    for p in PREFIXES:
        P = p.upper()
        lines += [
            f"    {{ {p}_params par; static double A[{P}_NX * {P}_NX];",
            f"      static double Ac[{P}_NXC * {P}_NXC], C1[{P}_NY * {P}_NXC];",
            f"      {p}_lqg_state s; double y[{P}_LQG_NY], u[{P}_LQG_NU]; int k, i;",
            f"      {p}_params_default(&par);",
            f"      if ({p}_state_space(&par, A, NULL, NULL, NULL) != {P}_OK) return 1;",
            f"      if ({p}_complete_state_space(&par, Ac, NULL, NULL, NULL) != {P}_OK) return 1;",
            f"      if ({p}_complete_outputs(&par, C1, NULL, NULL, NULL) != {P}_OK) return 1;",
            f'      print("{p} A", A, (size_t){P}_NX * {P}_NX);',
            f'      print("{p} Ac", Ac, (size_t){P}_NXC * {P}_NXC);',
            f"      {p}_lqg_init(&s);",
            f"      for (k = 0; k < {STEPS}; ++k) {{",
            f"          for (i = 0; i < {P}_LQG_NY; ++i) y[i] = 0.01 * ((k * 7 + i * 3) % 11 - 5);",
            f"          {p}_lqg_step(&s, y, u);",
            f'          print("{p} u", u, {P}_LQG_NU);',
            "      } }"]
    lines += ["    return 0;", "}", ""]
    return "\n".join(lines)


def _inputs(ny: int) -> np.ndarray:
    """The sensor samples the C program feeds: 0.01·(((7k + 3i) mod 11) − 5)."""
    k, i = np.meshgrid(np.arange(STEPS), np.arange(ny), indexing="ij")
    return 0.01 * ((k * 7 + i * 3) % 11 - 5)


@needs_gcc
def test_two_models_and_two_controllers_link_into_one_program(tmp_path):
    folder = tmp_path / "both"
    sources = {}
    for p in PREFIXES:
        _, files = generated(p)
        for suffix in ("model.h", "model.c", "lqg.h", "lqg.c"):
            sources[f"{p}_{suffix}"] = files[f"c/{p}_{suffix}"]
    sources["main.c"] = _program()
    write_sources(sources, folder)
    objects = []
    for name in sorted(n for n in sources if n.endswith(".c")):
        run([GCC, *STRICT, "-O1", "-c", name, "-o", name[:-2] + ".o"], folder)
        objects.append(name[:-2] + ".o")
    run([GCC, "-o", "both", *objects, "-lm"], folder)
    out = run([folder / "both"], folder).stdout
    rows: dict[str, np.ndarray] = {}
    forces: dict[str, list] = {p: [] for p in PREFIXES}
    for line in out.splitlines():
        p, what, *values = line.split()
        if what == "u":
            forces[p].append([float(v) for v in values])
        else:
            rows[f"{p} {what}"] = np.array([float(v) for v in values])
    for p, modes in PREFIXES.items():
        want = ref.vehicle_state_space(ref.E6_PARAMETERS, modes)["A"]
        got = rows[f"{p} A"].reshape(want.shape)
        assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max(), p
        want_c = ref.complete_system(ref.E6_PARAMETERS, modes, 2)["A"]
        got_c = rows[f"{p} Ac"].reshape(want_c.shape)
        assert np.abs(got_c - want_c).max() <= 1e-10 * np.abs(want_c).max(), p
        # the controller: xhat[k+1] = Ad xhat[k] + Bd y[k], u[k] = Cd xhat[k] (Dd = 0),
        # the discrete state space python-control simulates
        dl, _ = generated(p)
        ss = control.ss(dl.Ad, dl.Bd, dl.Cd, dl.Dd, dl.dt)
        Y = _inputs(len(dl.sensors))
        resp = control.forced_response(ss, T=np.arange(STEPS) * dl.dt, U=Y.T)
        U = np.atleast_2d(resp.outputs).T
        got_u = np.array(forces[p])
        assert got_u.shape == U.shape
        assert np.abs(got_u - U).max() <= 1e-9 * np.abs(U).max(), p
    # the two structures differ, so the program really holds two models
    assert rows["one A"].size == 14 * 14 and rows["two A"].size == 16 * 16


@pytest.mark.parametrize("command", ["generate", "export-controller"])
@pytest.mark.parametrize("bad", ["9lives", "my-model", "int", "trailing_", "", "a" * 40])
def test_a_bad_prefix_is_one_line_and_exit_2(tmp_path, command, bad):
    proc = subprocess.run([sys.executable, "-m", "flexrail", command, "--c-prefix", bad,
                           "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--c-prefix" in lines[0] and "C identifier" in lines[0]
    assert not (tmp_path / "out").exists()


def test_the_prefix_check_accepts_c_identifiers_only():
    from flexrail.emit.c import c_prefix
    from flexrail.errors import OptionError
    for good in ("flexrail", "car2", "E6_body", "x"):
        assert c_prefix(good) == good
    for bad in ("_x", "2x", "a b", "é", "static", "a" * 33, None):
        with pytest.raises(OptionError, match="--c-prefix"):
            c_prefix(bad)


def test_export_controller_with_a_prefix_writes_what_generate_writes(tmp_path, capsys):
    """`export-controller --c-prefix one` on the built-in model (1 mode) gives the bytes
    `generate --c-prefix one` puts beside one_model.h (the prefix does not change the
    model's content hash nor the design)."""
    from flexrail.cli import main
    out = tmp_path / "ctl"
    assert main(["export-controller", "--c-prefix", "one", "--out", str(out)]) == 0
    assert "one_lqg.h, one_lqg.c" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["one_lqg.c", "one_lqg.h"]
    _, files = generated("one")
    for name in ("one_lqg.h", "one_lqg.c"):
        assert (out / name).read_text(encoding="utf-8") == files[f"c/{name}"]
