"""One exception hierarchy for everything flatinput refuses to do.

Every message is a single line that says what was wrong, where (file, field,
expression) and, where possible, what to do about it.  The command-line tool
prints the message and exits with code 2; it never shows a traceback for a
`FlatInputError`.
"""

from __future__ import annotations

__all__ = [
    "FlatInputError",
    "InputError",
    "ModelError",
    "OptionError",
    "FileError",
    "ExpressionError",
    "DesignError",
    "UnobservableError",
    "InputNotEffectiveError",
    "AlphaError",
    "Terminated",
    "capped",
]


class FlatInputError(Exception):
    """Base class of every error flatinput raises on purpose."""


class InputError(FlatInputError, ValueError):
    """Something given to flatinput is malformed: a model, an option or a file.

    The kinds are :class:`ModelError`, :class:`OptionError`, :class:`FileError`
    and :class:`ExpressionError`; catch this class for all of them.

    Parameters
    ----------
    problem : str
        What is wrong, in a few words.
    source : str, optional
        Where: the model file (``"<python>"`` for models built in code), the
        command-line option, or the file read or written.
    field : str, optional
        The field of the model (``"dynamics.x2"``) or the option (``"x0"``).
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
                expression: str | None = None, kind: type | None = None) -> "InputError":
        """Return a copy with missing location parts filled in; with ``kind`` (an
        error found in a model's expression: a ModelError), of that kind."""
        kind = type(self) if kind is None or isinstance(self, kind) else kind
        return kind(self.problem, self.source or source,
                          self.field or field,
                          self.expression if self.expression is not None else expression)


class ModelError(InputError):
    """A model definition (a model file or the Python objects of a System) is malformed."""


class OptionError(InputError):
    """An option of a function or a command is invalid: x0, dt, gains, the
    reference, the controller and its options, an engine that cannot run the loop."""


class FileError(InputError):
    """A file flatinput reads or writes cannot be used: a result table, a sweep's
    partial rows, the kernel cache, an output path."""


def capped(text: str, limit: int = 200) -> str:
    """At most ``limit`` characters of an echoed expression (a file may hold 60 KB)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


class ExpressionError(InputError):
    """An expression (of a model or of an option such as the reference) is not in
    the safe expression language."""


class DesignError(FlatInputError):
    """The flat-input method does not apply to the given system."""


class UnobservableError(DesignError):
    """The drift f(x, 0) with output h(x) is not observable (det Q = 0)."""


class InputNotEffectiveError(DesignError):
    """The input does not reach the output within n derivatives."""


class AlphaError(DesignError):
    """The chosen alpha vanishes identically or on the design domain."""


class Terminated(KeyboardInterrupt):
    """The process was asked to stop (SIGTERM) during a sweep: it stops as on Ctrl-C,
    finished rows kept, and the command line exits 143, as a shell reports SIGTERM."""
