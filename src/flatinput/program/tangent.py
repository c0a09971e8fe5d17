"""The tangent-linear model of the predictive plan's prediction
(:mod:`flatinput.program.predictive`): the exact derivative of its RK4 steps, so
that the plan's Jacobian is its printed prediction's own and every engine agrees to
rounding.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition

from .nodes import DISCARD, Results, Unpack, call, definition, scalars

__all__ = ["plan_tangent"]

_I = sp.Symbol("i", integer=True)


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
