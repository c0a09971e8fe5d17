"""The step program's pieces in the C export, printed (:mod:`flatinput.export.c_code`
assembles them): the predictions on the controller's model, the compensator, and
the shaped search or the sampled law's step.  Each function is named
``<prefix>_<name>`` and takes the model parameters ``p`` last.
"""

from __future__ import annotations

import sympy as sp

from ..program import c_source
from ..program.compensation import compensator_functions
from ..program.expressions import expression_function
from ..program.prediction import advance, rk4, rounded, score, worst
from ..program.predictive import predictive_functions
from ..program.sampled import sampled_functions
from ..program.shaped import shaped_functions

__all__ = ["prediction_c", "compensator_c", "search_c", "spelled"]


def prediction_c(step, fields, prefix: str, p: str, lookahead: bool,
                  ahead: sp.codegen.ast.FunctionDefinition | None, margins: bool = True,
                  least: bool = True) -> str:
    """The step program's predictions (:mod:`flatinput.program.prediction`), printed:
    the controller model's right-hand side, det Q and domain margins, the RK4 step,
    ``worst`` (the smallest margin at a state), the tie rule ``rounded``, and with
    ``lookahead`` (its root choice between two roots) ``lookahead_score``, and
    ``ahead``, the shaped search's or the sampled law's prediction.  Each is named
    ``<prefix>_<name>`` and takes the state as scalars; without ``margins`` (a law
    that reads no domain margin) only the right-hand side, RK4 and ``ahead``; without
    ``least``, no ``worst`` (the predictive plan prints its own ``worst_beyond``)."""
    n, fn = step.n, step.functions
    k = len(fn["margins_nominal"][1]) if step.has_margins else 0
    to_fields = {sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}

    def model(name, scalar=False):
        args, exprs, _ = fn[name]
        return expression_function(name, args, [sp.sympify(e).xreplace(to_fields)
                                                for e in exprs], scalar)

    program = [model("rhs_nominal"), rk4(n)]
    if margins:
        program += [model("det_q", scalar=True), *([model("margins_nominal")] if k else []),
                    *([worst(n, k)] if least or lookahead else [])]
    if lookahead:                     # (C warns of a static function never called)
        program += [rounded(), score(n)]
    if ahead is not None:
        program.append(ahead)
    return ("/* Predictions on the controller's model (the step program's). */\n"
            + c_source(program, prefix=prefix, context=(p, "p")))


def compensator_c(step, fields, prefix: str, p: str) -> str:
    """The compensator's equation (rule, polynomial or Newton's residual) and the step
    program's ``candidates``, ``choose`` and ``compensate``, printed."""
    to_fields = {sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}
    name = {"rule": "paper_parts", "newton": "residual"}.get(step.solution, "coefficients")
    args, exprs, _ = step.functions[name]
    program = [expression_function(name, args, [sp.sympify(e).xreplace(to_fields)
                                                for e in exprs]),
               *compensator_functions(step.n, step.m, step.degree, step.solution,
                                      step.root_choice, step.without_root)]
    return ("/* The compensator (the step program's). */\n"
            + c_source(program, prefix=prefix, context=(p, "p"),
                       read_only={"limits"}))


def spelled(array: str, n: int) -> str:
    """``a[0], a[1], ...``: an array's n values as the step program's scalar arguments."""
    return ", ".join(f"{array}[{i}]" for i in range(n))


def search_c(step, fields, prefix: str, p: str, law: str, options: dict,
             constant: bool = False) -> str:
    """The shaped search (:mod:`flatinput.program.shaped`), the sampled law's step
    (:mod:`flatinput.program.sampled`) or the predictive plan
    (:mod:`flatinput.program.predictive`), printed, with the model pieces they call (the
    lower input derivatives, Phi_0..Phi_{n-1}; the plan: the tangent-linear model);
    with ``constant`` the search predicts on the filter's model (``rk4_estimated``,
    printed with the filter)."""
    to_fields = {sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}
    fn = step.functions
    called: tuple[str, ...] = (("phi_lower",) if law == "sampled" else
                               ("lower_derivatives", "phi_lower"))
    if law == "predictive":
        called += ("rhs_tangent", "output_nominal", "output_gradient", "terminal_nominal",
                   "terminal_gradient")
    pieces = [name for name in called if fn[name][1]]
    program = [expression_function(name, fn[name][0], [sp.sympify(e).xreplace(to_fields)
                                                       for e in fn[name][1]], fn[name][2])
               for name in pieces]
    if law == "sampled":
        program += sampled_functions(step.n, step.m, step.degree, options["coefficients"],
                                     options["order"], options["substeps"])
        return ("/* The sampled law's step (the step program's). */\n"
                + c_source(program, prefix=prefix, context=(p, "p"),
                           read_only={"window", "limits"}))
    if law == "predictive":
        program += predictive_functions(step.n, step.m, step.degree, options,
                                        len(fn["margins_nominal"][1]) if step.has_margins
                                        else 0, step.root_choice == "lookahead",
                                        step.tangent_constants)
        return ("/* The predictive plan (the step program's). */\n"
                + c_source(program, prefix=prefix, context=(p, "p"),
                           read_only={"preview", "gains", "limits"}))
    if constant:
        program.append(advance(step.n, options["substeps"], "advance_estimated", True))
    program += shaped_functions(step.n, step.m, step.degree, options,
                                step.root_choice == "lookahead", constant)
    return ("/* The shaped search (the step program's). */\n"
            + c_source(program, prefix=prefix, context=(p, "p"),
                       read_only={"preview", "gains", "limits"}))
