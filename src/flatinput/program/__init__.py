"""The closed loop's algorithms, written once as program trees and printed.

:mod:`~flatinput.program.nodes` holds the statements (SymPy's
``sympy.codegen.ast`` and the few it lacks), :mod:`~flatinput.program.printing`
the two printers (Python, run as is or compiled by numba, and C99), and the
algorithm modules build the programs (:mod:`~flatinput.program.prediction`:
RK4, domain margins, the lookahead's score and tie rule;
:mod:`~flatinput.program.compensation`: the compensator's step;
:mod:`~flatinput.program.shaped`: the shaped search;
:mod:`~flatinput.program.closed_loop`: the sampled-data loop over scenarios,
with its checks; :mod:`~flatinput.program.sums`: its running metric sums;
:mod:`~flatinput.program.noise`: the measurement noise it draws).
:func:`python_functions` makes a program callable from Python.

One tree, two languages:

>>> from flatinput.program import c_source, python_source
>>> from flatinput.program.prediction import rounded
>>> print(python_source([rounded()]), end="")
def rounded(value):
    return 1e-12*np.rint(1000000000000.0*value)
>>> print(c_source([rounded()]), end="")
static double rounded(double value)
{
    return 9.9999999999999998e-13*rint(1000000000000.0*value);
}
>>> step = rk4_function(1)            # xdot = -x, one step of 0.1 from 1
>>> round(step(lambda x, u: (-x,), 1.0, 0.0, 0.1)[0], 10)
0.9048375
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

__all__ = ["python_functions", "python_source", "c_source", "rk4_function"]


def python_functions(definitions, namespace: dict | None = None) -> dict:
    """The functions of ``definitions`` as Python callables.

    ``namespace`` supplies what they call and do not define (the model's
    functions); the printed source runs with ``math`` and NumPy (``np``).
    """
    scope = {"math": math, "np": np, **(namespace or {})}
    exec(_compiled(tuple(definitions)), scope)
    return {str(d.name): scope[str(d.name)] for d in definitions}


@lru_cache(maxsize=256)
def _compiled(definitions: tuple):
    """The definitions printed and compiled once (printing a loop takes a SymPy walk)."""
    from .printing import python_source
    return compile(python_source(definitions), "<flatinput step program>", "exec")


def __getattr__(name: str):
    # The printers import SymPy: a run whose kernel is cached (the loop's run-time
    # pieces, :mod:`~flatinput.program.layout`, :mod:`~flatinput.program.noise_seeds`)
    # does not load them.
    if name in ("c_source", "python_source"):
        from . import printing
        return getattr(printing, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@lru_cache(maxsize=None)
def rk4_function(n: int):
    """``rk4(rhs, x_0, ..., x_{n-1}, u, h) -> tuple``: the program's RK4 step for a
    right-hand side ``rhs(x_0, ..., u)`` of the caller's (floats, NumPy arrays or
    CasADi symbols alike)."""
    from .prediction import rk4
    return python_functions([rk4(n, "rk4", "rhs", rhs_argument=True)])["rk4"]

