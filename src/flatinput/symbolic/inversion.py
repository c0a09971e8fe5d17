"""Closed-form inversion of the maps y_k = F_k(x, ...) with a branch from the domain.

The same mechanism serves the observer-canonical-form map (xi = phi(x)) and
the elimination of x from the output derivatives (y_k = Phi_k(x, u)).  Unknowns
are solved one at a time from an equation that holds only one of them; when
several roots exist the one that reproduces sampled domain points is kept.  A
remaining block that is linear in its unknowns is solved as a linear system.
Anything else is reported as "no closed form", with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
import sympy as sp

from ..support.budget import SOLVE_SECONDS, within
from .forms import Note
from .kept_answers import kept
from ..model.numeric import compile_numeric

__all__ = ["Inversion", "invert"]

_MAX_OPS = 600  # equations larger than this are not handed to sympy.solve


@dataclass(frozen=True)
class Inversion:
    """Result of :func:`invert`.

    Attributes
    ----------
    solution : dict or None
        Unknown -> closed-form expression in the targets (and known symbols),
        or None if no closed form was found.
    reason : str
        Why there is no closed form ("" when there is one).
    branches : list of str
        Where a root was chosen among several, which one and why.
    """

    solution: dict | None
    reason: str = ""
    branches: tuple[str, ...] = ()


@lru_cache(maxsize=1024)
def _roots(equation: sp.Expr, var: sp.Symbol) -> tuple:
    """``sympy.solve``'s roots of ``equation`` for ``var``, kept for the process (a model
    designed again, by another design object or an in-process command, asks the same
    equations) and in the cache folder for the next one (:mod:`.kept_answers`: most
    of a small model's design in a new process was these solves, 0.8 s of the
    pendulum's 3.3-s ``simulate``).  A solve cut by its deadline raises, and is kept
    by neither."""
    roots = kept("roots", (equation, var), lambda: (sp.Tuple(*sp.solve(equation, var)), True))
    return tuple(roots or ())


def invert(exprs: Sequence[sp.Expr], targets: Sequence[sp.Symbol], unknowns: Sequence[sp.Symbol],
           known: Sequence[sp.Symbol], samples: np.ndarray, constants: dict) -> Inversion:
    """Solve ``targets[k] = exprs[k](unknowns, known)`` for the unknowns.

    Parameters
    ----------
    exprs : sequence of sympy.Expr
        The map, one expression per target.
    targets : sequence of sympy.Symbol
        Symbols naming the values of the map (e.g. ``xi_k`` or ``y_k``).
    unknowns : sequence of sympy.Symbol
        The variables to solve for (the states).
    known : sequence of sympy.Symbol
        Further variables the map depends on (e.g. input derivatives).
    samples : numpy.ndarray
        Points ``(unknowns..., known...)`` of the design domain; a branch is
        accepted only if it reproduces every one of them.
    constants : dict
        Nominal parameter values for the numeric branch check.

    Returns
    -------
    Inversion
    """
    equations = [sp.sympify(e) - t for e, t in zip(exprs, targets)]
    pending = list(unknowns)
    solution: dict = {}
    branches: list[str] = []
    slow: list[str] = []           # unknowns whose sympy.solve ran out of time
    # Targets of each sample: evaluate the map at the sample points.
    sample_targets = compile_numeric(exprs, [*unknowns, *known], constants)(samples)
    columns = {s: samples[:, i] for i, s in enumerate([*unknowns, *known])}
    columns.update({t: sample_targets[:, k] for k, t in enumerate(targets)})

    def reproduces(var, candidate) -> bool:
        args = [*targets, *known]
        value = compile_numeric([candidate], args, constants)(
            np.column_stack([columns[a] for a in args]))[:, 0]
        truth = columns[var]
        return bool(np.all(np.isfinite(value))
                    and np.allclose(value, truth, rtol=1e-7, atol=1e-7))

    while pending:
        equations = [e.xreplace(solution) for e in equations]
        holding = [(e, [v for v in pending if e.has(v)]) for e in equations]
        single = [(e, vs[0]) for e, vs in holding if len(vs) == 1 and sp.count_ops(e) <= _MAX_OPS]
        progress = False
        for equation, var in single:
            if str(var) in slow:     # one budget per unknown, not one per equation
                continue
            try:
                finished, roots = within(SOLVE_SECONDS, lambda: _roots(equation, var))
            except (NotImplementedError, ValueError, TypeError):
                continue
            if not finished or roots is None:
                slow.append(str(var))
                continue
            good = [r for r in roots if reproduces(var, _express(r, solution))]
            if not good:
                continue
            chosen = min(good, key=sp.count_ops)
            if len(roots) > 1:
                branches.append(Note(sp.Eq(var, chosen), f" (of {len(roots)} roots; "
                                     "the one that holds on the design domain)"))
            solution[var] = chosen
            pending.remove(var)
            equations.remove(equation)
            progress = True
            break
        if progress:
            continue
        finished, linear = within(SOLVE_SECONDS, lambda: _solve_linear(equations, pending))
        if linear is None:
            names = ", ".join(map(str, pending))
            if slow or not finished:
                return Inversion(None, f"sympy.solve did not finish within {SOLVE_SECONDS:g} s "
                                       f"for {', '.join(slow) or names}", tuple(branches))
            return Inversion(None, f"the equations couple {names} nonlinearly and no "
                                   "equation isolates a single one of them", tuple(branches))
        for var, value in linear.items():
            if not reproduces(var, _express(value, solution)):
                return Inversion(None, f"the linear solution for {var} fails on the domain "
                                       "(singular linear block)", tuple(branches))
        solution.update(linear)
        pending = []
    solution = {v: _express(solution[v], solution) for v in unknowns}
    return Inversion(solution, "", tuple(branches))


def _express(expr: sp.Expr, solution: dict) -> sp.Expr:
    """Substitute already-solved unknowns until none is left."""
    for _ in range(len(solution) + 1):
        new = expr.xreplace(solution)
        if new == expr:
            break
        expr = new
    return expr


def _solve_linear(equations, unknowns):
    equations = [e for e in equations if any(e.has(v) for v in unknowns)]
    if len(equations) < len(unknowns) or any(sp.count_ops(e) > _MAX_OPS for e in equations):
        return None
    try:
        matrix, rhs = sp.linear_eq_to_matrix(equations, unknowns)
    except ValueError:  # sympy's NonlinearError is a ValueError
        return None
    if matrix.shape[0] != matrix.shape[1] or matrix.det() == 0:
        return None
    values = matrix.LUsolve(rhs)
    return {v: sp.cancel(values[i]) for i, v in enumerate(unknowns)}
