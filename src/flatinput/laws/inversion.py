"""Tracking through non-minimum-phase internal dynamics: stable-inversion feedforward
with time-varying LQR feedback along it.

The flat-input feedback integrates the compensator forward, which through an
unstable internal branch diverges.  This law never integrates it: the bounded
input u*(t) of :func:`flatinput.symbolic.stable_inversion.stable_inversion`
(solved once, before the run, over [0, t_final]) and its state x*(t) are the
feedforward, and the feedback is a discrete LQR along them:

    u[k] = ubar*_k - K_k (x_k - x*(t_k)),

with ubar*_k the mean of u* over the hold [t_k, t_k + dt] (a held input with the
same area, second order in dt) and K_k from the Riccati recursion on the
one-period map of the nominal model (RK4 over the hold, ``substeps`` steps)
linearised at (x*(t_k), ubar*_k).  The feedback acts on the whole state, so it
stabilises the plant around the trajectory without inverting its zeros.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from .compensator_base import Step
from .controllers import ControlLaw, with_defaults
from ..errors import DesignError, OptionError
from ..symbolic.printers import scalar_function
from ..symbolic.stable_inversion import StableInversion, stable_inversion

__all__ = ["InversionController", "INVERSION_OPTIONS"]

#: The options of :class:`InversionController` and their defaults.
INVERSION_OPTIONS: dict[str, float] = {
    "output_weight": 1.0,     # Q = output_weight c c^T + state_weight I (c = grad h at x*)
    "state_weight": 1e-3,
    "input_weight": 1e-4,     # R
    "substeps": 10,           # RK4 steps of the one-period map
}


class InversionController(ControlLaw):
    """Stable-inversion feedforward plus LQR feedback along it (module docstring)."""

    name = "inversion"
    previews_reference = True
    integrates_internal_dynamics = False
    exports = frozenset({"c"})
    #: The law is built for the run's whole horizon (``make_law`` passes ``t_final``).
    needs_t_final = True

    @classmethod
    def check_options(cls, options) -> dict:
        merged = with_defaults(cls.name, options, INVERSION_OPTIONS)
        for key in ("output_weight", "state_weight", "input_weight"):
            value = merged[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise OptionError(f"inversion option {key} must be a finite number >= 0, got "
                                  f"{value!r}", field="controller_options")
        if not merged["input_weight"] > 0:
            raise OptionError("inversion option input_weight must be positive",
                              field="controller_options")
        substeps = merged["substeps"]
        if isinstance(substeps, bool) or substeps != int(substeps) or not 1 <= substeps <= 1000:
            raise OptionError(f"inversion option substeps must be a whole number in [1, 1000], "
                              f"got {substeps!r}", field="controller_options")
        return {**merged, "substeps": int(substeps)}

    def __init__(self, model, dt: float, u_init: float, x0, poles=None, t_final: float = 0.0,
                 **options):
        self.options = self.check_options(options)
        design = model.design
        if design.output_state_map is None:
            raise DesignError("the inversion controller needs x* = X(y, u), the closed-form "
                              "output-state map, which this design does not have")
        self.model, self.dt, self.t_final = model, float(dt), float(t_final)
        system = design.system
        self._gradient = scalar_function([sp.diff(system.output, s) for s in system.states],
                                         list(system.states), system.nominal, "grad h")
        self.inversion: StableInversion | None = None

    def preview(self, reference) -> None:
        super().preview(reference)
        model, dt = self.model, self.dt
        inv = stable_inversion(model.design, reference, (0.0, self.t_final), preview=0.0,
                               post=0.0)
        samples = int(round(self.t_final / dt)) + 1
        times = dt * np.arange(samples)
        self.u_bar = np.array([inv.average(t, dt) for t in times])
        self.x_star = np.array([inv.state_at(t) for t in times])
        self.K = self._riccati(times)
        self.inversion = inv

    def _riccati(self, times: np.ndarray) -> np.ndarray:
        """K_k of the finite-horizon discrete LQR along (x*, ubar*), backward."""
        n, opts = self.model.n, self.options
        substeps = opts["substeps"]
        A, B, C = [], [], []
        for x, u in zip(self.x_star, self.u_bar):
            A_k, B_k = self._one_period_jacobians(x, u, substeps)
            A.append(A_k)
            B.append(B_k)
            C.append(np.array(self._gradient(*x), dtype=float))
        R = np.array([[opts["input_weight"]]])
        P = opts["output_weight"] * np.outer(C[-1], C[-1]) + opts["state_weight"] * np.eye(n)
        gains = np.zeros((len(times), n))
        for k in range(len(times) - 1, -1, -1):
            Q = opts["output_weight"] * np.outer(C[k], C[k]) + opts["state_weight"] * np.eye(n)
            BtP = B[k].T @ P
            K = np.linalg.solve(R + BtP @ B[k], BtP @ A[k])
            P = Q + A[k].T @ P @ (A[k] - B[k] @ K)
            P = 0.5 * (P + P.T)
            gains[k] = K[0]
        if not np.all(np.isfinite(gains)):
            raise DesignError("the inversion controller's LQR gains are not finite along the "
                              "trajectory (the one-period map's linearisation is undefined)")
        return gains

    def _one_period_jacobians(self, x, u, substeps):
        """Central differences of x -> advance(x, u, dt) (relative steps of 1e-6)."""
        model, n, dt = self.model, self.model.n, self.dt

        def advance(z, v):
            return np.array(model.advance(list(z), float(v), dt, substeps), dtype=float)

        A = np.empty((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = 1e-6 * (1.0 + abs(x[j]))
            A[:, j] = (advance(x + e, u) - advance(x - e, u)) / (2 * e[j])
        du = 1e-6 * (1.0 + abs(u))
        B = ((advance(x, u + du) - advance(x, u - du)) / (2 * du))[:, None]
        return A, B

    def step(self, t, x, ref):
        if self.inversion is None:
            self.previewed()         # raises: the reference was not given ahead
        k = min(int(round(t / self.dt)), len(self.u_bar) - 1)
        u = float(self.u_bar[k] - self.K[k] @ (np.asarray(x, dtype=float) - self.x_star[k]))
        if not math.isfinite(u):
            return Step(math.nan, False, message="inversion: the feedback input is not "
                                                 "finite"), 0.0
        return Step(u), 0.0
