"""Expressions as functions of the step program: the model's right-hand side, det Q,
the domain margins, as every target calls them."""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, FunctionDefinition, Return

from .nodes import Results, definition

__all__ = ["expression_function"]


def expression_function(name: str, parameters, exprs, scalar: bool = False
                        ) -> FunctionDefinition:
    """``name(*parameters)``: the values of ``exprs`` (common subexpressions once),
    a scalar with ``scalar``, else a tuple (:class:`~flatinput.program.nodes.Results`)."""
    replacements, reduced = sp.cse([sp.sympify(e) for e in exprs],
                                   symbols=sp.numbered_symbols("t_"))
    body = [Assignment(s, e) for s, e in replacements]
    body.append(Return(reduced[0]) if scalar else Results(reduced))
    return definition(name, [sp.Symbol(str(p)) for p in parameters], body)
