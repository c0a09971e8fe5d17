"""What a printed search (the shaped controller's, the sampled law's) calls when the
reference engine runs it: the compensator's and the model's pieces as Python
callables, under numba's error model (an undefined value is NaN, a failed solve
no root), so that a rollout through an undefined point scores as in the kernel.
"""

from __future__ import annotations

import math

from .compensator_base import Compensator, Step
from ..program import python_functions
from ..program.actuator import actuator
from ..program.compensation import DEGRADED, NO_ROOT, OK
from ..program.loop import backward_differences
from ..program.predictive import terminal_count

__all__ = ["search_namespace", "undefined"]


def undefined(f, width: int, failed=None):
    """``f`` under numba's error model: where it raises a numeric error, ``failed``
    (default NaN, or ``width`` NaNs)."""
    def guarded(*args):
        try:
            return f(*args)
        except (ValueError, ZeroDivisionError, OverflowError):
            if failed is not None:
                return failed
            return (math.nan,) * width if width else math.nan
    return guarded


def _answer(step: Step, previous: float) -> tuple:
    """A compensator's Step as the step program's (u, flag)."""
    if not step.ok:
        return previous, NO_ROOT
    return step.u, DEGRADED if step.degraded else OK


#: The step program's actuator as a Python function (the shaped search scores inputs
#: as they would be applied).
_ACTUATOR = python_functions([actuator()], {})["actuator"]


def search_namespace(model, comp: Compensator, substeps: int, name: str = "advance",
                     plan: bool = False) -> dict:
    """What a printed search (shaped, sampled) calls, for the Python target: the
    compensator's and the model's pieces under numba's error model (an undefined
    value is NaN, a failed solve no root), so that a rollout through an undefined
    point scores inf as in the kernel; ``name`` (the prediction) takes ``substeps``
    RK4 steps.  With ``plan`` (the predictive plan) also the nominal right-hand side,
    the domain's margins and the tangent-linear model
    (:func:`~flatinput.symbolic.kernels.tangent_expressions`)."""
    n, m = model.n, comp.m
    printed = comp.step_functions                     # its own printed step
    candidates = undefined(printed["candidates"], 0, failed=-1)
    choose = undefined(printed["choose"], 0, failed=(math.nan, NO_ROOT))

    def compensate(*args):
        x, h = args[:n], list(args[n:n + m])
        demand, previous = args[n + m:n + m + 2]
        return _answer(comp.step(x, h, demand, previous, args[-1]), previous)

    return {"candidates": candidates, "choose": choose, "compensate": compensate,
            "actuator": _ACTUATOR,
            name: undefined(model.advance_function(substeps), n),
            "worst": lambda *a: model.worst_margin(a[:n], a[n]),
            "det_q": undefined(lambda *a: model.det_q(*a)[0], 0),
            "rounded": model.rounded,
            "lower_derivatives": lambda *a: backward_differences(a[:m], m, a[m]),
            "phi_lower": undefined(model.phi_lower, n), **(_plan_pieces(model) if plan else {})}


def _plan_pieces(model) -> dict:
    """The model functions the predictive plan calls beyond a search's."""
    n, margins = model.n, len(model.design.system.domain)
    tangent = model.tangent
    output, terminal = tangent["output_nominal"], terminal_count(model.design.relative_degree)
    return {"rhs_nominal": undefined(model.nominal_rhs, n),
            "margins_nominal": undefined(model.nominal_margins, margins) if margins else None,
            "rhs_tangent": undefined(tangent["rhs_tangent"], n * (n + 1)),
            "output_gradient": undefined(tangent["output_gradient"], n),
            "output_nominal": undefined(lambda *x: output(*x)[0], 0),
            "terminal_nominal": undefined(tangent["terminal_nominal"], terminal),
            "terminal_gradient": undefined(tangent["terminal_gradient"], terminal * n)}
