"""Reference trajectories y*(t) with their derivatives up to order n.

Every reference answers ``derivatives(t, order)`` with
``[y*(t), y*'(t), ..., y*^(order)(t)]``.  Expression references are
differentiated symbolically; the others have closed forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Callable, Sequence

import numpy as np
import sympy as sp

from ..errors import InputError, OptionError
from ..model.expressions import parse_expression
from ..model.numeric import lambdified

__all__ = ["Reference", "ExpressionReference", "Constant", "Sinusoid", "Transition",
           "Segments", "as_reference", "time_derivatives", "require_finite_derivatives", "T"]

#: The time symbol of reference expressions.
T = sp.Symbol("t")


def time_derivatives(expression: sp.Expr, order: int) -> list[sp.Expr]:
    """``[y*, y*', ..., y*^(order)]`` of an expression in ``t``: the one symbolic
    differentiation of references that every engine uses.

    Examples
    --------
    >>> time_derivatives(sp.sin(2 * T), 2)
    [sin(2*t), 2*cos(2*t), -4*sin(2*t)]
    """
    return list(_time_derivatives(expression, order))


@lru_cache(maxsize=1024)
def _time_derivatives(expression: sp.Expr, order: int) -> tuple:
    """(every run of a reference asks for them again: kept for the process)"""
    out = [expression]
    for _ in range(order):
        out.append(sp.diff(out[-1], T))
    return tuple(out)


def require_finite_derivatives(text: str, order: int, times: np.ndarray,
                               values: dict | None = None) -> None:
    """Raise an OptionError unless y*, ..., y*^(order) of the expression ``text`` are
    finite at every time of ``times`` for every row of ``values`` (name -> array of
    the swept values, all of one length).

    The loop reads them at every sample; a sweep checks some of its scenarios
    with this, as :func:`~flatinput.engines.simulation.simulate` finds it in its run.

    Examples
    --------
    >>> require_finite_derivatives("a*t**1.5", 2, np.array([0.0, 0.1]), {"a": np.ones(2)})
    Traceback (most recent call last):
    ...
    flatinput.errors.OptionError: reference: 'a*t**1.5': y*'' is not finite at t = 0 (a = 1); the loop needs y* and its 2 derivatives at every sample
    """
    values = {k: np.asarray(v, dtype=float) for k, v in (values or {}).items()}
    symbols = {k: sp.Symbol(k) for k in values}
    derivatives = time_derivatives(parse_expression(text, {"t": T, **symbols}), order)
    function = sp.lambdify([T, *symbols.values()], derivatives, modules="numpy")
    rows = len(next(iter(values.values()))) if values else 1
    grid = np.broadcast_to(np.asarray(times, dtype=float), (rows, len(times)))
    with np.errstate(all="ignore"):
        computed = function(grid, *(v[:, None] for v in values.values()))
    for k, column in enumerate(computed):
        bad = ~np.isfinite(np.broadcast_to(np.asarray(column, dtype=float), grid.shape))
        if bad.any():
            row, col = np.argwhere(bad)[0]
            where = ", ".join(f"{name} = {v[row]:g}" for name, v in values.items())
            raise OptionError(f"y*{chr(39) * k} is not finite at t = {grid[row, col]:g}"
                             f"{f' ({where})' if where else ''}; the loop needs y* and its "
                             f"{order} derivatives at every sample", field="reference",
                             expression=text)


class Reference:
    """Base class: a trajectory with derivatives."""

    #: Highest derivative order the reference is smooth to (None: infinitely smooth).
    smoothness: int | None = None

    def derivatives(self, t: float, order: int) -> np.ndarray:
        """``[y*(t), ..., y*^(order)(t)]`` as a float array."""
        raise NotImplementedError

    def require(self, order: int) -> "Reference":
        """Return self if it is ``order`` times differentiable, else raise OptionError."""
        if self.smoothness is not None and self.smoothness < order:
            raise OptionError(f"the reference {self} is only {self.smoothness} times continuously "
                             f"differentiable; the design needs {order} derivatives",
                             field="reference")
        return self

    def __call__(self, t: float) -> float:
        """y*(t) alone (what the loop reads at every integration step)."""
        return float(self.derivatives(t, 0)[0])

    def samples(self, times: np.ndarray, order: int) -> np.ndarray:
        """``derivatives(t, order)`` at each of ``times``, a row each: the analyses'
        scan of a whole run (its crossings, the values it passes)."""
        return np.array([self.derivatives(t, order) for t in np.asarray(times, dtype=float)],
                        dtype=float).reshape(-1, order + 1)


class ExpressionReference(Reference):
    """y*(t) from an expression in ``t``, differentiated symbolically.

    Parameters
    ----------
    expression : str or sympy.Expr
        Expression in ``t`` (and the ``names`` given), parsed safely.
    names : dict of str to float, optional
        Extra named values the expression may use (swept variables).

    Examples
    --------
    >>> ExpressionReference("0.5*sin(0.5*t)").derivatives(0.0, 1)
    array([0.  , 0.25])
    """

    def __init__(self, expression, names: dict | None = None):
        names = dict(names or {})
        symbols = {k: sp.Symbol(k) for k in names}
        if isinstance(expression, sp.Basic):
            expr = expression
        else:
            try:
                expr = parse_expression(expression, {"t": T, **symbols})
            except InputError as exc:
                raise exc.located(field="reference", expression=str(expression)) from None
        unknown = expr.free_symbols - {T} - set(symbols.values())
        if unknown:
            raise OptionError(f"unknown name(s) {', '.join(sorted(map(str, unknown)))} "
                             "(a reference may use t only)", field="reference",
                             expression=str(expression))
        self.expression = expr.xreplace({symbols[k]: sp.Float(v) for k, v in names.items()})
        self.text = str(expression)
        self._functions: dict[int, Callable] = {}
        self._arrays: dict[int, Callable] = {}

    def _function(self, order: int):
        if order not in self._functions:
            exprs = time_derivatives(self.expression, order)
            self._functions[order] = lambdified([T], exprs, "math")
        return self._functions[order]

    def _values(self, t: float, order: int) -> list:
        try:
            return self._function(order)(float(t))
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise OptionError(f"cannot evaluate at t = {t}: {exc}", field="reference",
                             expression=self.text) from None

    def derivatives(self, t: float, order: int) -> np.ndarray:
        return np.array(self._values(t, order), dtype=float)

    def __call__(self, t: float) -> float:
        return float(self._values(t, 0)[0])

    def samples(self, times: np.ndarray, order: int) -> np.ndarray:
        """The rows in one NumPy evaluation (a run's 4,001 samples: 0.7 ms, against 5
        ms one by one; equal to rounding, NumPy's exp and powers are not always the
        math module's to the last bit); where one is not finite, one by one, which
        says why."""
        times = np.asarray(times, dtype=float)
        if order not in self._arrays:
            self._arrays[order] = lambdified([T], time_derivatives(self.expression, order),
                                             "numpy")
        with np.errstate(all="ignore"):
            columns = self._arrays[order](times)
        rows = np.column_stack([np.broadcast_to(np.asarray(c, dtype=float), times.shape)
                                for c in columns])
        return rows if np.isfinite(rows).all() else super().samples(times, order)

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Constant(Reference):
    """y*(t) = value."""

    value: float

    def derivatives(self, t: float, order: int) -> np.ndarray:
        out = np.zeros(order + 1)
        out[0] = self.value
        return out

    def __call__(self, t: float) -> float:
        return float(self.value)

    def __str__(self) -> str:
        return f"{self.value:g}"


@dataclass(frozen=True)
class Sinusoid(Reference):
    """y*(t) = offset + amplitude sin(omega t + phase)."""

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def derivatives(self, t: float, order: int) -> np.ndarray:
        angle = self.omega * t + self.phase
        out = np.array([self.amplitude * self.omega**k * math.sin(angle + k * math.pi / 2)
                        for k in range(order + 1)])
        out[0] += self.offset
        return out

    def __str__(self) -> str:
        return f"{self.offset:g} + {self.amplitude:g}*sin({self.omega:g}*t + {self.phase:g})"


@dataclass(frozen=True)
class Transition(Reference):
    """Smooth rest-to-rest transition from ``start`` to ``stop`` over ``[t0, t0 + duration]``.

    The polynomial of degree ``2 s + 1`` whose derivatives up to ``s`` vanish at
    both ends; constant before and after.  ``s`` (``smoothness``) must be at
    least the system order n.

    Examples
    --------
    >>> Transition(0.0, 1.0, t0=0.0, duration=2.0, smoothness=3).derivatives(1.0, 1)
    array([0.5    , 1.09375])
    """

    start: float
    stop: float
    t0: float = 0.0
    duration: float = 1.0
    smoothness: int = 4

    def __post_init__(self):
        if not self.duration > 0:
            raise OptionError(f"transition duration must be positive, got {self.duration}",
                             field="reference")

    def _coefficients(self) -> np.ndarray:
        # Normalised shape s(tau) on [0, 1]: s(0)=0, s(1)=1, derivatives 1..k zero at both ends.
        k = self.smoothness
        coeffs = np.zeros(2 * k + 2)
        for j in range(k + 1):
            coeffs[k + 1 + j] = ((-1) ** j * math.comb(k + j, j) * math.comb(2 * k + 1, k - j))
        return coeffs  # ascending powers of tau

    def derivatives(self, t: float, order: int) -> np.ndarray:
        out = np.zeros(order + 1)
        tau = (t - self.t0) / self.duration
        if tau <= 0:
            out[0] = self.start
            return out
        if tau >= 1:
            out[0] = self.stop
            return out
        height = self.stop - self.start
        shapes = self._shapes
        for j in range(min(order, len(shapes) - 1) + 1):
            value = np.polynomial.polynomial.polyval(tau, shapes[j])
            out[j] = height * value / self.duration**j if j else self.start + height * value
        return out

    @cached_property
    def _shapes(self) -> list[np.ndarray]:
        """The shape's coefficients and those of its derivatives (a sweep of millions
        of calls must not differentiate the polynomial each time)."""
        coefficients = [self._coefficients()]
        while len(coefficients[-1]) > 1:
            coefficients.append(np.polynomial.polynomial.polyder(coefficients[-1]))
        return coefficients + [np.zeros(1)]

    def __str__(self) -> str:
        return f"transition({self.start:g} -> {self.stop:g}, t in [{self.t0:g}, {self.t0 + self.duration:g}])"


class Segments(Reference):
    """A sequence of references, each taking over at its start time.

    Parameters
    ----------
    pieces : sequence of (float, Reference)
        ``(start_time, reference)`` in increasing time order.  Derivatives must
        agree at every junction up to the order asked for (checked by
        :meth:`require`).
    """

    def __init__(self, pieces: Sequence[tuple[float, Reference]]):
        if not pieces:
            raise OptionError("a sequence of references needs at least one segment",
                             field="reference")
        times = [float(t) for t, _ in pieces]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise OptionError("segment start times must increase", field="reference")
        self.pieces = [(float(t), ref) for t, ref in pieces]

    def _piece(self, t: float) -> Reference:
        current = self.pieces[0][1]
        for start, ref in self.pieces:
            if t >= start:
                current = ref
        return current

    def derivatives(self, t: float, order: int) -> np.ndarray:
        return self._piece(t).derivatives(t, order)

    def require(self, order: int) -> "Segments":
        for _, ref in self.pieces:
            ref.require(order)
        for (_, before), (start, after) in zip(self.pieces, self.pieces[1:]):
            left, right = before.derivatives(start, order), after.derivatives(start, order)
            jump = np.abs(left - right)
            if np.any(jump > 1e-9 * (1 + np.abs(left))):
                k = int(np.argmax(jump > 1e-9 * (1 + np.abs(left))))
                raise OptionError(f"derivative {k} jumps by {jump[k]:.3g} at t = {start:g}; "
                                 f"the design needs {order} continuous derivatives",
                                 field="reference")
        return self

    def __str__(self) -> str:
        return "; ".join(f"from t={t:g}: {ref}" for t, ref in self.pieces)


def as_reference(value, names: dict | None = None) -> Reference:
    """A :class:`Reference` from a reference, a number or an expression text."""
    if isinstance(value, Reference):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Constant(float(value))
    return ExpressionReference(value, names)
