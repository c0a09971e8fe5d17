"""Time budgets for the symbolic steps that a model can make explode.

``sympy.solve``, ``cancel``, ``factor`` and ``simplify`` have no time bound:
``sin(sin(...(x3)))`` ten deep or ``(x1 + x2 + x3)**1000`` keep them busy for
hours.  :func:`within` runs such a step under a deadline and reports whether it
finished, so the caller can take the fallback it already has (the numeric OCF
inverse, the unsimplified expression); :func:`deadline` bounds a whole
derivation and raises :class:`OutOfTime`, which the command line reports in
one line.

Budgets count the process's CPU time (``ITIMER_PROF``, ``SIGPROF``,
:func:`time.process_time`), not the wall clock: a machine busy with other work
gives the derivation the same budget.  Deadlines hold in the main thread of a
POSIX process (where the command line and the tests run).  Elsewhere (a worker thread,
Windows) the step runs unbounded, as it did before.  Deadlines nest: an inner
one never extends an outer one, and an outer one that expires inside an inner
one propagates past it.  Code blocked inside a C extension is interrupted only
when it returns to Python.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from typing import Callable, Iterator, TypeVar

from ..errors import FlatInputError, capped

__all__ = ["OutOfTime", "deadline", "within", "symbolic_deadline", "symbolic_budget",
           "symbolic_seconds", "check_seconds", "SOLVE_SECONDS", "TIDY_SECONDS", "DESIGN_SECONDS"]

#: Budget of one ``sympy.solve`` call in the OCF inversion (past it: numeric inverse).
SOLVE_SECONDS = 5.0
#: Budget of one readability simplification (past it: the expression as derived).
TIDY_SECONDS = 5.0
#: Default budget of a whole symbolic derivation (a design, a compensator's equation).
DESIGN_SECONDS = 60.0
_ENVIRONMENT = "FLATINPUT_TIME_BUDGET"
#: Interval at which a passed deadline is raised again while its block has not unwound.
RERAISE_SECONDS = 0.1

T = TypeVar("T")


class OutOfTime(FlatInputError):
    """A deadline passed before the work it bounds finished.

    Parameters
    ----------
    what : str
        The work, as the message names it.
    seconds : float
        Its budget.
    """

    def __init__(self, what: str, seconds: float, token: object = None, advice: str = ""):
        self.what = what
        self.seconds = seconds
        self.token = token
        message = f"{what} did not finish within {seconds:g} s" + (f"; {advice}" if advice else "")
        super().__init__(" ".join(message.split()))       # one line, whatever ``what`` holds


#: Active deadlines, outermost first: [CPU time when due, token, what, seconds, advice].
_stack: list[list] = []
_previous_handler = None
#: The process's CPU-time timer and its signal (absent off POSIX: no deadlines there).
# The process's CPU-time timer and its signal; -1 where the platform has none (Windows).
_TIMER: int = getattr(signal, "ITIMER_PROF", -1)
_SIGNAL: int = getattr(signal, "SIGPROF", -1)


def _supported() -> bool:
    return (hasattr(signal, "setitimer") and _TIMER >= 0
            and threading.current_thread() is threading.main_thread())


def _arm() -> None:
    """Set the timer to the earliest active deadline (or clear it)."""
    pending = [entry[0] for entry in _stack if entry[0] != float("inf")]
    if not pending:
        signal.setitimer(_TIMER, 0)
        return
    remaining = min(pending) - time.process_time()
    signal.setitimer(_TIMER, max(remaining, 1e-4))


def _expired(signum, frame) -> None:
    now = time.process_time()
    due = [entry for entry in _stack if entry[0] <= now + 1e-3]
    if not due:            # woken early (timer granularity): wait for the rest
        _arm()
        return
    # The outermost expired deadline wins: inner fallbacks must not swallow it.
    when, token, what, seconds, advice = due[0]
    # Raised again every RERAISE_SECONDS until its block has unwound: library code that
    # catches every Exception (and carries on) must not swallow the deadline.
    due[0][0] = now + RERAISE_SECONDS
    _arm()
    raise OutOfTime(what, seconds, token, advice)


class deadline:
    """Raise :class:`OutOfTime` if the ``with`` block runs longer than ``seconds``.

    ``None``, zero or a negative budget means no deadline.  ``with`` yields the
    deadline's token (what :attr:`OutOfTime.token` carries when this one passed).

    Examples
    --------
    >>> with deadline(5.0, "a quick sum"):
    ...     total = sum(range(10))
    >>> total
    45
    """

    def __init__(self, seconds: float | None, what: str = "the computation", advice: str = ""):
        self.seconds, self.what, self.advice, self.token = seconds, what, advice, object()
        self.active = seconds is not None and seconds > 0 and _supported()

    def __enter__(self) -> object:
        global _previous_handler
        if self.active:
            if not _stack:
                _previous_handler = signal.signal(_SIGNAL, _expired)
            _stack.append([time.process_time() + (self.seconds or 0.0), self.token, self.what,
                           self.seconds, self.advice])
            _arm()
        return self.token

    def __exit__(self, *exc_info) -> None:
        if not self.active:
            return
        signal.setitimer(_TIMER, 0)     # first: nothing may fire while unwinding
        _stack[:] = [entry for entry in _stack if entry[1] is not self.token]
        if _stack:
            _arm()
        else:
            signal.signal(_SIGNAL, _previous_handler)


def within(seconds: float, work: Callable[[], T], what: str = "the step",
           failing: tuple[type[BaseException], ...] = ()) -> tuple[bool, T | None]:
    """Run ``work()`` under its own deadline.

    ``failing`` names exceptions that count as not finishing (SymPy's simplify
    and solveset raise many kinds on exotic input); an outer deadline always
    propagates, whatever ``failing`` says.

    Returns
    -------
    finished : bool
        False when this deadline passed or ``work`` raised one of ``failing``.
    value : object
        What ``work()`` returned, or ``None`` when it did not finish.
    """
    with deadline(seconds, what) as token:
        try:
            return True, work()
        except OutOfTime as exc:
            if exc.token is not token:
                raise
            return False, None
        except failing:
            return False, None


def symbolic_seconds() -> float:
    """The budget of a whole symbolic derivation: ``$FLATINPUT_TIME_BUDGET`` (seconds,
    0 for none) or :data:`DESIGN_SECONDS`."""
    text = os.environ.get(_ENVIRONMENT, "")
    if not text:
        return DESIGN_SECONDS
    return check_seconds(text, _ENVIRONMENT)


def check_seconds(value: str | float, name: str) -> float:
    """``value`` as a budget in seconds (finite, >= 0; 0 means no limit)."""
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = float("nan")
    if not (math.isfinite(seconds) and seconds >= 0):
        raise FlatInputError(f"{name}: {capped(str(value), 40)!r} is not a number of seconds >= 0 "
                             "(0: no limit)")
    return seconds


def symbolic_deadline(what: str) -> deadline:
    """A :class:`deadline` of :func:`symbolic_seconds` for the derivation ``what``."""
    return deadline(symbolic_seconds(), what,
                    "raise --time-budget (or $FLATINPUT_TIME_BUDGET) or simplify the model")


@contextlib.contextmanager
def symbolic_budget(seconds: float | None) -> Iterator[None]:
    """Set :func:`symbolic_seconds` for the block (and the processes it starts)."""
    if seconds is None:
        yield
        return
    previous = os.environ.get(_ENVIRONMENT)
    os.environ[_ENVIRONMENT] = repr(float(seconds))
    try:
        yield
    finally:
        if previous is None:
            del os.environ[_ENVIRONMENT]
        else:
            os.environ[_ENVIRONMENT] = previous
