"""The sampled-data law's step, written once (see
:class:`~flatinput.laws.sampled.SampledFeedbackController` for the method).

The continuous law v = y*_n + sum lambda_i (y*_i - y_i), evaluated at t_k and
held, ignores the zero-order hold: its error is first order in dt.  This step
instead asks the nominal model what holding u[k] for one period does.  With
the output error's derivatives E_i = Phi_i - y*_i (i < n) and
sigma = E_{n-1} + c_{n-2} E_{n-2} + ... + c_0 E_0 (c(s) has the gains' poles
but the fastest real one, p), it solves

    sigma(t_{k+1}) + beta_k = mu (sigma(t_k) + beta_{k-1}),   mu = exp(p dt),

for u[k], where sigma(t_{k+1}) is predicted by holding u[k] on the nominal
model (RK4) and beta_k is the curvature of sigma over the period (its mean
minus the mean of its ends, by Simpson's composite rule over the predicted
path, :func:`quadrature_intervals`).  Held input makes sigma bulge between
samples; without beta that bulge is an offset of order dt^2 in the error.

Where Phi_i depends on the input (i >= r, the compensator's part), the held
inputs are read as the averages over their periods of a smooth input, whose
value and derivatives u_0..u_{m-1} at a time are those of the polynomial of
degree m + order - 2 with the last m + order - 1 averages (:func:`reconstruction`):
u[k], ... at t_{k+1}, one sample older at t_k (and linear between them).
This keeps the seed's n-th order error dynamics and its compensator; the
reading is of that ``order`` in dt.

The functions take the step program's convention
(:mod:`flatinput.program.compensation`), with the inputs older than the history,
``past_0``, ... = u[k-m-1], ... (order - 1 of them, for m >= 1), and one more
array, ``window``:
the reference at t_k, t_k + dt/2 and t_k + dt (row j holds y*, ..., y*^(n) at
``window[j * (n + 1) + i]``).  They call ``advance_sampled`` (the nominal model
over one quadrature sub-interval), ``phi_lower`` and ``compensate``, whose root
starts the secant iteration: the root choice of the compensator (nearest, lookahead) picks the
branch, the sampled equation moves the input along it.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, break_

from ..errors import OptionError
from .compensation import DEGRADED, LIMITS, NO_ROOT, work_arrays
from .loop import error_poles
from .prediction import advance
from .nodes import If, Results, Unpack, call, definition, isfinite, negation, scalars
from ..support.memo import built_once

__all__ = ["sampled_functions", "sampled_coefficients", "reconstruction", "quadrature_intervals",
           "interval_steps", "sampled_prediction", "ORDERS", "OLDER", "SECANT_ITERATIONS",
           "SECANT_TOLERANCE"]

#: The orders of the held inputs' reading (:func:`reconstruction`) the law offers.
ORDERS = (2, 3, 4)

#: The inputs older than the history that the highest order reads: u[k-m-1], ...
OLDER = max(ORDERS) - 1

#: Secant iterations on the sampled equation at most (it converges in 3-6).
SECANT_ITERATIONS = 30

#: The secant stops where two iterates agree to this, relative to 1 + |u|.
SECANT_TOLERANCE = 1e-11

_I = sp.Symbol("i", integer=True)


def sampled_coefficients(gains, dt: float) -> tuple[float, ...]:
    """(c_0, ..., c_{n-2}, mu) of the sampled law for the gains lambda_0..lambda_{n-1}.

    The error dynamics s^n + lambda_{n-1} s^{n-1} + ... + lambda_0 has n poles; the
    fastest real one, p, is sigma's (mu = exp(p dt)), the others are the roots of
    c(s) = s^(n-1) + c_{n-2} s^(n-2) + ... + c_0.

    Raises
    ------
    OptionError
        Where a pole is not stable, or none is real (then sigma has no real pole).

    Examples
    --------
    The poles -1, -2, -3 (s^3 + 6 s^2 + 11 s + 6): sigma's filter is (s + 1)(s + 2),
    its pole -3.

    >>> [round(c, 6) for c in sampled_coefficients([6.0, 11.0, 6.0], 0.1)]
    [2.0, 3.0, 0.740818]
    """
    poles = error_poles(gains)
    # (a repeated real root comes back split by ~eps^(1/k): real within 1e-4)
    real = [p for p in poles if abs(p.imag) <= 1e-4 * (1 + abs(p))]
    if not real or any(p.real >= 0 for p in poles):
        raise OptionError("the sampled law needs stable error dynamics with a real pole "
                          f"(the gains' poles are {', '.join(f'{p:.4g}' for p in poles)})",
                          field="gains")
    fastest = min(real, key=lambda p: p.real)
    poles.remove(fastest)
    c = np.poly(poles).real if poles else np.array([1.0])
    return (*[float(a) for a in c[::-1][:-1]], math.exp(fastest.real * dt))


def reconstruction(m: int, at: float, order: int = 3) -> np.ndarray:
    """Weights W[j, c] of the input's j-th derivative (j < m, times dt^j) at the
    time ``at`` (in periods after the newest period's start) from the averages over
    the last m + order - 1 periods, newest first: those of the polynomial of degree
    m + order - 2 with these averages (the value is then of that ``order`` in dt).

    Examples
    --------
    The value at the newest period's end from three averages (m = 1):

    >>> [round(float(6 * w), 9) for w in reconstruction(1, 1.0)[0]]
    [11.0, -7.0, 2.0]
    >>> [round(float(w), 9) for w in reconstruction(1, 1.0, order=2)[0]]
    [1.5, -0.5]
    """
    p = m + order - 2
    averages = np.array([[((1 - c) ** (q + 1) - (-c) ** (q + 1)) / (q + 1) for q in range(p + 1)]
                         for c in range(p + 1)])
    inverse = np.linalg.inv(averages)
    rows = [[math.factorial(q) / math.factorial(q - j) * at ** (q - j) if q >= j else 0.0
             for q in range(p + 1)] for j in range(m)]
    return np.array(rows).reshape(m, p + 1) @ inverse


def _inputs(m: int, at: float, cells, dt, order: int) -> list:
    """u_0..u_{m-1} at ``at`` from the period averages ``cells`` (newest first)."""
    weights = reconstruction(m, at, order)
    return [sum(sp.Float(float(w)) * u for w, u in zip(row, cells)) / dt ** j
            for j, row in enumerate(weights)]


def _state_part(c, phi) -> sp.Expr:
    """sigma's output-derivative part at the state whose outputs are ``phi``."""
    return sum(a * b for a, b in zip([*c, sp.Float(1.0)], phi))


def _reference_part(n: int, c, row: int) -> sp.Expr:
    """sigma's reference part, at the window's row ``row``."""
    window = sp.IndexedBase("window")
    return sum(a * window[row * (n + 1) + i] for i, a in enumerate([*c, sp.Float(1.0)]))


def _sigma(n: int, c, row: int, phi) -> sp.Expr:
    """sigma at the state whose outputs are ``phi``, against the window's row ``row``."""
    return _state_part(c, phi) - _reference_part(n, c, row)


def quadrature_intervals(substeps: int) -> int:
    """The sub-intervals of the period over which sigma's mean is taken by Simpson's
    composite rule: ``substeps`` (even) up to 10, else its largest even divisor up to
    10 (each sub-interval is then substeps / intervals RK4 steps)."""
    return max(k for k in range(2, 11, 2) if substeps % k == 0)


def sampled_error(n: int, m: int, coefficients, order: int = 3, intervals: int = 2
                  ) -> FunctionDefinition:
    """``sampled_error(x.., w, h.., past.., dt, window, s0, beta0, start..)``:
    ``(g, beta)``, the sampled equation's residual for holding w from x (sigma(t_k) =
    s0, the last period's curvature beta0, the input's derivatives at t_k
    ``start``) and the curvature beta of this period.

    beta is the mean of sigma over the period less the mean of its ends.  The
    state's part of sigma (the output derivatives) is integrated by Simpson's
    composite rule over ``intervals`` sub-intervals (``advance_sampled`` predicts
    one); the reference's part, smooth, by Simpson's rule on the window.  Inside
    the period the input's derivatives are interpolated linearly between those at
    its ends, so that beta is the curvature of the state's path alone (measured:
    on the DC motor 4.5e-8 against 9.2e-7 with the reconstruction's own
    mid-period value).  Over a fast mode three points are not enough: on the Van
    de Vusse CSTR (internal eigenvalue -250 1/h, dt = 0.01 h) they left a settled
    error of 9.4e-4, ten sub-intervals 1.9e-4."""
    *c, mu = (sp.Float(a) for a in coefficients)
    x, xs, phi = scalars("x", n), scalars("xs", n), scalars("phi", n)
    h, past, start = scalars("h", m), scalars("past", order - 2 if m else 0), scalars("start", m)
    w, dt, s0, beta0, total, first, last, beta = sp.symbols(
        "w dt s0 beta0 total first last beta")
    window = sp.IndexedBase("window")
    end = _inputs(m, 1.0, [w, *h, *past], dt, order)
    r0, rm, re = (_reference_part(n, c, row) for row in range(3))
    body = [Assignment(first, s0 + r0), Assignment(total, first),      # (s0 = first - r0)
            *(Assignment(a, b) for a, b in zip(xs, x))]
    for j in range(1, intervals + 1):
        inputs = end if j == intervals else [a + sp.Float(j / intervals) * (b - a)
                                             for a, b in zip(start, end)]
        body += [Unpack(xs, call("advance_sampled", *xs, w, dt / intervals)),
                 Unpack(phi, call("phi_lower", *xs, *inputs))]
        if j < intervals:
            body.append(Assignment(total, total + (4 if j % 2 else 2) * _state_part(c, phi)))
    mean = (total + last) / (3 * intervals)
    body += [Assignment(last, _state_part(c, phi)),
             Assignment(beta, mean - sp.Float(0.5) * (first + last)
                        - sp.Rational(2, 3) * (rm - sp.Float(0.5) * (r0 + re))),
             Results([last - re + beta - mu * (s0 + beta0), beta])]
    parameters = [*x, w, *h, *past, dt, window, s0, beta0, *start]
    return definition("sampled_error", parameters, body)


def sampled_step(n: int, m: int, degree: int, coefficients, order: int = 3
                 ) -> FunctionDefinition:
    """``sampled_step(x.., h.., past.., demand, previous, dt, window, beta,
    found, ranked, coeff, limits)``: ``(u, flag, beta)`` at one sample.  The compensator's
    answer to the continuous demand starts a secant iteration on the sampled
    equation; where it finds no root, that answer is taken and flagged degraded."""
    *c, _ = (sp.Float(a) for a in coefficients)
    x, h, phi = scalars("x", n), scalars("h", m), scalars("phi", n)
    past = scalars("past", order - 1 if m else 0)
    (demand, previous, dt, beta, u, flag, s0, wa, wb, ga, gb, bb, nxt, done) = sp.symbols(
        "demand previous dt beta u flag s0 wa wb ga gb bb nxt done")
    window = sp.IndexedBase("window")
    found, ranked, coeff = work_arrays(degree)

    start = scalars("start", m)

    def error(at, g, b):
        return Unpack([g, b], call("sampled_error", *x, at, *h, *past[:-1], dt, window, s0,
                                   beta, *start))

    body = [
        Unpack([u, flag], call("compensate", *x, *h, demand, previous, dt, found, ranked, coeff,
                               LIMITS)),
        If(flag >= NO_ROOT, [Results([u, flag, beta])]),
        *(Assignment(a, b) for a, b in zip(start, _inputs(m, 1.0, [*h, *past], dt, order))),
        Unpack(phi, call("phi_lower", *x, *start)),
        Assignment(s0, _sigma(n, c, 0, phi)),
        Assignment(wa, u), error(wa, ga, bb),
        Assignment(wb, u + sp.Float(1e-6) * (1 + abs(u))), error(wb, gb, bb),
        Assignment(done, 0.0),
        For(_I, sp.Range(0, SECANT_ITERATIONS), [
            # (|a| <= 0 for a == 0: C's -Wfloat-equal)
            If(abs(gb) <= 0, [Assignment(done, 1.0), break_]),
            If(sp.Or(negation(isfinite(ga)), negation(isfinite(gb)), abs(gb - ga) <= 0),
               [break_]),
            Assignment(nxt, wb - gb * (wb - wa) / (gb - ga)),
            Assignment(wa, wb), Assignment(ga, gb),
            Assignment(wb, nxt), error(wb, gb, bb),
            If(abs(wb - wa) <= SECANT_TOLERANCE * (1 + abs(wb)), [
                If(isfinite(gb), [Assignment(done, 1.0)]), break_])]),
        If(done > 0, [Results([wb, flag, bb])]),
        Results([u, DEGRADED, beta])]
    parameters = [*x, *h, *past, demand, previous, dt, window, beta, found, ranked, coeff,
                  LIMITS]
    return definition("sampled_step", parameters, body)


def interval_steps(substeps: int) -> int:
    """The RK4 steps of ``advance_sampled`` over one quadrature sub-interval."""
    return substeps // quadrature_intervals(substeps)


def sampled_prediction(n: int, substeps: int) -> FunctionDefinition:
    """``advance_sampled``: the nominal model over one of the quadrature's sub-intervals
    (``substeps`` RK4 steps a period in all)."""
    return advance(n, interval_steps(substeps), "advance_sampled")


@built_once
def sampled_functions(n: int, m: int, degree: int, coefficients, order: int = 3,
                      substeps: int = 2) -> list:
    """``sampled_error`` and ``sampled_step`` for the coefficients of
    :func:`sampled_coefficients`, the reconstruction's ``order`` and the prediction's
    ``substeps`` a period (which set the quadrature, :func:`quadrature_intervals`)."""
    return [sampled_error(n, m, coefficients, order, quadrature_intervals(substeps)),
            sampled_step(n, m, degree, coefficients, order)]
