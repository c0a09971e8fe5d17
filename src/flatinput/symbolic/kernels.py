"""Numeric functions of a design for the sampled-data loop.

Generated once from the symbolic design (``math``-module code, fast on
scalars): the plant right-hand side (with its own parameter values), the
output derivatives Phi_0..Phi_n, the relative-degree coefficient and its
gradient, det Q and the domain inequalities.
"""

from __future__ import annotations

from functools import cached_property

import math
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np
import sympy as sp

from ..errors import OptionError
from ..support.memo import Derived
from .forms import input_symbol, output_symbol
from .printers import scalar_function
from ..program import python_functions, rk4_function
from ..program.prediction import advance, rk4, rounded, score, worst
from ..program.predictive import terminal_count

if TYPE_CHECKING:      # kernels sit below the design, which builds on them for its analyses
    from .design import FlatInputDesign

__all__ = ["NumericModel", "numeric_model", "kernel_expressions", "tangent_expressions",
           "tangent_constants", "scalar_function", "rk4_step"]

_NUMERIC_ERRORS = (ValueError, ZeroDivisionError, OverflowError)


def rk4_step(f: Callable, x: list, u: float, h: float) -> list:
    """One classical Runge-Kutta step of xdot = f(*x, u): the step program's
    (:func:`flatinput.program.rk4_function`), on floats or symbols."""
    return list(rk4_function(len(x))(f, *x, u, h))


def kernel_expressions(design) -> dict:
    """Expressions for the kernels: SymPy for ordinary models (fast ``math`` code),
    engine-native for large ones (no SymPy round trip; see FlatInputDesign.numeric_expressions)."""
    if design.is_large():
        return design.numeric_expressions()
    b = design.relative_degree_coefficient
    variables = [*design.system.states, input_symbol(0)]
    return {"output_derivatives": design.output_derivatives, "rd_coefficient": b,
            "rd_gradient": [sp.diff(b, v) for v in variables],
            "det_q": design.observability_det,
            "lie_n": design.drift_lie_derivative, "alpha": design.alpha}


def _rhs_tangent(system) -> list:
    """The right-hand side's Jacobian in (x, u), n rows of n + 1."""
    return [sp.diff(f, v) for f in system.dynamics for v in [*system.states, system.input]]


def tangent_expressions(design) -> dict:
    """What a plan is differentiated by (:func:`flatinput.program.predictive.plan_tangent`),
    by the name the step program calls it: ``rhs_tangent``, the right-hand side's
    Jacobian in (x, u), n rows of n + 1 (df_i/dx_0, ..., df_i/dx_{n-1}, df_i/du), a
    function of (x, u); ``output_nominal``, h(x), and ``output_gradient``, its gradient;
    ``terminal_nominal``, the output derivatives the input does not move,
    Phi_1..Phi_{r-1} (r the relative degree), and ``terminal_gradient``, their
    gradients row by row (the plan's terminal cost), functions of x."""
    system = design.system
    states = list(system.states)
    terminal = design.output_derivatives[1:1 + terminal_count(design.relative_degree)]
    return {"rhs_tangent": _rhs_tangent(system),
            "output_nominal": [system.output],
            "output_gradient": [sp.diff(system.output, v) for v in states],
            "terminal_nominal": list(terminal),
            "terminal_gradient": [sp.diff(e, v) for e in terminal for v in states]}


def tangent_constants(system) -> tuple:
    """The entries of :func:`tangent_expressions`'s ``rhs_tangent`` that are numbers
    in the model itself (its parameters kept as symbols, so that every engine and
    the C export, whose parameters are read at run time, agree), as floats; None
    for the others."""
    return tuple(float(e) if e.is_number else None for e in _rhs_tangent(system))


class NumericModel(Derived):
    """Scalar numeric kernels of a design.

    Parameters
    ----------
    design : FlatInputDesign
        The symbolic design (controller side uses nominal parameters).
    plant_parameters : mapping of str to float, optional
        Parameter values of the simulated plant where they differ from nominal.

    Raises
    ------
    OptionError
        If ``plant_parameters`` names an unknown parameter.
    """

    def __init__(self, design: FlatInputDesign, plant_parameters: Mapping | None = None):
        system = design.system
        self.design = design
        self.n, self.m, self.r = design.n, design.m, design.relative_degree
        nominal = system.nominal
        plant = dict(nominal)
        by_name = {s.name: s for s in system.parameters}
        for name, value in (plant_parameters or {}).items():
            if name not in by_name:
                raise OptionError(f"unknown parameter '{name}' (parameters: "
                                 f"{', '.join(by_name) or 'none'})", field="plant_parameters")
            plant[by_name[name]] = float(value)
        self.plant_parameters = {s.name: v for s, v in plant.items()}
        x, u = list(system.states), system.input
        us = [input_symbol(j) for j in range(self.m + 1)]
        # The right-hand sides stay unwrapped (called in every RK4 stage): their
        # callers name them in their own messages.
        self.plant_rhs = scalar_function(system.dynamics, [*x, u], plant)
        self.nominal_rhs = scalar_function(system.dynamics, [*x, u], nominal)
        self.plant_output = scalar_function([system.output], x, plant, "the output h(x)")
        pieces = kernel_expressions(design)
        xu0 = [*x, us[0]]
        self.rd_coefficient = scalar_function([pieces["rd_coefficient"], *pieces["rd_gradient"]],
                                              xu0, nominal)
        self.det_q = scalar_function([pieces["det_q"]], x, nominal, "det Q")
        inequalities = [rel.gts - rel.lts for rel in system.domain]
        self.domain_margins = (scalar_function(inequalities, x, plant, "the domain inequalities")
                               if inequalities else None)
        self.nominal_margins = (scalar_function(inequalities, x, nominal,
                                                "the domain inequalities")
                                if inequalities else None)
        self._advances: dict = {}
        self.flat_drift_alpha = scalar_function([pieces["lie_n"], pieces["alpha"]], x, nominal)
        self.phi_lower = scalar_function(pieces["output_derivatives"][: self.n],
                                         [*x, *us[: self.m]], nominal,
                                         f"Phi_0..Phi_{self.n - 1}")

    # The two closed-form inverses are derived on first use: solving phi(x) = y
    # symbolically takes seconds on a six-state model, and a compensator or a
    # compiled sweep does not need them.
    @cached_property
    def flat_io(self):
        """q and p_f of y_n = q(y) + p_f(y) u_f as one function of y, or None."""
        flat = self.design.io_flat
        ys = [output_symbol(k) for k in range(self.n)]
        return (scalar_function([flat.q, flat.p_f], ys, self.design.system.nominal,
                                "q and p_f of the flat I/O form") if flat else None)

    @cached_property
    def state_from_outputs(self):
        """x from y_0..y_{n-1} and u_0..u_{m-1} in closed form, or None."""
        state_map = self.design.output_state_map
        variables = [*(output_symbol(k) for k in range(self.n)),
                     *(input_symbol(j) for j in range(self.m))]
        return (scalar_function(state_map, variables, self.design.system.nominal)
                if state_map is not None else None)

    def flat_input(self, y, v: float, guess) -> tuple[float, list]:
        """u_f = (v - q(y)) / p_f(y), and the flat-input state xbar = phi^-1(y)."""
        if self.flat_io is not None:
            q, p_f = self.flat_io(*y)
            return (v - q) / p_f, guess
        xbar = self.design.ocf_inverse_numeric(y, guess)
        q, p_f = self.flat_drift_alpha(*xbar)
        return (v - q) / p_f, list(xbar)

    def estimate_state(self, y, lower, guess, tol: float = 1e-12) -> list:
        """x with Phi_k(x, u_0..u_{m-1}) = y_k for k < n (closed form, else Newton)."""
        if self.state_from_outputs is not None:
            return list(self.state_from_outputs(*y, *lower))
        x = np.array(guess, dtype=float)
        for _ in range(50):
            residual = np.array(self.phi_lower(*x, *lower)) - y
            if np.max(np.abs(residual)) <= tol * (1 + np.max(np.abs(y))):
                return list(x)
            jac = np.empty((self.n, self.n))
            for i in range(self.n):
                step = 1e-7 * (1 + abs(x[i]))
                shifted = x.copy()
                shifted[i] += step
                jac[:, i] = (np.array(self.phi_lower(*shifted, *lower)) - y - residual) / step
            x = x - np.linalg.lstsq(jac, residual, rcond=None)[0]
        raise ValueError("no state reproduces the reference derivatives (Newton failed)")

    def in_domain(self, x) -> bool:
        """Whether x satisfies every domain inequality (strictly)."""
        if self.domain_margins is None:
            return True
        try:
            return all(g > 0 for g in self.domain_margins(*x))
        except _NUMERIC_ERRORS:
            return False

    @cached_property
    def tangent(self) -> dict:
        """:func:`tangent_expressions` on the nominal model, as Python functions of
        scalars, each returning a sequence (``output_nominal``'s of one value)."""
        system = self.design.system
        return {name: scalar_function(exprs, [*system.states, *([system.input] if name ==
                                                                 "rhs_tangent" else [])],
                                      system.nominal)
                for name, exprs in tangent_expressions(self.design).items()}

    @cached_property
    def _predictions(self) -> dict:
        """The step program's predictions on the nominal model, as Python functions."""
        n, margins = self.n, len(self.design.system.domain)
        det_q = self.det_q
        return python_functions(
            [rk4(n), rounded(), worst(n, margins), score(n)],
            {"rhs_nominal": self.nominal_rhs, "det_q": lambda *x: det_q(*x)[0],
             "margins_nominal": self.nominal_margins})

    def lookahead_score(self, x, u: float, dt: float) -> float:
        """The lookahead's rank of holding u from x for dt: the smallest domain margin
        and signed det Q along the period (nominal RK4), by the tie rule; -inf when the
        prediction leaves the domain, crosses det Q = 0 or fails
        (:func:`flatinput.program.prediction.score`)."""
        try:
            return self._predictions["lookahead_score"](*x, u, dt)
        except _NUMERIC_ERRORS:
            return -math.inf

    def worst_margin(self, x, sign: float) -> float:
        """The smallest domain margin (nominal) and ``sign`` * det Q at x (``sign``: det
        Q's sign where a prediction started); -inf where x or any of them is not finite
        (:func:`flatinput.program.prediction.worst`)."""
        try:
            return self._predictions["worst"](*x, sign)
        except _NUMERIC_ERRORS:
            return -math.inf

    def advance(self, x, u: float, dt: float, substeps: int) -> tuple:
        """x after holding u for dt on the nominal model, in ``substeps`` RK4 steps
        (:func:`flatinput.program.prediction.advance`)."""
        return self.advance_function(substeps)(*x, u, dt)

    def advance_function(self, substeps: int) -> Callable:
        """:meth:`advance` for ``substeps`` as the printed ``advance(x_0, .., u, dt)``
        itself (a search calls it millions of times: no layer between)."""
        if substeps not in self._advances:
            self._advances[substeps] = python_functions(
                [advance(self.n, substeps)], {"rk4_nominal": self._predictions["rk4_nominal"]}
            )["advance"]
        return self._advances[substeps]

    def rounded(self, value: float) -> float:
        """The lookahead's tie rule (:func:`flatinput.program.prediction.rounded`)."""
        return self._predictions["rounded"](value)

    def singular_distance(self, x, u0: float) -> float:
        """First-order distance |b| / |grad b| of (x, u_0) to the set b = 0."""
        try:
            b, *grad = self.rd_coefficient(*x, u0)
        except _NUMERIC_ERRORS:
            return 0.0
        norm = math.sqrt(sum(g * g for g in grad))
        if norm == 0.0:
            return math.inf if b != 0 else 0.0
        return abs(b) / norm


def numeric_model(design: FlatInputDesign, plant_parameters: Mapping | None = None
                  ) -> NumericModel:
    """The :class:`NumericModel` of ``design`` for these plant parameters, built once."""
    return design.derived("numeric_model", tuple(sorted((plant_parameters or {}).items())),
                          lambda: NumericModel(design, plant_parameters))
