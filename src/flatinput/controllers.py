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
           "ShapedFeedbackController", "SHAPED_OPTIONS", "shaping_offsets", "refinement_steps",
           "linear_demand", "feedback_demand"]


def with_defaults(law: str, options, defaults: dict) -> dict:
    """``options`` over ``defaults``; a ModelError names any unknown one of ``law``."""
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ModelError(f"unknown {law} option(s) {', '.join(map(str, unknown))} (choose "
                         f"from {', '.join(defaults)})", field="controller_options")
    return {**defaults, **options}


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
    #: Code exports that print the law ("c": :func:`flatinput.export_c.export_c`).
    exports: frozenset = frozenset()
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

    #: The reference given to :meth:`preview` (laws with ``previews_reference``).
    reference = None

    def preview(self, reference) -> None:
        """Take the reference ahead of time (laws with ``previews_reference``)."""
        self.reference = reference

    def previewed(self):
        """The reference given to :meth:`preview`; a DesignError before it."""
        if self.reference is None:
            raise DesignError(f"the {self.name} controller needs the reference ahead "
                              "(preview())")
        return self.reference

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
        return self._taken(self.comp.step(x, self.history, v, self.previous), y, v)

    def _taken(self, step: Step, y, v: float) -> tuple[Step, float]:
        """Apply ``step`` (history and u[k-1] move on where it is ok) and record the
        flat input of the demand (y, v) it answered."""
        if step.ok:
            self.previous = step.u
            if self.model.m:
                self.history = [step.u, *self.history[:-1]]
        try:   # u_f is recorded, never needed: where it is undefined the run goes on
            u_f, self._xbar_guess = self.model.flat_input(y, v, self._xbar_guess)
        except (ValueError, ZeroDivisionError, OverflowError, DesignError):
            u_f = math.nan
        return step, u_f


class FeedbackController(FlatInputController):
    """Feedback linearisation with full state feedback and a discrete compensator."""

    name = "feedback"
    uses_compensator = True
    records_flat_input = True
    engines = frozenset({"python", "numpy", "numba"})
    exports = frozenset({"c"})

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
    exports = frozenset()

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = ()):
        super().__init__(model, compensator, gains, u_init, feedforward=True, x0=x0)


#: The options of :class:`ShapedFeedbackController` and their defaults.
SHAPED_OPTIONS: dict[str, float] = {
    "horizon": 20,          # samples each candidate is rolled out (2 s at dt = 0.1)
    "delta": 1.0,           # demand offsets tried: 0, +-delta, +-3 delta
    "substeps": 1,          # RK4 steps per period in the rollout
    "domain_margin": 0.02,  # a rollout fails nearer than this to the domain's boundary
    "root_margin": 0.5,     # in a rollout the far root is tried only nearer than this
    "refine": 2,            # compass polls around the winning offset (delta/2, delta/4, ...)
}

#: The bounds of the options: a typo (horizon=1e9) must not stall a run.
_SHAPED_BOUNDS = {"horizon": (1, 1000), "delta": (0.0, 1e6), "substeps": (1, 100),
                  "domain_margin": (0.0, 1e6), "root_margin": (0.0, 1e300),
                  "refine": (0, 30)}


class ShapedFeedbackController(FeedbackController):
    """Feedback linearisation whose demand is shaped by a short rollout search.

    At each sample the demand v of the feedback law gets an offset: first the
    one that won the last sample, then 0, +-delta and +-3 delta. Every u[k] that
    the compensator's equation admits for each offset is held on the nominal
    model, and the plain feedback law runs on from there for ``horizon``
    samples, with the reference previewed. The candidate with the smallest sum
    of squared output errors (plus 1e-3 offset^2) wins. Then compass polls
    around the winning offset, at +-delta/2, +-delta/4, ... (``refine`` of
    them): the step halves after a poll that finds nothing better, and a
    success ends them, since the next sample starts from it. A rollout that
    comes within ``domain_margin`` of the domain's boundary, crosses det Q = 0,
    or finds no input scores infinite. Where every candidate fails, the plain
    step is taken.

    Inside a rollout, a ``lookahead`` compensator chooses among its real roots
    by the rollout's own one-period prediction (the larger margin at the end of
    the period, the nearer to u[k-1] on a tie), not by its ten-sub-step one: the
    predicted state of the root taken is the rollout's next state.  The far
    root is predicted only where the nearest one ends the period within
    ``root_margin`` of the domain's boundary (or of det Q = 0), so that a
    sample away from the boundary costs one model step.  A rollout stops as
    soon as its partial cost can no longer win (the costs only grow), which
    changes no choice.

    The search trades a little tracking now for an internal state that stays
    feasible later. On DESIGN.md's public pendulum grid, with ``lookahead``, it
    tracks 16/16 holds and 8/9 sines in the reference simulator, NMPC's count
    (``reproduce.run_grid(d, "lookahead", controller="shaped")``), and keeps
    NMPC's count when every case starts from x1(0) perturbed by up to 1e-4
    (``benchmarks/shaped_robustness.py``). Its C step takes 1.9 us median
    against NMPC's 2.2 ms (``benchmarks/shaped.py``).  ``refine=0`` is the
    search without polls, whose count flipped under such perturbations.  The
    compiled kernel (:func:`flatinput.kernel_loop.shaped_source`) and the C
    export (``export_c(..., controller="shaped")``) print the same search.
    Keep the horizon long: at 5 samples a hold that 20 samples settle diverges.
    With ``refine=3``, ``delta=0.5`` or ``horizon=15``, some holds stall near
    x3 = pi/2, u = 0, where the compensator admits too small a demand.
    """

    name = "shaped"
    previews_reference = True
    engines = frozenset({"python", "numba"})

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, SHAPED_OPTIONS)
        for key, value in merged.items():
            low, high = _SHAPED_BOUNDS[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (low <= value <= high):
                raise ModelError(f"shaped option {key} must be a number in [{low:g}, "
                                 f"{high:g}], got {value!r}", field="controller_options")
        for key in ("horizon", "substeps", "refine"):
            if merged[key] != int(merged[key]):
                raise ModelError(f"shaped option {key} must be a whole number, got "
                                 f"{merged[key]!r}", field="controller_options")
            merged[key] = int(merged[key])
        return merged

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), **options):
        super().__init__(model, compensator, gains, u_init, x0=x0)
        self.options = self.check_options(options)
        self.offsets = shaping_offsets(self.options["delta"])
        self.steps = refinement_steps(self.options["delta"], self.options["refine"])
        self.lead = 0.0      # the offset that won the last search

    def step(self, t, x, ref):
        self.previewed()
        comp = self.comp
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        best, chosen = math.inf, None

        def wins(offset: float) -> bool:
            """Roll out each u[k] that the demand v + offset admits: whether one is the
            best so far (its rollouts stop once they cannot be)."""
            nonlocal best, chosen
            penalty = 1e-3 * offset * offset
            won = False
            for u in comp.candidates(x, self.history, v + offset, self.previous):
                score = self._rollout(t, x, u, best - penalty) + penalty
                if score < best:
                    best, chosen, won = score, u, True
            return won

        # the offset that won the last sample first: its score bounds the others sooner
        centre = self.lead
        wins(centre)
        for offset in self.offsets:
            if offset != self.lead and wins(offset):
                centre = offset
        if chosen is not None:
            # compass polls around the winner: the step halves after a poll that fails,
            # and a success ends them (the next sample starts from it)
            for step in self.steps:
                moved = None
                for offset in (centre - step, centre + step):
                    if wins(offset):
                        moved = offset
                if moved is not None:
                    centre = moved
                    break
        self.lead = centre if chosen is not None else 0.0
        # where every candidate fails, the plain law's step
        step = comp.step(x, self.history, v, self.previous) if chosen is None else Step(chosen)
        return self._taken(step, y, v)

    def _advance(self, x, u):
        """x after holding u for one period on the nominal model."""
        return self.model.advance(x, u, self.comp.dt, self.options["substeps"])

    def _rollout(self, t, x, u, bound: float) -> float:
        """Squared output errors of the plain law from x after holding u; inf as soon
        as they reach ``bound``, or where the rollout fails."""
        model, comp, dt = self.model, self.comp, self.comp.dt
        n, margin, horizon = model.n, self.options["domain_margin"], self.options["horizon"]
        root_margin = self.options["root_margin"]
        lookahead = comp.root_choice == "lookahead"
        history, previous = list(self.history), u
        cost = 0.0
        if not bound > 0.0:                  # the costs start at 0: this cannot win
            return math.inf
        try:
            sign = math.copysign(1.0, model.det_q(*x)[0])
            x = self._advance(x, u)
            here = model.worst_margin(x, sign)
            for j in range(horizon):
                if here <= margin:
                    return math.inf
                if model.m:
                    history = [u, *history[:-1]]
                r = self.previewed().derivatives(t + (j + 1) * dt, n)
                y, demand = feedback_demand(model, comp, self.gains, x, history, r)
                cost += (r[0] - y[0]) ** 2
                if not cost < bound:         # cannot win any more (or not finite)
                    return math.inf
                if j == horizon - 1:
                    break
                roots = comp.candidates(x, history, demand, previous)
                if not roots:                # no real root: the compensator's own answer
                    step = comp.step(x, history, demand, previous)
                    if not step.ok or not math.isfinite(step.u):
                        return math.inf
                    roots = [step.u]
                # roots come nearest first; the margin of the state taken is the next
                # sample's check
                u_next, x_next = roots[0], self._advance(x, roots[0])
                here = model.worst_margin(x_next, sign)
                if lookahead and here < root_margin:
                    for root in roots[1:]:   # the larger margin (rounded as the engines do)
                        other = self._advance(x, root)
                        there = model.worst_margin(other, sign)
                        if model.rounded(there) > model.rounded(here):
                            u_next, x_next, here = root, other, there
                previous = u = u_next
                x = x_next
        except (ValueError, ZeroDivisionError, OverflowError):
            return math.inf
        return cost


def shaping_offsets(delta: float) -> tuple[float, ...]:
    """The demand offsets the shaped search tries, in its order: 0, -delta, delta,
    -3 delta, 3 delta (only 0 when delta = 0)."""
    delta = float(delta)
    return (0.0, -delta, delta, -3 * delta, 3 * delta) if delta else (0.0,)


def refinement_steps(delta: float, refine: int) -> tuple[float, ...]:
    """The steps of the shaped search's refinement around its winning offset: delta/2,
    delta/4, ... (``refine`` of them; none when delta = 0)."""
    delta = float(delta)
    return tuple(delta / 2 ** (i + 1) for i in range(int(refine))) if delta else ()
