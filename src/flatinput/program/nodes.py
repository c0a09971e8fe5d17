"""The statements a step program is built of.

A program is a tree of :mod:`sympy.codegen.ast` nodes (``CodeBlock``,
``Assignment``, ``For`` over a ``Range``, ``While``, ``Return``, ``break_``,
``FunctionDefinition``, ``FunctionCall``) with SymPy expressions in them.
Three things that tree lacks for the closed loop are added here:

* :class:`If` - a statement selected by a condition (``Piecewise`` selects a
  *value*; the loop needs ``if not finite: break``);
* :class:`Results` and :class:`Unpack` - a function of several values (the
  state after an RK4 step) and the assignment of its call, printed as a tuple
  in Python and through an output array in C;
* :class:`Allocate` (a work array of the loop's own);
* the numeric functions :class:`isfinite`, :class:`rint`, :class:`copysign`
  and :class:`integer`, printed as ``math``/NumPy calls and as C99 ``math.h``;
* :class:`larger` and :class:`smaller`, a running extreme kept without a branch.

:func:`definition` spells a function of the program.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import (CodeBlock, FunctionCall, FunctionDefinition, Token, Tuple,
                               Variable, real)
from sympy.core.sympify import _sympify
from sympy.logic.boolalg import BooleanFunction

__all__ = ["If", "Results", "Unpack", "Allocate", "isfinite", "rint", "copysign",
           "integer", "larger", "smaller", "block", "call", "definition", "scalars",
           "negation", "INF", "DISCARD"]

#: Infinity, as every printer spells it (``math.inf``, ``HUGE_VAL``).
INF = sp.oo

#: An :class:`Unpack` target whose value is not kept (``_`` in Python; C assigns
#: nothing, so that no variable is set and never read).
DISCARD = sp.Symbol("_")


def block(statements) -> CodeBlock:
    """``statements`` (a CodeBlock, or an iterable of statements and of lists of them)
    as one CodeBlock."""
    if isinstance(statements, CodeBlock):
        return statements
    flat: list = []
    for s in statements:
        flat.extend(block(s).args if isinstance(s, (list, tuple, CodeBlock)) else [s])
    return CodeBlock(*flat)


class If(Token):
    """``if condition: body else: orelse`` (``orelse`` may be empty)."""

    __slots__ = _fields = ("condition", "body", "orelse")
    defaults = {"orelse": CodeBlock()}
    _construct_condition = staticmethod(lambda cond: _sympify(cond))
    _construct_body = staticmethod(block)
    _construct_orelse = staticmethod(block)


class Results(Token):
    """The values a function of several results returns (a tuple in Python; the
    caller's output array in C)."""

    __slots__ = _fields = ("values",)
    _construct_values = staticmethod(lambda values: Tuple(*[_sympify(v) for v in values]))


class Unpack(Token):
    """``targets = call``: the results of a :class:`Results` function, in order
    (:data:`DISCARD` for one not kept)."""

    __slots__ = _fields = ("targets", "call")
    _construct_targets = staticmethod(lambda targets: Tuple(*targets))


class Allocate(Token):
    """``target = a new array of shape``, zeros, or left unset with ``empty``."""

    __slots__ = _fields = ("target", "shape", "empty")
    defaults = {"empty": False}
    _construct_shape = staticmethod(lambda shape: Tuple(*[_sympify(s) for s in shape]))
    _construct_empty = staticmethod(lambda empty: sp.true if empty else sp.false)


def definition(name: str, parameters, body) -> FunctionDefinition:
    """The program's function ``name(parameters)`` (scalars and arrays) with ``body``."""
    return FunctionDefinition(real, name, [Variable(p) for p in parameters], body)


def negation(condition) -> sp.Basic:
    """``not condition``, kept as written: SymPy would turn ``not a > b`` into
    ``a <= b``, which is False, not True, where a or b is NaN."""
    return sp.Not(condition, evaluate=False)


def call(name: str, *args) -> FunctionCall:
    """``name(args...)`` as an expression (a scalar function of the program or model)."""
    return FunctionCall(name, [_sympify(a) for a in args])


def scalars(prefix: str, count: int, **assumptions) -> list[sp.Symbol]:
    """``prefix_0, ..., prefix_{count-1}``: the scalar names of the calling convention."""
    return [sp.Symbol(f"{prefix}_{i}", **assumptions) for i in range(count)]


class isfinite(BooleanFunction):
    """Whether a number is neither infinite nor NaN."""

    nargs = 1


class rint(sp.Function):
    """The nearest integer, ties to even (IEEE ``rint``)."""

    nargs = 1


class copysign(sp.Function):
    """``|a|`` with the sign of ``b``."""

    nargs = 2


class integer(sp.Function):
    """A whole number as an integer (for loop counts: ``int`` in Python, a C cast)."""

    nargs = 1


class larger(sp.Function):
    """``b`` where ``b > a``, else ``a`` (so a NaN ``b`` keeps ``a``): Python's
    ``max(a, b)``, which numba compiles to a select, not a branch; C's ``fmax``
    would differ where ``a`` is NaN."""

    nargs = 2


class smaller(sp.Function):
    """``b`` where ``b < a``, else ``a``: Python's ``min(a, b)``."""

    nargs = 2
