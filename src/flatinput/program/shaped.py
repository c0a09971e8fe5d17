"""The shaped controller's search, written once (see
:class:`~flatinput.laws.controllers.ShapedFeedbackController` for the method).

At each sample the demand v of the feedback law is offered with offsets; each
u[k] an offset admits is rolled out on the controller's model (or, where the
filter estimates a model constant, on the filter's model at its estimate) under
the plain law for ``horizon`` samples, and the least squared output error (plus 1e-3
offset^2) wins; compass polls refine the winning offset.  The functions take the
step program's convention (:mod:`flatinput.program.compensation`) and two more
arrays: ``preview``, the reference previewed over the horizon (row j, at t + j dt,
holds y*, ..., y*^(n) at ``preview[j * (n + 1) + i]``), and ``gains``; ``cand``
is one more place per root for the offers.  The history u[k-1], ..., u[k-m]
moves on as scalars.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, Comment, For, FunctionDefinition, Return, break_

from .compensation import LIMITS, NO_ROOT, OK, admitted, work_arrays
from .nodes import (INF, If, Results, Unpack, call, copysign, definition, isfinite, negation,
                    scalars)
from ..support.memo import built_once

__all__ = ["shaped_functions", "shaping_offsets", "refinement_steps", "preview_demand",
           "lower_outputs", "law_input"]

_I = sp.Symbol("i", integer=True)
_J = sp.Symbol("j", integer=True)


def shaping_offsets(delta: float) -> tuple[float, ...]:
    """The demand offsets the search tries, in its order: 0, -delta, delta, -3 delta,
    3 delta (only 0 when delta = 0)."""
    delta = float(delta)
    return (0.0, -delta, delta, -3 * delta, 3 * delta) if delta else (0.0,)


def refinement_steps(delta: float, refine: int) -> tuple[float, ...]:
    """The steps of the compass polls around the winning offset: delta/2, delta/4, ...
    (``refine`` of them; none when delta = 0)."""
    delta = float(delta)
    return tuple(delta / 2 ** (i + 1) for i in range(int(refine))) if delta else ()


def _extra(degree: int):
    return (sp.IndexedBase("preview"), sp.IndexedBase("gains"),
            sp.IndexedBase("cand", shape=(max(degree, 1),)))


#: The actuator's limits (u_min, u_max, du_max), an array the search takes.


def preview_demand(n: int, row, y) -> sp.Expr:
    """v = y*^(n) + sum lambda_i (y*_i - y_i) from the preview's row ``row``."""
    preview, gains, _ = _extra(1)
    at = row * (n + 1)
    return preview[at + n] + sum(gains[i] * (preview[at + i] - y[i]) for i in range(n))


def lower_outputs(n: int, m: int, y, h) -> list:
    """y_0.. = Phi_0..Phi_{n-1} at the state x and the history h."""
    x, dt = scalars("x", n), sp.Symbol("dt")
    if not m:
        return [Unpack(y, call("phi_lower", *x))]
    lw = scalars("lw", m)
    return [Unpack(lw, call("lower_derivatives", *h, dt)),
            Unpack(y, call("phi_lower", *x, *lw))]


def _advance(x, u, dt, constant: list):
    """The rollout's prediction: on the nominal model, or (``constant``, the filter's
    estimate of a model constant) on the filter's model."""
    if constant:
        return call("advance_estimated", *x, u, dt, *constant)
    return call("advance", *x, u, dt)


def law_input(n: int, m: int, degree: int, advance, constant: list, failed: list,
              root_margin: float | None, measured: bool = True) -> list:
    """Statements: the plain law's input at x (and h) for ``demand``, held from
    ``previous``, as the actuator applies it, in ``chosen``, the state after holding
    it for dt (``advance(x, u, dt, constant)``) in ``xn``, and (``measured``, or with
    far roots) its least margin there (``worst``, det Q's sign ``sign``) in ``here``.
    With ``root_margin`` (a lookahead compensator) a far root is taken where the
    near one ends within ``root_margin`` of the boundary and the far one ends
    farther (the tie rule): each root is predicted by the caller's own one-period
    step, not by ``lookahead_score``'s ten.  Where the compensator has no input,
    ``failed`` runs (statements that return, or set ``fallback``, the input then
    taken)."""
    x, h, xn, xo = scalars("x", n), scalars("h", m), scalars("xn", n), scalars("xo", n)
    dt, previous, demand, sign, here, there, chosen, fallback, flag, other = sp.symbols(
        "dt previous demand sign here there chosen fallback flag other")
    count = sp.Symbol("count", integer=True)
    found, ranked, coeff = work_arrays(degree)
    far = []
    if root_margin is not None and degree >= 2:    # (a rule or a linear equation: one root)
        far = [If(here < root_margin, [
            For(_I, sp.Range(1, count), [
                Assignment(other, admitted(ranked[_I], previous, dt)),
                Unpack(xo, advance(x, other, dt, constant)),
                Assignment(there, call("worst", *xo, sign)),
                If(call("rounded", there) > call("rounded", here), [
                    Assignment(chosen, other), Assignment(here, there),
                    *(Assignment(a, b) for a, b in zip(xn, xo))])])])]
    return [
        Assignment(count, call("candidates", *x, *h, demand, previous, dt, found, ranked,
                               coeff)),
        If(count <= 0, [                                 # the compensator's own answer
            Unpack([fallback, flag], call("choose", *x, count, previous, dt, found, ranked,
                                          coeff, LIMITS)),
            If(sp.Or(flag >= NO_ROOT, negation(isfinite(fallback))), failed),
            Assignment(ranked[0], fallback),
            Assignment(count, 1)]),
        Assignment(chosen, admitted(ranked[0], previous, dt)),
        Unpack(xn, advance(x, chosen, dt, constant)),
        *([Assignment(here, call("worst", *xn, sign))] if measured or far else []),
        *far]


def rollout(n: int, m: int, degree: int, options: dict, lookahead: bool,
            estimated: bool = False) -> FunctionDefinition:
    """``rollout(x.., h.., u, bound, dt, preview, gains, limits, found, ranked, coeff
    [, c])``: the squared output errors of the plain law from x after holding u
    (admissible), each later input as the actuator would apply it; inf as soon as they
    reach ``bound``, or where the rollout fails (within ``domain_margin`` of the
    boundary, no input).  With ``lookahead`` the far root is taken where the near one
    comes within ``root_margin`` and it keeps the larger margin.  With ``estimated``
    the plant is predicted on the filter's model, its constant at ``c`` (the law in
    the rollout stays the nominal one, as the real law is)."""
    x, h, xn, y = scalars("x", n), scalars("h", m), scalars("xn", n), scalars("y", n)
    u, bound, dt, previous, demand = sp.symbols("u bound dt previous demand")
    sign, here, cost, error, chosen = sp.symbols("sign here cost error chosen")
    preview, gains, _ = _extra(degree)
    found, ranked, coeff = work_arrays(degree)
    constant = [sp.Symbol("c")] if estimated else []
    horizon = int(options["horizon"])
    shift = [Assignment(h[i], h[i - 1]) for i in range(m - 1, 0, -1)] + (
        [Assignment(h[0], u)] if m else [])
    body = [
        If(negation(bound > 0), [Return(INF)]),       # the costs start at 0: cannot win
        Assignment(sign, copysign(1.0, call("det_q", *x))),
        Unpack(x, _advance(x, u, dt, constant)),
        Assignment(here, call("worst", *x, sign)),
        Assignment(previous, u),
        Assignment(cost, 0.0),
        For(_J, sp.Range(0, horizon), [
            If(negation(here > float(options["domain_margin"])), [Return(INF)]),
            *shift,
            *lower_outputs(n, m, y, h),
            Assignment(error, preview[(_J + 1) * (n + 1)] - y[0]),
            Assignment(cost, cost + error * error),
            If(negation(cost < bound), [Return(INF)]),      # cannot win any more
            If(sp.Eq(_J, horizon - 1), [break_]),
            Assignment(demand, preview_demand(n, _J + 1, y)),
            *law_input(n, m, degree, _advance, constant, [Return(INF)],
                       float(options["root_margin"]) if lookahead else None),
            Assignment(previous, chosen),
            Assignment(u, chosen),
            *(Assignment(a, b) for a, b in zip(x, xn))]),
        Return(cost)]
    parameters = [*x, *h, u, bound, dt, preview, gains, LIMITS, found, ranked, coeff,
                  *constant]
    return definition("rollout", parameters, body)


def offer(n: int, m: int, degree: int, estimated: bool = False) -> FunctionDefinition:
    """``offer(x.., h.., demand, offset, previous, dt, preview, gains, limits, best, u,
    found, ranked, coeff, cand [, c])``: each u[k] that demand + offset admits, as the
    actuator would apply it, rolled out: ``(best, u, won)``, won 1 where one beat
    ``best`` (then best and u are its)."""
    x, h = scalars("x", n), scalars("h", m)
    demand, offset, previous, dt, best, u, penalty, score, won, applied = sp.symbols(
        "demand offset previous dt best u penalty score won applied")
    count = sp.Symbol("count", integer=True)
    preview, gains, cand = _extra(degree)
    found, ranked, coeff = work_arrays(degree)
    constant = [sp.Symbol("c")] if estimated else []
    body = [Assignment(penalty, sp.Float(1e-3) * offset * offset),
            Assignment(won, 0.0),
            Assignment(count, call("candidates", *x, *h, demand + offset, previous, dt, found,
                                   cand, coeff)),
            For(_I, sp.Range(0, count), [
                Assignment(applied, admitted(cand[_I], previous, dt)),
                Assignment(score, call("rollout", *x, *h, applied, best - penalty, dt, preview,
                                       gains, LIMITS, found, ranked, coeff, *constant)
                       + penalty),
                If(score < best, [Assignment(best, score), Assignment(u, applied),
                                  Assignment(won, 1.0)])]),
            Results([best, u, won])]
    parameters = [*x, *h, demand, offset, previous, dt, preview, gains, LIMITS, best, u, found,
                  ranked, coeff, cand, *constant]
    return definition("offer", parameters, body)


def shaped_step(n: int, m: int, degree: int, options: dict,
                estimated: bool = False) -> FunctionDefinition:
    """``shaped_step(x.., h.., demand, previous, dt, preview, gains, limits, lead, found,
    ranked, coeff, cand [, c])``: the search at one sample, ``(u, flag, centre)``: the
    input (as the actuator of ``limits`` = (u_min, u_max, du_max) applies it, where an
    offset won), the compensator's flag (OK where an offset won, else the plain law's
    step) and the offset that won (0 where none did), ``lead`` the one that won the
    last sample; ``c``, with ``estimated``, the filter's model constant."""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt, lead, best, u, won, found_one, centre, moved, shift, polling, flag = \
        sp.symbols("demand previous dt lead best u won found_one centre moved shift polling "
                   "flag")
    preview, gains, cand = _extra(degree)
    found, ranked, coeff = work_arrays(degree)
    constant = [sp.Symbol("c")] if estimated else []

    def offered(offset) -> Unpack:
        return Unpack([best, u, won], call("offer", *x, *h, demand, offset, previous, dt,
                                           preview, gains, LIMITS, best, u, found, ranked,
                                           coeff, cand, *constant))

    # the offset that won the last sample first: its score bounds the others sooner
    body = [Assignment(best, INF), Assignment(u, previous), Assignment(centre, lead),
            offered(lead), Assignment(found_one, won)]
    for offset in shaping_offsets(options["delta"]):
        body.append(If(sp.Or(offset < lead, offset > lead), [
            offered(offset),
            If(won > 0, [Assignment(found_one, 1.0), Assignment(centre, offset)])]))
    polls = [Comment("compass polls: the step halves after a poll that fails, a success "
                     "ends them"), Assignment(polling, 1.0)] if options["refine"] else []
    for step in refinement_steps(options["delta"], options["refine"]):
        # compass polls: the step halves after a poll that fails, a success ends them
        polls.append(If(polling > 0, [
            Assignment(moved, 0.0), Assignment(shift, 0.0),
            *[s for side in (-1.0, 1.0) for s in (
                offered(centre + side * step),
                If(won > 0, [Assignment(moved, 1.0), Assignment(shift, side * step)]))],
            If(moved > 0, [Assignment(centre, centre + shift), Assignment(polling, 0.0)])]))
    body += [If(found_one > 0, [*polls, Results([u, OK, centre])]),
             Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked,
                                    coeff, LIMITS)),
             Results([u, flag, 0.0])]
    parameters = [*x, *h, demand, previous, dt, preview, gains, LIMITS, lead, found, ranked,
                  coeff, cand, *constant]
    return definition("shaped_step", parameters, body)


@built_once
def shaped_functions(n: int, m: int, degree: int, options: dict, lookahead: bool,
                     estimated: bool = False) -> list:
    """``rollout``, ``offer`` and ``shaped_step`` for the shaped controller's options
    (with ``estimated``, predicting on the filter's model: :func:`rollout`)."""
    return [rollout(n, m, degree, options, lookahead, estimated),
            offer(n, m, degree, estimated), shaped_step(n, m, degree, options, estimated)]
