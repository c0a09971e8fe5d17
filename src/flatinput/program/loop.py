"""The vocabulary of the sampled-data loop that every engine shares.

:class:`Status` is the one enumeration of run outcomes: engines store its
integer codes, results show its names.  The gains of the error dynamics and
the backward differences of the compensator history have their one home
here.  This module sits low in the package: it imports only the errors and
the metric names, so that every layer above may use it.
"""

from __future__ import annotations

import math
import numbers
from enum import IntEnum
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np

from ..errors import OptionError
from ..results.metrics import METRIC_NAMES

__all__ = ["Status", "STATUSES", "gains_from_poles", "backward_differences",
           "resolve_gains", "metric_selection", "noise_level", "noise_seed", "number",
           "numbers_list", "positive", "steps_per_period"]


class Status(IntEnum):
    """Outcome of a run: the integer code engines store, the name results show.

    Examples
    --------
    >>> Status.SINGULAR.label, Status.from_label("diverged").value
    ('singular', 3)
    """

    OK = 0            # the run completed
    LEFT_DOMAIN = 1   # the state crossed the design domain's boundary or det Q = 0
    SINGULAR = 2      # the compensator (or control law) had no solution
    DIVERGED = 3      # a state left the divergence bound or became non-finite
    FAILED = 4        # the engine raised inside the scenario; nothing of it was measured

    @property
    def label(self) -> str:
        """The name results and tables use: ``"ok"``, ``"left_domain"``, ..."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> "Status":
        return cls[label.upper()]

    @classmethod
    def labels(cls, codes) -> np.ndarray:
        """An object array of names from an array of codes."""
        return np.array(STATUSES, dtype=object)[np.asarray(codes, dtype=int)]


#: Status names in code order (the values of ``SimulationResult.status``).
STATUSES = tuple(s.label for s in Status)

def gains_from_poles(poles: Sequence[complex]) -> list[float]:
    """lambda_0..lambda_{n-1} of s^n + lambda_{n-1} s^{n-1} + ... + lambda_0 = prod (s - p_i).

    Examples
    --------
    >>> gains_from_poles([-1, -2])
    [2.0, 3.0]
    """
    coefficients = np.poly(np.asarray(poles, dtype=complex))
    if np.max(np.abs(coefficients.imag)) > 1e-9 * np.max(np.abs(coefficients)):
        raise OptionError("complex poles must come in conjugate pairs", field="poles")
    if np.any(np.asarray(poles, dtype=complex).real >= 0):
        raise OptionError("poles must lie in the open left half plane", field="poles")
    return [float(c) for c in coefficients.real[1:][::-1]]


def resolve_gains(n: int, gains: Sequence[float] | None = None,
                  poles: Sequence[complex] | None = None) -> tuple[float, ...]:
    """The n gains lambda_i from ``gains`` or ``poles`` (default: all poles at -1).

    The error dynamics e^(n) + lambda_{n-1} e^(n-1) + ... + lambda_0 e = 0 must be
    asymptotically stable: gains or poles that put a pole on or right of the
    imaginary axis are refused, naming it.

    Examples
    --------
    >>> resolve_gains(2, poles=[-1, -2])
    (2.0, 3.0)
    >>> resolve_gains(2, gains=[-2, 3])
    Traceback (most recent call last):
    ...
    flatinput.errors.OptionError: gains: the error dynamics s^2 + 3 s - 2 have a pole at 0.562 (real part >= 0): give gains whose polynomial is Hurwitz, or poles in the left half-plane
    """
    if gains is not None and poles is not None:
        raise OptionError("give gains or poles, not both", field="gains")
    lam = (numbers_list(gains, "gains") if gains is not None else
           gains_from_poles(poles if poles is not None else [-1.0] * n))
    if len(lam) != n:
        raise OptionError(f"{len(lam)} gains for n = {n}", field="gains")
    pole = _unstable_pole(tuple(lam))
    if pole is not None:
        terms = [f"s^{n}"] + [f"{'-' if c < 0 else '+'} {abs(c):g}" + (f" s^{j}" if j > 1 else
                                                                         " s" if j else "")
                              for j, c in zip(range(n - 1, -1, -1), lam[::-1]) if c]
        where = f"{pole.real:.3g}" if abs(pole.imag) < 1e-12 else f"{pole:.3g}"
        raise OptionError(f"the error dynamics {' '.join(terms)} have a pole at {where} (real "
                          "part >= 0): give gains whose polynomial is Hurwitz, or poles in the "
                          "left half-plane", field="gains" if gains is not None else "poles")
    return tuple(lam)


def error_poles(gains: Sequence[float]) -> list[complex]:
    """The roots of s^n + lambda_{n-1} s^{n-1} + ... + lambda_0, the error dynamics'
    poles of the gains lambda_0..lambda_{n-1} (the inverse of :func:`gains_from_poles`)."""
    return list(np.roots([1.0, *[float(g) for g in reversed(gains)]]))


@lru_cache(maxsize=256)
def _unstable_pole(gains: tuple):
    """A root of s^n + lambda_{n-1} s^{n-1} + ... + lambda_0 with real part >= 0, or
    None (remembered: a single compiled run takes less than the eigenvalue solve)."""
    return next((r for r in error_poles(gains) if not r.real < 0), None)


def backward_differences(values: Sequence, count: int, dt: float) -> list:
    """u_0, ..., u_{count-1} from (w[k], w[k-1], ...) by j-th backward differences / dt^j.

    Works on floats and on NumPy arrays alike (one home for every engine).

    Examples
    --------
    >>> backward_differences([3.0, 1.0, 0.0], 3, 0.5)
    [3.0, 4.0, 4.0]
    """
    out = []
    for j in range(count):
        total = sum((-1) ** i * math.comb(j, i) * values[i] for i in range(j + 1))
        out.append(total / dt**j)
    return out


def metric_selection(metrics) -> tuple:
    """Requested metric names, checked, in METRIC_NAMES order (None: all)."""
    if metrics is None:
        return METRIC_NAMES
    wanted = [metrics] if isinstance(metrics, str) else list(metrics)
    unknown = [m for m in wanted if m not in METRIC_NAMES]
    if unknown:
        raise OptionError(f"unknown metric(s) {', '.join(map(repr, unknown))}; choose from "
                         f"{', '.join(METRIC_NAMES)}", field="metrics")
    return tuple(m for m in METRIC_NAMES if m in wanted)


def steps_per_period(dt: float, h: float) -> int:
    """Integrator steps per controller period; an OptionError unless dt is a multiple of h."""
    count = round(dt / h)
    if count < 1 or abs(count * h - dt) > 1e-9 * dt:
        raise OptionError(f"dt = {dt} is not an integer multiple of h = {h}", field="dt")
    return count


def number(value, name: str, finite: bool = True) -> float:
    """``value`` as a float (finite unless ``finite`` is false; never NaN), else a
    OptionError naming ``name``: a real number (Python's or NumPy's), never a bool or
    a string read as one."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise OptionError(f"{name} must be a number, got {value!r}", field=name)
    value = float(value)
    if math.isnan(value) or (finite and math.isinf(value)):
        raise OptionError(f"{name} must be a {'finite ' if finite else ''}number, got {value}",
                          field=name)
    return value


def numbers_list(values, name: str, length: int | None = None) -> list[float]:
    """``values`` as a list of finite floats: a flat sequence or 1-D array of real
    numbers (of ``length`` entries where given), else an OptionError naming ``name``."""
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, (Sequence,
                                                                           np.ndarray)):
        raise OptionError(f"{name} must be a list of numbers, got {values!r}"[:200], field=name)
    if isinstance(values, np.ndarray) and values.ndim != 1:
        raise OptionError(f"{name} must be one row of numbers, got an array of shape "
                         f"{values.shape}", field=name)
    out = [number(v, f"{name}[{i}]") for i, v in enumerate(values)]
    if length is not None and len(out) != length:
        raise OptionError(f"{name} has {len(out)} values for {length}", field=name)
    return out


def noise_level(value) -> float:
    """A measurement-noise standard deviation: a number >= 0, else an OptionError."""
    try:
        level = float(value)
    except (TypeError, ValueError):
        level = math.nan
    if not (level >= 0 and math.isfinite(level)):
        raise OptionError(f"noise standard deviation must be a number >= 0, got {value!r}",
                         field="noise")
    return level


def noise_seed(value, field: str = "noise_seed") -> int:
    """A measurement-noise seed: a whole number in [0, 2^63), else an OptionError naming
    ``field`` (a sweep's scenario i draws from seed + i, a 64-bit word)."""
    if isinstance(value, bool) or not (
            isinstance(value, (int, np.integer)) or (isinstance(value, float)
                                                     and value.is_integer())) \
            or not 0 <= value < 2**63:
        raise OptionError(f"the noise seed must be a whole number in [0, 2**63), got "
                          f"{value!r}"[:200], field=field)
    return int(value)


def positive(value, name: str) -> float:
    """``value`` as a positive finite float, else an OptionError naming ``name``."""
    value = number(value, name)
    if not value > 0:
        raise OptionError(f"t_final, dt and h must be positive; {name} = {value}", field=name)
    return value
