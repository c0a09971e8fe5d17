"""The actuator's limits, one home for every engine and the C export.

``actuator(u, held, u_min, u_max, du_max, dt)`` is the input the actuator applies
when the law asks ``u`` and ``held`` is the input of the last period: within
``du_max dt`` of ``held``, then within ``[u_min, u_max]``.  Infinite limits
(the default) change nothing.  The closed loop (:mod:`flatinput.program.closed_loop`)
calls it after the law, so that the compensator's history, the hold and the
metrics see the applied input; the C step calls the same function, printed.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, Return

from .nodes import If, definition

__all__ = ["actuator", "ACTUATOR_ARGUMENTS"]

_u, _held, _low, _high, _rate, _dt, _step, _out = sp.symbols(
    "u held u_min u_max du_max dt step_max applied")

#: The function's parameters, in order.
ACTUATOR_ARGUMENTS = (_u, _held, _low, _high, _rate, _dt)


def actuator(name: str = "actuator"):
    """The function ``name(u, held, u_min, u_max, du_max, dt)`` (module docstring)."""
    return definition(name, ACTUATOR_ARGUMENTS, [
        Assignment(_out, _u),
        Assignment(_step, _rate * _dt),
        If(_out > _held + _step, [Assignment(_out, _held + _step)]),
        If(_out < _held - _step, [Assignment(_out, _held - _step)]),
        If(_out > _high, [Assignment(_out, _high)]),
        If(_out < _low, [Assignment(_out, _low)]),
        Return(_out)])
