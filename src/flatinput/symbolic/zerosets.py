"""Where det Q and the relative-degree coefficient vanish, decided against the design domain."""

from __future__ import annotations

import numpy as np
import sympy as sp

from .forms import Note, ZeroSet
from .printers import latex
from ..support.budget import SOLVE_SECONDS, within
from .calculus import is_small
from .kept_answers import kept
from ..model.system import System

__all__ = ["zero_set"]


def zero_set(d, expr: sp.Expr, backend_expr, variables, samples, label: str) -> ZeroSet:
    """Where ``expr`` (det Q, or the relative-degree coefficient of design ``d``)
    vanishes: its factors, decided against the domain symbolically where one
    variable is involved, and its values at the domain ``samples``."""
    values = d.engine.compile([backend_expr], variables, d.system.nominal)(samples)[:, 0]
    values = values[np.isfinite(values)]
    min_abs = float(np.min(np.abs(values))) if len(values) else float("nan")
    constant, candidates = _factors(expr)
    symbols = {f: d.symbols_of(f) for f in candidates}
    factors = tuple(f for f in candidates if symbols[f] & set(variables))
    name = _LABELS.get(label, label)
    if not factors:         # (a state-dependent one only through its denominator)
        what = (" is a nonzero constant" if not d.symbols_of(expr) & set(variables) else
                " is never zero (its numerator is a nonzero constant)")
        return ZeroSet(expr, (), Note(name, " = ", _math(d, expr), what), "nonzero", min_abs)
    zeros = [_describe_zeros(d, f, symbols[f]) for f in factors]
    decided = [z for z in zeros if z[1] is not None]
    if any(z[1] == "vanishes" for z in decided) or (np.any(values > 0) and np.any(values < 0)):
        on_domain = "vanishes"
    elif len(decided) == len(zeros):
        on_domain = "nonzero"
    else:
        on_domain = "undecided"
    where = [part for i, z in enumerate(zeros) for part in ((" or ", z[0]) if i else (z[0],))]
    domain_text = {"nonzero": Note("nonzero on the design domain"),
                   "vanishes": Note("vanishes inside the design domain"),
                   "undecided": Note("not decided on the domain (numerically nonzero at the "
                                     "samples, min |", name, f"| = {min_abs:.3g})")}[on_domain]
    return ZeroSet(expr, factors, Note(name, " = 0 where ", *where, "; ", domain_text),
                   on_domain, min_abs)


#: The two expressions whose zero sets a design describes, in text and in LaTeX.
_LABELS = {"det Q": ("det Q", r"\det Q"),
           "dPhi_r/du_0": ("dPhi_r/du_0", r"\partial \Phi_r / \partial u_0")}


def _math(d, expr: sp.Expr):
    """``expr`` itself for a note, or the size note of a large one (as text; printing
    a large one only to compare took most of a six-state design's report)."""
    return expr if is_small(expr, 300) else d.short_text(expr)

def _describe_zeros(d, factor: sp.Expr, symbols: set) -> tuple[str, str | None]:
    """Describe factor = 0 and decide, for one-variable factors, if it meets the domain."""
    variables = sorted(symbols - set(d.system.nominal), key=str)
    math = _math(d, factor)
    text = Note(sp.Eq(math, 0, evaluate=False) if isinstance(math, sp.Basic) else f"{math} = 0")
    if len(variables) != 1 or variables[0] not in d.system.states:
        return text, None
    var = variables[0]
    interval = _interval_of(var, d.system, d.system.nominal)
    equation = factor.subs(d.system.nominal)
    roots = kept("solveset", (equation, var, interval), lambda: _roots(equation, var, interval))
    if roots is None:
        return text, None
    if roots is sp.S.EmptySet:
        return text, "nonzero"
    if isinstance(roots, sp.FiniteSet):
        if factor == var:
            return text, "vanishes"
        listed = ", ".join(map(str, roots))
        member = (f"{var} in {{{listed}}}", rf"{latex(var)} \in {latex(roots)}")
        return Note(text, " (", member, ")"), "vanishes"
    return text, None


def _factors(expr: sp.Expr) -> tuple[sp.Expr, list[sp.Expr]]:
    """Constant and distinct non-constant numerator factors (factoring only small ones)."""
    if is_small(expr, 300):
        numerator = sp.fraction(sp.together(expr))[0]
        try:
            finished, listed = within(SOLVE_SECONDS, lambda: sp.factor_list(numerator))
            if finished and listed is not None:
                return listed[0], [base for base, _ in listed[1]]
        except sp.PolynomialError:
            finished, factored = within(SOLVE_SECONDS, lambda: sp.factor(numerator))
            expr = factored if finished else numerator
    if isinstance(expr, sp.Mul):
        bases = [a.base if isinstance(a, sp.Pow) and a.exp.is_positive else a for a in expr.args]
        return 1, list(dict.fromkeys(b for b in bases if not b.is_number))
    return 1, [expr]


def _roots(equation: sp.Expr, var: sp.Symbol, interval: sp.Set) -> tuple:
    """``equation = 0``'s solutions in ``interval``, and whether solveset decided in
    time (it raises many types on what it cannot decide: undecided then too; the
    solutions are then None)."""
    finished, roots = within(SOLVE_SECONDS, lambda: sp.solveset(equation, var, interval),
                             failing=(Exception,))
    return roots, finished


def _interval_of(var: sp.Symbol, system: System, constants: dict) -> sp.Set:
    """The interval of ``var`` implied by the domain's one-variable inequalities (kept
    for the next process: solving them is most of a small model's zero sets)."""
    relations = tuple(relation.subs(constants) for relation in system.domain)
    return kept("interval", (var, *relations), lambda: (_intersection(var, relations), True))


def _intersection(var: sp.Symbol, relations: tuple) -> sp.Set:
    """The reals where every relation of ``var`` alone holds."""
    interval = sp.S.Reals
    for relation in relations:
        if relation.free_symbols == {var}:
            try:
                interval = interval.intersect(sp.solve_univariate_inequality(
                    relation, var, relational=False))
            except (NotImplementedError, ValueError):
                continue
    return interval
