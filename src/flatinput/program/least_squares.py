"""The predictive plan's Gauss-Newton step, the linear algebra
(:mod:`flatinput.program.predictive`): the least squares

    min_delta  sum_k (r_k + c_k . dx_{k+1})^2 + rho (d_k + delta_k - delta_{k-1})^2
               + 1e-12 delta_k^2 + sum_i (e_i + g_i . dx_N)^2,
               dx_{k+1} = A_k dx_k + b_k delta_k,  dx_0 = 0,

r_k the output error at sample k + 1, c_k the output's gradient there, e_i and g_i
the terminal terms' residuals and gradients at x_N (``scales``, their count), A_k, b_k
period k's sensitivity (``transition``, ``slopes``), d_k = u_k - u_{k-1} the plan's
rate (u_{-1} the input held) and delta_{-1} = 0.  It is the normal equations'
(J^T J + rho D^T D + 1e-12 I) delta = -(J^T r + rho D^T d), J the outputs' Jacobian,
solved by a Riccati recursion on the state (dx_k, delta_{k-1}): O(N n^3) work and
N (n + 2) numbers beside the sensitivities, where J and its normal matrix took
O(N^2 n^2 + N^3) work and 2 N^2 numbers.

The functions give statements on the plan's work arrays (``arrays``: name ->
IndexedBase, :data:`~flatinput.program.predictive.PLAN_ARRAYS`) and the reference
``preview``; ``riccati`` holds each period's n + 2 numbers (the gain's h_k, H_k, g_k).
:func:`plan_factored` and :func:`plan_direction` are the step's two functions made of
them: each is printed once, though the step solves twice on one factorisation, and
numba's type inference, superlinear in a function's length, takes seconds less.
"""

from __future__ import annotations

from typing import Sequence

import sympy as sp
from sympy.codegen.ast import Assignment, For, FunctionDefinition, Return

from .nodes import If, definition

__all__ = ["gradient", "factored", "substituted", "riccati_width", "plan_factored",
           "plan_direction"]

_I, _K = sp.Symbol("i", integer=True), sp.Symbol("k", integer=True)


def riccati_width(n: int) -> int:
    """Numbers ``riccati`` keeps a period: h (n), H and g."""
    return n + 2


def _period(n: int, arrays: dict, k):
    """A_k (n x n), b_k and c_k of period k, as matrices of array entries."""
    transition, slopes = arrays["transition"], arrays["slopes"]
    width, size = n + 1, n * (n + 1)
    A = sp.Matrix(n, n, lambda r, q: transition[k * size + r * width + q])
    b = sp.Matrix(n, 1, lambda r, _: transition[k * size + r * width + n])
    c = sp.Matrix(n, 1, lambda r, _: slopes[k * n + r])
    return A, b, c


def _residual(n: int, arrays: dict, outputs: str, k):
    """r_k: the output of sample k + 1 in ``outputs`` less y* there."""
    return arrays[outputs][k] - sp.IndexedBase("preview")[(k + 1) * (n + 1)]


def _ends(n: int, horizon: int, arrays: dict, outputs: str, scales: list):
    """The terminal terms (:func:`~flatinput.program.predictive.terminal_scales`) at
    x_N: each one's residual e_i (its scaled Phi_i in ``outputs`` less the scaled
    y*^(i)(t + T)) and gradient g_i (a column), from the arrays."""
    preview, slopes = sp.IndexedBase("preview"), arrays["slopes"]
    return [(arrays[outputs][horizon + i] - scale * preview[horizon * (n + 1) + i + 1],
             sp.Matrix(n, 1, lambda q, _: slopes[(horizon + i) * n + q]))
            for i, scale in enumerate(scales)]


def _at_end(n: int, horizon: int, arrays: dict, outputs: str, scales: list):
    """sum_i e_i g_i over the terminal terms (:func:`_ends`): the gradient of their
    half cost in x_N, where the adjoint and the linear part start."""
    return sum((e * g for e, g in _ends(n, horizon, arrays, outputs, scales)),
               sp.zeros(n, 1))


def _rate(into, arrays: dict, k) -> list:
    """Statements: ``into`` = d_k = u_k - u_{k-1} (u_{-1}: ``previous``, the input held)."""
    plan = arrays["plan"]
    return [Assignment(into, plan[k] - sp.Symbol("previous")),
            If(k > 0, [Assignment(into, plan[k] - plan[k - 1])])]


def gradient(n: int, horizon: int, rate: float, arrays: dict, outputs: str,
             scales: Sequence = ()) -> list:
    """gradient = J^T r + rho D^T d (r = ``outputs`` - y*, with the terminal terms'
    residuals, ``scales``): half the cost's gradient in the plan, J^T r by the adjoint
    of the sensitivities (lam_{k+1} = r_k c_k + A_{k+1}^T lam_{k+2}, and lam_N =
    r_{N-1} c_{N-1} + the terminal terms' sum e_i g_i; gradient_k = b_k . lam_{k+1})."""
    half, plan = arrays["gradient"], arrays["plan"]
    lam, new = sp.Matrix(sp.symbols(f"lam0:{n}")), sp.Matrix(sp.symbols(f"lamn0:{n}"))
    rate_a, rate_b = sp.symbols("rate_a rate_b")
    N, rho = horizon, sp.Float(rate)
    k = N - 1 - _I                                     # backward: period k = N - 1 - i
    A_next, _, _ = _period(n, arrays, k + 1)
    _, b, c = _period(n, arrays, k)
    end = _at_end(n, horizon, arrays, outputs, list(scales))
    return [
        *(Assignment(lam[q], end[q]) for q in range(n)),
        For(_I, sp.Range(0, N), [
            *(Assignment(new[q], lam[q]) for q in range(n)),    # (at k = N - 1: the end's)
            If(k < N - 1, [Assignment(new[q], (A_next.T * lam)[q]) for q in range(n)]),
            *(Assignment(lam[q], new[q] + _residual(n, arrays, outputs, k) * c[q])
              for q in range(n)),
            # the rate's part: D^T d has d_k - d_{k+1}
            *_rate(rate_a, arrays, k),
            Assignment(rate_b, 0.0),
            If(k < N - 1, [Assignment(rate_b, plan[k + 1] - plan[k])]),
            Assignment(half[k], (b.T * lam)[0] + rho * (rate_a - rate_b))])]


def factored(n: int, horizon: int, rate: float, arrays: dict, scales: Sequence = ()) -> list:
    """The recursion's quadratic part, backward from the last period: the cost-to-go
    s^T P s of the state s = (dx_k, delta_{k-1}) (P in scalars, n + 1 square; at
    x_N the terminal terms' sum g_i g_i^T, ``scales``), each period's c_k c_k^T
    added, then delta_k eliminated: into ``riccati`` its h_k =
    A_k^T (P_xx b_k + P_xu) and H_k = b_k^T P_xx b_k + 2 b_k^T P_xu + P_uu + rho +
    1e-12, where delta_k = -(h_k . dx_k - rho delta_{k-1} + g_k) / H_k."""
    riccati, width = arrays["riccati"], riccati_width(n)
    P = sp.Matrix(n + 1, n + 1, lambda i, j: sp.Symbol(f"P{min(i, j)}_{max(i, j)}"))
    q, h = sp.Matrix(sp.symbols(f"q0:{n}")), sp.Matrix(sp.symbols(f"hx0:{n}"))
    M = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"M{i}_{j}"))
    H, rho = sp.Symbol("H"), sp.Float(rate)
    k = horizon - 1 - _I
    A, b, c = _period(n, arrays, k)
    Pxx, Pxu = P[:n, :n], P[:n, n]
    upper = [(i, j) for i in range(n + 1) for j in range(i, n + 1)]
    new_xx = A.T * M - h * h.T / H
    end = sum((g * g.T for _, g in _ends(n, horizon, arrays, "base", list(scales))),
              sp.zeros(n, n))
    return [
        *(Assignment(P[i, j], end[i, j] if j < n else 0.0) for i, j in upper),
        For(_I, sp.Range(0, horizon), [
            *(Assignment(P[i, j], P[i, j] + c[i] * c[j]) for i, j in upper if j < n),
            *(Assignment(q[i], (Pxx * b + Pxu)[i]) for i in range(n)),
            Assignment(H, (b.T * q)[0] + (Pxu.T * b)[0] + P[n, n] + rho + sp.Float(1e-12)),
            # (a pivot rounded to <= 0, with input_rate_weight 0: a huge step, which
            # the line search refuses, instead of a division by zero)
            Assignment(H, sp.Max(H, sp.Float(1e-300))),
            *(Assignment(h[i], (A.T * q)[i]) for i in range(n)),
            *(Assignment(M[i, j], (Pxx * A)[i, j]) for i in range(n) for j in range(n)),
            *(Assignment(riccati[k * width + i], h[i]) for i in range(n)),
            Assignment(riccati[k * width + n], H),
            *(Assignment(P[i, j], new_xx[i, j]) for i, j in upper if j < n),
            *(Assignment(P[i, n], rho * h[i] / H) for i in range(n)),
            Assignment(P[n, n], rho - rho * rho / H)])]


def substituted(n: int, horizon: int, rate: float, arrays: dict, outputs: str,
                scales: Sequence = ()) -> list:
    """delta, the least squares' solution for the residuals of ``outputs`` on the
    factored recursion (:func:`factored`): the linear part backward (p, from the
    terminal terms' sum e_i g_i, ``scales``; each g_k into ``riccati``), then delta
    forward from s_0 = 0; and (the scalar ``predicted``) -gradient . delta, the
    Gauss-Newton model's decrease of the cost at delta."""
    riccati, delta, half = (arrays[name] for name in ("riccati", "delta", "gradient"))
    width, rho = riccati_width(n), sp.Float(rate)
    p, pn = sp.Matrix(sp.symbols(f"p0:{n}")), sp.Matrix(sp.symbols(f"pn0:{n}"))
    s, sn = sp.Matrix(sp.symbols(f"s0:{n}")), sp.Matrix(sp.symbols(f"sn0:{n}"))
    pu, su, g, d, v, predicted = sp.symbols("pu su g d v predicted")
    k = horizon - 1 - _I
    A, b, c = _period(n, arrays, k)
    h = sp.Matrix(n, 1, lambda i, _: riccati[k * width + i])
    H = riccati[k * width + n]
    Af, bf, _ = _period(n, arrays, _K)
    hf = sp.Matrix(n, 1, lambda i, _: riccati[_K * width + i])
    end = _at_end(n, horizon, arrays, outputs, list(scales))
    return [
        *(Assignment(p[i], end[i]) for i in range(n)), Assignment(pu, 0.0),
        For(_I, sp.Range(0, horizon), [
            *(Assignment(p[i], p[i] + _residual(n, arrays, outputs, k) * c[i])
              for i in range(n)),
            *_rate(d, arrays, k),
            Assignment(g, (p.T * b)[0] + pu + rho * d),
            Assignment(riccati[k * width + n + 1], g),
            *(Assignment(pn[i], (A.T * p)[i] - h[i] * g / H) for i in range(n)),
            *(Assignment(p[i], pn[i]) for i in range(n)),
            Assignment(pu, rho * g / H - rho * d)]),
        *(Assignment(s[i], 0.0) for i in range(n)), Assignment(su, 0.0),
        For(_K, sp.Range(0, horizon), [
            Assignment(v, -((hf.T * s)[0] - rho * su + riccati[_K * width + n + 1])
                       / riccati[_K * width + n]),
            Assignment(delta[_K], v),
            *(Assignment(sn[i], (Af * s)[i] + bf[i] * v) for i in range(n)),
            *(Assignment(s[i], sn[i]) for i in range(n)),
            Assignment(su, v)]),
        Assignment(predicted, 0.0),
        For(_I, sp.Range(0, horizon), [Assignment(predicted, predicted - half[_I] * delta[_I])])]


def plan_factored(n: int, horizon: int, rate: float, arrays: dict,
                  scales: Sequence = ()) -> FunctionDefinition:
    """``plan_factored(riccati, transition, slopes)``: the quadratic part into
    ``riccati`` (:func:`factored`); returns 0."""
    body = [*factored(n, horizon, rate, arrays, scales), Return(0.0)]
    return definition("plan_factored", [arrays[name] for name in ("riccati", "transition",
                                                                  "slopes")], body)


def plan_direction(n: int, horizon: int, rate: float, arrays: dict,
                   scales: Sequence = ()) -> FunctionDefinition:
    """``plan_direction(plan, previous, dt, preview, outputs, gradient, delta, riccati,
    transition, slopes)``: the step for the residuals of ``outputs`` on the factored
    recursion, into ``delta`` (:func:`gradient`, then :func:`substituted`); returns
    its predicted decrease."""
    predicted = sp.Symbol("predicted")
    body = [*gradient(n, horizon, rate, arrays, "outputs", scales),
            *substituted(n, horizon, rate, arrays, "outputs", scales), Return(predicted)]
    parameters = [arrays["plan"], sp.Symbol("previous"), sp.Symbol("dt"),
                  sp.IndexedBase("preview"),
                  *(arrays[name] for name in ("outputs", "gradient", "delta", "riccati",
                                              "transition", "slopes"))]
    return definition("plan_direction", parameters, body)
