"""The sampled-data feedback law: the demand's equation solved over the hold.

See :mod:`flatinput.program.sampled` for the equation; this module is its
controller for the Python engine (the compiled kernel and the C export print the
same step).
"""

from __future__ import annotations

import math

from typing import Sequence

import numpy as np

from .compensator_base import Compensator, Step
from .controllers import FeedbackController, feedback_demand, with_defaults
from .search_pieces import search_namespace
from ..errors import OptionError
from ..program import python_functions
from ..program.compensation import NO_ROOT, OK
from ..program.sampled import ORDERS, interval_steps, sampled_coefficients, sampled_functions

__all__ = ["SampledFeedbackController", "SAMPLED_OPTIONS", "sampled_order"]

#: The options of :class:`SampledFeedbackController` and their defaults.
SAMPLED_OPTIONS: dict[str, float | str] = {
    "substeps": 10,     # RK4 steps of the prediction over one period (even)
    "order": "auto",    # of the held inputs' reading as period averages: 2, 3, 4 or "auto"
}


def sampled_order(design, options) -> int:
    """The order of the held inputs' reading: the option, or for ``"auto"`` 4 where the
    design shows its relative degree regular on the domain (b = dPhi_r/du_0 nonzero) and
    2 elsewhere, where the higher readings meet the singular set badly (the pendulum,
    order 3: an alternating input mode, steps without a root)."""
    order = options.get("order", "auto")
    if order != "auto":
        return int(order)
    return max(ORDERS) if design.relative_degree_singular_set.on_domain == "nonzero" else 2


class SampledFeedbackController(FeedbackController):
    """Feedback linearisation that accounts for the zero-order hold.

    The continuous law asks y^(n) = v at t_k and holds the input that answers it,
    so its tracking error is first order in dt (and large where the plant has a
    fast mode against dt).  This law chooses the held u[k] by what holding it
    does: the nominal model predicts the output's derivatives Phi_0..Phi_{n-1}
    along the period (RK4, ``substeps`` steps a period), and u[k] solves
    sigma(t_{k+1}) + beta_k = mu (sigma(t_k) + beta_{k-1}), where sigma is the
    output error filtered by the gains' poles but the fastest real one, p,
    mu = exp(p dt), and beta the curvature of sigma over the period (Simpson's
    composite rule over up to ten sub-intervals: on the Van de Vusse CSTR, whose
    internal mode is 2.5 / dt, three points left 9.4e-4, ten 1.9e-4).  Where
    Phi_i depends on the input (the compensator's part, m >= 1), the held inputs
    are read as period averages of a smooth input
    (:mod:`flatinput.program.sampled`).  The compensator's root (with its root
    choice) starts a secant iteration, so the branch stays the compensator's;
    where the iteration finds no root, the compensator's answer is taken and
    counted degraded.

    Measured (``benchmarks/sampled.py``, settled RMS error in the same loop):
    magnetic levitation at dt = 0.01 (m = 0), 8.9e-8 against 2.6e-3 for the
    continuous law and 1.1e-6 for NMPC, third order in dt; the DC motor (m = 1,
    relative degree regular: ``order`` 4 by default) 3.8e-8, 4.5e-8 with
    ``order=3``, 3.7e-6 with ``order=2`` (continuous law 1.1e-3, NMPC 1.1e-8);
    Slotine & Li's example 5.5e-7, 1.2e-6 with ``order=3`` (NMPC 7.2e-8); the
    seed's pendulum sine
    (relative degree singular at u = 0: ``order`` 2 by default) 1.9e-7
    (continuous law 3.8e-4, NMPC 2.1e-8).  There the third-order reading has an
    alternating input mode (with the state held, a perturbation grows 2.3 times
    a sample near t = 7.5 s of the seed sine) and steps where the equation has
    no root near the compensator's answer.
    """

    name = "sampled"
    previews_reference = True
    predicts_over_hold = True
    engines = frozenset({"python", "numba"})
    exports = frozenset({"c"})

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, SAMPLED_OPTIONS)
        substeps = merged["substeps"]
        if isinstance(substeps, bool) or not isinstance(substeps, (int, float)) \
                or substeps != int(substeps) or not 2 <= substeps <= 1000 or substeps % 2:
            raise OptionError(f"sampled option substeps must be an even whole number in "
                             f"[2, 1000], got {substeps!r}", field="controller_options")
        order = merged["order"]
        if order != "auto" and (isinstance(order, bool) or order not in ORDERS):
            raise OptionError(f"sampled option order must be 2, 3 or 4 (or auto), got "
                             f"{order!r}", field="controller_options")
        return {"substeps": int(substeps), "order": order if order == "auto" else int(order)}

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), limits: Sequence[float] = (-math.inf, math.inf,
                                                                      math.inf), **options):
        super().__init__(model, compensator, gains, u_init, x0=x0, limits=limits)
        self.options = self.check_options(options)
        self.beta = 0.0      # sigma's curvature over the last period
        order = sampled_order(model.design, self.options)
        self.older = [float(u_init)] * (order - 1 if model.m else 0)   # u[k-m-1], ...
        n = model.n
        degree = compensator.program_degree
        self._window = np.empty(3 * (n + 1))
        places = max(degree, 1)
        self._arrays = (np.empty(places), np.empty(places), np.empty(degree + 1))
        coefficients = sampled_coefficients(self.gains, compensator.dt)
        substeps = self.options["substeps"]
        self._step = python_functions(
            sampled_functions(n, compensator.m, degree, coefficients, order, substeps),
            search_namespace(model, compensator, interval_steps(substeps), "advance_sampled")
        )["sampled_step"]

    def step(self, t, x, ref):
        previewed = self.previewed()
        comp, n, dt = self.comp, self.model.n, self.comp.dt
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        for j in range(3):
            self._window[j * (n + 1):(j + 1) * (n + 1)] = previewed.derivatives(t + j * dt / 2, n)
        u, flag, self.beta = self._step(*x, *self.history[:comp.m], *self.older, v,
                                        self.previous, dt, self._window, self.beta,
                                        *self._arrays, self.limits)
        if flag >= NO_ROOT:      # the plain law's failure, with its message
            return self._taken(comp.step(x, self.history, v, self.previous, self.limits), y,
                               v)
        if self.older:
            self.older = [self.history[-1], *self.older[:-1]]
        return self._taken(Step(float(u), degraded=flag != OK), y, v)
