"""The predictive plan's Gauss-Newton step, the linear algebra
(:mod:`flatinput.program.predictive`): the normal equations of its least squares,

    (J^T J + rho D^T D + 1e-12 I) delta = -(J^T r + rho D^T d),

J the outputs' Jacobian in the plan (lower triangular), r the output errors, D the
plan's first differences (from the input held) and d = D u, solved by Cholesky.  The
functions give statements on the plan's work arrays (``arrays``: name -> IndexedBase,
:data:`~flatinput.program.predictive.PLAN_ARRAYS`) and the reference ``preview``.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For

from .nodes import If

__all__ = ["gradient", "factored", "substituted"]

_A, _B, _I, _K = (sp.Symbol(s, integer=True) for s in ("a", "b", "i", "k"))


def gradient(n: int, horizon: int, rate: float, arrays: dict, outputs: str) -> list:
    """gradient = J^T r + rho D^T d (r = ``outputs`` - y*, d the plan's rate): half the
    cost's gradient in the plan.  J is lower triangular (an input moves no earlier
    output), so J^T's sums start at the diagonal."""
    jac, half, plan, y = (arrays[name] for name in ("jacobian", "gradient", "plan", outputs))
    preview = sp.IndexedBase("preview")
    s, rate_a, rate_b, previous = sp.symbols("s rate_a rate_b previous")
    N, rho = horizon, sp.Float(rate)
    return [For(_A, sp.Range(0, N), [
        Assignment(s, 0.0),
        For(_I, sp.Range(_A, N), [
            Assignment(s, s + jac[_I * N + _A] * (y[_I] - preview[(_I + 1) * (n + 1)]))]),
        # the rate's part: d_a = u_a - u_{a-1}; D^T d has d_a - d_{a+1}
        Assignment(rate_a, plan[_A] - previous),
        If(_A > 0, [Assignment(rate_a, plan[_A] - plan[_A - 1])]),
        Assignment(rate_b, 0.0),
        If(_A < N - 1, [Assignment(rate_b, plan[_A + 1] - plan[_A])]),
        Assignment(half[_A], s + rho * (rate_a - rate_b))])]


def factored(horizon: int, rate: float, arrays: dict) -> list:
    """J^T J + rho D^T D + 1e-12 I, factored by Cholesky (lower, in place) in
    ``normal``; J^T J's sums start at the diagonal (J lower triangular): a third of
    the full products' work."""
    jac, normal = arrays["jacobian"], arrays["normal"]
    s = sp.Symbol("s")
    N, rho = horizon, sp.Float(rate)
    return [
        For(_A, sp.Range(0, N), [
            For(_B, sp.Range(0, _A + 1), [
                Assignment(s, 0.0),
                For(_I, sp.Range(_A, N), [Assignment(s, s + jac[_I * N + _A]
                                                     * jac[_I * N + _B])]),
                If(sp.Eq(_A, _B), [Assignment(s, s + sp.Float(1e-12) + rho)]),
                If(sp.And(sp.Eq(_A, _B), _A < N - 1), [Assignment(s, s + rho)]),
                If(sp.Eq(_A, _B + 1), [Assignment(s, s - rho)]),
                Assignment(normal[_A * N + _B], s)])]),
        For(_A, sp.Range(0, N), [
            For(_B, sp.Range(0, _A + 1), [
                Assignment(s, normal[_A * N + _B]),
                For(_K, sp.Range(0, _B), [Assignment(s, s - normal[_A * N + _K]
                                                     * normal[_B * N + _K])]),
                # (a pivot rounded to <= 0, with input_rate_weight 0: a huge step, which
                # the line search refuses, instead of a math domain error)
                If(sp.Eq(_A, _B), [Assignment(normal[_A * N + _B],
                                              sp.sqrt(sp.Max(s, sp.Float(1e-300))))]),
                If(_A > _B, [Assignment(normal[_A * N + _B], s / normal[_B * N + _B])])])])]


def substituted(horizon: int, arrays: dict) -> list:
    """delta = -(L L^T)^-1 gradient, L the factor in ``normal``; then (the scalar
    ``predicted``) -gradient . delta, the Gauss-Newton model's decrease of the cost at
    delta."""
    normal, half, delta = arrays["normal"], arrays["gradient"], arrays["delta"]
    s, predicted = sp.symbols("s predicted")
    N = horizon
    return [
        For(_A, sp.Range(0, N), [
            Assignment(s, -half[_A]),
            For(_K, sp.Range(0, _A), [Assignment(s, s - normal[_A * N + _K] * delta[_K])]),
            Assignment(delta[_A], s / normal[_A * N + _A])]),
        For(_I, sp.Range(0, N), [                       # back: row N - 1 - i
            Assignment(s, delta[N - 1 - _I]),
            For(_K, sp.Range(N - _I, N), [Assignment(s, s - normal[_K * N + N - 1 - _I]
                                                     * delta[_K])]),
            Assignment(delta[N - 1 - _I], s / normal[(N - 1 - _I) * (N + 1)])]),
        Assignment(predicted, 0.0),
        For(_I, sp.Range(0, N), [Assignment(predicted, predicted - half[_I] * delta[_I])])]
