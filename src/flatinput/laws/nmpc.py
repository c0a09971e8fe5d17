"""Nonlinear model predictive control: the optimisation-based baseline.

What a control engineer picks today for tracking on a non-flat plant, built from
the design's own model so that it runs in the same sampled-data loop as the
flat-input controllers (CasADi + IPOPT, the optional extra ``flatinput[nmpc]``):

* multiple shooting over the loop's zero-order hold: states X_0..X_N and inputs
  U_0..U_{N-1} are the unknowns, X_{k+1} = F(X_k, U_k) with F an RK4 prediction
  of the nominal model over one controller period (``prediction_step`` long
  substeps);
* cost sum_k ``output_weight`` (h(X_k) - y*(t + k dt))^2 +
  ``input_rate_weight`` (U_k - U_{k-1})^2, with the reference previewed from its
  own expression and U_{-1} the input applied last;
* the design domain as state constraints, each inequality g(x) > 0 held as
  g(X_k) >= ``domain_margin`` for k = 1..N; optional input bounds;
* warm starts: each solve starts from the previous solution shifted by one
  period.

Each step's solver wall time is recorded; a step where IPOPT does not report
success still applies its first input when finite (and is counted in
``solver_failures``), the usual practice; a step without a finite input stops
the run as ``singular``.
"""

from __future__ import annotations

import math
import time
from typing import Mapping

import numpy as np
import sympy as sp

from .compensator_base import Step
from .controllers import ControlLaw, with_defaults
from ..errors import DesignError, OptionError
from ..symbolic.kernels import rk4_step
from ..symbolic.printers import casadi_function
from .sensing import estimated_dynamics

__all__ = ["NonlinearMPC", "NMPC_OPTIONS"]

#: The options of :class:`NonlinearMPC` and their defaults.
NMPC_OPTIONS: dict[str, float | None] = {
    "horizon": 20,               # samples predicted (2 s at the seed's dt = 0.1)
    "output_weight": 100.0,
    "input_rate_weight": 1e-3,
    "prediction_step": None,     # RK4 substep of the prediction; default dt / 2
    "domain_margin": 0.02,
    "u_min": None,
    "u_max": None,
    "du_max": None,              # |U[k] - U[k-1]| <= du_max dt (the actuator's rate limit)
    "max_iter": 100,             # IPOPT iterations per sample
}


#: The longest prediction (samples) and the most RK4 substeps per period it takes:
#: the NLP grows with both, and a typo (horizon=1e9) must not exhaust the memory.
MAX_HORIZON = 1000
MAX_SUBSTEPS = 100


def _casadi():
    try:
        import casadi
    except ImportError:
        raise DesignError("the nmpc controller needs CasADi: pip install 'flatinput[nmpc]' "
                          "(or pip install casadi)") from None
    return casadi


def check_options(options: Mapping) -> dict:
    """The NMPC options with defaults filled in; an OptionError names a bad one."""
    merged = with_defaults("nmpc", options, NMPC_OPTIONS)
    for key, value in merged.items():
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise OptionError(f"nmpc option {key} must be a finite number, got {value!r}",
                             field="controller_options")
    for key, most in (("horizon", MAX_HORIZON), ("max_iter", 100_000)):
        if merged[key] != int(merged[key]) or not 1 <= merged[key] <= most:
            raise OptionError(f"nmpc option {key} must be a whole number from 1 to {most}",
                             field="controller_options")
    for key in ("output_weight", "input_rate_weight", "domain_margin"):
        if merged[key] < 0:
            raise OptionError(f"nmpc option {key} must be >= 0", field="controller_options")
    if merged["du_max"] is not None and merged["du_max"] <= 0:
        raise OptionError("nmpc option du_max must be positive", field="controller_options")
    if merged["prediction_step"] is not None and merged["prediction_step"] <= 0:
        raise OptionError("nmpc option prediction_step must be positive",
                         field="controller_options")
    return merged


class NonlinearMPC(ControlLaw):
    """Multiple-shooting NMPC with reference preview (see the module docstring).

    Parameters
    ----------
    model : NumericModel
    dt : float
        Controller period (the zero-order hold of the prediction).
    u_init : float
        The input applied before the first sample.
    x0 : sequence of float
        First guess of the predicted states.
    poles : ignored
        (The interface of the baselines.)
    filter_constant : tuple, optional
        The filter's estimated model constant
        (:func:`~flatinput.laws.sensing.estimated_constant`) to predict with
        (``certainty_equivalence``): a parameter of the NLP, ``model_constant`` at
        each step, which the loop sets.
    **options
        See :data:`NMPC_OPTIONS`.
    """

    name = "nmpc"
    previews_reference = True
    needs_flat_input = False

    @classmethod
    def check_options(cls, options) -> dict:
        return check_options(options)

    #: Where the filter estimates a model constant, the prediction uses its estimate.
    predicts_on_filter = True

    def __init__(self, model, dt: float, u_init: float, x0, poles=None,
                 filter_constant: tuple | None = None, **options):
        opts = check_options(options)
        substeps = max(1, round(dt / (opts["prediction_step"] or dt / 2)))
        if substeps > MAX_SUBSTEPS:
            raise OptionError(f"nmpc option prediction_step = {opts['prediction_step']:g} asks "
                             f"{substeps} RK4 steps per period; at most {MAX_SUBSTEPS} "
                             f"(prediction_step >= dt / {MAX_SUBSTEPS})",
                             field="controller_options")
        ca = _casadi()
        design = model.design
        system = design.system
        n, N = design.n, int(opts["horizon"])
        self.dt, self.horizon = dt, N
        states = list(system.states)
        # the filter's model constant (sensing.estimated_constant), a parameter of the NLP
        self.estimated = filter_constant is not None
        c = ca.SX.sym("c", int(self.estimated))         # (empty without one)
        if filter_constant is not None:
            value = sp.Symbol("_constant_")
            estimated = casadi_function(estimated_dynamics(system, filter_constant, value),
                                        [*states, system.input, value], system.nominal)

            def rhs(*a):
                return estimated(*a, c[0])
        else:
            rhs = casadi_function(system.dynamics, [*states, system.input], system.nominal)
        #: The filter's estimate of the constant, set by the loop before each step.
        self.model_constant = math.nan
        output = casadi_function([system.output], states, system.nominal)
        margins = casadi_function([r.gts - r.lts for r in system.domain], states,
                                  system.nominal) if system.domain else None

        x, u = ca.SX.sym("x", n), ca.SX.sym("u")
        z = [x[i] for i in range(n)]
        for _ in range(substeps):      # the simulator's RK4, on CasADi symbols
            z = rk4_step(rhs, z, u, dt / substeps)
        advance = ca.Function("advance", [x, u, c], [ca.vertcat(*z)])

        X = ca.SX.sym("X", n, N + 1)
        U = ca.SX.sym("U", N)
        x_now, u_last, y_ref = ca.SX.sym("x_now", n), ca.SX.sym("u_last"), ca.SX.sym("y_ref", N)
        cost, constraints, lower, upper = 0, [X[:, 0] - x_now], [0.0] * n, [0.0] * n
        previous = u_last
        for k in range(N):
            constraints.append(X[:, k + 1] - advance(X[:, k], U[k], c))
            lower += [0.0] * n
            upper += [0.0] * n
            y = output(*[X[i, k + 1] for i in range(n)])[0]
            cost += opts["output_weight"] * (y - y_ref[k]) ** 2
            cost += opts["input_rate_weight"] * (U[k] - previous) ** 2
            if opts["du_max"] is not None:
                constraints.append(U[k] - previous)
                lower.append(-opts["du_max"] * dt)
                upper.append(opts["du_max"] * dt)
            previous = U[k]
            if margins is not None:
                g = margins(*[X[i, k + 1] for i in range(n)])
                constraints.append(ca.vertcat(*g))
                lower += [opts["domain_margin"]] * len(g)
                upper += [math.inf] * len(g)
        nlp = {"x": ca.vertcat(ca.reshape(X, -1, 1), U), "p": ca.vertcat(x_now, u_last, y_ref, c),
               "f": cost, "g": ca.vertcat(*constraints)}
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, {
            "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.max_iter": int(opts["max_iter"])})
        self.lbg, self.ubg = np.array(lower), np.array(upper)
        u_low = -math.inf if opts["u_min"] is None else opts["u_min"]
        u_high = math.inf if opts["u_max"] is None else opts["u_max"]
        self.lbx = np.r_[np.full(n * (N + 1), -math.inf), np.full(N, u_low)]
        self.ubx = np.r_[np.full(n * (N + 1), math.inf), np.full(N, u_high)]
        self.n = n
        self.guess = np.r_[np.tile(np.asarray(x0, float), N + 1), np.full(N, float(u_init))]
        self.previous = float(u_init)
        self.step_times: list[float] = []
        self.failures = 0

    def step(self, t, x, ref):
        reference = self.previewed()
        N, n = self.horizon, self.n
        y_ref = [reference.derivatives(t + (k + 1) * self.dt, 0)[0] for k in range(N)]
        start = time.perf_counter()
        constant = [self.model_constant] if self.estimated else []
        solution = self.solver(x0=self.guess, p=np.r_[np.asarray(x, float), self.previous, y_ref,
                                                      constant],
                               lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        self.step_times.append(time.perf_counter() - start)
        success = bool(self.solver.stats()["success"])
        self.failures += not success
        w = np.asarray(solution["x"], dtype=float).ravel()
        u = float(w[n * (N + 1)])
        if not math.isfinite(u):
            return Step(math.nan, False, message="nmpc: the solver returned no finite input "
                                                 f"({self.solver.stats()['return_status']})")
        # Warm start: the plan shifted by one period, its last entries repeated.
        X = w[: n * (N + 1)].reshape(N + 1, n)
        U = w[n * (N + 1):]
        self.guess = np.r_[np.vstack([X[1:], X[-1:]]).ravel(), U[1:], U[-1:]]
        self.previous = u
        return Step(u), 0.0
