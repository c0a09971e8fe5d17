"""The sampled-data feedback law: the demand's equation solved over the hold.

See :mod:`flatinput.program.sampled` for the equation; this module is its
controller for the Python engine (the compiled kernel and the C export print the
same step).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .compensator_base import Compensator, Step
from .controllers import FeedbackController, feedback_demand, search_namespace, with_defaults
from ..errors import OptionError
from ..program import python_functions
from ..program.compensation import NO_ROOT, OK
from ..program.sampled import sampled_coefficients, sampled_functions

__all__ = ["SampledFeedbackController", "SAMPLED_OPTIONS"]

#: The options of :class:`SampledFeedbackController` and their defaults.
SAMPLED_OPTIONS: dict[str, float] = {
    "substeps": 10,     # RK4 steps of the prediction over one period (even)
}


class SampledFeedbackController(FeedbackController):
    """Feedback linearisation that accounts for the zero-order hold.

    The continuous law asks y^(n) = v at t_k and holds the input that answers it,
    so its tracking error is first order in dt (and large where the plant has a
    fast mode against dt).  This law chooses the held u[k] by what holding it
    does: the nominal model predicts the output's first r derivatives at
    t_k + dt/2 and t_{k+1} (RK4, ``substeps`` steps a period), and u[k] solves
    sigma(t_{k+1}) + beta_k = mu (sigma(t_k) + beta_{k-1}), where sigma is the
    output error filtered by the r - 1 slowest poles of the gains' error
    dynamics, mu = exp(p dt) for the next one, and beta the curvature of sigma
    over the period (:mod:`flatinput.program.sampled`).  The compensator's root
    (with its root choice) starts a secant iteration, so the branch stays the
    compensator's; where the iteration finds no root, the compensator's answer
    is taken and counted degraded.

    The error dynamics it follows are of order r (the output's relative degree):
    with m = n - r >= 1 the m fastest poles of the gains are not used, since the
    law does not differentiate the input.  On the textbook systems of
    ``benchmarks/sampled.py`` it tracks within a few times NMPC's settled error
    (magnetic levitation, dt = 0.01: 2e-7 against 2.6e-3 for the continuous law).
    """

    name = "sampled"
    previews_reference = True
    engines = frozenset({"python", "numba"})

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, SAMPLED_OPTIONS)
        substeps = merged["substeps"]
        if isinstance(substeps, bool) or not isinstance(substeps, (int, float)) \
                or substeps != int(substeps) or not 2 <= substeps <= 1000 or substeps % 2:
            raise OptionError(f"sampled option substeps must be an even whole number in "
                             f"[2, 1000], got {substeps!r}", field="controller_options")
        return {"substeps": int(substeps)}

    def __init__(self, model, compensator: Compensator, gains: Sequence[float], u_init: float,
                 x0: Sequence[float] = (), **options):
        super().__init__(model, compensator, gains, u_init, x0=x0)
        self.options = self.check_options(options)
        self.beta = 0.0      # sigma's curvature over the last period
        n, r = model.n, model.r
        degree = compensator.degree if compensator.solution == "polynomial" else 1
        self._window = np.empty(3 * (n + 1))
        places = max(degree, 1)
        self._arrays = (np.empty(places), np.empty(places), np.empty(degree + 1))
        coefficients = sampled_coefficients(self.gains, r, compensator.dt)
        self._step = python_functions(
            sampled_functions(n, compensator.m, r, degree, coefficients),
            search_namespace(model, compensator, self.options["substeps"] // 2))["sampled_step"]

    def step(self, t, x, ref):
        previewed = self.previewed()
        comp, n, dt = self.comp, self.model.n, self.comp.dt
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        for j in range(3):
            self._window[j * (n + 1):(j + 1) * (n + 1)] = previewed.derivatives(t + j * dt / 2, n)
        u, flag, self.beta = self._step(*x, *self.history[:comp.m], v, self.previous, dt,
                                        self._window, self.beta, *self._arrays)
        if flag >= NO_ROOT:      # the plain law's failure, with its message
            return self._taken(comp.step(x, self.history, v, self.previous), y, v)
        return self._taken(Step(float(u), degraded=flag != OK), y, v)
