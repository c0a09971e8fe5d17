"""Baseline controllers a user would otherwise pick, in the same sampled-data loop.

* ``static`` - exact input-output linearisation of relative degree r: u solves
  Phi_r(x, u) = y*_r + sum_{i<r} lambda_i (y*_i - Phi_i(x)).  Singular where
  dPhi_r/du = 0 (pendulum: x1 = 0 or u = 0), and blind to the internal dynamics.
* ``approximate`` - approximate input-output linearisation (Hauser, Sastry and
  Kokotovic 1992): the input terms of Phi_k, k < n, are dropped, so the
  approximate system has relative degree n; u solves Phi~_n(x, u) = v.  For
  the ball and beam this drops 2 B r w u; for the pendulum x1 u^2.
* ``switched`` - ``static`` away from the singular set, ``approximate`` near
  it (|dPhi_r/du| below a threshold, with hysteresis, or where the static
  equation has no real solution), after Tomlin and Sastry's "switching
  through singularities".
* ``linear`` - LQR state feedback (Q = I, R = 1) on the Jacobian linearisation
  at the equilibrium of the first reference value; the set point x_e(y*(t)),
  u_e(y*(t)) follows the reference quasi-statically.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from .compensator_base import Step
from .controllers import ControlLaw, linear_demand
from ..symbolic.design import input_symbol
from ..errors import DesignError
from ..symbolic.printers import scalar_function
from ..program.roots import nearest_real_root
from ..program.loop import gains_from_poles

__all__ = ["make_baseline", "BASELINES", "StaticLinearization", "ApproximateLinearization",
           "SwitchedLinearization", "LinearStateFeedback"]

_NUMERIC_ERRORS = (ValueError, ZeroDivisionError, OverflowError)


class _PolynomialLaw(ControlLaw):
    """Solve poly(u) = v for the real u nearest the previous input."""

    needs_flat_input = False

    def __init__(self, model, top, lower, order, u_init, poles):
        design = model.design
        system = design.system
        x, u = list(system.states), system.input
        top = sp.sympify(top).subs(input_symbol(0), u)
        try:
            poly = sp.Poly(sp.expand(top), u)
        except sp.PolynomialError:
            raise DesignError(f"the {self.name} baseline needs its top derivative polynomial "
                              "in the input") from None
        if poly.degree() < 1:
            raise DesignError(f"the {self.name} baseline does not apply: the input does not "
                              f"appear in derivative {order} of the output")
        self.order = order
        self.gains = gains_from_poles(poles if poles is not None else [-1.0] * order)
        if len(self.gains) != order:
            raise DesignError(f"the {self.name} baseline needs {order} poles")
        self.coefficients = scalar_function(poly.all_coeffs(), x, system.nominal)
        self.lower = scalar_function(lower, x, system.nominal)
        self.previous = float(u_init)

    def demand(self, x, ref) -> float:
        y = self.lower(*x)
        return linear_demand(self.gains, ref, y, self.order)

    def solve(self, x, v) -> Step:
        try:
            c = np.array(self.coefficients(*x), dtype=float)
        except _NUMERIC_ERRORS as exc:
            return Step(math.nan, False, message=f"{self.name} law undefined ({exc})")
        c[-1] -= v
        if not np.all(np.isfinite(c)):
            return Step(math.nan, False, message=f"{self.name} law: coefficients not finite")
        value, found = nearest_real_root(c[None], np.array([self.previous]))
        if not found[0]:
            return Step(math.nan, False, message=f"{self.name} law: no real input solves the "
                                                 "linearising equation (decoupling term vanishes)")
        self.previous = float(value[0])
        return Step(self.previous)

    def step(self, t, x, ref):
        return self.solve(x, self.demand(x, ref)), 0.0


class StaticLinearization(_PolynomialLaw):
    """Exact input-output linearisation of relative degree r."""

    name = "static"

    def __init__(self, model, dt, u_init, x0, poles=None):
        d = model.design
        r = d.relative_degree
        super().__init__(model, d.output_derivatives[r], d.output_derivatives[:r], r, u_init,
                         poles)


def approximate_derivatives(design) -> list[sp.Expr]:
    """Phi~_0..Phi~_n: output derivatives with the input terms of orders < n dropped."""
    system = design.system
    u = system.input
    current = system.output
    out = [current]
    for k in range(1, design.n + 1):
        current = sp.Add(*(sp.diff(current, xi) * fi
                           for xi, fi in zip(system.states, system.dynamics)))
        if k < design.n:
            current = current.subs(u, 0)
        out.append(current)
    return out


class ApproximateLinearization(_PolynomialLaw):
    """Hauser-Sastry-Kokotovic approximate linearisation (relative degree n)."""

    name = "approximate"

    def __init__(self, model, dt, u_init, x0, poles=None):
        phis = approximate_derivatives(model.design)
        super().__init__(model, phis[-1], phis[:-1], model.design.n, u_init, poles)


class SwitchedLinearization(ControlLaw):
    """``static`` away from the singular set, ``approximate`` near it (hysteresis).

    Parameters
    ----------
    threshold : float
        Switch to ``approximate`` when |dPhi_r/du_0| at the previous input drops
        below ``threshold``; back to ``static`` above twice that.
    """

    name = "switched"
    needs_flat_input = False

    def __init__(self, model, dt, u_init, x0, poles=None, threshold: float = 0.1):
        self.static = StaticLinearization(model, dt, u_init, x0, poles)
        self.approximate = ApproximateLinearization(model, dt, u_init, x0, poles)
        d = model.design
        self.coefficient = scalar_function([d.relative_degree_coefficient],
                                           [*d.system.states, input_symbol(0)], d.system.nominal)
        self.threshold = threshold
        self.mode: StaticLinearization | ApproximateLinearization = self.approximate
        self.switches = 0

    def step(self, t, x, ref):
        previous = self.mode.previous
        try:
            size = abs(self.coefficient(*x, previous)[0])
        except _NUMERIC_ERRORS:
            size = 0.0
        wanted = (self.static if size > 2 * self.threshold else
                  self.approximate if size < self.threshold else self.mode)
        if wanted is not self.mode:
            self.switches += 1
            wanted.previous = previous
            self.mode = wanted
        step = self.mode.solve(x, self.mode.demand(x, ref))
        if not step.ok and self.mode is self.static:   # static law ill-posed here: switch
            self.switches += 1
            self.approximate.previous = previous
            self.mode = self.approximate
            step = self.mode.solve(x, self.mode.demand(x, ref))
        if step.ok:
            self.static.previous = self.approximate.previous = step.u
        return step, 0.0


class LinearStateFeedback(ControlLaw):
    """LQR on the Jacobian linearisation at an equilibrium, set point from y*(t)."""

    name = "linear"
    needs_flat_input = False

    def __init__(self, model, dt, u_init, x0, poles=None):
        from scipy.linalg import solve_continuous_are

        d = model.design
        system = d.system
        x, u = list(system.states), system.input
        self.n = d.n
        residual = [system.output, *system.dynamics]
        unknowns = [*x, u]
        jac = sp.Matrix(residual).jacobian(unknowns)
        self.residual = scalar_function(residual, unknowns, system.nominal)
        self.jacobian = scalar_function(list(jac), unknowns, system.nominal)
        self.guess = np.array([*x0, u_init], dtype=float)
        self.K = None
        self._care = solve_continuous_are

    def equilibrium(self, y: float) -> np.ndarray:
        z = self.guess.copy()
        for _ in range(50):
            r = np.array(self.residual(*z), dtype=float)
            r[0] -= y
            if np.max(np.abs(r)) < 1e-12:
                self.guess = z
                return z
            J = np.array(self.jacobian(*z), dtype=float).reshape(self.n + 1, self.n + 1)
            z = z - np.linalg.lstsq(J, r, rcond=None)[0]
        raise DesignError(f"linear baseline: no equilibrium with y = {y:g}")

    def step(self, t, x, ref):
        z = self.equilibrium(ref[0])
        if self.K is None:
            J = np.array(self.jacobian(*z), dtype=float).reshape(self.n + 1, self.n + 1)
            A, B = J[1:, :-1], J[1:, -1:]
            P = self._care(A, B, np.eye(self.n), np.eye(1))
            self.K = (B.T @ P)[0]
        u = float(z[-1] - self.K @ (np.asarray(x) - z[:-1]))
        return Step(u), 0.0


BASELINES = {"static": StaticLinearization, "approximate": ApproximateLinearization,
             "switched": SwitchedLinearization, "linear": LinearStateFeedback}


def make_baseline(name, model, dt, u_init, x0, poles=None) -> ControlLaw:
    """The baseline controller called ``name`` (one of :data:`BASELINES`)."""
    return BASELINES[name](model, dt, u_init, x0, poles)
