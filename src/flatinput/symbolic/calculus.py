"""Symbolic workhorses: Lie derivatives, Jacobians and determinants.

Differentiation runs on SymEngine when it is installed (two to three orders of
magnitude faster than SymPy on the six-state model) and on SymPy otherwise;
both engines give the same expressions up to SymPy's canonical form.  Results
are converted to SymPy only when asked for.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Sequence

import numpy as np
import sympy as sp
from ..support.budget import TIDY_SECONDS, within
from ..model.numeric import compile_numeric
from .kept_answers import kept

try:  # SymEngine is a dependency, but the SymPy path must keep working without it.
    import symengine as se
except ImportError:  # pragma: no cover - exercised by the backend="sympy" tests
    se = None

__all__ = ["Engine", "available_backends", "minors", "determinant_and_last_cofactors", "tidy",
           "is_small"]


def available_backends() -> list[str]:
    """Names of the symbolic backends importable here."""
    return ["symengine", "sympy"] if se is not None else ["sympy"]


class Engine:
    """A symbolic backend: convert, differentiate, build matrices.

    Parameters
    ----------
    backend : {"auto", "symengine", "sympy"}
        ``"auto"`` picks SymEngine when it is installed.
    """

    def __init__(self, backend: str = "auto"):
        if backend == "auto":
            backend = available_backends()[0]
        if backend not in ("symengine", "sympy"):
            raise ValueError(f"unknown symbolic backend {backend!r} (use 'symengine' or 'sympy')")
        if backend == "symengine" and se is None:
            raise ValueError("the symengine backend is not installed (pip install symengine)")
        self.name = backend
        self._lib = se if backend == "symengine" else sp

    def convert(self, expr):
        """SymPy expression -> backend expression."""
        return se.sympify(expr) if self.name == "symengine" else sp.sympify(expr)

    def to_sympy(self, expr) -> sp.Expr:
        """Backend expression -> SymPy expression."""
        return sp.sympify(expr)

    def compile(self, exprs: Sequence, args: Sequence, constants: dict | None = None):
        """Vectorised numeric function of backend expressions.

        ``f(points)`` maps an ``(N, len(args))`` array to ``(N, len(exprs))``.
        Arguments get private names first: SymEngine's CSE names its
        temporaries ``x0, x1, ...`` and returns wrong values when a model uses
        the same names.
        """
        if self.name == "sympy":
            return compile_numeric(exprs, args, constants)
        private = [se.Symbol(f"_arg{i}_") for i in range(len(args))]
        replace = {self.convert(a): p for a, p in zip(args, private)}
        replace.update({self.convert(k): se.Float(v) for k, v in (constants or {}).items()})
        exprs = [self.convert(e).xreplace(replace) for e in exprs]
        # The interpreting backend: these functions are evaluated once, on the domain's
        # samples, and LLVM's build (SymEngine's default where it has LLVM) took 4 ms
        # of each against 0.03 ms.
        function = se.Lambdify(private, exprs, cse=True, real=True, backend="lambda")

        def evaluate(points):
            points = np.atleast_2d(np.asarray(points, dtype=float))
            with np.errstate(all="ignore"):
                return np.asarray(function(points), dtype=float).reshape(len(points), len(exprs))

        return evaluate

    def diff(self, expr, symbol):
        return expr.diff(symbol)

    def zero(self):
        return self._lib.Integer(0)

    def lie(self, expr, vector_field: Sequence, variables: Sequence):
        """Lie derivative L_f expr = d expr/dx . f, skipping zero terms."""
        total = self.zero()
        for fi, xi in zip(vector_field, map(self.convert, variables)):
            if fi != 0 and xi in expr.free_symbols:
                total = total + self.diff(expr, xi) * fi
        return total

    def jacobian(self, exprs: Sequence, variables: Sequence) -> list[list]:
        variables = [self.convert(v) for v in variables]
        return [[self.diff(e, v) if v in e.free_symbols else self.zero() for v in variables]
                for e in exprs]


def minors(matrix: Sequence[Sequence]):
    """Memoised Laplace-expansion minors of a square matrix, without division.

    Returns a function ``minor(rows, cols)`` giving the determinant of the
    submatrix on the (sorted) tuples ``rows`` and ``cols``.  Expanding along the
    sparsest row keeps the unit rows of observability matrices cheap and never
    divides, so no cancellation is needed (Bareiss would divide by trigonometric
    pivots that do not cancel symbolically).
    """

    @lru_cache(maxsize=None)
    def minor(rows: tuple[int, ...], cols: tuple[int, ...]):
        if len(rows) == 1:
            return matrix[rows[0]][cols[0]]
        row = min(rows, key=lambda r: sum(matrix[r][c] != 0 for c in cols))
        rest = tuple(r for r in rows if r != row)
        sign_row = rows.index(row)
        total = 0
        for position, col in enumerate(cols):
            entry = matrix[row][col]
            if entry == 0:
                continue
            sub = minor(rest, cols[:position] + cols[position + 1:])
            if sub == 0:
                continue
            sign = -1 if (sign_row + position) % 2 else 1
            total = total + sign * entry * sub
        return total

    return minor


def determinant_and_last_cofactors(matrix: Sequence[Sequence]):
    """det(M) and the cofactors C_{n-1, i} of its last row.

    ``adj(M)[:, n-1] = (C_{n-1, 0}, ..., C_{n-1, n-1})``, so with these
    ``M^{-1} e_n = cofactors / det``.
    """
    n = len(matrix)
    minor = minors(matrix)
    everything = tuple(range(n))
    cofactors = []
    upper = everything[:-1]
    for i in range(n):
        cols = tuple(c for c in everything if c != i)
        sign = -1 if (n - 1 + i) % 2 else 1
        cofactors.append(sign * minor(upper, cols) if n > 1 else 1)
    det = 0
    for i in range(n):
        entry = matrix[n - 1][i]
        if entry != 0:
            det = det + entry * cofactors[i]
    return det, cofactors


def is_small(expr: sp.Basic, budget: int = 400) -> bool:
    """Whether ``expr`` has at most ``budget`` nodes (cost O(budget), not O(size))."""
    for count, _ in enumerate(sp.preorder_traversal(expr)):
        if count > budget:
            return False
    return True


def _has_high_power_of_sum(expr: sp.Basic, limit: int = 12) -> bool:
    """Whether ``expr`` holds ``(a + b)**n`` with ``|n| > limit`` (expansion explodes)."""
    return any(p.base.is_Add and p.exp.is_Integer and abs(p.exp) > limit
               for p in expr.atoms(sp.Pow))


def tidy(expr: sp.Expr, budget: int = 400, simplify_budget: int = 120) -> sp.Expr:
    """Simplify small expressions for reading; leave large ones unexpanded.

    ``sympy.simplify`` (trigsimp in particular) takes seconds on a few hundred
    nodes, so it is tried only below ``simplify_budget``; ``cancel`` and
    ``factor`` up to ``budget``, and not on high powers of sums, which they
    would expand term by term.  Each runs within
    :data:`~flatinput.support.budget.TIDY_SECONDS`; one that does not finish is left out.
    The answers are kept for the process, and on disk for the next
    (:mod:`~flatinput.symbolic.kept_answers`): a model designed again (another design
    object, the command line's next run) asks the same expressions, which take the cart
    13 s.
    """
    if not is_small(expr, budget) or _has_high_power_of_sum(expr):
        return expr
    return _tidied(expr, simplify_budget)


@lru_cache(maxsize=4096)
def _tidied(expr: sp.Expr, simplify_budget: int) -> sp.Expr:
    """:func:`tidy`'s answer for a small ``expr``, from its record if there is one."""
    return kept("tidy", (expr, simplify_budget), lambda: _simplest(expr, simplify_budget))


def _simplest(expr: sp.Expr, simplify_budget: int) -> tuple[sp.Expr, bool]:
    """The simplest of ``expr``, its cancelled and factored forms and (below
    ``simplify_budget`` nodes) its simplified form, by operation count then length; and
    whether every step finished."""
    candidates = [expr]
    steps = [sp.cancel, sp.factor] + ([sp.simplify] if is_small(expr, simplify_budget) else [])
    for step in steps:     # simplify may fail on exotic input: then keep the rest
        finished, value = within(TIDY_SECONDS, lambda: step(expr), failing=(Exception,))
        if finished:
            candidates.append(value)
    answer = min(candidates, key=lambda e: (sp.count_ops(e), len(str(e))))
    return answer, len(candidates) == len(steps) + 1
