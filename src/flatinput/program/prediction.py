"""The loop's numerical pieces, written once: the RK4 step, the domain margin at a
state, its prediction over a held period, and the lookahead's tie rule.

Each function returns a ``FunctionDefinition`` of scalars in the calling
convention of the step program (``x_0, ..., x_{n-1}`` the state, ``u`` the
held input); the model functions they call are ``rhs_nominal`` (or the name
given), ``det_q`` (a scalar) and ``margins_nominal`` (the domain inequalities'
margins ``g > 0``, a tuple).  :mod:`flatinput.program.printing` prints them for
the reference engine, numba and C alike.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return

from .nodes import (INF, If, Results, Unpack, call, copysign, definition, isfinite, negation,
                    rint, scalars)

__all__ = ["rk4", "rounded", "worst", "score", "advance", "signum", "TIE_DECIMALS",
           "SCORE_STEPS"]

#: The lookahead's tie rule: predicted margins are compared rounded to 10^-12, so
#: that candidates whose predictions differ only by rounding noise are equal
#: (and the one nearest to u[k-1] is then taken).
TIE_DECIMALS = 12

#: RK4 steps of the prediction that scores a root over one held period.
SCORE_STEPS = 10


def rk4(n: int, name: str = "rk4_nominal", rhs: str = "rhs_nominal", extra=(),
        rhs_argument: bool = False) -> FunctionDefinition:
    """``name(x_0.., u, h, *extra)``: one classical Runge-Kutta step of length h of
    xdot = rhs(x, u, *extra) with u held.

    With ``rhs_argument`` the right-hand side is the first parameter (a Python
    callable: the Python-only form, for callers with their own right-hand side).
    """
    x = scalars("x", n)
    u, h = sp.Symbol("u"), sp.Symbol("h")
    extra = list(extra)
    k = [scalars(f"k{stage}", n) for stage in range(1, 5)]
    half = sp.Float(0.5) * h
    body = [Unpack(k[0], call(rhs, *x, u, *extra)),
            Unpack(k[1], call(rhs, *[a + half * b for a, b in zip(x, k[0])], u, *extra)),
            Unpack(k[2], call(rhs, *[a + half * b for a, b in zip(x, k[1])], u, *extra)),
            Unpack(k[3], call(rhs, *[a + h * b for a, b in zip(x, k[2])], u, *extra)),
            Results([a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                     for a, b1, b2, b3, b4 in zip(x, *k)])]
    parameters = [*([sp.Symbol(rhs)] if rhs_argument else []), *x, u, h, *extra]
    return definition(name, parameters, body)


def rounded() -> FunctionDefinition:
    """``rounded(value)``: the tie rule (:data:`TIE_DECIMALS`)."""
    value = sp.Symbol("value")
    scale = sp.Float(10.0 ** TIE_DECIMALS)
    return definition("rounded", [value], [Return(rint(value * scale) / scale)])


def worst(n: int, margins: int, beyond: bool = False) -> FunctionDefinition:
    """``worst(x_0.., sign)``: the smallest domain margin and ``sign`` * det Q at x
    (``sign``, det Q's sign where a prediction started); -inf where x or any of
    them is not finite.  ``margins`` is the number of domain inequalities.

    With ``beyond``, ``worst_beyond(x_0.., sign, margin)``: the same with each domain
    margin less ``margin`` (positive where x is more than ``margin`` inside every
    inequality and det Q keeps its sign: NMPC's constraint, which asks no margin of
    det Q, a number in the model's own units)."""
    x, sign, value = scalars("x", n), sp.Symbol("sign"), sp.Symbol("value")
    margin = sp.Symbol("margin")
    body = [If(negation(sp.And(*[isfinite(a) for a in x])), [Return(-INF)]),
            Assignment(value, sign * call("det_q", *x)),
            If(negation(isfinite(value)), [Return(-INF)])]
    if margins:
        g = scalars("g", margins)
        body.append(Unpack(g, call("margins_nominal", *x)))
        for gi in g:
            body += [If(negation(isfinite(gi)), [Return(-INF)]),
                     If((gi - margin if beyond else gi) < value,
                        [Assignment(value, gi - margin if beyond else gi)])]
    body.append(Return(value))
    if beyond:
        return definition("worst_beyond", [*x, sign, margin], body)
    return definition("worst", [*x, sign], body)


def score(n: int) -> FunctionDefinition:
    """``lookahead_score(x_0.., u, dt)``: the lookahead's rank of a root u: the smallest
    :func:`worst` along one held period on the nominal model (:data:`SCORE_STEPS`
    RK4 steps), by the tie rule; -inf where the prediction fails."""
    x, u, dt = scalars("x", n), sp.Symbol("u"), sp.Symbol("dt")
    sign, least, here = sp.Symbol("sign"), sp.Symbol("least"), sp.Symbol("here")
    i = sp.Symbol("i", integer=True)
    body = [Assignment(sign, copysign(1.0, call("det_q", *x))),
            Assignment(least, INF),
            For(i, sp.Range(SCORE_STEPS), [
                Unpack(x, call("rk4_nominal", *x, u, dt / SCORE_STEPS)),
                Assignment(here, call("worst", *x, sign)),
                If(here < least, [Assignment(least, here)])]),
            If(isfinite(least), [Return(call("rounded", least))]),
            Return(-INF)]
    return definition("lookahead_score", [*x, u, dt], body)


def advance(n: int, substeps: int, name: str = "advance",
            estimated: bool = False) -> FunctionDefinition:
    """``name(x_0.., u, dt)``: the state after holding u for a time dt on the nominal
    model (``substeps`` RK4 steps); with ``estimated``, ``name(x_0.., u, dt, c)`` on the
    model with the filter's estimated constant c (``rk4_estimated``,
    :func:`flatinput.program.observer.ekf_predict`)."""
    x, u, dt, c = scalars("x", n), sp.Symbol("u"), sp.Symbol("dt"), sp.Symbol("c")
    i = sp.Symbol("i", integer=True)
    step = (call("rk4_estimated", *x, u, dt / int(substeps), c) if estimated else
            call("rk4_nominal", *x, u, dt / int(substeps)))
    body = [For(i, sp.Range(int(substeps)), [Unpack(x, step)]), Results(x)]
    return definition(name, [*x, u, dt, *([c] if estimated else [])], body)


def signum(name: str = "signum"):
    """``signum(value)``: the sign of a number, 0 where it is 0 or not finite."""
    value = sp.Symbol("value")
    return definition(name, [value], [
        If(sp.Or(sp.Eq(value, 0), negation(isfinite(value))), [Return(sp.Float(0.0))]),
        If(value > 0, [Return(sp.Float(1.0))]),
        Return(sp.Float(-1.0))])
