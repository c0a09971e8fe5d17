"""The predictive law: NMPC's cost over a horizon, planned by Gauss-Newton from the
flat-input law's own plan.

See :mod:`flatinput.program.predictive` for the plan; this module is its controller
for the Python engine (the printed step, run as Python; the compiled kernel prints the
same step).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .compensator_base import Compensator, Step
from .controllers import FeedbackController, feedback_demand, preview_into, with_defaults
from .search_pieces import search_namespace
from ..errors import OptionError
from ..program import python_functions
from ..program.compensation import NO_ROOT, OK
from ..program.loop import error_poles
from ..program.predictive import plan_arrays, plan_options, predictive_functions
from ..symbolic.kernels import tangent_constants

__all__ = ["PredictiveController", "PREDICTIVE_OPTIONS", "default_horizon", "FEWEST_SAMPLES"]

#: The options of :class:`PredictiveController` and their defaults (NMPC's cost:
#: its horizon, its input-rate weight relative to its output weight, its margin and
#: its prediction at dt / 2).
PREDICTIVE_OPTIONS: dict[str, float] = {
    "horizon": 20,                # samples planned; a loop's default: default_horizon
    "iterations": 10,             # Gauss-Newton steps a sample at most (most settle in 1-2)
    "first_iterations": 30,       # at the first sample, from the flat-input law's plan
    "input_rate_weight": 1e-5,    # of (u_j - u_{j-1})^2, the output error's weight 1
    "terminal_weight": 1.0,       # of the terminal cost (program/predictive.py), 0: none
    "domain_margin": 0.02,        # every predicted sample at least this inside the domain
    "substeps": 2,                # RK4 steps of the prediction over one period
}

#: Bounds of the whole-number options: the plan's matrices are horizon^2, and each
#: Gauss-Newton step is horizon + 6 rollouts (a sample's cost is bounded).
_COUNTS = {"horizon": (1, 200), "iterations": (0, 100), "first_iterations": (0, 1000),
           "substeps": (1, 1000)}


#: The fewest samples the default horizon plans (NMPC's default horizon): with poles
#: at -5 (0.2 s, 2 samples of 0.1 s) the pendulum's hold 0.3 from 0.2 is lost at
#: horizons 1 to 3 and kept at 5, 10 and 20, its seed sine settles at 3.9e-5, 5.3e-7,
#: 4.5e-8 at 2, 5 and 20.
FEWEST_SAMPLES = 20


def default_horizon(dt: float, gains) -> int:
    """The samples in one time constant of the designed error dynamics (the slowest
    pole of ``gains``, 1 / min |Re p|), rounded, at least :data:`FEWEST_SAMPLES` and
    at most 200: the plan covers the time the loop is designed to take, whatever
    ``dt``, so that its error falls with dt (a fixed count of samples plans half the
    time at dt / 2, and its error grows; docs/controllers.md).  The seed's gains 2, 6,
    4 at dt = 0.1: 22 (2.19 s), 44 at dt / 2; poles all at -1: 20, 40 at dt / 4.
    (Rounded, not raised: a k-fold pole's computed roots spread by about
    1e-16^(1/k).)"""
    slowest = min(-pole.real for pole in error_poles(gains))
    return int(min(max(round(1.0 / (slowest * dt)), FEWEST_SAMPLES), _COUNTS["horizon"][1]))


class PredictiveController(FeedbackController):
    """NMPC's tracking cost and a terminal cost, planned each sample by Gauss-Newton
    steps.

    The sampled law solves one period's equation, and on the seed's pendulum that
    equation has no root past a peak of y (an input held for one period lowers y''
    by at most dt^2 / (4 x1)) and pins the input at each zero of y*: it stalls from
    some starts and on the fast sines.  This law plans ``horizon`` periods of inputs
    against the reference as NMPC does (output error at the samples, the input's
    rate weighted by ``input_rate_weight``, every predicted sample at least
    ``domain_margin`` inside the domain; RK4, ``substeps`` steps a period), with a
    terminal cost on the output derivatives the input does not move
    (``terminal_weight``; :func:`~flatinput.program.predictive.terminal_scales`), by
    at most ``iterations`` Gauss-Newton steps a sample instead of an NLP solver, from the
    better of its last plan shifted and the continuous flat-input law's inputs along
    its own prediction: without that start the steps diverge from the README's
    sensor start.  The steps are projected on the actuator's [u_min, u_max].  Where
    no plan keeps the domain it takes the continuous law's input, counted degraded.

    Measured (docs/controllers.md): on the pendulum's public grid 16/16 holds and 8/9
    sines, each sine's settled RMS within 1.7x of NMPC's, 2.9e-8 on the README's seed
    sine (NMPC 2.1e-8), falling as dt^2.5 to dt^3.4 at the default horizon; every
    run of the README's hold map, where NMPC's cost alone lets 170 of 2,500 run away
    past its horizon; its exported C step 1/100 of NMPC's median step or less on the
    seven systems measured there.  The plan's Jacobian is its
    prediction's own derivative (the tangent-linear model through each RK4 stage),
    so that the kernel, the C step and this engine agree to rounding.
    """

    name = "predictive"
    previews_reference = True
    predicts_over_hold = True
    #: It plans, as NMPC does: the hold probes, which rerun the law to explain a
    #: failure, are not run for it (the reference's own limits are still said).
    integrates_internal_dynamics = False
    engines = frozenset({"python", "numba"})
    exports = frozenset({"c"})

    @classmethod
    def loop_options(cls, options, dt: float, gains) -> dict:
        """The options with ``horizon``, where not given, :func:`default_horizon`."""
        return cls.check_options({"horizon": default_horizon(dt, gains), **dict(options)})

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, PREDICTIVE_OPTIONS)
        checked: dict = {}
        for key, value in merged.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise OptionError(f"predictive option {key} must be a finite number, got "
                                  f"{value!r}", field="controller_options")
            if key in _COUNTS:
                low, high = _COUNTS[key]
                if value != int(value) or not low <= value <= high:
                    raise OptionError(f"predictive option {key} must be a whole number in "
                                      f"[{low}, {high}], got {value!r}",
                                      field="controller_options")
                checked[key] = int(value)
            elif value < 0:
                raise OptionError(f"predictive option {key} must be >= 0, got {value!r}",
                                  field="controller_options")
            else:
                checked[key] = float(value)
        return checked

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), limits: Sequence[float] = (-math.inf, math.inf,
                                                                      math.inf), **options):
        super().__init__(model, compensator, gains, u_init, x0=x0, limits=limits)
        self.options = self.check_options(options)
        n, horizon = model.n, self.options["horizon"]
        degree = compensator.program_degree
        places = max(degree, 1)
        self._work = (np.empty(places), np.empty(places), np.empty(degree + 1))
        #: The options the printed plan takes (with its count of terminal terms).
        self.plan_options = plan_options(self.options, model.design.relative_degree)
        self._plan = [np.empty(a.shape[0]) for a in plan_arrays(self.plan_options, n)]
        self._preview = np.empty((horizon + 1) * (n + 1))
        self._gains = np.asarray(self.gains, dtype=float)
        self._sample = 0
        namespace = search_namespace(model, compensator, self.options["substeps"],
                                     "advance_plan", plan=True)
        #: The printed plan's functions (program/predictive.py) as Python callables.
        self.functions = python_functions(predictive_functions(
            n, compensator.m, degree, self.plan_options, len(model.design.system.domain),
            compensator.root_choice == "lookahead", tangent_constants(model.design.system)),
            namespace)
        self._step = self.functions["plan_step"]

    def step(self, t, x, ref):
        comp, n, dt = self.comp, self.model.n, self.comp.dt
        preview_into(self._preview, self.previewed(), t, dt, n)
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        first = int(self._sample == 0)
        u, flag = self._step(*x, *self.history[:comp.m], v, self.previous, dt, self._preview,
                             self._gains, *self._work, self.limits, *self._plan, first)
        self._sample += 1
        if flag >= NO_ROOT:      # the plain law's failure, with its message
            return self._taken(comp.step(x, self.history, v, self.previous, self.limits), y,
                               v)
        return self._taken(Step(float(u), degraded=flag != OK), y, v)
