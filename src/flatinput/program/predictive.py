"""The predictive law's plan, written once (see
:class:`~flatinput.laws.predictive.PredictiveController` for the method).

Each sample the law plans the inputs of the next ``horizon`` periods, u_0..u_{N-1},
to minimise NMPC's cost

    sum_j (y(t + (j + 1) dt) - y*(t + (j + 1) dt))^2 + rho sum_j (u_j - u_{j-1})^2

(u_{-1} the input held, rho the input-rate weight relative to the output's), with
y predicted on the nominal model (RK4, ``substeps`` steps a period) and every
predicted sample more than ``domain_margin`` inside each of the domain's
inequalities, with det Q's sign kept, as NMPC asks
(:func:`~flatinput.program.prediction.worst` with ``beyond``), else the plan costs
inf.  It starts from the better of the last plan shifted by one period and the
continuous flat-input law's inputs along its own prediction (:func:`law_plan`), and
takes Gauss-Newton steps from there (:func:`plan_step`): the Jacobian of the printed
prediction itself, by its tangent-linear model (:func:`plan_tangent`,
:func:`plan_linearised`), the least squares by a Riccati recursion
(:mod:`~flatinput.program.least_squares`), the best of up to five step lengths
(halved while that lowers the cost, :data:`GOOD_STEP`), each step projected on the
actuator's range, until the step's predicted decrease is rounding or the plan is
settled (:data:`SETTLED`, :data:`NEXT_SETTLED`).  The functions
take the step program's convention (:mod:`flatinput.program.compensation`); the
arrays ``preview`` (the reference at t + j dt, row j holding y*, ..., y*^(n) at
``preview[j * (n + 1) + i]``, j = 0..N) and the plan's work arrays
(:data:`PLAN_ARRAYS`).
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return, break_

from .compensation import DEGRADED, LIMITS, NO_ROOT, OK, work_arrays
from .least_squares import riccati_width, factored, gradient, substituted
from .nodes import DISCARD, INF, If, Results, Unpack, call, copysign, definition, isfinite, \
    negation, scalars
from .prediction import worst
from .shaped import law_input, lower_outputs, preview_demand

__all__ = ["predictive_functions", "plan_arrays", "PLAN_ARRAYS", "LINE_SEARCH"]

#: The plan's work arrays, in ``plan_step``'s order: ``plan`` (kept from sample to
#: sample), then scratch (their lengths: :func:`plan_arrays`).
PLAN_ARRAYS = ("plan", "trial", "outputs", "base", "gradient", "delta", "riccati",
               "transition", "slopes")

#: Step lengths the line search tries at most, each half the last: 1, 1/2, ..., 1/16
#: (the best one that lowers the cost is taken; it stops at the first length that
#: does worse than the one before it).
LINE_SEARCH = 5

#: A step length is taken where it lowers the cost by more than this, relative: a
#: decrease below it is the rounding of two engines (their cosines' last ulps), and
#: taking it in one and not the other parts their plans by ~1e-9.
DECREASE = 1e-10

#: A Gauss-Newton step that lowered the cost by less than this, relative, ends the
#: plan's steps: the next one's decrease would be smaller still.
SETTLED = 1e-6

#: After a step, the next one's decrease predicted on this step's Jacobian (its
#: Cholesky factor and the new outputs, no new Jacobian) below this, relative, ends
#: the steps.  At SETTLED (1e-6) the inputs part from the NumPy trial's, which runs
#: its steps to the end, by 7.2e-6 in the sensor start's transient; at 1e-8 by
#: 8.2e-9, as when every step is run.
NEXT_SETTLED = 1e-8

#: A step length L that lowers the cost by at least GOOD_STEP P L (P = -gradient .
#: delta, the Gauss-Newton model's decrease at the full step; the cost's slope along
#: the step is -2 P) is taken without trying L / 2: were the cost quadratic along the
#: step, L / 2 would lower it more only where L lowers it by less than 2/3 P L.
GOOD_STEP = 2 / 3

_I, _J, _K = (sp.Symbol(s, integer=True) for s in ("i", "j", "k"))


def _arrays(horizon: int, n: int = 1) -> dict:
    """The work arrays of a plan of N = ``horizon`` inputs for n states: N values each,
    each period's one-period sensitivity (n x (n + 1): d x_{j+1} / d (x_j, u_j)) in
    ``transition``, each predicted output's gradient in x in ``slopes`` and the
    Riccati recursion's numbers in ``riccati`` (:mod:`.least_squares`)."""
    lengths = {"riccati": horizon * riccati_width(n),
               "transition": horizon * n * (n + 1), "slopes": horizon * n}
    return {name: sp.IndexedBase(name, shape=(lengths.get(name, horizon),))
            for name in PLAN_ARRAYS}


def plan_arrays(horizon: int, n: int) -> list:
    """The plan's work arrays (:data:`PLAN_ARRAYS`) for ``horizon`` and n states."""
    return list(_arrays(horizon, n).values())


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


def plan_outputs(n: int, horizon: int, margin: float) -> FunctionDefinition:
    """``plan_outputs(x.., plan, dt, outputs)``: the smallest margin beyond ``margin``
    along the plan (:func:`~flatinput.program.prediction.worst` with ``beyond``, det
    Q's sign as at x: positive where the plan keeps the domain) and, into ``outputs``,
    y at t + dt, ..., t + N dt (:func:`_sampled`)."""
    x = scalars("x", n)
    dt, sign, least = sp.symbols("dt sign least")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    body = [Assignment(sign, copysign(1.0, call("det_q", *x))), Assignment(least, INF),
            For(_J, sp.Range(0, horizon), [
                Unpack(x, call("advance_plan", *x, plan[_J], dt)),
                *_sampled(n, horizon, margin)]),
            Return(least)]
    return definition("plan_outputs", [*x, plan, dt, outputs], body)


def plan_sum(n: int, horizon: int, rate: float) -> FunctionDefinition:
    """``plan_sum(plan, previous, preview, outputs)``: the cost of a plan whose
    outputs are ``outputs``, inf where it is not finite."""
    previous, cost, error, last = sp.symbols("previous cost error last")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    preview = sp.IndexedBase("preview")
    body = [Assignment(cost, 0.0), Assignment(last, previous),
            For(_J, sp.Range(0, horizon), [
                Assignment(error, outputs[_J] - preview[(_J + 1) * (n + 1)]),
                Assignment(cost, cost + error * error
                           + sp.Float(rate) * (plan[_J] - last) ** 2),
                Assignment(last, plan[_J])]),
            If(negation(isfinite(cost)), [Return(INF)]),
            Return(cost)]
    return definition("plan_sum", [plan, previous, preview, outputs], body)


def plan_cost(n: int, horizon: int) -> FunctionDefinition:
    """``plan_cost(x.., plan, previous, dt, preview, outputs)``: the plan's cost
    (:func:`plan_sum`), inf where it does not keep the domain (:func:`plan_outputs`)."""
    x = scalars("x", n)
    previous, dt = sp.symbols("previous dt")
    arrays = _arrays(horizon)
    plan, outputs = arrays["plan"], arrays["outputs"]
    preview = sp.IndexedBase("preview")
    body = [If(negation(call("plan_outputs", *x, plan, dt, outputs) > 0), [Return(INF)]),
            Return(call("plan_sum", plan, previous, preview, outputs))]
    return definition("plan_cost", [*x, plan, previous, dt, preview, outputs], body)


def plan_tangent(n: int, substeps: int, constants=None) -> FunctionDefinition:
    """``plan_tangent(x.., u, dt, transition, offset)``: the state after holding u for
    dt on the nominal model (the RK4 steps of ``advance_plan``), and, into
    ``transition[offset:]`` row by row, its derivative in (x, u): the exact derivative
    of those RK4 steps (each stage differentiated, ``rhs_tangent`` the right-hand
    side's Jacobian in (x, u), n rows of n + 1).  ``constants``: that Jacobian's
    entries that are numbers in the model (:func:`~flatinput.symbolic.kernels.
    tangent_constants`), printed as numbers, so that its zeros cost nothing (most of
    a chain of integrators': the pendulum's 12 entries hold 9)."""
    x, u, dt, offset = scalars("x", n), sp.Symbol("u"), sp.Symbol("dt"), \
        sp.Symbol("offset", integer=True)
    h, half = sp.Symbol("step"), sp.Symbol("half")
    width = n + 1
    constants = constants or (None,) * (n * width)
    s = [scalars(f"s{r}", width) for r in range(n)]          # the sensitivity, n x (n + 1)
    k = [scalars(f"k{stage}", n) for stage in range(4)]
    f = [[sp.Symbol(f"f{stage}_{i}") if c is None else
          sp.Integer(int(c)) if float(c).is_integer() else sp.Float(c)
          for i, c in enumerate(constants)] for stage in range(4)]
    transition = sp.IndexedBase("transition", shape=(n * width,))
    body = [Assignment(h, dt / int(substeps)), Assignment(half, sp.Float(0.5) * h),
            *(Assignment(s[r][c], sp.Float(1.0 if r == c else 0.0))
              for r in range(n) for c in range(width))]
    step: list = []
    d: list = []                 # each stage's derivative: a variable, or a number
    for stage, weight in enumerate((None, half, half, h)):
        at = x if weight is None else [a + weight * b for a, b in zip(x, k[stage - 1])]
        moved = s if weight is None else [[s[r][c] + weight * d[stage - 1][r][c]
                                           for c in range(width)] for r in range(n)]
        step += [Unpack(k[stage], call("rhs_nominal", *at, u)),
                 Unpack([v if c is None else DISCARD for v, c in zip(f[stage], constants)],
                        call("rhs_tangent", *at, u))]
        d.append([])
        for r in range(n):
            d[stage].append([])
            for c in range(width):
                value = sum((f[stage][r * width + q] * moved[q][c] for q in range(n)),
                            sp.Integer(0)) + (f[stage][r * width + n] if c == n else 0)
                if value.is_number:
                    d[stage][r].append(value)
                else:
                    d[stage][r].append(sp.Symbol(f"d{stage}_{r}_{c}"))
                    step.append(Assignment(d[stage][r][c], value))
    step += [Assignment(s[r][c], s[r][c] + h / 6 * (d[0][r][c] + 2 * d[1][r][c]
                                                    + 2 * d[2][r][c] + d[3][r][c]))
             for r in range(n) for c in range(width)
             if any(d[stage][r][c] != 0 for stage in range(4))]    # (else it stays)
    step += [Assignment(a, a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4))
             for a, b1, b2, b3, b4 in zip(x, *k)]
    body += [For(_I, sp.Range(0, int(substeps)), step),
             *(Assignment(transition[offset + r * width + c], s[r][c])
               for r in range(n) for c in range(width)),
             Results(x)]
    return definition("plan_tangent", [*x, u, dt, transition, offset], body)


def plan_linearised(n: int, horizon: int) -> FunctionDefinition:
    """``plan_linearised(x.., plan, dt, base, transition, slopes)``: into ``base`` the
    plan's outputs y_1..y_N, into ``transition`` each period's sensitivity A_j, b_j
    (:func:`plan_tangent`) and into ``slopes`` the output's gradient c_j at x_{j+1}
    (``output_gradient``): the plan's Jacobian dy_{i+1} / du_k = c_i A_i ... A_{k+1}
    b_k in factors, which the Riccati recursion takes as they are
    (:mod:`~flatinput.program.least_squares`); returns 0."""
    x, c = scalars("x", n), scalars("c", n)
    dt = sp.Symbol("dt")
    a = _arrays(horizon, n)
    plan, base, transition, slopes = (a[name] for name in ("plan", "base", "transition",
                                                           "slopes"))
    size = n * (n + 1)
    body = [For(_J, sp.Range(0, horizon), [
                Unpack(x, call("plan_tangent", *x, plan[_J], dt, transition, _J * size)),
                Assignment(base[_J], call("output_nominal", *x)),
                Unpack(c, call("output_gradient", *x)),
                *(Assignment(slopes[_J * n + q], c[q]) for q in range(n))]),
            Return(0.0)]
    return definition("plan_linearised", [*x, plan, dt, base, transition, slopes], body)


def law_plan(n: int, m: int, degree: int, horizon: int, lookahead: bool,
             margin: float) -> FunctionDefinition:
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


def plan_step(n: int, m: int, degree: int, horizon: int, rate: float,
              iterations: tuple[int, int]) -> FunctionDefinition:
    """``plan_step(x.., h.., demand, previous, dt, preview, gains, found, ranked, coeff,
    limits, plan.., sample)``: ``(u, flag)``, the first input of the plan after the
    Gauss-Newton steps (module docstring; ``iterations`` = (at the first sample, at
    every later one), the first, ``sample`` 0, from the flat-input law's plan alone),
    the plan kept in ``plan``; the continuous law's answer to ``demand`` where no plan
    keeps the domain."""
    x, h = scalars("x", n), scalars("h", m)
    demand, previous, dt, best, shifted, cost, predicted, length, moved, u, flag = \
        sp.symbols("demand previous dt best shifted cost predicted length moved u flag")
    sample, count, it, tries, fresh = (sp.Symbol(s, integer=True)
                                       for s in ("sample", "count", "it", "tries", "fresh"))
    a = _arrays(horizon)
    plan, trial, outputs, base, delta = (a[name] for name in ("plan", "trial", "outputs",
                                                              "base", "delta"))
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
        Assignment(best, INF),        # (the law's plan, costed from its own prediction)
        If(call("law_plan", *x, *h, previous, dt, preview, gains, found, ranked, coeff, LIMITS,
                plan, outputs) > 0,
           [Assignment(best, call("plan_sum", plan, previous, preview, outputs))]),
        If(shifted < best, [_copy(plan, trial, N), Assignment(best, shifted)]),
        For(it, sp.Range(0, count), [
            If(negation(isfinite(best)), [break_]),
            call("plan_linearised", *x, plan, dt, base, a["transition"], a["slopes"]),
            *gradient(n, horizon, rate, a, "base"), *factored(n, horizon, rate, a),
            *substituted(n, horizon, rate, a, "base"),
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
            If(sp.Eq(fresh, 1), [*gradient(n, horizon, rate, a, "outputs"),
                                 *substituted(n, horizon, rate, a, "outputs"),
                                 If(predicted < sp.Float(NEXT_SETTLED) * best, [break_])])]),
        If(isfinite(best), [Results([plan[0], OK])]),
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked,
                               coeff, LIMITS)),
        If(flag < NO_ROOT, [Assignment(flag, DEGRADED)]),     # (the plan did not hold)
        Results([u, flag])]
    arrays = [a[name] for name in PLAN_ARRAYS]
    parameters = [*x, *h, demand, previous, dt, preview, gains, found, ranked, coeff, LIMITS,
                  *arrays, sample]
    return definition("plan_step", parameters, body)


def predictive_functions(n: int, m: int, degree: int, options: dict, margins: int,
                         lookahead: bool, constants=None) -> list:
    """``plan_outputs``, ``plan_sum``, ``plan_cost``, ``law_plan`` and ``plan_step`` for
    the predictive law's options (``horizon``, ``input_rate_weight`` relative to the
    output's, ``domain_margin``, ``first_iterations``, ``iterations``, ``substeps``), with
    ``worst_beyond`` (``margins``: the domain's inequalities), ``plan_tangent`` and
    ``plan_linearised``; the caller supplies ``advance_plan``, the model's ``det_q``,
    ``margins_nominal``, ``rhs_nominal``, ``rhs_tangent``, ``output_nominal``,
    ``output_gradient`` (:func:`~flatinput.symbolic.kernels.tangent_expressions`),
    ``phi_lower``, ``worst`` and ``rounded``.  ``lookahead``: the compensator chooses
    its root by lookahead (:func:`law_plan`); ``constants``: the entries of
    ``rhs_tangent`` that are numbers (:func:`plan_tangent`)."""
    horizon, rate, margin = (int(options["horizon"]), float(options["input_rate_weight"]),
                             float(options["domain_margin"]))
    iterations = (int(options["first_iterations"]), int(options["iterations"]))
    return [worst(n, margins, beyond=True), plan_outputs(n, horizon, margin),
            plan_sum(n, horizon, rate), plan_cost(n, horizon),
            plan_tangent(n, int(options["substeps"]), constants), plan_linearised(n, horizon),
            law_plan(n, m, degree, horizon, lookahead, margin),
            plan_step(n, m, degree, horizon, rate, iterations)]
