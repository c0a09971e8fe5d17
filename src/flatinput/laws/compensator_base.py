"""What every discrete compensator is: :class:`Step`, the outcome of one step, and
:class:`Compensator`, the base class that declares where a rule runs and runs its
step through the step program (:mod:`flatinput.program.compensation`).

The rules themselves are in :mod:`flatinput.laws.compensators`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Sequence

import numpy as np

from ..program import python_functions
from ..program.actuator import actuator
from ..program.compensation import DEGRADED, NOT_FINITE, OK, compensator_functions
from ..program.loop import backward_differences
from ..program.roots import least_residual, real_roots_into
from ..symbolic.kernels import NumericModel

#: The actuator without limits.
_UNLIMITED = np.array([-math.inf, math.inf, math.inf])

__all__ = ["Step", "Compensator", "NUMERIC_ERRORS"]

#: What evaluating a step's expressions raises where they are undefined.
NUMERIC_ERRORS = (ValueError, ZeroDivisionError, OverflowError)


@dataclass(frozen=True)
class Step:
    """One compensator step: the input, or why there is none.

    Attributes
    ----------
    u : float
        u[k] (meaningful only when ``ok``).
    ok : bool
        False when the compensator equation has no solution.
    degraded : bool
        True when ``exact`` took a least-residual value instead of a root.
    message : str
        What went wrong, if anything.
    """

    u: float
    ok: bool = True
    degraded: bool = False
    message: str = ""


class Compensator:
    """Base class of the discrete compensators.

    Parameters
    ----------
    model : NumericModel
        Numeric kernels of the design.
    dt : float
        Controller period.
    """

    name = "base"
    #: Whether the compensator equation contains the feedback gains.
    needs_gains = False
    #: Engines that run it: "python" (simulate), "numba" (the compiled kernel); a
    #: design may still rule one out, see :meth:`unsupported`.
    engines = frozenset({"python", "numba"})
    #: Exports that cover it ("c"); :meth:`unsupported` says why where one does not.
    exports = frozenset({"c"})
    #: Among several real roots: the one "nearest" u[k-1], or by "lookahead" prediction.
    root_choice = "nearest"
    #: A step without a real root: "singular" (ends the run) or "least_residual".
    without_root = "singular"
    #: What it keeps between samples (the history lives in the controller).
    state = "the inputs u[k-1], ..., u[k-m]"
    #: Why an engine or export is not covered, by name (class-level reasons).
    reasons: dict = {}
    #: The compensator orders m its rule is written for (None: any).
    orders: frozenset | None = None

    # What a rule sets up, by its :attr:`solution` (the step program reads them):
    # "rule": the closed-form parts of the paper's rule, in x and u0;
    rule_exprs: list
    rule_args: list
    _parts: Callable
    # "polynomial": the coefficients of the equation in u[k], highest first;
    degree: int | None              # None where the equation is solved by Newton
    coefficient_exprs: list
    coefficient_args: list
    _coefficients: Callable | None
    # "newton": the residual g(w) = equation(w) - v and dg/dw.
    residual_exprs: list
    residual_args: list
    _residual: Callable
    #: The feedback gains, where :attr:`needs_gains`.
    gains: tuple[float, ...]

    def __init__(self, model: NumericModel, dt: float):
        self.model, self.dt, self.m = model, float(dt), model.m

    @property
    def solution(self) -> str:
        """How a step finds u[k]: ``"rule"`` (a closed-form rule), ``"polynomial"``
        (real roots of a polynomial in u[k]) or ``"newton"`` (safeguarded Newton)."""
        raise NotImplementedError

    @property
    def program_degree(self) -> int:
        """The degree in u[k] the step program solves: the polynomial's, 1 for a
        closed-form rule or Newton (one candidate)."""
        return self.degree or 1 if self.solution == "polynomial" else 1

    @classmethod
    def declared_reason(cls, target: str) -> str | None:
        """Why the class itself does not run on ``target``, or None where it declares it."""
        if target in cls.engines | cls.exports:
            return None
        return cls.reasons.get(target, f"the {cls.name} compensator does not run on {target!r}")

    def unsupported(self, target: str) -> str | None:
        """Why the engine or export ``target`` cannot run this compensator on this
        design, or None where it can."""
        declared = self.declared_reason(target)
        if declared:
            return declared
        if target == "c" and self.program_degree > 2:
            return (f"the C export solves compensator equations of degree <= 2 in u[k]; "
                    f"this one has degree {self.program_degree}")
        return None

    def lower_derivatives(self, history: Sequence[float]) -> list[float]:
        """u_0..u_{m-1} from the history (u[k-1], ..., u[k-m]), for Phi_i with i < n."""
        return backward_differences(history, self.m, self.dt)

    def step(self, x: Sequence[float], history: Sequence[float], v: float,
             previous: float | None = None,
             limits: Sequence[float] | np.ndarray | None = None) -> Step:
        """Choose u[k] for state x, history (u[k-1], ..., u[k-m]) and demand v.

        ``previous`` is u[k-1] (u_init at the first sample), where root choice and
        Newton start, also for m = 0 where the history is empty; None takes
        ``history[0]`` (0 when m = 0).  ``limits`` (u_min, u_max, du_max; default
        none) is the actuator a root choice that predicts ranks the roots through.
        """
        raise NotImplementedError

    def candidates(self, x, history, v, previous=None) -> list[float]:
        """Every u[k] the equation admits for demand v (the one :meth:`step` takes
        where there is a single solution; none where it has none)."""
        step = self.step(x, history, v, previous)
        return [step.u] if step.ok and math.isfinite(step.u) else []

    @cached_property
    def step_functions(self) -> dict:
        """The step program's ``candidates``, ``choose`` and ``compensate`` for this
        compensator (:mod:`flatinput.program.compensation`) as Python functions, and
        under ``"arrays"`` the work arrays (found, ranked, coeff) they fill."""
        n, m, model = self.model.n, self.m, self.model
        degree = self.program_degree
        pieces: dict
        if self.solution == "rule":
            pieces = {"paper_parts": self._parts}
        elif self.solution == "polynomial":
            pieces = {"coefficients": self._coefficients}
        else:
            pieces = {"residual": self._residual}
        functions = python_functions(
            compensator_functions(n, m, degree, self.solution, self.root_choice,
                                  self.without_root),
            {**pieces, "_real_roots": real_roots_into, "_least_residual": least_residual,
             "lookahead_score": lambda *a: model.lookahead_score(a[:n], a[n], a[n + 1]),
             "actuator": python_functions([actuator()])["actuator"]})
        places = max(degree, 1)
        return {**functions, "arrays": (np.empty(places), np.empty(places),
                                        np.empty(degree + 1))}

    def _printed_step(self, x, history, v, previous, limits=None) -> Step:
        """:meth:`step` by the step program (a rule or a polynomial)."""
        limits = _UNLIMITED if limits is None else np.asarray(limits, dtype=float)
        try:        # (Python floats: an overflow is inf, as in the kernel, and no warning)
            u, flag = self.step_functions["compensate"](*map(float, x), *map(float, history[:self.m]),
                                                  float(v), float(previous), self.dt,
                                                  *self.step_functions["arrays"], limits)
        except NUMERIC_ERRORS as exc:
            return Step(math.nan, False, message=f"compensator undefined ({exc})")
        if flag == OK:
            return Step(float(u))
        if flag == DEGRADED:
            return Step(float(u), True, degraded=True,
                        message="no real root: least residual taken")
        if self.solution == "rule":
            return Step(math.nan, False, message="paper rule: zero denominator or not finite")
        if self.solution == "newton":
            return Step(math.nan, False, message="compensator equation: Newton found no root")
        return Step(math.nan, False, message=("compensator coefficients are not finite"
                                              if flag == NOT_FINITE else
                                              "compensator equation has no real root"))

    def _printed_candidates(self, x, history, v, previous) -> list[float]:
        try:
            count = self.step_functions["candidates"](*map(float, x), *map(float, history[:self.m]),
                                                float(v), float(previous), self.dt,
                                                *self.step_functions["arrays"])
        except NUMERIC_ERRORS:
            return []
        return [float(u) for u in self.step_functions["arrays"][1][:max(count, 0)]]
