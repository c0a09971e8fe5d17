"""The symbols and records a flat-input design is made of.

They sit below :mod:`flatinput.symbolic.design` so that the numeric layers (kernels,
compensators, exports) name ``y_k``, ``u_j`` and ``u_f`` without importing
the design itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import sympy as sp

from ..errors import DesignError
from .printers import latex

if TYPE_CHECKING:
    from ..model.system import System
    from .calculus import Engine

__all__ = ["DesignState", "Note", "PHI_INVERSE", "latex_text", "FlatIO", "OriginalIO", "FlatInputSystem",
           "ZeroSet", "output_symbol",
           "input_symbol", "U_F"]


#: The flat input.
U_F = sp.Symbol("u_f")


def output_symbol(k: int) -> sp.Symbol:
    """The symbol ``y_k`` for the k-th time derivative of the output."""
    return sp.Symbol(f"y_{k}")


def input_symbol(j: int) -> sp.Symbol:
    """The symbol ``u_j`` for the j-th time derivative of the input."""
    return sp.Symbol(f"u_{j}")


class DesignState:
    """What :class:`~flatinput.symbolic.design.FlatInputDesign` sets up before its
    sections are derived: the sections' mixins read it (declared here for the type
    checker; the design's constructor assigns every name)."""

    system: System
    engine: Engine
    n: int
    m: int
    relative_degree: int
    notes: list[str]
    _constants: dict
    _u: list[sp.Symbol]
    _y: list[sp.Symbol]
    _samples: np.ndarray
    _samples_with_inputs: np.ndarray
    _lie: list                    # h, L_f0 h, ..., L_f0^n h in the engine's form
    _Q: list
    _Q_numeric: Callable
    _alpha_b: object              # the given alpha in the engine's form, or None
    _phi_derivs: list             # y, y', ..., y^(n) along the real system
    flat_input_problem: str | None

    def require_flat_input(self, what: str) -> None:
        """A DesignError where the design has no flat input: ``what`` needs one."""
        if self.flat_input_problem:
            raise DesignError(f"{self.flat_input_problem}; {what} needs a flat input")

    def _sympy(self, expr) -> sp.Expr:
        """The SymPy form of an engine expression (the design's constructor defines it)."""
        raise NotImplementedError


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


_LATEX_TEXT = {"\\": r"\textbackslash{}", "_": r"\_", "^": r"\^{}", "&": r"\&", "%": r"\%",
               "#": r"\#", "{": r"\{", "}": r"\}", "$": r"\$", "~": r"\textasciitilde{}",
               # (the default OT1 font sets these as other glyphs: < as an inverted !)
               "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}"}


def latex_text(text: str) -> str:
    """Text for LaTeX's text mode, every special character escaped in one pass."""
    return "".join(_LATEX_TEXT.get(c, c) for c in str(text))


class Note(str):
    r"""A remark of the derivation: plain text (it is a ``str``), with its mathematics
    kept for LaTeX.

    ``parts`` are text, SymPy expressions (``sympy.Eq`` for an equation), or
    (text, LaTeX) pairs such as :data:`PHI_INVERSE`; a Note among them is spliced in.

    Examples
    --------
    >>> x, y = sp.symbols("x3 y_2")
    >>> note = Note(PHI_INVERSE, ": ", sp.Eq(x, sp.acos(-y)), " (of 2 roots)")
    >>> note
    'phi^-1: x3 = acos(-y_2) (of 2 roots)'
    >>> print(note.latex(inline=True))
    $\varphi^{-1}$: $x_{3} = \operatorname{acos}{\left(- y_{2} \right)}$ (of 2 roots)
    >>> print(note.latex())
    \varphi^{-1}\text{: }x_{3} = \operatorname{acos}{\left(- y_{2} \right)}\text{ (of 2 roots)}
    """

    parts: tuple

    def __new__(cls, *parts):
        flat: list = []
        for part in parts:
            flat.extend(part.parts if isinstance(part, Note) else [part])
        note = super().__new__(cls, "".join(map(_plain_part, flat)))
        note.parts = tuple(flat)
        return note

    def __reduce__(self):
        return (Note, self.parts)

    def latex(self, inline: bool = False) -> str:
        """The note in LaTeX: for math mode (text in ``\\text{}``), or with
        ``inline=True`` for a paragraph (mathematics in ``$...$``), which wraps."""
        if not inline:
            return "".join(_latex_part(part) for part in self.parts)
        return "".join(latex_text(part) if isinstance(part, str) else f"${_latex_part(part)}$"
                       for part in self.parts)


#: phi^-1, the inverse of the observability map, in notes.
PHI_INVERSE = ("phi^-1", r"\varphi^{-1}")


def _plain_part(part) -> str:
    if isinstance(part, str):
        return part
    if isinstance(part, tuple):
        return part[0]
    if isinstance(part, sp.Eq):
        return f"{part.lhs} = {part.rhs}"
    return str(part)


def _latex_part(part) -> str:
    if isinstance(part, str):
        return rf"\text{{{latex_text(part)}}}" if part else ""
    if isinstance(part, tuple):
        return part[1]
    if isinstance(part, sp.Eq):
        return f"{latex(part.lhs)} = {latex(part.rhs)}"
    return latex(part)
