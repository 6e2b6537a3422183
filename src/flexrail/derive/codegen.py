"""One CSE over all matrices of a model, printed per target language (after PyDy's codegen).

The language-neutral core, :func:`matrix_program`, takes the auxiliary definitions (mode
shape values) and the symbolic matrices, checks that every free symbol is a declared
parameter, runs one common-subexpression elimination over every entry, and keeps the
non-zero entries.  :func:`print_program` turns it into code strings for ``python`` (numpy)
or ``c`` (C99, ``<math.h>``); the emitters place those strings into templates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp
from sympy.core.mul import _keep_coeff
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter

from flexrail.errors import DerivationError


@dataclass(frozen=True)
class MatrixProgram:
    """Straight-line program computing several matrices from scalar parameters."""

    parameters: tuple[str, ...]
    temporaries: tuple[tuple[sp.Symbol, sp.Expr], ...]
    matrices: tuple[tuple[str, tuple[int, int], tuple[tuple[int, int, sp.Expr], ...]], ...]


_FREE_SYMBOLS_OF: dict[type, object] = {}


def _free_symbol_names(exprs) -> set[str]:
    """The names of the free symbols of all ``exprs`` together: Basic's ``free_symbols``
    (the union over the arguments) with every shared subexpression visited once."""
    basic = sp.Basic.__dict__["free_symbols"]
    names, seen, stack = set(), set(), list(exprs)
    while stack:
        e = stack.pop()
        if e in seen:
            continue
        seen.add(e)
        if e.is_Symbol:
            names.add(e.name)
            continue
        kind = type(e)
        if kind not in _FREE_SYMBOLS_OF:
            _FREE_SYMBOLS_OF[kind] = next(c.__dict__["free_symbols"] for c in kind.__mro__
                                          if "free_symbols" in c.__dict__)
        if _FREE_SYMBOLS_OF[kind] is basic:
            stack.extend(e.args)
        else:                          # bound variables (Integral, Derivative, ...)
            names.update(sym.name for sym in e.free_symbols)
    return names


def check_free_symbols(exprs, declared: set[str], what: str) -> None:
    """Raise if an expression has a free symbol that is not a declared argument."""
    exprs = list(exprs)
    if _free_symbol_names(exprs) <= declared:
        return
    for expr in exprs:
        for sym in sorted(expr.free_symbols, key=str):
            if sym.name not in declared:
                raise DerivationError(
                    f"symbol '{sym.name}' in {what} is not a declared parameter "
                    f"(declared: {', '.join(sorted(declared))})")


def matrix_program(parameters: tuple[str, ...],
                   definitions: tuple[tuple[sp.Symbol, sp.Expr], ...],
                   matrices: dict[str, sp.Matrix]) -> MatrixProgram:
    """Check the symbols, then one CSE over the definitions and all matrix entries."""
    declared = set(parameters)
    for sym, expr in definitions:
        check_free_symbols([expr], declared, f"the definition of {sym.name}")
        declared.add(sym.name)
    for name, M in matrices.items():
        check_free_symbols(list(M), declared, f"matrix {name}")

    entries: list[tuple[str, int, int, sp.Expr]] = []
    for name, M in matrices.items():
        for i in range(M.rows):
            for j in range(M.cols):
                if M[i, j] != 0:
                    entries.append((name, i, j, M[i, j]))
    # definitions first: they become the first temporaries, named after themselves
    exprs = [e for _, _, _, e in entries]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), order="canonical")
    out = []
    k = 0
    for name, M in matrices.items():
        cells = []
        for (mname, i, j, _) in entries[k:]:
            if mname != name:
                break
            cells.append((i, j, reduced[k]))
            k += 1
        out.append((name, (M.rows, M.cols), tuple(cells)))
    temporaries = tuple(definitions) + tuple(replacements)
    return MatrixProgram(parameters, temporaries, tuple(out))


def evaluate(program: MatrixProgram, n_definitions: int,
             values: dict[str, float]) -> dict[str, tuple[tuple[float, ...], ...]]:
    """The program's matrices at ``values``, row-major floats.

    The numbers are those of ``sp.lambdify(args, matrices, "numpy", cse=True)``, which
    :mod:`flexrail.derive.model` used before, to the bit: the definitions evaluated first
    (each to 20 digits, then a float), then the straight-line numpy code of the CSE.
    ``cse=True`` would run ``sp.cse`` over the matrices again and find the same temporaries
    as :func:`matrix_program` (the same expressions, order ``canonical``), so the program's
    own CSE is used.  Its arithmetic is done as the printed numpy code would do it
    (:class:`_PrintedValue`), without printing and compiling that code; an expression it
    does not mirror sends the program to ``lambdify`` (temporaries renamed to the
    ``x0, x1, ...`` that ``sp.cse`` gives, so the code is the same line for line).
    """
    import numpy as np
    definitions = program.temporaries[:n_definitions]
    subs = {sp.Symbol(k, positive=True): v for k, v in values.items()}
    defs = {sym: float(expr.xreplace(subs).evalf(20)) for sym, expr in definitions}
    temporaries = program.temporaries[n_definitions:]
    names = {s.name for s in subs} | {s.name for s in defs}
    if not any(n[:1] in "tuvwx" for n in names):
        # the arithmetic follows the printed order of terms and factors, which compares
        # symbols by name: with no other name between "t..." and "x...", the temporaries
        # t0, t1, ... sort as x0, x1, ... would, so they need no renaming
        try:
            return _evaluate_as_printed(program, defs, subs, temporaries,
                                        [cells for _, _, cells in program.matrices])
        except _NotMirrored:
            pass
    rename = {t: x for (t, _), x in zip(temporaries, sp.numbered_symbols("x"))}
    cses = [(rename[t], e.xreplace(rename)) for t, e in temporaries]
    reduced = []
    for _, (rows, cols), cells in program.matrices:
        M = sp.zeros(rows, cols)
        for i, j, e in cells:
            M[i, j] = e.xreplace(rename)
        reduced.append(M)
    f = sp.lambdify(list(defs) + list(subs), reduced, "numpy", cse=lambda exprs: (cses, exprs),
                    use_imps=False, printer=_LambdifyPrinter())
    arrays = f(*defs.values(), *subs.values())
    return {name: tuple(tuple(float(v) for v in row) for row in np.asarray(arr, dtype=float))
            for (name, _, _), arr in zip(program.matrices, arrays)}


class _NotMirrored(Exception):
    """An expression :class:`_PrintedValue` does not mirror (``lambdify`` then prints it)."""


class _PrintedValue:
    """The float that the numpy code ``lambdify`` prints for an expression computes.

    Printing the program as numpy code and compiling it costs more than the arithmetic.
    This walks each expression and does the arithmetic of the text ``NumPyPrinter`` would
    print for it, in the same order: the terms of a sum in ``as_ordered_terms`` order, added
    left to right; a product's factors in ``as_ordered_factors`` order, its numerator
    multiplied left to right and divided by the product of its denominator
    (``CodePrinter._print_Mul``: a negative coefficient printed as a leading minus, a
    rational coefficient as ``(p/q)``, a negative power as a factor of the denominator);
    ``x**n`` with an integer ``n`` (a float ``n`` when negative), ``sqrt`` for the
    power 1/2 and ``1/sqrt`` for -1/2; integers as Python ints, rationals as ``p/q``,
    floats from their printed digits.  Signs are applied where the text has them; IEEE
    negation is exact, so ``a - b`` is ``a + (-b)`` to the bit.  Anything else raises
    :class:`_NotMirrored`.  The test suite checks the floats against ``lambdify``'s.
    """

    def __init__(self, env):
        import numpy as np
        self.env = env
        self.sqrt = np.sqrt
        self.printer = _LambdifyPrinter()

    def __call__(self, expr):
        if expr.is_Symbol:
            return self.env[expr]
        if expr.is_Number:
            return self.number(expr)
        if expr.is_Add:
            terms = _ordered_terms(expr, None)
            value = self(terms[0])
            for term in terms[1:]:
                value = value + self(term)
            return value
        if expr.is_Mul:
            return self.mul(expr)
        if expr.is_Pow:
            return self.pow(expr)
        raise _NotMirrored(type(expr).__name__)

    def number(self, x):
        if x.is_Integer:
            return int(x)
        if x.is_Rational:
            return int(x.p) / int(x.q)
        if x.is_Float:
            return float(self.printer._print_Float(x))
        raise _NotMirrored(type(x).__name__)

    def mul(self, expr):
        c, e = expr.as_coeff_Mul()
        negative = c < 0
        if negative:
            expr = _keep_coeff(-c, e)
        numerator, denominator = [], []
        for item in expr.as_ordered_factors():
            if item.is_Pow and item.exp.is_Rational and item.exp.is_negative:
                if item.exp != -1:
                    denominator.append(sp.Pow(item.base, -item.exp, evaluate=False))
                else:
                    denominator.append(sp.Pow(item.base, -item.exp))
            else:
                numerator.append(item)
        value = self(numerator[0]) if numerator else 1
        for item in numerator[1:]:
            value = value * self(item)
        if denominator:
            d = self(denominator[0])
            for item in denominator[1:]:
                d = d * self(item)
            value = value / d
        return -value if negative else value

    def pow(self, expr):
        base, exp = expr.args
        if exp == sp.S.Half:
            return self.sqrt(self(base))
        if exp == -sp.S.Half:
            return 1 / self.sqrt(self(base))
        if exp.is_Integer:
            return self(base) ** (float(exp) if exp.is_negative else int(exp))
        if exp.is_Rational:
            return self(base) ** (int(exp.p) / int(exp.q))
        raise _NotMirrored("Pow")


def _evaluate_as_printed(program, defs, subs, temporaries, cells):
    """:func:`evaluate`'s numbers by :class:`_PrintedValue`, without printing the code."""
    env = {**defs, **subs}
    value = _PrintedValue(env)
    for sym, expr in temporaries:
        env[sym] = value(expr)
    out = {}
    for (name, (rows, cols), _), entries in zip(program.matrices, cells):
        M = [[0.0] * cols for _ in range(rows)]
        for i, j, e in entries:
            M[i][j] = float(value(e))
        out[name] = tuple(tuple(row) for row in M)
    return out


def _rational(r: sp.Rational) -> str:
    """A rational as a double literal: exact when the denominator is a power of two."""
    q = int(r.q)
    if q & (q - 1) == 0:
        return repr(float(r))
    return f"({int(r.p)}.0/{q}.0)"


@lru_cache(maxsize=16384)
def _ordered_terms(expr: sp.Expr, order) -> tuple[sp.Expr, ...]:
    return tuple(expr.as_ordered_terms(order=order))


_PRINTED: dict[type, dict[sp.Basic, str]] = {}


class _OrderedTermsOnce:
    """Printers that sort the terms of each sum once, whichever printer sees it first, and
    print each expression once per kind of printer.

    The same expressions are printed for numpy, Python and C, and the vehicle's program
    shares about half of its expressions with the complete system's; sorting the terms of
    a sum (``as_ordered_terms``) is a third of the printing.  Both the order and the
    printed text are functions of the expression alone (``==`` is structural, a Float's
    precision included), so remembering them changes nothing that is printed.
    """

    def doprint(self, expr, assign_to=None):
        if assign_to is not None or not isinstance(expr, sp.Basic) or expr.is_Matrix:
            return super().doprint(expr, assign_to)
        printed = _PRINTED.setdefault(type(self), {})
        text = printed.get(expr)
        if text is None:
            if len(printed) > 50000:
                printed.clear()
            text = printed[expr] = super().doprint(expr)
        return text

    def _as_ordered_terms(self, expr, order=None):
        order = order or self.order
        if order in ("old", "none"):
            return super()._as_ordered_terms(expr, order=order)
        return list(_ordered_terms(expr, order))


class _LambdifyPrinter(_OrderedTermsOnce, NumPyPrinter):
    """The printer ``lambdify(..., "numpy")`` makes for itself, with its settings."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "inline": True,
                          "allow_unknown_functions": True, "user_functions": {}})


class _NumericPrinting(_OrderedTermsOnce):
    """Shared by both printers: doubles at full precision, short integer powers expanded.

    ``x**3`` becomes ``(x*x*x)`` and ``x**-1`` ``(1.0/x)``; the parentheses matter because the
    result may stand in a divisor.  ``_sqrt`` names the language's square root.
    """

    _sqrt = "sqrt"

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Rational(self, expr):
        return _rational(expr)

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.as_base_exp()
        b = self.parenthesize(base, 100)
        if exp.is_Integer and 1 <= abs(int(exp)) <= 4:
            k = abs(int(exp))
            prod = b if k == 1 else "(" + "*".join([b] * k) + ")"
            return prod if exp > 0 else f"(1.0/{prod})"
        if exp == sp.Rational(1, 2):
            return f"{self._sqrt}({self._print(base)})"
        if exp == sp.Rational(-1, 2):
            return f"(1.0/{self._sqrt}({self._print(base)}))"
        return self._other_pow(expr, rational)

    def _other_pow(self, expr, rational):
        return super()._print_Pow(expr, rational=rational)


class _PyPrinter(_NumericPrinting, NumPyPrinter):
    """numpy printer with the module alias ``np``."""

    _sqrt = "np.sqrt"

    def __init__(self):
        super().__init__({"fully_qualified_modules": True, "inline": True,
                          "allow_unknown_functions": False})

    def _module_format(self, fqn, register=True):
        return super()._module_format(fqn, register).replace("numpy.", "np.")


class _CPrinter(_NumericPrinting, C99CodePrinter):
    """C99 printer: integers as double literals."""

    def _print_Integer(self, expr):
        return f"{int(expr)}.0" if abs(int(expr)) < 2**53 else super()._print_Integer(expr)

    def _other_pow(self, expr, rational):
        return C99CodePrinter._print_Pow(self, expr)


def print_program(program: MatrixProgram, language: str) -> dict:
    """Code strings for a program: temporaries and the non-zero matrix entries."""
    if language == "python":
        printer = _PyPrinter()
        doprint = printer.doprint
    elif language == "c":
        printer = _CPrinter()
        doprint = printer.doprint
    else:
        raise DerivationError(f"code language {language!r}: 'python' or 'c'")
    temps = [(sym.name, doprint(expr)) for sym, expr in program.temporaries]
    mats = []
    for name, shape, cells in program.matrices:
        mats.append({"name": name, "rows": shape[0], "cols": shape[1],
                     "entries": [{"i": i, "j": j, "code": doprint(e)} for i, j, e in cells]})
    return {"parameters": list(program.parameters), "temporaries": [
        {"name": n, "code": c} for n, c in temps], "matrices": mats}
