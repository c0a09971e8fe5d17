"""The sampled-data law's step, written once (see
:class:`~flatinput.laws.sampled.SampledFeedbackController` for the method).

The continuous law v = y*_n + sum lambda_i (y*_i - y_i), evaluated at t_k and
held, ignores the zero-order hold: its error is first order in dt.  This step
instead asks the nominal model what holding u[k] for one period does.  With
the error e = y - y* of the output's first r derivatives and
sigma = e^(r-1) + c_{r-2} e^(r-2) + ... + c_0 e (the error dynamics' r - 1
slowest poles), it solves

    sigma(t_{k+1}) + beta_k = mu (sigma(t_k) + beta_{k-1}),   mu = exp(p dt),

for u[k], where sigma(t_{k+1}) is predicted by holding u[k] on the nominal
model (RK4) and beta_k is the curvature of sigma over the period (its mean
minus the mean of its ends, by Simpson's rule with the predicted mid-period
state).  Held input makes sigma bulge between samples; without beta that bulge
is an offset of order dt^2 in the error, with it the law follows the designed
dynamics in the mean.

The functions take the step program's convention
(:mod:`flatinput.program.compensation`) and one more array, ``window``: the
reference at t_k, t_k + dt/2 and t_k + dt (row j holds y*, ..., y*^(n) at
``window[j * (n + 1) + i]``).  They call ``advance`` (half a period, on the
nominal model), ``phi_lower`` and ``compensate``, whose root starts the secant
iteration: the root choice of the compensator (nearest, lookahead) picks the
branch, the sampled equation moves the input along it.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, break_

from ..errors import OptionError
from .compensation import DEGRADED, NO_ROOT, work_arrays
from .nodes import If, Results, Unpack, call, definition, isfinite, negation, scalars

__all__ = ["sampled_functions", "sampled_coefficients", "SECANT_ITERATIONS", "SECANT_TOLERANCE"]

#: Secant iterations on the sampled equation at most (it converges in 3-6).
SECANT_ITERATIONS = 30

#: The secant stops where two iterates agree to this, relative to 1 + |u|.
SECANT_TOLERANCE = 1e-11

_I = sp.Symbol("i", integer=True)


def sampled_coefficients(gains, r: int, dt: float) -> tuple[float, ...]:
    """(c_0, ..., c_{r-2}, mu) of the sampled law for the gains lambda_0..lambda_{n-1}.

    The error dynamics s^n + lambda_{n-1} s^{n-1} + ... + lambda_0 has n poles;
    the output's first r derivatives take r of them, the slowest first, a
    complex pair together (a pair that no longer fits gives its real part).  The
    fastest real one of those is sigma's pole p (mu = exp(p dt)); the others are
    the roots of c(s) = s^(r-1) + c_{r-2} s^(r-2) + ... + c_0.

    Examples
    --------
    The poles -1, -2, -3 (s^3 + 6 s^2 + 11 s + 6): sigma's filter is (s + 1)(s + 2),
    its pole -3.

    >>> [round(c, 6) for c in sampled_coefficients([6.0, 11.0, 6.0], 3, 0.1)]
    [2.0, 3.0, 0.740818]
    """
    poles = np.roots([1.0, *reversed([float(g) for g in gains])])
    order = sorted(poles, key=lambda p: (-p.real, abs(p.imag), p.imag))
    chosen: list[complex] = []
    for p in order:
        if len(chosen) == r:
            break
        if abs(p.imag) <= 1e-4 * (1 + abs(p)):   # (a repeated root splits by ~eps^(1/k))
            chosen.append(complex(p.real, 0.0))
        elif p.imag > 0:
            chosen += ([p, p.conjugate()] if len(chosen) + 2 <= r else [complex(p.real, 0.0)])
    real = [p for p in chosen if p.imag == 0]
    if not real or any(p.real >= 0 for p in chosen):
        raise OptionError("the sampled law needs stable error dynamics with a real pole among "
                          f"the output's {r}", field="gains")
    fastest = min(real, key=lambda p: p.real)
    chosen.remove(fastest)
    c = np.poly(chosen).real if chosen else np.array([1.0])
    return (*[float(a) for a in c[::-1][:-1]], math.exp(fastest.real * dt))


def _sigma(n: int, r: int, c, x, row: int, phi) -> sp.Expr:
    """sigma at the state whose outputs are ``phi``, against the window's row ``row``."""
    window = sp.IndexedBase("window")
    weights = [*c, sp.Float(1.0)]
    return sum(w * (phi[i] - window[row * (n + 1) + i]) for i, w in enumerate(weights[:r]))


def sampled_error(n: int, m: int, r: int, coefficients) -> FunctionDefinition:
    """``sampled_error(x.., w, dt, window, s0, beta0)``: ``(g, beta)``, the sampled
    equation's residual for holding w from x (sigma(t_k) = s0, the last period's
    curvature beta0) and the curvature beta of this period."""
    *c, mu = (sp.Float(a) for a in coefficients)
    x, xm, xe, phi = scalars("x", n), scalars("xm", n), scalars("xe", n), scalars("phi", n)
    w, dt, s0, beta0, fm, fe, beta = sp.symbols("w dt s0 beta0 fm fe beta")
    zeros = [sp.Float(0.0)] * m        # (Phi_0..Phi_{r-1} do not depend on the input)
    half = sp.Float(0.5) * dt
    body = [Unpack(xm, call("advance", *x, w, half)),
            Unpack(phi, call("phi_lower", *xm, *zeros)),
            Assignment(fm, _sigma(n, r, c, xm, 1, phi)),
            Unpack(xe, call("advance", *xm, w, half)),
            Unpack(phi, call("phi_lower", *xe, *zeros)),
            Assignment(fe, _sigma(n, r, c, xe, 2, phi)),
            Assignment(beta, sp.Rational(2, 3) * (fm - sp.Float(0.5) * (s0 + fe))),
            Results([fe + beta - mu * (s0 + beta0), beta])]
    return definition("sampled_error", [*x, w, dt, sp.IndexedBase("window"), s0, beta0], body)


def sampled_step(n: int, m: int, r: int, degree: int, coefficients) -> FunctionDefinition:
    """``sampled_step(x.., h.., demand, previous, dt, window, beta, found, ranked,
    coeff)``: ``(u, flag, beta)`` at one sample.  The compensator's answer to the
    continuous demand starts a secant iteration on the sampled equation; where
    it finds no root near that answer, the answer is taken and flagged degraded."""
    *c, _ = (sp.Float(a) for a in coefficients)
    x, h, phi = scalars("x", n), scalars("h", m), scalars("phi", n)
    (demand, previous, dt, beta, u, flag, s0, wa, wb, ga, gb, ba, bb, nxt, done) = sp.symbols(
        "demand previous dt beta u flag s0 wa wb ga gb ba bb nxt done")
    window = sp.IndexedBase("window")
    found, ranked, coeff = work_arrays(degree)
    zeros = [sp.Float(0.0)] * m

    def error(at, g, b):
        return Unpack([g, b], call("sampled_error", *x, at, dt, window, s0, beta))

    body = [
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked, coeff)),
        If(flag >= NO_ROOT, [Results([u, flag, beta])]),
        Unpack(phi, call("phi_lower", *x, *zeros)),
        Assignment(s0, _sigma(n, r, c, x, 0, phi)),
        Assignment(wa, u), error(wa, ga, ba),
        Assignment(wb, u + sp.Float(1e-6) * (1 + abs(u))), error(wb, gb, bb),
        Assignment(done, 0.0),
        For(_I, sp.Range(0, SECANT_ITERATIONS), [
            If(sp.Eq(gb, 0), [Assignment(done, 1.0), break_]),
            If(sp.Or(negation(isfinite(ga)), negation(isfinite(gb)), sp.Eq(ga, gb)), [break_]),
            Assignment(nxt, wb - gb * (wb - wa) / (gb - ga)),
            Assignment(wa, wb), Assignment(ga, gb),
            Assignment(wb, nxt), error(wb, gb, bb),
            If(abs(wb - wa) <= SECANT_TOLERANCE * (1 + abs(wb)), [
                If(isfinite(gb), [Assignment(done, 1.0)]), break_])]),
        If(done > 0, [Results([wb, flag, bb])]),
        Results([u, DEGRADED, beta])]
    parameters = [*x, *h, demand, previous, dt, window, beta, found, ranked, coeff]
    return definition("sampled_step", parameters, body)


def sampled_functions(n: int, m: int, r: int, degree: int, coefficients) -> list:
    """``sampled_error`` and ``sampled_step`` for the coefficients of
    :func:`sampled_coefficients` (``advance`` must do half a period)."""
    return [sampled_error(n, m, r, coefficients), sampled_step(n, m, r, degree, coefficients)]
