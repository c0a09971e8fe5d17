"""Where a reference meets the compensator's singular set: a limit no controller escapes.

Along y = y*, a design with m = 1 is the compensator's ODE in the input,

    G(Y*(t), u_0, u_1) = p(Y*, u_0, u_1) + q(Y*) - y*^(n) = 0,

affine in u_1 with the coefficient a(Y, u_0) = dG/du_1
(:mod:`flatinput.symbolic.stable_inversion`).  Where a factor of a that depends on
the outputs alone vanishes on the reference (the seed's pendulum: a = 2 u_0 y_0, at
every zero of y*), the ODE degenerates there to the algebraic G(Y*(t0), u_0) = 0:
an input that makes y = y* through t0 (differentiable on either side of it) takes a
real root of that equation at t0.  Where it has none, no input tracks y* exactly
through t0, whatever the law: the best is a residual error.

On the pendulum's sines A sin(w t) the equation at a zero is A w u_0^2 + u_0 + A w^3
= 0 (up to sign), real only where 2 A w^2 <= 1: of the public grid, A = 0.4 and
A = 0.8 at w = 1.5 have no exact trajectory, and NMPC leaves 1.1e-3 and 0.28 there
(docs/controllers.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import sympy as sp

from ..model.numeric import compile_numeric

__all__ = ["CrossingEquation", "crossing_equation", "crossing_times", "has_real_input",
           "crossing_warnings"]

#: Samples of the reference over [0, t_final] among which the factors' zeros are sought.
SAMPLES = 4001

#: The most crossings checked in one run (a fast sine over a long run has thousands).
MAX_CHECKED = 200


@dataclass(frozen=True)
class CrossingEquation:
    """The output-only factors of the compensator's coefficient of u_1, and its
    equation where they vanish."""

    #: The factors of a = dG/du_1 in the outputs alone (y_0 for the pendulum).
    factors: tuple[sp.Expr, ...]
    #: a itself, for the message.
    coefficient: sp.Expr
    #: G with u_1 = 0 (nominal parameters in): the equation where a factor vanishes.
    residual: sp.Expr
    #: y_0..y_n and u_0, the symbols of ``residual``.
    outputs: tuple[sp.Symbol, ...]
    input: sp.Symbol
    #: The factors' values at rows of (y_0..y_n).
    values: Callable[[np.ndarray], np.ndarray]


def crossing_equation(design) -> CrossingEquation | None:
    """The design's :class:`CrossingEquation` (built once), or None where there is no
    such limit: m != 1, no compensator in closed form, G not affine in u_1, or no factor
    of its coefficient in the outputs alone."""
    return design.derived("crossing_equation", None, lambda: _build(design))


def _build(design) -> CrossingEquation | None:
    if design.m != 1 or design.compensator is None or design.io_flat is None:
        return None
    ys, us = design.output_derivative_symbols, design.input_derivative_symbols
    nominal = design.system.nominal
    G = (design.io_original.p + design.io_flat.q - ys[design.n]).xreplace(nominal)
    a = sp.diff(G, us[1])
    if sp.diff(a, us[1]) != 0:
        return None
    numerator = sp.fraction(sp.together(a))[0]
    try:
        parts = sp.Mul.make_args(sp.factor(numerator))
    except (sp.PolynomialError, sp.CoercionFailed, NotImplementedError):
        parts = (numerator,)
    bases = [part.base if isinstance(part, sp.Pow) else part for part in parts]
    factors = tuple(dict.fromkeys(
        f for f in bases if f.free_symbols & set(ys) and not f.free_symbols & set(us)))
    if not factors:
        return None
    outputs = tuple(ys[:design.n + 1])
    return CrossingEquation(factors, a, G.xreplace({us[1]: 0}), outputs, us[0],
                            compile_numeric(list(factors), outputs))


def crossing_times(equation: CrossingEquation, reference, t_final: float) -> list[float]:
    """The times in [0, t_final] where a factor vanishes on ``reference``: its sign
    changes between samples (refined by Brent's method) and the first sample of every
    stretch where it is 0."""
    n = len(equation.outputs) - 1
    times = np.linspace(0.0, float(t_final), SAMPLES)
    rows = reference.samples(times, n)
    with np.errstate(all="ignore"):
        values = np.atleast_2d(equation.values(rows)).reshape(len(times), -1)
    found: list[float] = []
    for column in range(values.shape[1]):
        f = values[:, column]
        scale = 1e-12 * (1.0 + float(np.nanmax(np.abs(f), initial=0.0)))
        zero = np.abs(f) <= scale
        found += [float(t) for t, z, before in zip(times, zero, np.r_[False, zero[:-1]])
                  if z and not before]
        signs = np.sign(f)           # (a product of the values overflows at 1e300)
        change = np.flatnonzero((signs[:-1] * signs[1:] < 0) & ~zero[:-1] & ~zero[1:])

        def along(t, column=column):
            row = np.asarray(reference.derivatives(t, n), dtype=float)[None, :]
            return float(np.atleast_2d(equation.values(row)).reshape(-1)[column])
        found += [_zero(along, times[i], times[i + 1]) for i in change]
    return sorted(found)


def _at(equation: CrossingEquation, outputs) -> sp.Expr:
    """G(Y, u_0) at the outputs' values, those within rounding of 0 (a zero found by
    Brent's method) and the coefficients that come of them taken as 0."""
    values = np.asarray(outputs, dtype=float)
    tiny = 1e-12 * (1.0 + float(np.max(np.abs(values), initial=0.0)))
    expr = equation.residual.xreplace(
        {s: sp.Float(0.0 if abs(v) <= tiny else float(v)) for s, v in zip(equation.outputs,
                                                                           values)})
    expr = sp.expand(expr)
    return expr.xreplace({f: sp.Integer(0) for f in expr.atoms(sp.Float) if abs(f) <= tiny})


def _zero(f, a: float, b: float) -> float:
    """The zero of ``f`` between samples a and b where it changes sign (their midpoint
    where it is not finite in between)."""
    from scipy.optimize import brentq    # (here, not at import: 0.3-0.9 s of every start)
    try:
        return float(brentq(f, a, b, xtol=1e-12))
    except (ValueError, RuntimeError):
        return 0.5 * (a + b)


def has_real_input(equation: CrossingEquation, outputs) -> bool | None:
    """Whether G(Y, u_0) = 0 has a real root u_0 at the outputs' values ``outputs``
    (None where it cannot tell: the equation is not real there)."""
    expr = _at(equation, outputs)
    u = equation.input
    try:
        poly = sp.Poly(expr, u)
    except sp.PolynomialError:
        poly = None
    if poly is not None and poly.free_symbols <= {u}:
        coefficients = [complex(c) for c in poly.all_coeffs()]
        if any(abs(c.imag) > 1e-12 * (1 + abs(c)) for c in coefficients):
            return None
        real = [c.real for c in coefficients]
        if len(real) == 1:
            return abs(real[0]) <= 1e-12
        roots = np.roots(real)
        return bool(np.any(np.abs(roots.imag) <= 1e-7 * (1 + np.abs(roots))))
    f = sp.lambdify(u, expr, "math")
    grid = np.r_[-np.logspace(6, -6, 121), 0.0, np.logspace(-6, 6, 121)]
    values = []
    for value in grid:
        try:
            values.append(float(f(value)))
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            values.append(math.nan)
    finite = np.asarray(values)[np.isfinite(values)]
    if not len(finite):
        return None
    signs = np.sign(finite)
    return bool(np.any(signs == 0) or np.any(signs[:-1] * signs[1:] < 0))


def crossing_warnings(design, reference, t_final: float) -> list[str]:
    """A warning where ``reference`` meets the compensator's singular set at an instant
    whose equation has no real input (module docstring): no controller tracks it
    exactly there."""
    equation = crossing_equation(design)
    if equation is None:
        return []
    times = crossing_times(equation, reference, t_final)
    failed = []
    for t in times[:MAX_CHECKED]:
        outputs = np.asarray(reference.derivatives(t, len(equation.outputs) - 1), dtype=float)
        if has_real_input(equation, outputs) is False:
            failed.append((t, outputs))
    if not failed:
        return []
    t, outputs = failed[0]
    vanishing = " or ".join(f"{f} = 0" for f in equation.factors)
    checked = (f"the first {MAX_CHECKED}" if len(times) > MAX_CHECKED else
               f"the {len(times)}")
    more = (f" (and {len(failed) - 1} more of {checked} such instants, up to t = "
            f"{failed[-1][0]:.4g} s)" if len(failed) > 1 else "")
    return [f"y* has no exact trajectory: at t = {t:.4g} s{more}, where {vanishing}, the "
            f"compensator's coefficient of u_1 ({equation.coefficient}) vanishes and its "
            f"equation becomes {sp.N(_at(equation, outputs), 4)} = 0, with no real "
            f"{equation.input}; no input makes y = y* through such an instant, so every "
            "controller leaves a residual error there"]
