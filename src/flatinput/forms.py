"""The symbols and records a flat-input design is made of.

They sit below :mod:`flatinput.design` so that the numeric layers (kernels,
compensators, exports) name ``y_k``, ``u_j`` and ``u_f`` without importing
the design itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

__all__ = ["FlatIO", "OriginalIO", "FlatInputSystem", "ZeroSet", "output_symbol",
           "input_symbol", "U_F"]


#: The flat input.
U_F = sp.Symbol("u_f")


def output_symbol(k: int) -> sp.Symbol:
    """The symbol ``y_k`` for the k-th time derivative of the output."""
    return sp.Symbol(f"y_{k}")


def input_symbol(j: int) -> sp.Symbol:
    """The symbol ``u_j`` for the j-th time derivative of the input."""
    return sp.Symbol(f"u_{j}")


@dataclass(frozen=True)
class FlatIO:
    """Input-output form of the flat-input system: y_n = q(y) + p_f(y) u_f."""

    q: sp.Expr
    p_f: sp.Expr


@dataclass(frozen=True)
class OriginalIO:
    """Input-output form of the real system: y_n = q(y) + p(y, u_0..u_m)."""

    q: sp.Expr
    p: sp.Expr


@dataclass(frozen=True)
class FlatInputSystem:
    """The flat-input system xdot = f(x, 0) + gamma(x) u_f, y = h(x)."""

    states: tuple
    input: sp.Symbol
    dynamics: tuple
    output: sp.Expr


@dataclass(frozen=True)
class ZeroSet:
    """Where an expression vanishes, and how that relates to the design domain.

    Attributes
    ----------
    expression : sympy.Expr
        The expression (det Q, or the relative-degree coefficient).
    factors : tuple of sympy.Expr
        Its non-constant factors; it vanishes where one of them does.
    description : str
        One readable sentence.
    on_domain : str
        ``"nonzero"`` (shown nonzero on the domain), ``"vanishes"`` (a zero
        or sign change was found inside it) or ``"undecided"``.
    min_abs_sampled : float
        Smallest absolute value over the sampled domain points.
    """

    expression: sp.Expr
    factors: tuple
    description: str
    on_domain: str
    min_abs_sampled: float
