"""Discrete-time dynamic compensators u_f -> u (docs/method.md, section 6).

At each controller sample the compensator picks u[k] so that the highest
output derivative Phi_n(x, u_0, ..., u_m) equals the value v the controller
asks for, with the input derivatives replaced by backward differences over
(u[k], u[k-1], ..., u[k-m]).  Its state, the history (u[k-1], ..., u[k-m]),
also supplies the lower input derivatives of Phi_i, i < n.

* ``paper`` - the seed's rule (m = 1): u^2 -> u[k] u[k-1], i.e. the input
  enters the equation once at u[k] and elsewhere at u[k-1]; a linear equation.
* ``exact`` - the backward-difference equation solved exactly for u[k]: the
  real root nearest u[k-1] (polynomial roots, or safeguarded Newton when the
  equation is not polynomial in u[k]); any m.  A step with no real root takes
  the real u[k] of least residual nearest u[k-1] (for a quadratic, the real
  part of its complex roots) and is counted in ``degraded_steps``.
* ``strict`` - ``exact`` without that fallback: no real root ends the run
  with status ``singular``.
* ``implicit`` - ``exact`` with the feedback law evaluated after the sample:
  the output derivatives Phi_i, r <= i < n, that the feedback subtracts are
  taken at the new input u[k] (the derivatives the held input will produce)
  instead of at u[k-1].  Needs the gains.  First order in dt with a far smaller
  error constant, for m = 2 in particular.
* ``lookahead`` and ``implicit_lookahead`` - ``exact`` and ``implicit`` with a
  domain-aware choice among several real roots.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import sympy as sp

from ..support.budget import SOLVE_SECONDS, within
from ..symbolic.design import input_symbol
from ..errors import DesignError
from ..symbolic.kernels import NumericModel
from ..symbolic.printers import scalar_function
from ..program.loop import backward_differences
from ..symbolic.calculus import is_small
from .compensator_base import Compensator, Step

__all__ = ["COMPENSATORS", "DEFAULT_COMPENSATOR", "make_compensator",
           "backward_differences", "differences",
           "PaperCompensator", "ExactCompensator", "StrictCompensator", "SecantCompensator",
           "LookaheadCompensator", "ImplicitCompensator", "ImplicitLookaheadCompensator"]

class PaperCompensator(Compensator):
    """The seed's rule for m = 1 (docs/method.md, section 6).

    With Phi_n = a(x, u_0) + b(x, u_0) u_1 and a(x, u) = a(x, 0) + u a~(x, u):
    u[k] = (v - a(x, 0) + b u[k-1] / dt) / (a~(x, u[k-1]) + b / dt), a~ and b at u[k-1].
    """

    name = "paper"
    solution = "rule"
    orders = frozenset({1})

    def __init__(self, model: NumericModel, dt: float):
        super().__init__(model, dt)
        if self.m not in self.orders:
            raise DesignError(f"the paper's compensator rule needs m = 1 (this design has "
                              f"m = {self.m}); use compensator='exact'")
        self.parts = paper_parts(model.design)
        x = list(model.design.system.states)
        #: The rule's pieces (a(x, 0), a~(x, u_0), b(x, u_0)) and their arguments.
        self.rule_exprs, self.rule_args = list(self.parts), [*x, input_symbol(0)]
        self._parts = scalar_function(self.rule_exprs, self.rule_args,
                                      model.design.system.nominal, "the paper rule's a, a~, b")

    def step(self, x, history, v, previous=None, limits=None) -> Step:
        return self._printed_step(x, history, v, history[0], limits)


def paper_parts(design) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """(a0, a~(x, u_0), b(x, u_0)) of Phi_n = a(x, u_op) + (u_0 - u_op) a~ + b u_1 (m = 1),
    with a0 = a(x, u_op) - u_op a~, so that the rule reads the same for every
    operating input u_op (0 unless the model declares one: a0 = a(x, 0))."""
    u0, u1 = input_symbol(0), input_symbol(1)
    u_op = design.system.operating_input.subs(design.system.nominal)
    phi_n = design.output_derivatives[-1]
    b = sp.diff(phi_n, u1)
    if b.has(u1):
        raise DesignError("Phi_n is not affine in u_1; the paper's rule does not apply")
    a = phi_n.subs(u1, 0)
    a_op = a.subs(u0, u_op)
    shifted = u0 - u_op
    finished, a_tilde = (within(SOLVE_SECONDS, lambda: sp.cancel(sp.expand(a - a_op) / shifted))
                         if is_small(a, 3000) else (False, None))
    if not finished:        # large, or too slow to expand: the quotient as it stands
        a_tilde = (a - a_op) / shifted
    return (a_op if u_op == 0 else a_op - u_op * a_tilde), a_tilde, b


class StrictCompensator(Compensator):
    """Solve the backward-difference compensator equation exactly for u[k].

    Phi_n(x, D_0, ..., D_m) = v with D_j the j-th backward difference of
    (u[k], u[k-1], ..., u[k-m]) over dt^j.  When this is polynomial in u[k]
    its real roots are computed and the one nearest u[k-1] is taken;
    otherwise a safeguarded Newton iteration starts from u[k-1].  No real root
    ends the run (status ``singular``).
    """

    name = "strict"

    @property
    def solution(self) -> str:
        return "newton" if self.degree is None else "polynomial"

    def __init__(self, model: NumericModel, dt: float, solver: str = "auto"):
        super().__init__(model, dt)
        if solver not in ("auto", "newton"):
            raise ValueError(f"solver must be 'auto' or 'newton', got {solver!r}")
        design = model.design
        system = design.system
        x = list(system.states)
        w = sp.Symbol("_w_")                                           # u[k]
        past = [sp.Symbol(f"_p{i}_") for i in range(1, self.m + 1)]   # u[k-1], ...
        step = sp.Symbol("_dt_")
        large = design.is_large() and design.engine.name == "symengine"
        native = self.engine_equation(design, [w, *past], step) if large else None
        if native is not None:
            # Too large for SymPy: substitute and differentiate in SymEngine, solve by Newton.
            self.degree = None
            e = design.engine
            substituted = native
            self.residual_exprs = [substituted, substituted.diff(e.convert(w))]
            self.residual_args = [*x, w, *past, step]
            self._coefficients = None
            self._residual = scalar_function(self.residual_exprs, self.residual_args,
                                             system.nominal,
                                             f"the {self.name} compensator equation")
            return
        substituted = self.equation(design, [w, *past], step)
        self._coefficients = None
        if solver == "auto" and is_small(substituted, 5000):
            try:     # past the budget: no polynomial, Newton below
                poly = within(SOLVE_SECONDS, lambda: sp.Poly(sp.expand(substituted), w))[1]
            except sp.PolynomialError:
                poly = None
            if poly is not None and poly.degree() >= 1 and not any(
                    c.has(w) for c in poly.all_coeffs()):
                self.degree = poly.degree()
                #: Symbolic pieces, for compiled and vectorised kernels.
                self.coefficient_exprs = poly.all_coeffs()
                self.coefficient_args = [*x, *past, step]
                self._coefficients = scalar_function(
                    self.coefficient_exprs, self.coefficient_args, system.nominal,
                    f"the {self.name} compensator's polynomial in u[k]",
                    self._labels(self.coefficient_args))
        if self._coefficients is None:  # Newton on g(w) = equation(w) - v
            self.degree = None
            self.residual_exprs = [substituted, sp.diff(substituted, w)]
            self.residual_args = [*x, w, *past, step]
            self._residual = scalar_function(self.residual_exprs, self.residual_args,
                                             system.nominal,
                                             f"the {self.name} compensator equation",
                                             self._labels(self.residual_args))

    def _labels(self, args) -> list[str]:
        """Readable names of the equation's arguments for error messages."""
        names = {"_w_": "u[k]", "_dt_": "dt",
                 **{f"_p{i}_": f"u[k-{i}]" for i in range(1, self.m + 1)}}
        return [names.get(str(a), str(a)) for a in args]

    def equation(self, design, window, step) -> sp.Expr:
        """Left side of the discrete compensator equation (= v) in u[k], u[k-1], ..., dt.

        Here Phi_n with u_j replaced by the j-th backward difference of ``window``.
        """
        return design.output_derivatives[-1].xreplace(differences(window, self.m, step))

    def engine_equation(self, design, window, step):
        """:meth:`equation` in the engine's own form (SymEngine), built from
        ``design.numeric_expressions()`` without a SymPy round trip, or None where
        only the SymPy form exists (a subclass with its own :meth:`equation`)."""
        if type(self).equation is not StrictCompensator.equation:
            return None
        phis = design.numeric_expressions()["output_derivatives"]
        return phis[-1].xreplace(_engine_differences(design.engine, window, self.m, step))

    def step(self, x, history, v, previous=None, limits=None) -> Step:
        if previous is None:
            previous = history[0] if self.m else 0.0
        return self._printed_step(x, history, v, previous, limits)

    def candidates(self, x, history, v, previous=None) -> list[float]:
        previous = (history[0] if self.m else 0.0) if previous is None else previous
        return self._printed_candidates(x, history, v, previous)


class ExactCompensator(StrictCompensator):
    """``strict``, continuing through steps without a real root.

    Where the polynomial has no real root, u[k] is the real critical point of
    |residual|^2 nearest u[k-1] (for a quadratic, its vertex, the real part of
    the complex pair): the input that comes closest to the demanded v.  Such
    steps are flagged ``degraded`` and counted in the metrics, never silent.
    """

    name = "exact"
    without_root = "least_residual"


class LookaheadCompensator(ExactCompensator):
    """``exact`` with a domain-aware choice among the real roots.

    Each real root u[k] is held for one period on the (nominal) model and the
    one whose predicted state keeps the largest margin to the boundary of the
    design domain (and of det Q != 0) is taken; the nearest to u[k-1] breaks
    ties.  Without a domain this is ``exact``.
    """

    name = "lookahead"
    root_choice = "lookahead"


def _engine_differences(engine, window, count, step) -> dict:
    """:func:`_differences` in the engine's own form."""
    return {engine.convert(k): engine.convert(v)
            for k, v in differences(window, count, step).items()}


def differences(window, count, step) -> dict:
    """u_j -> j-th backward difference of ``window`` over step^j, j = 0..count (symbolic;
    :func:`~flatinput.program.loop.backward_differences` is the numeric twin)."""
    return {input_symbol(j): sum((-1) ** i * math.comb(j, i) * window[i]
                                 for i in range(j + 1)) / step**j
            for j in range(count + 1)}


class SecantCompensator(ExactCompensator):
    """Sample-time aware: the jump of Phi_{n-1} at the sample replaces its chain-rule derivative.

    Under a zero-order hold the input is constant between samples and jumps
    at them, so Phi_{n-1}(x, u, ...) jumps too.  Phi_n = (dPhi_{n-1}/dx) f +
    sum_j (dPhi_{n-1}/du_j) u_{j+1}; this rule keeps the drift term and
    replaces the input terms by the exact difference quotient
    [Phi_{n-1}(x, D(u[k], ...)) - Phi_{n-1}(x, D(u[k-1], ...))] / dt.  For the
    pendulum, 2 x1 u u' becomes x1 (u[k]^2 - u[k-1]^2) / dt instead of
    2 x1 u[k] (u[k] - u[k-1]) / dt.  Falls back like ``exact``.
    """

    name = "secant"

    def equation(self, design, window, step) -> sp.Expr:
        system = design.system
        u0 = input_symbol(0)
        phi = design.output_derivatives[-2]
        f = [fi.subs(system.input, u0) for fi in system.dynamics]
        drift = sp.Add(*(sp.diff(phi, xi) * fi for xi, fi in zip(system.states, f)))
        now = differences(window, self.m, step)
        before = differences(window[1:] + [window[-1]], self.m - 1, step)
        jump = phi.xreplace(now) - phi.xreplace(before)
        return drift.xreplace(now) + jump / step


class _PostSampleFeedback(ExactCompensator):
    """The equation of the ``implicit`` compensators (the base of both).

    The feedback law v = y*_n + sum_i lambda_i (y*_i - Phi_i) is imposed after
    the sample: the Phi_i with r <= i < n, which depend on the input, are taken
    at the new window (u[k], u[k-1], ...) like Phi_n, not at the history.  With
    the demand v computed from the history (as for every compensator), the
    equation is

        Phi_n(x, D(u[k], ...)) + sum_{r <= i < n} lambda_i [Phi_i(x, D(u[k], ...))
                                                          - Phi_i(x, D(u[k-1], ...))] = v,

    so that the terms computed from the history cancel.  The gains are numbers
    in the equation; a compensator serves one set of gains.
    """

    needs_gains = True

    def __init__(self, model: NumericModel, dt: float, gains: Sequence[float]):
        design = model.design
        if gains is None or len(gains) != design.n:
            raise DesignError(f"the {self.name} compensator needs the n = {design.n} feedback "
                              "gains lambda_0..lambda_{n-1}")
        self.gains = tuple(float(g) for g in gains)
        super().__init__(model, dt)

    def equation(self, design, window, step) -> sp.Expr:
        return self._post_sample(design, design.output_derivatives, lambda e: e, window, step)

    def engine_equation(self, design, window, step):
        return self._post_sample(design, design.numeric_expressions()["output_derivatives"],
                                 design.engine.convert, window, step)

    def _post_sample(self, design, phis, convert, window, step):
        """The equation from Phi_0..Phi_n in either form; ``convert`` brings a SymPy
        expression into that form."""
        def converted(values, count):
            return {convert(k): convert(v) for k, v in differences(values, count, step).items()}

        now = converted(window, self.m)
        before = converted(window[1:] + window[-1:], max(self.m - 1, 0))
        expr = phis[-1].xreplace(now)
        for i in range(design.relative_degree, design.n):
            if self.gains[i]:
                gain = convert(sp.Float(self.gains[i]))
                expr = expr + gain * (phis[i].xreplace(now) - phis[i].xreplace(before))
        return expr


class ImplicitCompensator(_PostSampleFeedback, ExactCompensator):
    """``exact`` with the feedback law imposed after the sample (see the module notes).

    Parameters
    ----------
    model : NumericModel
    dt : float
    gains : sequence of float
        lambda_0..lambda_{n-1} of the feedback law (zeros for feedforward,
        which makes this ``exact``).
    """

    name = "implicit"


class ImplicitLookaheadCompensator(_PostSampleFeedback, LookaheadCompensator):
    """``implicit`` with the root choice of ``lookahead``."""

    name = "implicit_lookahead"


#: The default everywhere (simulate, sweep, compare, to_control, export, the command
#: line): the most tracked cases of the public pendulum grid (docs/method.md) (16/16 holds,
#: 5/9 sines; ``lookahead`` tracks 6/9 sines but 14/16 holds).  ``reproduce`` uses
#: ``paper``, the seed's rule.
DEFAULT_COMPENSATOR = "implicit_lookahead"

COMPENSATORS: dict[str, type[Compensator]] = {
    "paper": PaperCompensator, "exact": ExactCompensator, "strict": StrictCompensator,
    "secant": SecantCompensator, "lookahead": LookaheadCompensator,
    "implicit": ImplicitCompensator, "implicit_lookahead": ImplicitLookaheadCompensator}


def make_compensator(name: str, model: NumericModel, dt: float,
                     gains: Sequence[float] | None = None) -> Compensator:
    """The compensator called ``name`` (one of :data:`COMPENSATORS`).

    ``gains`` (lambda_0..lambda_{n-1}) are needed by the compensators whose
    equation contains the feedback law (``needs_gains``) and ignored by the others.
    """
    try:
        cls = COMPENSATORS[name]
    except KeyError:
        raise DesignError(f"unknown compensator {name!r} (choose from "
                          f"{', '.join(COMPENSATORS)})") from None
    make: Callable[..., Compensator] = cls      # the gains where it needs them
    return make(model, dt, gains) if cls.needs_gains else make(model, dt)
