"""Polynomial algebra on SymPy expressions without the general machinery's overhead.

The model's expressions are polynomials in the coordinates, velocities and inputs whose
coefficients are products of parameters, numbers and the mode-shape symbols.  For these,
``sp.expand``, ``Matrix.jacobian`` and ``sp.diff`` spend most of their time in hint
dispatch and ``Derivative`` bookkeeping.  The functions here do the same algebra directly
on the terms (distributing products, reading off coefficients) and return the same
canonical SymPy expressions: SymPy's ``Add`` and ``Mul`` constructors combine like terms
and powers whatever the route, so the results compare equal (``==``) to what ``expand``
and ``jacobian`` give, which the tests check.
"""

from __future__ import annotations

from itertools import product

import sympy as sp

from flexrail.errors import DerivationError


def expand(expr: sp.Expr) -> sp.Expr:
    """``sp.expand(expr)`` for sums and products of monomials and positive integer powers
    of sums (anything else, e.g. a product with a sum in its denominator, goes to
    ``sp.expand`` itself)."""
    if expr.is_Atom:
        return expr
    if expr.is_Add:
        args = [expand(a) for a in expr.args]
        return expr if all(a is b for a, b in zip(args, expr.args)) else sp.Add(*args)
    if expr.is_Mul:
        if _sum_in_denominator(expr):
            return sp.expand(expr)     # expand also multiplies out the denominator
        args = [expand(f) for f in expr.args]
        if all(a is b and not a.is_Add for a, b in zip(args, expr.args)):
            return expr
        return sp.Add(*_products(args))
    if expr.is_Pow:
        base, exp = expr.args
        if base.is_Atom and exp.is_Rational:
            return expr
        if base.is_Add and exp.is_Integer and 0 < exp <= 4:
            terms = sp.Add.make_args(expand(base))
            return sp.Add(*[sp.Mul(*combo) for combo in product(terms, repeat=int(exp))])
    return sp.expand(expr)


def expand_matrix(M: sp.MatrixBase) -> sp.Matrix:
    """:func:`expand` of every entry (``M.applyfunc(sp.expand)``)."""
    return M.applyfunc(expand)


def _sum_in_denominator(term: sp.Expr) -> bool:
    return any(f.is_Pow and not f.base.is_Atom and f.exp.is_negative
               for f in sp.Mul.make_args(term))


def _products(factors) -> list[sp.Expr]:
    """The terms of the expanded product of expanded factors: one Mul per choice of term
    (``sp.expand`` of those with a sum in the denominator, which it multiplies out)."""
    terms = [sp.Add.make_args(f) for f in factors]
    out = [sp.Mul(*combo) for combo in product(*terms)]
    if not any(_sum_in_denominator(t) for ts in terms for t in ts):
        return out      # a product of terms without a sum in a denominator has none either
    return [sp.expand(t) if _sum_in_denominator(t) else t for t in out]


def matmul(A: sp.MatrixBase, B: sp.MatrixBase) -> sp.Matrix:
    """``expand_matrix(A * B)`` for matrices of expanded entries, zeros skipped."""
    if A.cols != B.rows:
        raise DerivationError(f"cannot multiply {A.shape} by {B.shape}")
    rows_A = [[(k, A[i, k]) for k in range(A.cols) if A[i, k] != 0] for i in range(A.rows)]
    cols_B = [{k: B[k, j] for k in range(B.rows) if B[k, j] != 0} for j in range(B.cols)]
    return sp.Matrix(A.rows, B.cols, lambda i, j: sp.Add(*[
        t for k, a in rows_A[i] if k in cols_B[j] for t in _products((a, cols_B[j][k]))]))


def combination(pairs) -> sp.Matrix:
    """``expand_matrix(Σ w_k R_k)`` for (weight, matrix) pairs of expanded expressions."""
    pairs = [(w, R) for w, R in pairs if w != 0]
    shape = pairs[0][1].shape
    return sp.Matrix(*shape, lambda i, j: sp.Add(*[
        t for w, R in pairs if R[i, j] != 0 for t in _products((w, R[i, j]))]))


def terms(expr: sp.Expr, variables) -> list[tuple[sp.Expr, tuple[int, ...]]]:
    """An expanded polynomial in ``variables`` as (coefficient, exponents) per term.

    The coefficient is the product of the term's other factors (parameters, numbers),
    the exponents are those of ``variables``, in their order.
    """
    index = {v: k for k, v in enumerate(variables)}
    out = []
    for term in sp.Add.make_args(expr):
        powers = [0] * len(index)
        rest = []
        for factor in sp.Mul.make_args(term):
            base, exp = factor.as_base_exp()
            k = index.get(base)
            if k is not None and exp.is_Integer and exp > 0:
                powers[k] += int(exp)
            else:
                rest.append(factor)
        out.append((sp.Mul(*rest), tuple(powers)))
    return out


def gradient(poly_terms, variables, wrt, sign: int = 1) -> list[list[sp.Expr]]:
    """``sign`` times the partial derivatives, w.r.t. each of ``wrt``, of a polynomial
    given by its :func:`terms`, each as the list of its terms:
    ∂(c·Πx_j^p_j)/∂x_k = p_k c x_k^(p_k - 1) Π_(j≠k) x_j^p_j."""
    index = {v: k for k, v in enumerate(variables)}
    grads = []
    for x in wrt:
        k = index[x]
        parts = []
        for c, powers in poly_terms:
            if powers[k]:
                monomial = [v ** (p - (j == k)) for j, (v, p) in enumerate(zip(variables, powers))
                            if p - (j == k)]
                parts.append(sp.Mul(c, sign * powers[k], *monomial))
        grads.append(parts)
    return grads


def linear_coefficients(exprs, variables) -> sp.Matrix:
    """The Jacobian of expanded expressions linear in ``variables``: entry (i, j) is the sum
    of the coefficients of ``variables[j]`` in ``exprs[i]``, read off its terms."""
    rows = []
    for expr in exprs:
        row = [[] for _ in variables]
        for c, powers in terms(expr, variables):
            degree = sum(powers)
            if degree > 1:
                raise DerivationError(f"{expr} is not linear in {tuple(variables)}")
            if degree:
                row[powers.index(1)].append(c)
        rows.append([sp.Add(*cs) for cs in row])
    return sp.Matrix(rows)


def hessian(expr: sp.Expr, variables) -> sp.Matrix:
    """``sp.hessian(expr, variables)`` of a polynomial in ``variables`` of degree <= 2:
    the coefficients of its expanded gradient."""
    grad = gradient(terms(expand(expr), variables), variables, variables)
    return linear_coefficients([sp.Add(*parts) for parts in grad], variables)


__all__ = ["expand", "expand_matrix", "matmul", "combination", "terms", "gradient",
           "linear_coefficients", "hessian"]
