"""One exception hierarchy for everything flatinput refuses to do.

Every message is a single line that says what was wrong, where (file, field,
expression) and, where possible, what to do about it.  The command-line tool
prints the message and exits with code 2; it never shows a traceback for a
`FlatInputError`.
"""

from __future__ import annotations

__all__ = [
    "FlatInputError",
    "ModelError",
    "ExpressionError",
    "DesignError",
    "UnobservableError",
    "InputNotEffectiveError",
    "AlphaError",
    "capped",
]


class FlatInputError(Exception):
    """Base class of every error flatinput raises on purpose."""


class ModelError(FlatInputError, ValueError):
    """A model definition (file or Python objects) is malformed.

    Parameters
    ----------
    problem : str
        What is wrong, in a few words.
    source : str, optional
        The model file (or ``"<python>"`` for models built in code).
    field : str, optional
        The field of the model, e.g. ``"dynamics.x2"``.
    expression : str, optional
        The offending expression text.
    """

    def __init__(self, problem: str, source: str | None = None,
                 field: str | None = None, expression: str | None = None):
        self.problem = problem
        self.source = source
        self.field = field
        self.expression = expression
        super().__init__(self._format())

    def _format(self) -> str:
        shown = None if self.expression is None else repr(capped(self.expression))
        parts = [self.source and capped(self.source), self.field and capped(self.field, 80),
                 shown, capped(self.problem, 300)]
        return " ".join(": ".join(p for p in parts if p).split())  # one line, always

    def located(self, source: str | None = None, field: str | None = None,
                expression: str | None = None) -> "ModelError":
        """Return a copy with missing location parts filled in."""
        return type(self)(self.problem, self.source or source,
                          self.field or field,
                          self.expression if self.expression is not None else expression)


def capped(text: str, limit: int = 200) -> str:
    """At most ``limit`` characters of an echoed expression (a file may hold 60 KB)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


class ExpressionError(ModelError):
    """An expression is not in the safe expression language."""


class DesignError(FlatInputError):
    """The flat-input method does not apply to the given system."""


class UnobservableError(DesignError):
    """The drift f(x, 0) with output h(x) is not observable (det Q = 0)."""


class InputNotEffectiveError(DesignError):
    """The input does not reach the output within n derivatives."""


class AlphaError(DesignError):
    """The chosen alpha vanishes identically or on the design domain."""
