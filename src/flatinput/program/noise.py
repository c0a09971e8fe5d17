"""Measurement noise, drawn by the step program itself: the same draws on every target.

Each scenario owns a stream of L'Ecuyer's MRG32k3a generator (period 2^191), whose
recurrence needs only products below 2^53 and ``floor``, so it is exact in double
precision and prints unchanged as Python, numba and C.  :func:`measure` adds
its channel's ``std`` times a standard normal (Box-Muller on two uniforms) to every
measured channel (the state's entries, or the sensors') at a sample;
:func:`noise_rows` gives each scenario its standard deviations and the generator's state, seeded by SplitMix64 from the scenario's seed
(:func:`splitmix64`, vectorised: a million scenarios are seeded in a fraction of a
second; streams from different seeds start at unrelated points of a 2^191 period,
so they do not meet within any run's length).

>>> from flatinput.program import python_functions
>>> f = python_functions([uniform()], {})["uniform"]
>>> u, *state = f(0.0, 0.0, 1234567.0, 0.0, 0.0, 1234567.0)
>>> round(u * 4294967088) + 1          # the first integer of Rosetta Code's MRG32k3a task
1459213977
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment

from .nodes import If, Results, Unpack, call, definition, scalars

from .noise_seeds import M1 as _M1, M2 as _M2, STATE_SIZE, noise_rows, splitmix64

__all__ = ["uniform", "measure", "noise_rows", "splitmix64", "STATE_SIZE"]
_A12, _A13N, _A21, _A23N = 1403580.0, 810728.0, 527612.0, 1370589.0
_NORM = 2.328306549295727688e-10          # 1 / (m1 + 1): uniforms in (0, 1)


def uniform(name: str = "uniform"):
    """``uniform(q0, .., q5) -> (u, q0, .., q5)``: one MRG32k3a draw in (0, 1) and the
    generator's next state (L'Ecuyer 1999, the floating-point form)."""
    q = scalars("q", STATE_SIZE)
    p1, p2, d = sp.symbols("p1 p2 d")
    return definition(name, q, [
        Assignment(p1, _A12 * q[1] - _A13N * q[0]),          # exact: |p1| < 2^53
        *_reduced(p1, _M1),
        Assignment(p2, _A21 * q[5] - _A23N * q[3]),
        *_reduced(p2, _M2),
        Assignment(d, p1 - p2),
        If(d <= 0, [Assignment(d, d + _M1)]),
        Results([d * _NORM, q[1], q[2], p1, q[4], q[5], p2])])


def _reduced(p, m: float) -> list:
    """``p`` mod ``m`` in [0, m), exactly: the quotient by the printed reciprocal may be
    one off either way, which the two corrections take back."""
    return [Assignment(p, p - sp.floor(p / m) * m),
            If(p < 0, [Assignment(p, p + m)]),
            If(p >= m, [Assignment(p, p - m)])]


def measure(n: int, channels: int | None = None, parameters: int = 0, name: str = "measure"):
    """``measure(x_0.., q0.., std_0..) -> (z_0.., q0..)``: each measured channel with its
    own N(0, std_i^2) error, and the generator's next state.  The channels are the
    state itself (``channels`` None), or the ``channels`` values of the model's
    ``sensor(x_0.., p_0..)``, whose ``parameters`` then follow the state."""
    x, q, ps = scalars("x", n), scalars("q", STATE_SIZE), scalars("p", parameters)
    count = n if channels is None else channels
    std, z = scalars("std", count), scalars("z", count)
    u1, u2 = sp.symbols("u1 u2")
    body = [] if channels is None else [Unpack(z, call("sensor", *x, *ps))]
    exact = x if channels is None else z
    for i in range(count):
        body += [Unpack([u1, *q], call("uniform", *q)),
                 Unpack([u2, *q], call("uniform", *q)),
                 Assignment(z[i], exact[i] + std[i] * sp.sqrt(-2 * sp.log(u1))
                            * sp.cos(2 * sp.pi * u2))]
    arguments = [*x, *(ps if channels is not None else []), *q, *std]
    return definition(name, arguments, [*body, Results([*z, *q])])
