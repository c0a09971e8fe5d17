"""Discrete control laws: u[k] from the measured state and the reference derivatives.

:class:`FlatInputController` is the method of the seed paper (DESIGN.md
section 5): feedback linearisation v = y*_n + sum lambda_i (y*_i - y_i) with
y_i = Phi_i(x, u_0..u_{m-1}), or feedforward v = y*_n with the state placed on
the reference, followed by a discrete compensator.  Baseline controllers
(:mod:`flatinput.baselines`) share the interface.
"""

from __future__ import annotations

from typing import Sequence

import math

from .compensators import Compensator, Step
from .errors import DesignError, ModelError

__all__ = ["ControlLaw", "FlatInputController", "FeedbackController", "FeedforwardController",
           "linear_demand", "feedback_demand"]


def linear_demand(gains, ref, y, order: int) -> float:
    """v = y*^(order) + sum_i lambda_i (y*_i - y_i): the linear error dynamics' demand."""
    return ref[order] + sum(l * (r - yi) for l, r, yi in zip(gains, ref, y))


def feedback_demand(model, compensator: Compensator, gains, x, history, ref):
    """The feedback law's (y, v): y_i = Phi_i(x, u_0..u_{m-1}) with the input
    derivatives from the compensator's ``history`` (u[k-1], ..., u[k-m]), and
    v = y*_n + sum lambda_i (y*_i - y_i).  One home for the controller here and
    the python-control one (:func:`flatinput.interop.to_control`)."""
    lower = compensator.lower_derivatives(history)
    y = list(model.phi_lower(*x, *lower))
    return y, linear_demand(gains, ref, y, model.n)


class ControlLaw:
    """Interface of a discrete controller in the sampled-data loop.

    A law declares what it is, so that the engine choice, the CLI and the
    exports ask the class instead of keeping lists of names.
    """

    #: Whether the law reads the (possibly noisy) measured state.
    uses_measurement = True
    name = "law"
    #: Whether a discrete compensator turns its demand into u (and which one matters).
    uses_compensator = False
    #: Engines that run the law: "python" (simulate), "numpy" (batch), "numba" (compiled).
    #: A compensator may narrow the set further.
    engines = frozenset({"python"})
    #: Whether it records the flat input u_f (baselines record 0).
    records_flat_input = False
    #: Whether it reads the reference ahead of time (NMPC's preview): the engine
    #: then calls :meth:`preview` with the reference before the first step.
    previews_reference = False
    #: Steps whose online solver did not report success (laws without one: 0).
    failures = 0

    @classmethod
    def check_options(cls, options) -> dict:
        """``options`` with the defaults filled in; a ModelError names a bad one."""
        if options:
            raise ModelError(f"the {cls.name!r} controller takes no options (got "
                             f"{', '.join(map(str, options))})", field="controller_options")
        return {}

    def preview(self, reference) -> None:
        """Take the reference ahead of time (laws with ``previews_reference``)."""

    def step(self, t: float, x: Sequence[float], ref: Sequence[float]) -> tuple[Step, float]:
        """(u[k] as a :class:`Step`, the flat input u_f: 0.0 where the law has none,
        NaN where it is undefined)."""
        raise NotImplementedError


class FlatInputController(ControlLaw):
    """Flat-input tracking controller with a dynamic compensator.

    Parameters
    ----------
    model : NumericModel
    compensator : Compensator
    gains : sequence of float
        lambda_0..lambda_{n-1}.
    u_init : float
        u[-1] and earlier history.
    feedforward : bool
        Open loop: v = y*_n and x from the reference (ignores measurements).
    x0 : sequence of float
        Starting guess for the numeric state placement of feedforward.
    """

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 feedforward: bool = False, x0: Sequence[float] = ()):
        self.model, self.comp, self.gains = model, compensator, list(gains)
        self.feedforward = feedforward
        self.uses_measurement = not feedforward
        self.name = "feedforward" if feedforward else "feedback"
        self.history = [float(u_init)] * model.m
        self.previous = float(u_init)     # u[k-1], where root choice and Newton start
        self._xbar_guess = list(x0)
        self._state_guess = list(x0)

    def step(self, t, x, ref):
        n, model = self.model.n, self.model
        if self.feedforward:
            lower = self.comp.lower_derivatives(self.history)
            x = model.estimate_state(ref[:n], lower, self._state_guess)
            self._state_guess = x
            y, v = list(ref[:n]), ref[n]
        else:
            y, v = feedback_demand(model, self.comp, self.gains, x, self.history, ref)
        step = self.comp.step(x, self.history, v, self.previous)
        if step.ok:
            self.previous = step.u
            if model.m:
                self.history = [step.u, *self.history[:-1]]
        try:   # u_f is recorded, never needed: where it is undefined the run goes on
            u_f, self._xbar_guess = model.flat_input(y, v, self._xbar_guess)
        except (ValueError, ZeroDivisionError, OverflowError, DesignError):
            u_f = math.nan
        return step, u_f


class FeedbackController(FlatInputController):
    """Feedback linearisation with full state feedback and a discrete compensator."""

    name = "feedback"
    uses_compensator = True
    records_flat_input = True
    engines = frozenset({"python", "numpy", "numba"})

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = ()):
        super().__init__(model, compensator, gains, u_init, feedforward=False, x0=x0)


class FeedforwardController(FlatInputController):
    """Open loop: u_f* = Psi_uf(y*) through the compensator, the state placed on the reference."""

    name = "feedforward"
    uses_compensator = True
    records_flat_input = True
    uses_measurement = False
    engines = frozenset({"python", "numpy"})

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = ()):
        super().__init__(model, compensator, gains, u_init, feedforward=True, x0=x0)
