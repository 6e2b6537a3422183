"""Showing equations to a reader: the paper's symbols, exact constants, short lines.

Used by ``generated/derivation.md`` (:mod:`flexrail.derive.equations`) and by the
derivation notebooks (:func:`show`): LaTeX in Jupyter and in the Markdown file, pretty
text in a terminal.

- Symbols print as the paper writes them: ``Mb`` as M_b, ``muI`` as μI, ``z1_dot`` as ż₁,
  an acceleration ``z1_ddot`` as z̈₁, ``zw1`` as z_w1, the shape value ``Y1_l1`` as
  Y₁(l₁) (ERRATA.md, item 4).
- :func:`exact` turns a 30-digit float that is a simple exact number (a rational p/q or
  ±√(p/q) with q ≤ 1000: 1/12, √3, 2√3) back into that number, and rounds any other
  float to 12 digits for display.
- :func:`wrap` breaks LaTeX into lines of at most :data:`WIDTH` characters, only at spaces
  where a line break cannot change the formula (LaTeX math ignores whitespace) nor start a
  Markdown list or heading.
"""

from __future__ import annotations

import re
from fractions import Fraction
from functools import lru_cache

import sympy as sp

from flexrail.derive.symbols import TRACK_SYMBOLS, VEHICLE_SYMBOLS

WIDTH = 160          # the longest line of LaTeX that :func:`wrap` makes
DISPLAY_DIGITS = 12  # a float that is not an exact number prints with this many digits

# the paper's typography for the schema's symbols
_TEX = {"Mb": "M_b", "Mt": "M_t", "Ib": "I_b", "It": "I_t", "Cs": "C_s", "Cp": "C_p",
        "Ks": "K_s", "Kp": "K_p", "Lw": "L_w", "Lb": "L_b", "muI": r"\mu I", "EI": "EI",
        "L": "L", "V": "V", "Av": "A_v", "Omega_c": r"\Omega_c", "Omega_s": r"\Omega_s"}
SYMBOL_NAMES = {sym: _TEX[name] for name, sym in {**VEHICLE_SYMBOLS, **TRACK_SYMBOLS}.items()}
_BY_NAME = {sym.name: tex for sym, tex in SYMBOL_NAMES.items()}

_SHAPE = re.compile(r"Y(\d+)_(l1|l2|c)")
_WHEEL = re.compile(r"zw(\d+)")
_AT = {"l1": "l_1", "l2": "l_2", "c": "L/2"}


def tex_name(name: str) -> str:
    """LaTeX of a symbol's name: ``z1_ddot`` -> ``\\ddot{z}_{1}``, ``Y1_l1`` -> ``Y_{1}(l_1)``."""
    for suffix, accent in (("_ddot", r"\ddot"), ("_dot", r"\dot")):
        if name.endswith(suffix):
            base = tex_name(name[:-len(suffix)])
            head, sep, sub = base.partition("_")   # the accent goes on the letter only
            return f"{accent}{{{head}}}{sep}{sub}"
    if name in _BY_NAME:
        return _BY_NAME[name]
    m = _SHAPE.fullmatch(name)
    if m:
        return f"Y_{{{m.group(1)}}}({_AT[m.group(2)]})"
    m = _WHEEL.fullmatch(name)
    if m:
        return f"z_{{w{m.group(1)}}}"
    return sp.latex(sp.Symbol(name))


def _simple(value: sp.Float) -> sp.Expr:
    """``value`` as ±p/q or ±√(p/q), q ≤ 1000, when that matches all its digits; else rounded."""
    digits = min(max(value._prec * 0.30103, 15.0), 30.0)   # precision in decimal digits
    tol = 10.0 ** (-digits + 4)
    x = sp.Rational(value)
    for power in (1, 2):
        target = x**power
        guess = Fraction(int(target.p), int(target.q)).limit_denominator(1000)
        exact_value = sp.Rational(guess.numerator, guess.denominator)
        if x != 0 and abs(target - exact_value) <= tol * abs(target) \
                and abs(guess.numerator) < 10**6:
            root = exact_value if power == 1 else sp.sign(x) * sp.sqrt(exact_value)
            return root
    # a double's precision, so that exact() of this float leaves it as it is
    return sp.Float(format(float(value), f".{DISPLAY_DIGITS}g"), 15)


def exact(expr):
    """``expr`` with every float replaced by its exact value where it has a short one.

    sqrt(2)·1.7320508... becomes √6, 0.5 becomes 1/2; λ = 4.7300407... (a root of
    cosh λ cos λ = 1) keeps 12 digits.  Matrices are handled entry by entry.
    """
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(exact)
    if not isinstance(expr, sp.Basic):
        return expr
    floats = {f: _simple(f) for f in expr.atoms(sp.Float)}
    if not floats:
        return expr
    return expr.xreplace(floats)


def latex(expr) -> str:
    """LaTeX of an expression with the paper's symbols and exact constants (one line).

    A matrix's entries repeat (K and C are symmetric): each expression is printed once.
    """
    try:
        return _latex_once(expr)
    except TypeError:                  # unhashable (a mutable matrix): printed as it is
        return _latex(expr)


@lru_cache(maxsize=4096, typed=True)
def _latex_once(expr) -> str:
    return _latex(expr)


def _latex(expr) -> str:
    expr = exact(expr)
    free = getattr(expr, "free_symbols", set())
    names = {sym: tex_name(sym.name) for sym in free if isinstance(sym, sp.Symbol)}
    return sp.latex(expr, symbol_names={**SYMBOL_NAMES, **names}, mat_str="bmatrix",
                    mat_delim="", full_prec=False)


def matrix(M: sp.MatrixBase, name: str | None = None) -> str:
    """A matrix as ``\\begin{bmatrix}``, one row per line (:func:`wrap` it), maybe ``name =``.

    Each row after the first starts its line with the row separator ``\\\\``, so that no
    line starts with a minus sign (which Markdown could take for a list item).
    """
    rows = [" & ".join(latex(e) for e in M.row(i)) for i in range(M.rows)]
    body = "\\begin{bmatrix} " + "\n\\\\ ".join(rows) + "\n\\end{bmatrix}"
    return (f"{name} = " if name else "") + body


# a break is allowed at a space followed by one of these (never "-", "+", "=", a digit:
# a Markdown renderer could take a line starting with them for a list or a heading)
_BREAK = re.compile(r" (?=[\\A-Za-z{(&])")


def wrap(tex: str, width: int = WIDTH) -> str:
    """``tex`` with each line longer than ``width`` broken at safe spaces (see module doc)."""
    out = []
    for line in tex.split("\n"):
        while len(line) > width:
            cuts = [m.start() for m in _BREAK.finditer(line, 0, width + 1) if m.start() > 0]
            if not cuts:
                cuts = [m.start() for m in _BREAK.finditer(line) if m.start() > 0][:1]
                if not cuts:
                    break
            out.append(line[:cuts[-1]])
            line = line[cuts[-1] + 1:]
        out.append(line)
    return "\n".join(out)


def equation(lhs, rhs) -> str:
    """``lhs = rhs`` as LaTeX (one line: :func:`wrap` it); a string ``lhs`` is used as it is."""
    left = lhs if isinstance(lhs, str) else latex(lhs)
    return f"{left} = {latex(rhs)}"


def show(label: str, expr) -> None:
    """Display ``label = expr``: rendered in a notebook, ``sympy.pretty`` in a terminal.

    Constants are shown exact (:func:`exact`): √3 rather than 1.7320508075688772935.
    """
    expr = exact(expr)
    try:
        from IPython import get_ipython
        from IPython.display import Math, display
        if get_ipython() is not None:
            display(Math(f"{label} = {latex(expr)}" if label else latex(expr)))
            return
    except ImportError:
        pass
    print(f"{label} =" if label else "", sp.pretty(expr), sep="\n")
