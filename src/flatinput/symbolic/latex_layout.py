"""How a long expression is laid out in the design report's LaTeX: a sum broken over
the rows of an ``align*`` (inside products and quotients too), a wide matrix by its
entries, so that a typeset page has no overfull line (the cart's design had 18, up
to 1193 pt too wide)."""

from __future__ import annotations

import sympy as sp

from .calculus import is_small
from .printers import latex

__all__ = ["LINE", "TEXT_LINE", "broken", "wide_matrix", "matrix_rows"]

#: LaTeX source characters on one line of a displayed sum before it is broken.
LINE = 110

#: Characters of a sentence that fit a line beside its label (longer ones wrap).
TEXT_LINE = 80


def broken(expr: sp.Expr) -> str:
    """A long expression over several rows of the ``align*``: each row a run of pieces
    of at most about :data:`LINE` characters, continuation rows indented by
    ``\\quad`` (:func:`_pieces`)."""
    text = latex(expr)
    if len(text) <= LINE:
        return text
    rows, row = [], ""
    for piece in _pieces(expr):
        if row and len(row) + len(piece) > LINE:
            rows.append(row)
            row = piece.lstrip()
        else:
            row += piece
    rows.append(row)
    return " \\\\\n&\\quad ".join(rows)


def _pieces(expr: sp.Expr) -> list[str]:
    """What a long expression may be broken between: the terms of a sum (with their
    signs), and inside a long term, the terms of a sum it holds: a quotient's
    numerator after 1/denominator, a product's longest sum factor after the other
    factors (in ``\\Bigl( .. \\Bigr)``, which may span rows).  Each piece starts with
    the space or sign that joins it to the one before."""
    text = latex(expr)
    if len(text) <= LINE:
        return [text]
    if isinstance(expr, sp.Add):
        out: list[str] = []
        for i, term in enumerate(expr.as_ordered_terms()):
            negative = i > 0 and term.could_extract_minus_sign()
            body = -term if negative else term
            inner = _grouped(body) if isinstance(body, sp.Add) else _pieces(body)
            first = inner[0]
            if first.startswith("- "):        # (a sign the printer put inside the term)
                negative, first = not negative, first[2:]
            sign = ("- " if negative else "") if i == 0 else (" - " if negative else " + ")
            out += [sign + first, *inner[1:]]
        return out
    numerator, denominator = sp.fraction(expr)
    if denominator != 1 and len(latex(numerator)) > LINE:
        inner = _grouped(numerator) if isinstance(numerator, sp.Add) else _pieces(numerator)
        return [rf"\frac{{1}}{{{latex(denominator)}}}", " " + inner[0], *inner[1:]]
    sums = [f for f in expr.args if isinstance(f, sp.Add)] if isinstance(expr, sp.Mul) else []
    if sums:
        longest = max(sums, key=lambda f: len(latex(f)))
        inner = _grouped(longest)
        return [*_pieces(expr / longest), " " + inner[0], *inner[1:]]
    return [text]


def wide_matrix(value, budget: int) -> bool:
    """A matrix too wide for a line (and small enough to print at all)."""
    return (isinstance(value, sp.MatrixBase) and is_small(sp.Add(*value), budget)
            and len(latex(value)) > LINE)


def matrix_rows(label_tex: str, value: sp.MatrixBase) -> list[str]:
    """A wide matrix by its nonzero entries, one row each (``Q_{31} = ...``)."""
    vector = 1 in value.shape
    rows = [rf"{label_tex} &= \text{{{value.rows} x {value.cols}, its nonzero entries:}}"]
    for i in range(value.rows):
        for j in range(value.cols):
            if value[i, j] != 0:
                index = str(max(i, j) + 1) if vector else f"{i + 1}{j + 1}"
                rows.append(rf"{{{label_tex}}}_{{{index}}} &= {broken(value[i, j])}")
    return rows


def _grouped(expr: sp.Add) -> list[str]:
    """A sum inside a product, parenthesised: ``\\Bigl(`` and ``\\Bigr)`` around its
    pieces where it is long."""
    inner = _pieces(expr)
    if len(inner) == 1:
        return [rf"\left({inner[0]}\right)"]
    return [r"\Bigl(" + inner[0], *inner[1:], r" \Bigr)"]
