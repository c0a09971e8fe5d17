"""The predictive law's plan, written once (see
:class:`~flatinput.laws.predictive.PredictiveController` for the method).

Each sample the law plans the inputs of the next ``horizon`` periods, u_0..u_{N-1},
to minimise NMPC's cost

    sum_j (y(t + (j + 1) dt) - y*(t + (j + 1) dt))^2 + rho sum_j (u_j - u_{j-1})^2

(u_{-1} the input held, rho the input-rate weight relative to the output's), with
y predicted on the nominal model (``advance_plan``, which the caller supplies: RK4,
``substeps`` steps a period) and every predicted sample at least ``domain_margin``
inside the domain (the margin of :func:`~flatinput.program.prediction.worst`), else
the plan costs inf.  It starts
from the better of the last plan shifted by one period and the continuous
flat-input law's inputs along its own prediction (:func:`law_plan`), and takes
Gauss-Newton steps from there (:func:`plan_step`): the Jacobian by differences,
the normal equations by Cholesky, the best of five step lengths, until none lowers
the cost.  The functions take
the step program's convention (:mod:`flatinput.program.compensation`); the arrays
``preview`` (the reference at t + j dt, row j holding y*, ..., y*^(n) at
``preview[j * (n + 1) + i]``, j = 0..N) and the plan's work arrays
(:data:`PLAN_ARRAYS`).
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return, break_

from .compensation import DEGRADED, LIMITS, NO_ROOT, OK, work_arrays
from .nodes import INF, If, Results, Unpack, call, copysign, definition, isfinite, negation, \
    scalars
from .shaped import lower_outputs, preview_demand

__all__ = ["predictive_functions", "plan_arrays", "PLAN_ARRAYS", "LINE_SEARCH",
           "DIFFERENCE_STEP"]

#: The plan's work arrays: (name, length in horizons N, or in N^2 for the matrices).
PLAN_ARRAYS = (("plan", 1), ("trial", 1), ("outputs", 1), ("base", 1), ("gradient", 1),
               ("delta", 1), ("jacobian", 2), ("normal", 2))

#: Step lengths the line search tries, each half the last: 1, 1/2, ..., 1/16 (the
#: best one that lowers the cost is taken).
LINE_SEARCH = 5

#: The difference step of the Jacobian, relative to 1 + |u_j|.
DIFFERENCE_STEP = 1e-6

_A, _B, _I, _J, _K = (sp.Symbol(s, integer=True) for s in ("a", "b", "i", "j", "k"))


def _arrays(horizon: int) -> dict:
    return {name: sp.IndexedBase(name, shape=(horizon ** power,))
            for name, power in PLAN_ARRAYS}


def plan_arrays(horizon: int) -> list:
    """The plan's work arrays (:data:`PLAN_ARRAYS`) for ``horizon``, in ``plan_step``'s
    order: ``plan`` is kept from sample to sample, the others are scratch."""
    return list(_arrays(horizon).values())


def plan_outputs(n: int, m: int, horizon: int) -> FunctionDefinition:
    """``plan_outputs(x.., plan, dt, outputs)``: the smallest margin along the plan
    (:func:`~flatinput.program.prediction.worst`, det Q's sign as at x) and, into
    ``outputs``, y at t + dt, ..., t + N dt."""
    x = scalars("x", n)
    dt, sign, least, here = sp.symbols("dt sign least here")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    y0 = scalars("y", n)[0]
    zeros = [sp.Float(0.0)] * m
    body = [Assignment(sign, copysign(1.0, call("det_q", *x))), Assignment(least, INF),
            For(_J, sp.Range(0, horizon), [
                Unpack(x, call("advance_plan", *x, plan[_J], dt)),
                Assignment(here, call("worst", *x, sign)),
                If(here < least, [Assignment(least, here)]),   # (worst: -inf if not finite)
                Unpack(scalars("y", n), call("phi_lower", *x, *zeros)),
                Assignment(outputs[_J], y0)]),
            Return(least)]
    return definition("plan_outputs", [*x, plan, dt, outputs], body)


def plan_cost(n: int, horizon: int, rate: float, margin: float) -> FunctionDefinition:
    """``plan_cost(x.., plan, previous, dt, preview, outputs)``: the plan's cost, inf
    where it comes within ``margin`` of the domain's boundary or is not finite."""
    x = scalars("x", n)
    previous, dt, cost, error, last = sp.symbols("previous dt cost error last")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    preview = sp.IndexedBase("preview")
    body = [If(negation(call("plan_outputs", *x, plan, dt, outputs) >= margin), [Return(INF)]),
            Assignment(cost, 0.0), Assignment(last, previous),
            For(_J, sp.Range(0, horizon), [
                Assignment(error, outputs[_J] - preview[(_J + 1) * (n + 1)]),
                Assignment(cost, cost + error * error
                           + sp.Float(rate) * (plan[_J] - last) ** 2),
                Assignment(last, plan[_J])]),
            If(negation(isfinite(cost)), [Return(INF)]),
            Return(cost)]
    return definition("plan_cost", [*x, plan, previous, dt, preview, outputs], body)


def law_plan(n: int, m: int, degree: int, horizon: int) -> FunctionDefinition:
    """``law_plan(x.., h.., previous, dt, preview, gains, found, ranked, coeff, limits,
    plan)``: into ``plan``, the inputs of the continuous flat-input law along its own
    nominal prediction (the input held where it has none)."""
    x, h = scalars("x", n), scalars("h", m)
    previous, dt, demand, u, flag = sp.symbols("previous dt demand u flag")
    y = scalars("y", n)
    preview, gains = sp.IndexedBase("preview"), sp.IndexedBase("gains")
    found, ranked, coeff = work_arrays(degree)
    plan = _arrays(horizon)["plan"]
    shift = [Assignment(h[i], h[i - 1]) for i in range(m - 1, 0, -1)] + (
        [Assignment(h[0], u)] if m else [])
    body = [For(_J, sp.Range(0, horizon), [
        *lower_outputs(n, m, y, h),
        Assignment(demand, preview_demand(n, _J, y)),
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked, coeff,
                               LIMITS)),
        If(sp.Or(flag >= NO_ROOT, negation(isfinite(u))), [Assignment(u, previous)]),
        Assignment(plan[_J], u),
        Unpack(x, call("advance_plan", *x, u, dt)),
        *shift,
        Assignment(previous, u)]),
        Return(0.0)]
    return definition("law_plan", [*x, *h, previous, dt, preview, gains, found, ranked, coeff,
                                   LIMITS, plan], body)


def _copy(to, source, horizon: int) -> For:
    return For(_I, sp.Range(0, horizon), [Assignment(to[_I], source[_I])])


def _solve(n: int, horizon: int, rate: float) -> list:
    """delta = -(J^T J + rho D^T D + 1e-12 I)^-1 (J^T r + rho D^T d): the normal
    equations (r = base - y*, d the plan's rate) by Cholesky, in ``normal``."""
    a = _arrays(horizon)
    jac, normal, gradient, delta, base, plan = (a["jacobian"], a["normal"], a["gradient"],
                                                a["delta"], a["base"], a["plan"])
    preview = sp.IndexedBase("preview")
    s, rate_a, rate_b, previous = sp.symbols("s rate_a rate_b previous")
    N, rho = horizon, sp.Float(rate)
    return [
        For(_A, sp.Range(0, N), [
            Assignment(s, 0.0),
            For(_I, sp.Range(0, N), [
                Assignment(s, s + jac[_I * N + _A] * (base[_I] - preview[(_I + 1) * (n + 1)]))]),
            # the rate's part: d_a = u_a - u_{a-1}; D^T d has d_a - d_{a+1}
            Assignment(rate_a, plan[_A] - previous),
            If(_A > 0, [Assignment(rate_a, plan[_A] - plan[_A - 1])]),
            Assignment(rate_b, 0.0),
            If(_A < N - 1, [Assignment(rate_b, plan[_A + 1] - plan[_A])]),
            Assignment(gradient[_A], s + rho * (rate_a - rate_b)),
            For(_B, sp.Range(0, _A + 1), [
                Assignment(s, 0.0),
                For(_I, sp.Range(0, N), [Assignment(s, s + jac[_I * N + _A] * jac[_I * N + _B])]),
                If(sp.Eq(_A, _B), [Assignment(s, s + sp.Float(1e-12) + rho)]),
                If(sp.And(sp.Eq(_A, _B), _A < N - 1), [Assignment(s, s + rho)]),
                If(sp.Eq(_A, _B + 1), [Assignment(s, s - rho)]),
                Assignment(normal[_A * N + _B], s)])]),
        For(_A, sp.Range(0, N), [                       # Cholesky, lower, in place
            For(_B, sp.Range(0, _A + 1), [
                Assignment(s, normal[_A * N + _B]),
                For(_K, sp.Range(0, _B), [Assignment(s, s - normal[_A * N + _K]
                                                     * normal[_B * N + _K])]),
                # (a pivot rounded to <= 0, with input_rate_weight 0: a huge step, which
                # the line search refuses, instead of a math domain error)
                If(sp.Eq(_A, _B), [Assignment(normal[_A * N + _B],
                                              sp.sqrt(sp.Max(s, sp.Float(1e-300))))]),
                If(_A > _B, [Assignment(normal[_A * N + _B], s / normal[_B * N + _B])])])]),
        For(_A, sp.Range(0, N), [
            Assignment(s, -gradient[_A]),
            For(_K, sp.Range(0, _A), [Assignment(s, s - normal[_A * N + _K] * delta[_K])]),
            Assignment(delta[_A], s / normal[_A * N + _A])]),
        For(_I, sp.Range(0, N), [                       # back: row N - 1 - i
            Assignment(s, delta[N - 1 - _I]),
            For(_K, sp.Range(N - _I, N), [Assignment(s, s - normal[_K * N + N - 1 - _I]
                                                     * delta[_K])]),
            Assignment(delta[N - 1 - _I], s / normal[(N - 1 - _I) * (N + 1)])])]


def plan_step(n: int, m: int, degree: int, horizon: int, rate: float, margin: float,
              iterations: tuple[int, int]) -> FunctionDefinition:
    """``plan_step(x.., h.., demand, previous, dt, preview, gains, found, ranked, coeff,
    limits, plan.., sample)``: ``(u, flag)``, the first input of the plan after the
    Gauss-Newton steps (module docstring; ``iterations`` = (at the first sample, at
    every later one), the first, ``sample`` 0, from the flat-input law's plan alone),
    the plan kept in ``plan``; the continuous law's answer to ``demand`` where no plan
    keeps the domain."""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt, best, shifted, cost, eps, length, moved, u, flag, least = \
        sp.symbols("demand previous dt best shifted cost eps length moved u flag least")
    sample, count, it, tries = (sp.Symbol(s, integer=True)
                                for s in ("sample", "count", "it", "tries"))
    a = _arrays(horizon)
    plan, trial, outputs, base, jac, delta = (a["plan"], a["trial"], a["outputs"], a["base"],
                                              a["jacobian"], a["delta"])
    preview, gains = sp.IndexedBase("preview"), sp.IndexedBase("gains")
    found, ranked, coeff = work_arrays(degree)
    N = horizon

    def cost_of(name):
        return call("plan_cost", *x, sp.IndexedBase(name), previous, dt, preview, outputs)

    body = [
        Assignment(count, iterations[1]), Assignment(shifted, INF),
        If(sp.Eq(sample, 0), [Assignment(count, iterations[0])], [
            For(_I, sp.Range(0, N - 1), [Assignment(trial[_I], plan[_I + 1])]),
            Assignment(trial[N - 1], plan[N - 1]),
            Assignment(shifted, cost_of("trial"))]),
        Assignment(least, call("law_plan", *x, *h, previous, dt, preview, gains, found, ranked,
                               coeff, LIMITS, plan)),
        Assignment(best, cost_of("plan")),
        If(shifted < best, [_copy(plan, trial, N), Assignment(best, shifted)]),
        For(it, sp.Range(0, count), [
            If(negation(isfinite(best)), [break_]),
            Assignment(least, call("plan_outputs", *x, plan, dt, base)),    # (y: the base)
            For(_K, sp.Range(0, N), [
                _copy(trial, plan, N),
                Assignment(eps, sp.Float(DIFFERENCE_STEP) * (1 + abs(plan[_K]))),
                Assignment(trial[_K], plan[_K] + eps),
                Assignment(least, call("plan_outputs", *x, trial, dt, outputs)),
                For(_I, sp.Range(0, N), [
                    Assignment(jac[_I * N + _K], (outputs[_I] - base[_I]) / eps)])]),
            *_solve(n, horizon, rate),
            # the best of the step's lengths 1, 1/2, ..., where it lowers the cost
            Assignment(moved, 0.0), Assignment(length, 1.0), Assignment(shifted, best),
            For(tries, sp.Range(0, LINE_SEARCH), [
                For(_I, sp.Range(0, N), [Assignment(trial[_I], plan[_I] + length * delta[_I])]),
                Assignment(cost, cost_of("trial")),
                If(cost < shifted, [Assignment(shifted, cost), Assignment(moved, length)]),
                Assignment(length, sp.Float(0.5) * length)]),
            If(negation(moved > 0), [break_]),
            For(_I, sp.Range(0, N), [Assignment(plan[_I], plan[_I] + moved * delta[_I])]),
            Assignment(best, shifted)]),
        If(isfinite(best), [Results([plan[0], OK])]),
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked,
                               coeff, LIMITS)),
        If(flag < NO_ROOT, [Assignment(flag, DEGRADED)]),     # (the plan did not hold)
        Results([u, flag])]
    arrays = [a[name] for name, _ in PLAN_ARRAYS]
    parameters = [*x, *h, demand, previous, dt, preview, gains, found, ranked, coeff, LIMITS,
                  *arrays, sample]
    return definition("plan_step", parameters, body)


def predictive_functions(n: int, m: int, degree: int, options: dict) -> list:
    """``plan_outputs``, ``plan_cost``, ``law_plan`` and ``plan_step`` for the predictive
    law's options (``horizon``, ``input_rate_weight`` relative to the output's,
    ``domain_margin``, ``first_iterations``, ``iterations``)."""
    horizon, rate, margin = (int(options["horizon"]), float(options["input_rate_weight"]),
                             float(options["domain_margin"]))
    iterations = (int(options["first_iterations"]), int(options["iterations"]))
    return [plan_outputs(n, m, horizon), plan_cost(n, horizon, rate, margin),
            law_plan(n, m, degree, horizon),
            plan_step(n, m, degree, horizon, rate, margin, iterations)]
