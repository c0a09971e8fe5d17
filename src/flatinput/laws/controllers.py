"""Discrete control laws: u[k] from the measured state and the reference derivatives.

:class:`FlatInputController` is the method of the seed paper (docs/method.md,
section 5): feedback linearisation v = y*_n + sum lambda_i (y*_i - y_i) with
y_i = Phi_i(x, u_0..u_{m-1}), or feedforward v = y*_n with the state placed on
the reference, followed by a discrete compensator.  Baseline controllers
(:mod:`flatinput.laws.baselines`) share the interface.
"""

from __future__ import annotations

from typing import Sequence

import math

import numpy as np
import sympy as sp

from .compensator_base import Compensator, Step
from ..errors import DesignError, OptionError
from ..program import python_functions
from ..program.compensation import OK
from ..program.prediction import advance, rk4
from ..program.shaped import refinement_steps, shaped_functions, shaping_offsets
from .search_pieces import search_namespace, undefined

__all__ = ["ControlLaw", "FlatInputController", "FeedbackController", "FeedforwardController",
           "ShapedFeedbackController", "SHAPED_OPTIONS", "shaping_offsets", "refinement_steps",
           "linear_demand", "feedback_demand", "preview_into"]


def with_defaults(law: str, options, defaults: dict) -> dict:
    """``options`` over ``defaults``; an OptionError names any unknown one of ``law``."""
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise OptionError(f"unknown {law} option(s) {', '.join(map(str, unknown))} (choose "
                         f"from {', '.join(defaults)})", field="controller_options")
    return {**defaults, **options}


def preview_into(preview: np.ndarray, reference, t: float, dt: float, n: int) -> None:
    """Fill ``preview`` with the rows a printed search or plan reads: row j holds y*,
    ..., y*^(n) at t + j dt (as many rows as it has room for)."""
    for j in range(len(preview) // (n + 1)):
        preview[j * (n + 1):(j + 1) * (n + 1)] = reference.derivatives(t + j * dt, n)


def linear_demand(gains, ref, y, order: int) -> float:
    """v = y*^(order) + sum_i lambda_i (y*_i - y_i): the linear error dynamics' demand."""
    return ref[order] + sum(l * (r - yi) for l, r, yi in zip(gains, ref, y))


def feedback_demand(model, compensator: Compensator, gains, x, history, ref):
    """The feedback law's (y, v): y_i = Phi_i(x, u_0..u_{m-1}) with the input
    derivatives from the compensator's ``history`` (u[k-1], ..., u[k-m]), and
    v = y*_n + sum lambda_i (y*_i - y_i).  One home for the controller here and
    the python-control one (:func:`flatinput.export.interop.to_control`)."""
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
    #: Engines that run the law: "python" (simulate), "numba" (compiled).
    #: A compensator may narrow the set further.
    engines = frozenset({"python"})
    #: Code exports that print the law ("c": :func:`flatinput.export.c_code.export_c`).
    exports: frozenset = frozenset()
    #: Whether it records the flat input u_f (baselines record 0).
    records_flat_input = False
    #: Whether it needs a flat input to exist (an observable drift): the flat-input
    #: laws do; NMPC and the baselines run on a design without one.
    needs_flat_input = True
    #: Whether it reads the reference ahead of time (NMPC's preview): the engine
    #: then calls :meth:`preview` with the reference before the first step.
    previews_reference = False
    #: Whether the law runs the internal dynamics forward (so that their stability at the
    #: reference matters and is warned about); stable inversion does not.
    integrates_internal_dynamics = True
    #: Whether it predicts over the zero-order hold (so that an internal mode fast
    #: against dt, if stable, is no warning): the sampled law does.
    predicts_over_hold = False
    #: Steps whose online solver did not report success (laws without one: 0).
    failures = 0

    @classmethod
    def design_reason(cls, design, target: str) -> str | None:
        """Why the engine ``target`` cannot run this law on ``design``, or None where it
        can (what the class's ``engines`` cannot say: it depends on the design)."""
        return None

    @classmethod
    def check_options(cls, options) -> dict:
        """``options`` with the defaults filled in; an OptionError names a bad one."""
        if options:
            raise OptionError(f"the {cls.name!r} controller takes no options (got "
                             f"{', '.join(map(str, options))})", field="controller_options")
        return {}

    @classmethod
    def loop_options(cls, options, dt: float, gains) -> dict:
        """:meth:`check_options` for a loop of period ``dt`` with ``gains`` (a law whose
        defaults depend on them says how)."""
        return cls.check_options(options)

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

    def applied(self, u: float) -> float:
        """The actuator's limits applied ``u`` instead of the last step's answer: a law
        with a memory of its inputs takes the applied one (no wind-up).  Returns 0.0."""
        if hasattr(self, "previous"):
            self.previous = float(u)
        return 0.0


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
    limits : sequence of float
        The actuator's (u_min, u_max, du_max): a root choice that predicts ranks the
        roots as the actuator applies them (``make_law`` passes the loop's).
    """

    #: The law ranks inputs as the actuator applies them (``make_law`` passes the limits).
    takes_limits = True

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 feedforward: bool = False, x0: Sequence[float] = (),
                 limits: Sequence[float] = (-math.inf, math.inf, math.inf)):
        self.model, self.comp, self.gains = model, compensator, list(gains)
        self.limits = np.array(limits, dtype=float)      # u_min, u_max, du_max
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
        return self._taken(self.comp.step(x, self.history, v, self.previous, self.limits), y,
                           v)

    def applied(self, u: float) -> float:
        """The compensator's history holds the applied input (see ControlLaw.applied)."""
        self.previous = float(u)
        if self.history:
            self.history[0] = float(u)
        return 0.0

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
    engines = frozenset({"python", "numba"})
    exports = frozenset({"c"})

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), limits: Sequence[float] = (-math.inf, math.inf,
                                                                      math.inf)):
        super().__init__(model, compensator, gains, u_init, feedforward=False, x0=x0,
                         limits=limits)


class FeedforwardController(FlatInputController):
    """Open loop: u_f* = Psi_uf(y*) through the compensator, the state placed on the reference."""

    name = "feedforward"
    uses_compensator = True
    records_flat_input = True
    uses_measurement = False
    engines = frozenset({"python", "numba"})
    exports = frozenset()

    @classmethod
    def design_reason(cls, design, target: str) -> str | None:
        if target != "python" and design.output_state_map is None:
            return ("the feedforward law places the state by the closed form x = X(y, u), "
                    "which this design lacks (the Python engine solves for it numerically)")
        return None

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), limits: Sequence[float] = (-math.inf, math.inf,
                                                                      math.inf)):
        super().__init__(model, compensator, gains, u_init, feedforward=True, x0=x0,
                         limits=limits)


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
    model (with ``filter_model``, the filter's model functions, and
    ``certainty_equivalence``: on the model at the filter's estimate of its
    constant, ``model_constant``), and the plain feedback law runs on from there
    for ``horizon`` samples, with the reference previewed. The candidate with the
    smallest sum of squared output errors (plus 1e-3 offset^2) wins. Then compass polls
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
    feasible later. On the public pendulum grid (docs/method.md), with ``lookahead``, it
    tracks 16/16 holds and 8/9 sines in the reference simulator, NMPC's count
    (``reproduce.run_grid(d, "lookahead", controller="shaped")``), and keeps
    NMPC's count when every case starts from x1(0) perturbed by up to 1e-4
    (``benchmarks/shaped_robustness.py``). Its C step takes 1.9 us median
    against NMPC's 2.2 ms (``benchmarks/shaped.py``).  ``refine=0`` is the
    search without polls, whose count flipped under such perturbations.  The
    search is the step program's (:mod:`flatinput.program.shaped`): this class
    runs it as Python, the compiled kernel and the C export
    (``export_c(..., controller="shaped")``) print it.
    Keep the horizon long: at 5 samples a hold that 20 samples settle diverges.
    With ``refine=3``, ``delta=0.5`` or ``horizon=15``, some holds stall near
    x3 = pi/2, u = 0, where the compensator admits too small a demand.
    """

    name = "shaped"
    previews_reference = True
    engines = frozenset({"python", "numba"})
    #: Where the filter estimates a model constant, the rollouts predict on its model.
    predicts_on_filter = True

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, SHAPED_OPTIONS)
        for key, value in merged.items():
            low, high = _SHAPED_BOUNDS[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (low <= value <= high):
                raise OptionError(f"shaped option {key} must be a number in [{low:g}, "
                                 f"{high:g}], got {value!r}", field="controller_options")
        for key in ("horizon", "substeps", "refine"):
            if merged[key] != int(merged[key]):
                raise OptionError(f"shaped option {key} must be a whole number, got "
                                 f"{merged[key]!r}", field="controller_options")
            merged[key] = int(merged[key])
        return merged

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), limits: Sequence[float] = (-math.inf, math.inf,
                                                                      math.inf),
                 filter_model: dict | None = None, **options):
        super().__init__(model, compensator, gains, u_init, x0=x0, limits=limits)
        self.options = self.check_options(options)
        self.lead = 0.0      # the offset that won the last search
        #: The filter's estimate of a model constant, set by the loop before each step
        #: (with ``filter_model``, the filter's model functions, the rollouts use it).
        self.model_constant = None
        n, degree = model.n, compensator.program_degree
        places = max(degree, 1)
        self._gains = np.array(self.gains, dtype=float)
        self._preview = np.empty((self.options["horizon"] + 1) * (n + 1))
        self._arrays = (np.empty(places), np.empty(places), np.empty(degree + 1),
                        np.empty(places))      # found, ranked, coeff, cand
        namespace = search_namespace(model, compensator, self.options["substeps"])
        self._estimated = filter_model is not None
        if self._estimated:
            ahead = advance(n, self.options["substeps"], "advance_estimated", True)
            printed = python_functions([rk4(n, "rk4_estimated", "rhs_estimated",
                                            [sp.Symbol("c")]), ahead], filter_model)
            namespace["advance_estimated"] = undefined(printed["advance_estimated"], n)
        self._search = python_functions(
            shaped_functions(n, compensator.m, degree, self.options,
                             compensator.root_choice == "lookahead", self._estimated),
            namespace)["shaped_step"]

    def step(self, t, x, ref):
        comp, n, dt = self.comp, self.model.n, self.comp.dt
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        preview_into(self._preview, self.previewed(), t, dt, n)
        constant = [self.model_constant] if self._estimated else []
        u, flag, self.lead = self._search(*x, *self.history[:comp.m], v, self.previous, dt,
                                          self._preview, self._gains, self.limits, self.lead,
                                          *self._arrays, *constant)
        # where every candidate failed, the plain law's step (with its message)
        step = (Step(float(u)) if flag == OK else
                comp.step(x, self.history, v, self.previous, self.limits))
        return self._taken(step, y, v)
