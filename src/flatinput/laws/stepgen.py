"""The per-sample controller step, described once for every code target.

:func:`controller_step` gathers what one sample of the flat-input feedback
controller computes, as named functions of scalars in one calling convention
(``x_i`` states, ``h_i`` the history u[k-1-i], ``dt``, ``lw_j`` the lower
input derivatives, ``u`` an input):

* ``lower_derivatives(h_0.., dt)`` - u_0..u_{m-1} by backward differences;
* ``phi_lower(x_0.., lw_0..)`` - the output derivatives Phi_0..Phi_{n-1};
* ``paper_parts(x_0.., u0)`` (a closed-form rule) or ``coefficients(x_0..,
  h_0.., dt)`` (the compensator polynomial in u[k], highest power first);
* for the ``lookahead`` root choice (and a law that predicts, ``predicts``),
  ``rhs_nominal``, ``margins_nominal`` and ``det_q``, which predict a root over
  one held period.

with the compensator's declared strategies (``solution``, ``root_choice``,
``without_root``), which select the pieces of the step program
(:mod:`flatinput.program.compensation`) that solve the equation.  The compiled
kernel (:mod:`flatinput.engines.codegen`) prints it as Python for numba, the C export
(:mod:`flatinput.export.c_code`) as C99; a new compensator that gives its equation
and declares its strategies reaches both.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .compensator_base import Compensator
from .compensators import differences
from ..symbolic.forms import input_symbol
from ..symbolic.kernels import tangent_constants, tangent_expressions

__all__ = ["ControllerStep", "controller_step"]


@dataclass(frozen=True)
class ControllerStep:
    """One sample of feedback + compensator, as printable pieces.

    Attributes
    ----------
    n, m, degree : int
        States, compensator order, degree of the compensator polynomial (1 for
        a rule).
    solution, root_choice, without_root : str
        The compensator's declared strategies (see
        :class:`~flatinput.laws.compensator_base.Compensator`).
    gains : tuple or None
        The gains that the compensator equation holds (implicit compensators), else None.
    functions : dict
        Name -> (argument names, expressions in those names, returns a scalar).
    tangent_constants : tuple or None
        With the tangent-linear model, the entries of ``rhs_tangent`` that are
        numbers in the model (:func:`~flatinput.symbolic.kernels.tangent_constants`).
    """

    n: int
    m: int
    degree: int
    solution: str
    root_choice: str
    without_root: str
    gains: tuple | None
    functions: dict
    tangent_constants: tuple | None = None

    @property
    def has_margins(self) -> bool:
        """Whether the design domain has inequalities (``margins_nominal`` exists)."""
        return "margins_nominal" in self.functions


def names(prefix: str, count: int) -> list[str]:
    """``prefix_0, ..., prefix_{count-1}``: the argument names of the convention."""
    return [f"{prefix}_{i}" for i in range(count)]


def controller_step(design, compensator: Compensator, parameters: bool = False,
                    predicts: bool = False, tangent: bool = False) -> ControllerStep:
    """The printable step of ``compensator`` (built for ``design``).

    The model's parameters take their nominal values, or with ``parameters=True``
    stay arguments ``p_0, p_1, ...`` (in the model's order) for a target that sets
    them at run time.  With ``predicts`` (a law that predicts on the model, as the
    shaped search does) the prediction functions are there whatever the root choice;
    with ``tangent`` (the predictive plan, differentiated) also ``rhs_tangent``,
    ``output_nominal``, ``output_gradient``, ``terminal_nominal`` and
    ``terminal_gradient``
    (:func:`~flatinput.symbolic.kernels.tangent_expressions`).
    An equation solved by Newton gives ``residual`` (its value and derivative in
    u[k]), which the numba kernel prints; the C export refuses it before.
    """
    system = design.system
    n, m = design.n, design.m
    nominal = ({p: sp.Symbol(name) for p, name in zip(system.parameters,
                                                      names("p", len(system.parameters)))}
               if parameters else {k: sp.Float(v) for k, v in system.nominal.items()})
    xs, hs, ls = names("x", n), names("h", m), names("lw", m)
    X = {s: sp.Symbol(v) for s, v in zip(system.states, xs)}
    dt = sp.Symbol("dt")
    history = [sp.Symbol(v) for v in hs]

    def at(expr, extra=None):
        return sp.sympify(expr).xreplace(nominal).xreplace({**X, **(extra or {})})

    lower = differences(history, m - 1, dt) if m else {}
    functions = {
        "lower_derivatives": ([*hs, "dt"], [lower[input_symbol(j)] for j in range(m)], False),
        "phi_lower": ([*xs, *ls], [at(e, {input_symbol(j): sp.Symbol(ls[j]) for j in range(m)})
                                   for e in design.output_derivatives[:n]], False),
        "det_q": (xs, [at(design.observability_det)], True),
    }
    if compensator.solution == "rule":
        u0 = compensator.rule_args[-1]
        functions["paper_parts"] = ([*xs, "u0"], [at(e, {u0: sp.Symbol("u0")})
                                                  for e in compensator.rule_exprs], False)
        degree = 1
    elif compensator.solution == "newton":         # its value and derivative in u[k]
        w, *past, step = compensator.residual_args[n:]
        H = {s: sp.Symbol(v) for s, v in zip(past, hs)}
        functions["residual"] = ([*xs, "w", *hs, "dt"],
                                 [at(e, {**H, w: sp.Symbol("w"), step: dt})
                                  for e in compensator.residual_exprs], False)
        degree = 1
    else:
        past = compensator.coefficient_args[n:n + m]
        step = compensator.coefficient_args[-1]
        H = {s: sp.Symbol(v) for s, v in zip(past, hs)}
        functions["coefficients"] = ([*xs, *hs, "dt"],
                                     [at(e, {**H, step: dt})
                                      for e in compensator.coefficient_exprs], False)
        degree = compensator.program_degree
    if compensator.root_choice == "lookahead" or predicts or tangent:
        u = {system.input: sp.Symbol("u")}
        functions["rhs_nominal"] = ([*xs, "u"], [at(e, u) for e in system.dynamics], False)
        margins = [rel.gts - rel.lts for rel in system.domain]
        if margins:
            functions["margins_nominal"] = (xs, [at(e) for e in margins], False)
    if tangent:
        for name, exprs in tangent_expressions(design).items():
            functions[name] = ([*xs, *(["u"] if name == "rhs_tangent" else [])],
                               [at(e, u) for e in exprs], name == "output_nominal")
    return ControllerStep(n, m, degree, compensator.solution, compensator.root_choice,
                          compensator.without_root,
                          tuple(compensator.gains) if compensator.needs_gains else None,
                          functions, tangent_constants(system) if tangent else None)
