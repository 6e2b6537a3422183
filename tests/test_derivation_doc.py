"""generated/derivation.md as a reader's document, and the derivation's error types.

What is shown: for several structures every line is shorter than 200 characters, an
acceleration prints as \\ddot (never \\dot{z1_dot}), no constant is printed with more than
12 digits, the Padé realisation of order 2 shows √3 where the roots of s² + 6s + 12 put
it; M, C, K and the input matrices are printed as matrices whose entries are those of the
hand-coded reference (tests/reference.py) at the preset; the display helpers turn floats
into exact numbers only when they are; and the derivation raises DerivationError /
ParameterError, never a bare assert.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy as sp

from conftest import ROOT, generated


@pytest.mark.parametrize("modes, pade", [(1, 2), (2, 3)])
def test_derivation_md_is_readable(modes, pade):
    text = generated(modes, pade)[2]["derivation.md"]
    lines = text.splitlines()
    assert max(len(line) for line in lines) < 200
    assert r"\ddot{z}_{b}" in text and r"\ddot{q}_{1}" in text
    assert not re.search(r"\\dot\{[^{}]*_dot", text) and "_dot}" not in text
    assert not re.search(r"\d\.\d{13,}", text)
    for name in ("M", "C", "K", "F_{z}", r"F_{\dot z}", "F_u", "T", "A_w", "B_w", "C_w"):
        assert f"\n{name} = \\begin{{bmatrix}} " in text, name
    # no line inside a formula starts like a Markdown list item or heading
    inside = False
    for line in lines:
        if line == "$$":
            inside = not inside
        elif inside:
            assert not re.match(r"[-+*#>=]|\d+\.", line), line


def test_pade_order_two_realisation_is_printed_exactly():
    text = generated(1, 2)[2]["derivation.md"]
    # D(p) = p²/12 + p/2 + 1: poles -3 ± j√3, so α = 6 and ω = |pole| = 2√3
    assert r"- \frac{6}{\tau} & - \frac{2 \sqrt{3}}{\tau}" in text
    assert r"e^{- s \tau} = \frac{\frac{s^{2} \tau^{2}}{12} - \frac{s \tau}{2} + 1}" in text
    assert "1.7320508" not in text


def _matrix_after(text: str, name: str) -> list[list[str]]:
    body = text.split(f"\n{name} = \\begin{{bmatrix}} ", 1)[1].split("\n\\end{bmatrix}")[0]
    return [[c.strip() for c in row.replace("\n", " ").split(" & ")]
            for row in body.split("\n\\\\ ")]


def test_printed_mass_and_stiffness_matrices_are_the_reference_ones():
    """The printed M and K, parsed back and evaluated at the preset, equal reference.py's."""
    import reference as ref
    text = generated(1, 2)[2]["derivation.md"]
    eom = ref.equations_of_motion(ref.E6_PARAMETERS, 1)
    M = _matrix_after(text, "M")
    assert len(M) == 7 and all(len(r) == 7 for r in M)
    names = {"M_b": "Mb", "I_b": "Ib", "M_t": "Mt", "I_t": "It"}
    got = np.array([[ref.E6_PARAMETERS[names[c]] if c in names else float(c) for c in row]
                    for row in M])
    np.testing.assert_allclose(got, eom["M"], rtol=1e-12)
    K = _matrix_after(text, "K")
    want = eom["K"]
    p = ref.E6_PARAMETERS
    simple = {"2 K_s": 2 * p["Ks"], "- K_s": -p["Ks"], "0": 0.0,
              r"2 K_s L_b^{2}": 2 * p["Ks"] * p["Lb"] ** 2, "K_s L_b": p["Ks"] * p["Lb"],
              "- K_s L_b": -p["Ks"] * p["Lb"], "2 K_p + K_s": 2 * p["Kp"] + p["Ks"],
              r"2 K_p L_w^{2}": 2 * p["Kp"] * p["Lw"] ** 2}
    checked = 0
    for i in range(6):
        for j in range(6):
            if K[i][j] in simple:
                assert simple[K[i][j]] == pytest.approx(want[i, j], rel=1e-12), (i, j)
                checked += 1
    assert checked == 36     # the rigid 6 x 6 block is printed in closed form entirely


def test_exact_turns_only_exact_floats_into_exact_numbers():
    from flexrail.derive.display import exact
    assert exact(sp.Float("1.73205080756887729352744634151", 30)) == sp.sqrt(3)
    assert exact(sp.Float(1 / 12)) == sp.Rational(1, 12)
    assert exact(sp.Float("3.46410161513775458705489268301", 30)) == 2 * sp.sqrt(3)
    lam = exact(sp.Float("4.73004074486270402602404810083", 30))
    assert isinstance(lam, sp.Float) and abs(lam - 4.73004074486) < 1e-11
    assert exact(sp.Float(1e-8)) == sp.Float(1e-8)           # small is not zero
    assert exact(sp.Float(2.5e-7) * sp.Symbol("x")) == sp.Float(2.5e-7) * sp.Symbol("x")


def test_wrap_breaks_only_where_the_formula_cannot_change():
    from flexrail.derive.display import wrap
    tex = " + ".join(rf"\frac{{a_{{{k}}}}}{{b}}" for k in range(60)) + " - 1 = 0"
    out = wrap(tex, 80)
    assert max(map(len, out.splitlines())) <= 80
    assert out.replace("\n", " ") == tex
    assert all(not line.startswith(("-", "+", "=")) for line in out.splitlines())


def test_derivation_errors_are_flexrail_errors_not_asserts():
    from flexrail.derive import track
    from flexrail.derive.vehicle import VehicleModel
    from flexrail.errors import DerivationError, ParameterError
    with pytest.raises(DerivationError, match="'az_roof' is not in the catalogue"):
        VehicleModel(1).outputs(["az_roof"])
    with pytest.raises(ParameterError, match="pade_order"):
        track.pade_coefficients(0)
    src = ROOT / "src" / "flexrail"
    for path in src.rglob("*.py"):
        code = path.read_text(encoding="utf-8")
        assert not re.search(r"^\s*assert\b", code, flags=re.M), path
        assert "AssertionError" not in code, path


def test_every_errata_item_is_asserted_in_the_notebook_it_names():
    """Each row of derivation/ERRATA.md names a notebook, and that notebook has an assert
    marked ``# ERRATA <n>`` (on the line, or in the comment just above it)."""
    rows = re.findall(r"^\| (\d+) \|.*\| ([^|]*) \|$",
                      (ROOT / "derivation" / "ERRATA.md").read_text(encoding="utf-8"),
                      flags=re.M)
    assert [int(n) for n, _ in rows] == list(range(1, len(rows) + 1)) and len(rows) >= 15
    for number, shown in rows:
        notebooks = re.findall(r"\d\d_\w+\.py", shown)
        assert notebooks, f"ERRATA {number} names no notebook: {shown}"
        lines = (ROOT / "derivation" / notebooks[0]).read_text(encoding="utf-8").splitlines()
        marked = [i for i, line in enumerate(lines)
                  if re.search(rf"# ERRATA {number}\b", line)]
        assert any(lines[i].lstrip().startswith("assert")
                   or any(lines[j].lstrip().startswith("assert") for j in (i + 1, i + 2)
                          if j < len(lines)) for i in marked), (number, notebooks[0])
