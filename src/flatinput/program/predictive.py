"""The predictive law's plan, written once (see
:class:`~flatinput.laws.predictive.PredictiveController` for the method).

Each sample the law plans the inputs of the next ``horizon`` periods, u_0..u_{N-1},
to minimise NMPC's cost and a terminal cost

    sum_j (y(t + (j + 1) dt) - y*(t + (j + 1) dt))^2 + rho sum_j (u_j - u_{j-1})^2
    + sum_i W_i (Phi_i(x_N) - y*^(i)(t + N dt))^2

(u_{-1} the input held, rho the input-rate weight relative to the output's, the
terminal terms those of :func:`terminal_scales`, none with ``terminal_weight`` 0), with
y predicted on the nominal model (RK4, ``substeps`` steps a period) and every
predicted sample more than ``domain_margin`` inside each of the domain's
inequalities, with det Q's sign kept, as NMPC asks
(:func:`~flatinput.program.prediction.worst` with ``beyond``), else the plan costs
inf.  It starts from the better of the last plan shifted by one period and the
continuous flat-input law's inputs along its own prediction (:func:`law_plan`), and
takes Gauss-Newton steps from there (:func:`plan_step`): the Jacobian of the printed
prediction itself, by its tangent-linear model (:func:`~.tangent.plan_tangent`,
:func:`plan_linearised`), the least squares by a Riccati recursion
(:mod:`~flatinput.program.least_squares`), the best of up to five step lengths (halved
while that lowers the cost, :data:`GOOD_STEP`), each step projected on the actuator's
range, until the step's predicted decrease is rounding or the plan is settled
(:data:`SETTLED`, :data:`NEXT_SETTLED`).  The functions take the step program's
convention (:mod:`flatinput.program.compensation`); the arrays ``preview`` (the
reference at t + j dt, row j holding y*, ..., y*^(n) at ``preview[j * (n + 1) + i]``,
j = 0..N) and the plan's work arrays (:data:`PLAN_ARRAYS`).
"""

from __future__ import annotations

import math

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return, break_

from .compensation import DEGRADED, LIMITS, NO_ROOT, OK, work_arrays
from .least_squares import plan_direction, plan_factored, riccati_width
from .nodes import INF, If, Results, Unpack, call, copysign, definition, isfinite, negation, scalars
from .prediction import worst
from .shaped import law_input, lower_outputs, preview_demand
from .tangent import plan_tangent
from ..support.memo import built_once

__all__ = ["predictive_functions", "plan_arrays", "plan_lengths", "plan_options",
           "terminal_count", "terminal_scales", "PLAN_ARRAYS", "LINE_SEARCH"]

#: The plan's work arrays, in ``plan_step``'s order: ``plan`` (kept from sample to
#: sample), then scratch (their lengths: :func:`plan_arrays`).
PLAN_ARRAYS = ("plan", "trial", "outputs", "base", "gradient", "delta", "riccati",
               "transition", "slopes")

#: Step lengths the line search tries at most, halved each time: 1, 1/2, ..., 1/16 (the
#: best that lowers the cost is taken; it stops at the first that does worse than the last).
LINE_SEARCH = 5

#: A step length is taken where it lowers the cost by more than this, relative: a
#: decrease below it is the rounding of two engines (their cosines' last ulps), and
#: taking it in one and not the other parts their plans by ~1e-9.
DECREASE = 1e-10

#: A Gauss-Newton step that lowered the cost by less than this, relative, ends the
#: plan's steps: the next one's decrease would be smaller still.
SETTLED = 1e-6

#: After a step, the next one's decrease predicted on this step's Jacobian (its
#: factorisation, the new outputs) below this, relative, ends the steps.  At SETTLED the
#: inputs part from the NumPy trial's, which runs every step, by 7.2e-6 in the sensor
#: start's transient; at 1e-8 by 8.2e-9, as when every step is run.
NEXT_SETTLED = 1e-8

#: A step length L that lowers the cost by at least GOOD_STEP P L (P = -gradient .
#: delta, the Gauss-Newton model's decrease at the full step; the cost's slope along
#: the step is -2 P) is taken without trying L / 2: were the cost quadratic along the
#: step, L / 2 would lower it more only where L lowers it by less than 2/3 P L.
GOOD_STEP = 2 / 3

_I, _J, _K = (sp.Symbol(s, integer=True) for s in ("i", "j", "k"))


def plan_lengths(n: int, terminal: int = 0) -> dict:
    """Each work array's length as (a period's, beyond the horizon's): the length is
    N times the first plus the second.  One value a period each, but each period's
    one-period sensitivity (n x (n + 1): d x_{j+1} / d (x_j, u_j)) in ``transition``
    and the Riccati recursion's numbers in ``riccati`` (:mod:`.least_squares`);
    ``outputs`` and ``base`` hold the N predicted outputs and then the ``terminal``
    terms' scaled Phi_i(x_N) (:func:`terminal_scales`), ``slopes`` each one's gradient
    in x."""
    lengths = {"riccati": (riccati_width(n), 0), "transition": (n * (n + 1), 0),
               "slopes": (n, terminal * n), "outputs": (1, terminal), "base": (1, terminal)}
    return {name: lengths.get(name, (1, 0)) for name in PLAN_ARRAYS}


def _arrays(horizon: int, n: int = 1, terminal: int = 0) -> dict:
    """The work arrays of a plan of N = ``horizon`` inputs for n states and
    ``terminal`` terminal terms (their lengths: :func:`plan_lengths`)."""
    return {name: sp.IndexedBase(name, shape=(horizon * per_period + extra,))
            for name, (per_period, extra) in plan_lengths(n, terminal).items()}


def plan_arrays(options: dict, n: int) -> list:
    """The plan's work arrays (:data:`PLAN_ARRAYS`) for n states and the plan's
    ``options`` (:func:`plan_options`: its ``horizon`` and ``terminal`` terms)."""
    return list(_arrays(int(options["horizon"]), n, int(options["terminal"])).values())


def terminal_scales(horizon: int, weight: float, terminal: int) -> list:
    """The terminal terms' scales sqrt(W_i), i = 1..``terminal`` (:func:`terminal_count`),
    as expressions in ``dt``: the plan's cost has W_i (Phi_i(x_N) - y*^(i)(t + T))^2 at
    the horizon's end t + T, T = N dt, W_i = ``weight`` N T^(2i) / ((i!)^2 (2i + 1)): the
    squared output error that Phi_i's error, held, would leave over another horizon
    (the integral of (e t^i / i!)^2 over [0, T], per sample).  A plan ending off the
    reference's derivatives costs what it would later: it does not end where y runs away."""
    T = int(horizon) * sp.Symbol("dt")
    return [sp.Float(math.sqrt(weight * horizon / (2 * i + 1)) / math.factorial(i)) * T ** i
            for i in range(1, terminal + 1)]


def _terminal(n: int, horizon: int, scales: list, into) -> list:
    """Statements at the plan's last state x_N: into ``into[N:]`` each terminal term's
    scaled Phi_i (``terminal_nominal``)."""
    if not scales:
        return []
    x, phi = scalars("x", n), scalars("phi", len(scales))
    return [Unpack(phi, call("terminal_nominal", *x)),
            *(Assignment(into[horizon + i], scale * phi[i]) for i, scale in enumerate(scales))]


def _sampled(n: int, horizon: int, margin: float) -> list:
    """Statements at the state x of the plan's sample j + 1: the least margin
    beyond ``margin`` so far in ``least`` (``worst_beyond``, det Q's sign ``sign``),
    y there into ``outputs[j]`` (``output_nominal``: h(x))."""
    x = scalars("x", n)
    beyond, least, sign = sp.symbols("beyond least sign")
    outputs = _arrays(horizon)["outputs"]
    return [Assignment(beyond, call("worst_beyond", *x, sign, sp.Float(margin))),
            If(beyond < least, [Assignment(least, beyond)]),   # (worst: -inf if not finite)
            Assignment(outputs[_J], call("output_nominal", *x))]


def plan_outputs(n: int, horizon: int, margin: float, scales: list) -> FunctionDefinition:
    """``plan_outputs(x.., plan, dt, outputs)``: the smallest margin beyond ``margin``
    along the plan (:func:`~flatinput.program.prediction.worst` with ``beyond``, det
    Q's sign as at x: positive where the plan keeps the domain) and, into ``outputs``,
    y at t + dt, ..., t + N dt (:func:`_sampled`), then the terminal terms
    (:func:`_terminal`)."""
    x = scalars("x", n)
    dt, sign, least = sp.symbols("dt sign least")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    body = [Assignment(sign, copysign(1.0, call("det_q", *x))), Assignment(least, INF),
            For(_J, sp.Range(0, horizon), [
                Unpack(x, call("advance_plan", *x, plan[_J], dt)),
                *_sampled(n, horizon, margin)]),
            *_terminal(n, horizon, scales, outputs),
            Return(least)]
    return definition("plan_outputs", [*x, plan, dt, outputs], body)


def plan_sum(n: int, horizon: int, rate: float, scales: list) -> FunctionDefinition:
    """``plan_sum(plan, previous, dt, preview, outputs)``: the cost of a plan whose
    outputs are ``outputs`` (with the terminal terms', :func:`terminal_scales`), inf
    where it is not finite."""
    previous, cost, error, last = sp.symbols("previous cost error last")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    preview = sp.IndexedBase("preview")
    ends = [outputs[horizon + i] - scale * preview[horizon * (n + 1) + i + 1]
            for i, scale in enumerate(scales)]
    body = [Assignment(cost, sum((e * e for e in ends), sp.Float(0.0))),
            Assignment(last, previous),
            For(_J, sp.Range(0, horizon), [
                Assignment(error, outputs[_J] - preview[(_J + 1) * (n + 1)]),
                Assignment(cost, cost + error * error
                           + sp.Float(rate) * (plan[_J] - last) ** 2),
                Assignment(last, plan[_J])]),
            If(negation(isfinite(cost)), [Return(INF)]),
            Return(cost)]
    return definition("plan_sum", [plan, previous, sp.Symbol("dt"), preview, outputs], body)


def plan_cost(n: int, horizon: int) -> FunctionDefinition:
    """``plan_cost(x.., plan, previous, dt, preview, outputs)``: the plan's cost
    (:func:`plan_sum`), inf where it does not keep the domain (:func:`plan_outputs`)."""
    x = scalars("x", n)
    previous, dt = sp.symbols("previous dt")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    preview = sp.IndexedBase("preview")
    body = [If(negation(call("plan_outputs", *x, plan, dt, outputs) > 0), [Return(INF)]),
            Return(call("plan_sum", plan, previous, dt, preview, outputs))]
    return definition("plan_cost", [*x, plan, previous, dt, preview, outputs], body)


def plan_linearised(n: int, horizon: int, scales: list) -> FunctionDefinition:
    """``plan_linearised(x.., plan, dt, base, transition, slopes)``: into ``base`` the
    plan's outputs y_1..y_N, into ``transition`` each period's sensitivity A_j, b_j
    (:func:`~.tangent.plan_tangent`) and into ``slopes`` the output's gradient c_j at
    x_{j+1} (``output_gradient``): the plan's Jacobian dy_{i+1} / du_k = c_i A_i ...
    A_{k+1} b_k in factors, which the Riccati recursion takes as they are
    (:mod:`~flatinput.program.least_squares`); then the terminal terms' values and
    gradients at x_N (``terminal_gradient``, scaled by ``scales``); returns 0."""
    x, c = scalars("x", n), scalars("c", n)
    dt = sp.Symbol("dt")
    a = _arrays(horizon, n)
    plan, base, transition, slopes = (a[name] for name in ("plan", "base", "transition",
                                                           "slopes"))
    size = n * (n + 1)
    ends = scalars("e", n * len(scales))
    body = [For(_J, sp.Range(0, horizon), [
                Unpack(x, call("plan_tangent", *x, plan[_J], dt, transition, _J * size)),
                Assignment(base[_J], call("output_nominal", *x)),
                Unpack(c, call("output_gradient", *x)),
                *(Assignment(slopes[_J * n + q], c[q]) for q in range(n))]),
            *_terminal(n, horizon, scales, base)]
    if scales:
        body += [Unpack(ends, call("terminal_gradient", *x)),
                 *(Assignment(slopes[(horizon + i) * n + q], scale * ends[i * n + q])
                   for i, scale in enumerate(scales) for q in range(n))]
    body.append(Return(0.0))
    return definition("plan_linearised", [*x, plan, dt, base, transition, slopes], body)


def law_plan(n: int, m: int, degree: int, horizon: int, lookahead: bool,
             margin: float, scales: list) -> FunctionDefinition:
    """``law_plan(x.., h.., previous, dt, preview, gains, found, ranked, coeff, limits,
    plan, outputs)``: into ``plan``, the inputs of the continuous flat-input law along
    its own nominal prediction (:func:`~flatinput.program.shaped.law_input`; with
    ``lookahead``, every root predicted by the plan's own step and the one of larger
    margin taken), the input held where it has none; returns what
    :func:`plan_outputs` returns for that plan, and fills ``outputs`` as it does,
    from the same prediction."""
    x, h, xn = scalars("x", n), scalars("h", m), scalars("xn", n)
    previous, dt, demand, sign, chosen, fallback, least = sp.symbols(
        "previous dt demand sign chosen fallback least")
    y = scalars("y", n)
    preview, gains = sp.IndexedBase("preview"), sp.IndexedBase("gains")
    found, ranked, coeff = work_arrays(degree)
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    shift = [Assignment(h[i], h[i - 1]) for i in range(m - 1, 0, -1)] + (
        [Assignment(h[0], chosen)] if m else [])

    def advance_plan(state, u, step, constant):
        return call("advance_plan", *state, u, step)

    far = lookahead and degree >= 2         # (a rule or a linear equation: one root)
    body = [Assignment(sign, copysign(1.0, call("det_q", *x))), Assignment(least, INF),
            For(_J, sp.Range(0, horizon), [
                *lower_outputs(n, m, y, h),
                Assignment(demand, preview_demand(n, _J, y)),
                *law_input(n, m, degree, advance_plan, [], [Assignment(fallback, previous)],
                           INF if far else None, measured=False),
                Assignment(plan[_J], chosen),
                *(Assignment(a, b) for a, b in zip(x, xn)),
                *_sampled(n, horizon, margin),
                *shift,
                Assignment(previous, chosen)]),
            *_terminal(n, horizon, scales, outputs),
            Return(least)]
    return definition("law_plan", [*x, *h, previous, dt, preview, gains, found, ranked, coeff,
                                   LIMITS, plan, outputs], body)


def _in_range(value, dt):
    """``value`` within the actuator's [u_min, u_max] (:func:`~.actuator.actuator`
    without its rate limit): the Gauss-Newton steps are projected on that box.  The
    rate limit, projected input after input, stalls the plan (the pendulum's grid
    with |u| <= 2, |du/dt| <= 20: 14/16 holds against 15/16); the loop's actuator
    applies it to the input taken."""
    return call("actuator", value, value, LIMITS[0], LIMITS[1], INF, dt)


def _copy(to, source, horizon: int) -> For:
    return For(_I, sp.Range(0, horizon), [Assignment(to[_I], source[_I])])


def plan_step(n: int, m: int, degree: int, horizon: int, iterations: tuple) -> FunctionDefinition:
    """``plan_step(x.., h.., demand, previous, dt, preview, gains, found, ranked, coeff,
    limits, plan.., first)``: ``(u, flag)``, the first input of the plan after the
    Gauss-Newton steps (module docstring; ``iterations`` = (at the first sample, where
    ``first`` is nonzero, from the flat-input law's plan alone; at every later one)),
    the plan kept in ``plan``; where no plan keeps the domain, the continuous law's
    answer to ``demand``.  (A flag: numba typed a counter from 0 as Literal[int](0)
    first, and compiled this function twice.)"""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt, best, shifted, cost, predicted, length, moved, u, flag = \
        sp.symbols("demand previous dt best shifted cost predicted length moved u flag")
    first, count, it, tries, fresh = (sp.Symbol(s, integer=True)
                                      for s in ("first", "count", "it", "tries", "fresh"))
    a = _arrays(horizon)
    plan, trial, outputs, base, delta = (a[name] for name in ("plan", "trial", "outputs",
                                                              "base", "delta"))
    preview, gains = sp.IndexedBase("preview"), sp.IndexedBase("gains")
    found, ranked, coeff = work_arrays(degree)
    N = horizon

    def cost_of(name):
        return call("plan_cost", *x, sp.IndexedBase(name), previous, dt, preview, outputs)

    def direction(name):
        return call("plan_direction", plan, previous, dt, preview, a[name],
                    *(a[key] for key in ("gradient", "delta", "riccati", "transition",
                                         "slopes")))

    body = [
        Assignment(count, iterations[1]), Assignment(shifted, INF),
        If(sp.Ne(first, 0), [Assignment(count, iterations[0])], [
            For(_I, sp.Range(0, N - 1), [Assignment(trial[_I], plan[_I + 1])]),
            Assignment(trial[N - 1], plan[N - 1]),
            Assignment(shifted, cost_of("trial"))]),
        Assignment(best, INF),        # (the law's plan, costed from its own prediction)
        If(call("law_plan", *x, *h, previous, dt, preview, gains, found, ranked, coeff, LIMITS,
                plan, outputs) > 0,
           [Assignment(best, call("plan_sum", plan, previous, dt, preview, outputs))]),
        If(shifted < best, [_copy(plan, trial, N), Assignment(best, shifted)]),
        For(it, sp.Range(0, count), [
            If(negation(isfinite(best)), [break_]),
            call("plan_linearised", *x, plan, dt, base, a["transition"], a["slopes"]),
            call("plan_factored", *(a[name] for name in ("riccati", "transition", "slopes"))),
            Assignment(predicted, direction("base")),
            # converged: the step's predicted decrease is rounding
            If(negation(predicted > sp.Float(DECREASE) * best), [break_]),
            # the best of the step's lengths 1, 1/2, ..., where it lowers the cost: halved
            # until one does, then while each does better than the last, and not past a
            # length that did as the line's quadratic needs (GOOD_STEP)
            Assignment(moved, 0.0), Assignment(length, 1.0), Assignment(shifted, best),
            Assignment(fresh, 0),
            For(tries, sp.Range(0, LINE_SEARCH), [
                For(_I, sp.Range(0, N), [
                    Assignment(trial[_I], _in_range(plan[_I] + length * delta[_I], dt))]),
                Assignment(cost, cost_of("trial")),
                If(cost < shifted * (1 - sp.Float(DECREASE)),
                   [Assignment(shifted, cost), Assignment(moved, length), Assignment(fresh, 1),
                    If(best - cost >= sp.Float(GOOD_STEP) * predicted * length, [break_])],
                   [Assignment(fresh, 0),
                    If(moved > 0, [break_])]),     # (past the best length along the line)
                Assignment(length, sp.Float(0.5) * length)]),
            If(negation(moved > 0), [break_]),
            For(_I, sp.Range(0, N), [
                Assignment(plan[_I], _in_range(plan[_I] + moved * delta[_I], dt))]),
            Assignment(cost, best), Assignment(best, shifted),
            If(cost - best < sp.Float(SETTLED) * best, [break_]),
            # settled, by the next step's decrease on this step's Jacobian (the outputs
            # are the plan's where the last length tried was taken): no new Jacobian
            If(sp.Eq(fresh, 1), [Assignment(predicted, direction("outputs")),
                                 If(predicted < sp.Float(NEXT_SETTLED) * best, [break_])])]),
        If(isfinite(best), [Results([plan[0], OK])]),
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked,
                               coeff, LIMITS)),
        If(flag < NO_ROOT, [Assignment(flag, DEGRADED)]),     # (the plan did not hold)
        Results([u, flag])]
    arrays = [a[name] for name in PLAN_ARRAYS]
    parameters = [*x, *h, demand, previous, dt, preview, gains, found, ranked, coeff, LIMITS,
                  *arrays, first]
    return definition("plan_step", parameters, body)


def terminal_count(relative_degree: int) -> int:
    """Phi_1..Phi_{r-1}, the output derivatives u does not move: the terminal terms."""
    return max(int(relative_degree) - 1, 0)


def plan_options(options: dict, relative_degree: int) -> dict:
    """The options the plan's functions take: the predictive law's ``options`` with
    ``terminal``, how many terminal terms the plan has (:func:`terminal_count`, none
    with ``terminal_weight`` 0)."""
    weighted = float(options["terminal_weight"]) > 0
    return {**options, "terminal": terminal_count(relative_degree) if weighted else 0}


@built_once
def predictive_functions(n: int, m: int, degree: int, options: dict, margins: int,
                         lookahead: bool, constants=None) -> list:
    """``plan_outputs``, ``plan_sum``, ``plan_cost``, ``law_plan`` and ``plan_step`` for
    the predictive law's options (``horizon``, ``input_rate_weight`` relative to the
    output's, ``terminal_weight``, ``domain_margin``, ``first_iterations``,
    ``iterations``, ``substeps``, and ``terminal``, :func:`plan_options`), with
    ``worst_beyond`` (``margins``: the domain's inequalities), ``plan_tangent``,
    ``plan_linearised``, ``plan_factored`` and ``plan_direction``; the caller supplies
    ``advance_plan``, the model's ``det_q``, ``margins_nominal``, ``rhs_nominal``,
    ``rhs_tangent``, ``output_nominal``, ``output_gradient`` and, with terminal terms,
    ``terminal_nominal`` and ``terminal_gradient``
    (:func:`~flatinput.symbolic.kernels.tangent_expressions`), ``phi_lower``,
    ``worst`` and ``rounded``.  ``lookahead``: the compensator chooses its root by
    lookahead (:func:`law_plan`); ``constants``: the entries of ``rhs_tangent`` that
    are numbers (:func:`plan_tangent`)."""
    horizon, rate, margin = (int(options["horizon"]), float(options["input_rate_weight"]),
                             float(options["domain_margin"]))
    iterations = (int(options["first_iterations"]), int(options["iterations"]))
    scales = terminal_scales(horizon, float(options["terminal_weight"]),
                             int(options["terminal"]))
    return [worst(n, margins, beyond=True), plan_outputs(n, horizon, margin, scales),
            plan_sum(n, horizon, rate, scales), plan_cost(n, horizon),
            plan_tangent(n, int(options["substeps"]), constants),
            plan_linearised(n, horizon, scales),
            *(solver(n, horizon, rate, _arrays(horizon, n, len(scales)), scales)
              for solver in (plan_factored, plan_direction)),
            law_plan(n, m, degree, horizon, lookahead, margin, scales),
            plan_step(n, m, degree, horizon, iterations)]
