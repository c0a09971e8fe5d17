"""The compensator's step, written once: from the equation's coefficients (or the
paper's rule) to the real roots u[k], their order, the choice among them and the
answer where there is none.

:func:`candidates` and :func:`compensate` build ``FunctionDefinition`` trees in
the step program's convention: the state ``x_0, ...``, the input history
``h_0 = u[k-1], ..., h_{m-1}``, the ``demand`` v, ``previous`` = u[k-1] (where
roots are measured from), ``dt``, and three work arrays the caller owns (no
target allocates in the step): ``found`` and ``ranked`` (one place per root) and
``coeff`` (the polynomial, highest power first).  They call the model pieces of
:func:`flatinput.laws.stepgen.controller_step` (``coefficients``, ``paper_parts`` or,
for an equation solved by Newton, ``residual``: its value and derivative in u[k]),
``lookahead_score`` (:mod:`flatinput.program.prediction`) for the lookahead
choice and, above degree two, ``_real_roots`` and ``_least_residual`` (the
eigenvalue solves each target supplies: numba's and NumPy's; C covers degree
two at most).

:func:`compensate` (:func:`candidates`, then :func:`choose`) returns ``(u, flag)``: :data:`OK`, :data:`DEGRADED` (no real
root: the least-residual u[k]), :data:`NO_ROOT` or :data:`NOT_FINITE` (no
input: the coefficients or the rule are not finite); u is u[k-1] for the last
two.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return, While, break_

from .nodes import (If, Results, Unpack, call, copysign, definition, isfinite, negation,
                    scalars)

__all__ = ["candidates", "choose", "compensate", "compensator_functions", "REAL_TOLERANCE",
           "work_arrays", "admitted", "LIMITS", "OK", "DEGRADED", "NO_ROOT", "NOT_FINITE",
           "NEWTON_ITERATIONS", "NEWTON_HALVINGS"]

#: A root counts as real where |imag| <= REAL_TOLERANCE * (1 + |real|): a double
#: root that rounding has split into a complex pair stays a root.
REAL_TOLERANCE = 1e-9

OK, DEGRADED, NO_ROOT, NOT_FINITE = 0, 1, 2, 3

_I = sp.Symbol("i", integer=True)
_J = sp.Symbol("j", integer=True)
_COUNT = sp.Symbol("count", integer=True)

#: The actuator's limits (u_min, u_max, du_max), an argument of the steps that rank
#: inputs by what they predict: they rank each as the actuator would apply it.
LIMITS = sp.IndexedBase("limits", shape=(3,))


def admitted(u, previous, dt):
    """What the actuator applies of ``u`` after ``previous`` (:mod:`flatinput.program.actuator`)."""
    return call("actuator", u, previous, LIMITS[0], LIMITS[1], LIMITS[2], dt)


def work_arrays(degree: int):
    """The step's work arrays ``found``, ``ranked`` (a place per root) and ``coeff``."""
    places = max(degree, 1)
    return (sp.IndexedBase("found", shape=(places,)), sp.IndexedBase("ranked", shape=(places,)),
            sp.IndexedBase("coeff", shape=(degree + 1,)))


def _parameters(n: int, m: int, degree: int) -> list:
    found, ranked, coeff = work_arrays(degree)
    return [*scalars("x", n), *scalars("h", m), sp.Symbol("demand"), sp.Symbol("previous"),
            sp.Symbol("dt"), found, ranked, coeff]


def _solve(degree: int) -> list:
    """``count`` real roots of c_0 w^d + ... + c_d into ``found`` (closed forms up to
    degree two; numerically stable quadratic formula)."""
    found, _, coeff = work_arrays(degree)
    c = scalars("c", degree + 1)
    if degree == 1:
        return [Assignment(_COUNT, 0),
                If(abs(c[0]) > 0, [Assignment(found[0], -c[1] / c[0]), Assignment(_COUNT, 1)])]
    if degree == 2:
        disc, q, re, im = sp.symbols("disc q re im")
        return [
            Assignment(_COUNT, 0),
            If(negation(abs(c[0]) > 0),           # a linear equation this time
               [If(abs(c[1]) > 0, [Assignment(found[0], -c[2] / c[1]), Assignment(_COUNT, 1)])],
               [Assignment(disc, c[1] * c[1] - 4 * c[0] * c[2]),
                If(disc >= 0,
                   [Assignment(q, -sp.Float(0.5) * (c[1] + copysign(sp.sqrt(disc), c[1]))),
                    Assignment(found[0], q / c[0]),
                    Assignment(found[1], found[0]),
                    If(abs(q) > 0, [Assignment(found[1], c[2] / q)]),
                    Assignment(_COUNT, 2)],
                   # a pair split from a double root by rounding: its real part, twice
                   [Assignment(re, -c[1] / (2 * c[0])),
                    Assignment(im, sp.sqrt(-disc) / (2 * abs(c[0]))),
                    If(im <= REAL_TOLERANCE * (1 + abs(re)),
                       [Assignment(found[0], re), Assignment(found[1], re),
                        Assignment(_COUNT, 2)])])])]
    return [Assignment(_COUNT, call("_real_roots", coeff, found))]


def _rank(degree: int) -> list:
    """The finite roots of ``found`` into ``ranked``, nearest ``previous`` first (a tie
    keeps their order): ``count`` becomes their number."""
    found, ranked, _ = work_arrays(degree)
    previous, kept, value = sp.Symbol("previous"), sp.Symbol("kept", integer=True), \
        sp.Symbol("value")
    keep = [Assignment(kept, 0),
            For(_I, sp.Range(0, _COUNT), [
                If(isfinite(found[_I]), [Assignment(ranked[kept], found[_I]),
                                          Assignment(kept, kept + 1)])])]
    if degree < 2:                       # one root at most: nothing to order
        return [*keep, Assignment(_COUNT, kept)]
    return [
        *keep,
        For(_I, sp.Range(1, kept), [     # insertion sort by the distance to u[k-1]
            Assignment(value, ranked[_I]),
            Assignment(_J, _I - 1),
            While(_J >= 0, [
                If(negation(abs(ranked[_J] - previous) > abs(value - previous)), [break_]),
                Assignment(ranked[_J + 1], ranked[_J]),
                Assignment(_J, _J - 1)]),
            Assignment(ranked[_J + 1], value)]),
        Assignment(_COUNT, kept)]


def candidates(n: int, m: int, degree: int, solution: str) -> FunctionDefinition:
    """``candidates(x.., h.., demand, previous, dt, found, ranked, coeff)``: every
    real u[k] the compensator equation admits for the demand, nearest u[k-1] first, in
    ``ranked``; their count, or -1 where the coefficients (or the rule) are not finite.
    The equation, less the demand, is left in ``coeff``.

    ``solution`` is the compensator's: ``"rule"`` (the paper's, one u[k]),
    ``"polynomial"`` (of ``degree`` in u[k]) or ``"newton"`` (:func:`_newton`: one
    root at most)."""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt = sp.symbols("demand previous dt")
    found, ranked, _ = work_arrays(degree)
    if solution == "rule":
        a0, at, bb, den, u = sp.symbols("a0 at bb den u")
        body = [Unpack([a0, at, bb], call("paper_parts", *x, previous)),
                Assignment(den, at + bb / dt),
                If(negation(abs(den) > 0), [Return(-1)]),
                Assignment(u, (demand - a0 + bb * previous / dt) / den),
                If(negation(isfinite(u)), [Return(-1)]),
                Assignment(ranked[0], u),
                Return(1)]
    elif solution == "newton":
        body = _newton(n, m)
    else:
        c, coeff = scalars("c", degree + 1), work_arrays(degree)[2]
        body = [Unpack(c, call("coefficients", *x, *h, dt)),
                Assignment(c[degree], c[degree] - demand),
                If(negation(sp.And(*[isfinite(ci) for ci in c])), [Return(-1)]),
                *(Assignment(coeff[i], c[i]) for i in range(degree + 1)),
                Return(call("nearest_roots", previous, found, ranked, coeff))]
    return definition("candidates", _parameters(n, m, degree), body)


def nearest_roots(degree: int) -> FunctionDefinition:
    """``nearest_roots(previous, found, ranked, coeff)``: the real roots of the
    polynomial ``coeff`` of ``degree``, nearest ``previous`` first, in ``ranked``;
    their count.  (It reads no model function: kernels share it compiled.)"""
    found, ranked, coeff = work_arrays(degree)
    c = scalars("c", degree + 1) if degree <= 2 else []     # (above, the eigenvalues')
    return definition("nearest_roots", [sp.Symbol("previous"), found, ranked, coeff], [
        *(Assignment(ci, coeff[i]) for i, ci in enumerate(c)),
        *_solve(degree), *_rank(degree), Return(_COUNT)])


#: Newton's iterations, and the halvings of a step that does not reduce |residual|.
NEWTON_ITERATIONS, NEWTON_HALVINGS = 60, 30


def _newton(n: int, m: int) -> list:
    """Safeguarded Newton on ``residual(x.., w, h.., dt) - demand`` from u[k-1]: a step
    is halved until it reduces |residual|; the root (to 1e-12 (1 + |demand|)) goes to
    ``ranked``, count 1, or none is found, count 0."""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt = sp.symbols("demand previous dt")
    _, ranked, _ = work_arrays(1)
    w, g, dg, gn, dgn, trial, step, accepted = sp.symbols("w g dg gn dgn trial step accepted")
    return [
        Assignment(w, previous),
        Unpack([g, dg], call("residual", *x, w, *h, dt)),
        Assignment(g, g - demand),
        For(_I, sp.Range(0, NEWTON_ITERATIONS), [
            If(abs(g) <= sp.Float(1e-12) * (1 + abs(demand)),
               [Assignment(ranked[0], w), Return(1)]),
            # (|dg| <= 0 for dg == 0: C's -Wfloat-equal)
            If(sp.Or(abs(dg) <= 0, negation(isfinite(dg))), [break_]),
            Assignment(step, g / dg),
            Assignment(accepted, 0.0),     # (a number, not a bool: C has none)
            For(_J, sp.Range(0, NEWTON_HALVINGS), [
                Assignment(trial, w - step),
                Unpack([gn, dgn], call("residual", *x, trial, *h, dt)),
                Assignment(gn, gn - demand),
                If(abs(gn) < abs(g), [Assignment(accepted, 1.0), break_]),
                Assignment(step, step / 2)]),
            If(accepted <= 0, [break_]),
            Assignment(w, trial), Assignment(g, gn), Assignment(dg, dgn)]),
        Return(0)]


def choose(n: int, degree: int, solution: str, root_choice: str,
           without_root: str) -> FunctionDefinition:
    """``choose(x.., count, previous, dt, found, ranked, coeff, limits)``: the
    compensator's answer to what :func:`candidates` found (``count`` and ``ranked``,
    the equation left in ``coeff``), ``(u, flag)`` (see the module's flags).

    Its declared strategies select the pieces: ``root_choice`` ``"nearest"`` takes
    the root nearest u[k-1], ``"lookahead"`` the one of best ``lookahead_score``
    (the nearest among equals), each root scored as the actuator of ``limits``
    would apply it; ``without_root`` ``"least_residual"`` takes, where
    there is no real root, the real critical point of the squared residual
    nearest u[k-1] (for a quadratic, its vertex), ``"singular"`` gives none."""
    x = scalars("x", n)
    previous, dt = sp.Symbol("previous"), sp.Symbol("dt")
    found, ranked, coeff = work_arrays(degree)
    u, best, here = sp.symbols("u best here")
    body = [If(_COUNT < 0, [Results([previous, NOT_FINITE])])]
    if without_root == "least_residual" and solution == "polynomial" and degree >= 2:
        if degree == 2:
            residual = [If(abs(coeff[0]) > 0, [Assignment(u, -coeff[1] / (2 * coeff[0])),
                                               If(isfinite(u), [Results([u, DEGRADED])])])]
        else:
            residual = [Assignment(u, call("_least_residual", coeff, previous)),
                        If(isfinite(u), [Results([u, DEGRADED])])]
        body.append(If(sp.Eq(_COUNT, 0), residual))
    body += [If(sp.Eq(_COUNT, 0), [Results([previous, NO_ROOT])]),
             Assignment(u, ranked[0])]
    if root_choice == "lookahead" and degree >= 2:
        body += [If(_COUNT >= 2, [
            Assignment(best, call("lookahead_score", *x, admitted(ranked[0], previous, dt),
                                  dt)),
            For(_I, sp.Range(1, _COUNT), [
                Assignment(here, call("lookahead_score", *x,
                                      admitted(ranked[_I], previous, dt), dt)),
                If(here > best, [Assignment(best, here), Assignment(u, ranked[_I])])])])]
    body.append(Results([u, OK]))
    parameters = [*x, _COUNT, previous, dt, found, ranked, coeff, LIMITS]
    return definition("choose", parameters, body)


def compensate(n: int, m: int) -> FunctionDefinition:
    """``compensate(x.., h.., demand, previous, dt, found, ranked, coeff, limits)``: the
    compensator's step, ``(u, flag)``: :func:`candidates`, then :func:`choose`."""
    parameters = _parameters(n, m, 1)
    x = scalars("x", n)
    previous, dt = sp.Symbol("previous"), sp.Symbol("dt")
    found, ranked, coeff = parameters[-3:]
    u, flag = sp.symbols("u flag")
    body = [Assignment(_COUNT, call("candidates", *parameters)),
            Unpack([u, flag], call("choose", *x, _COUNT, previous, dt, found, ranked, coeff,
                                   LIMITS)),
            Results([u, flag])]
    return definition("compensate", [*parameters, LIMITS], body)


def compensator_functions(n: int, m: int, degree: int, solution: str, root_choice: str,
                          without_root: str) -> list:
    """``candidates`` (and, for a polynomial, its ``nearest_roots``), ``choose`` and
    ``compensate`` for a compensator's strategies."""
    return [*([nearest_roots(degree)] if solution == "polynomial" else []),
            candidates(n, m, degree, solution),
            choose(n, degree, solution, root_choice, without_root), compensate(n, m)]
