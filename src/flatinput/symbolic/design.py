"""The symbolic flat-input design of docs/method.md, sections 1-4.

:func:`design` checks observability of the drift, builds the flat input vector
field, derives both input-output representations and the dynamic
compensator.  Checks that decide whether the method applies run at once (and
raise); the readable SymPy forms are computed on first access and cached.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Sequence

import numpy as np
import sympy as sp

from ..errors import (AlphaError, DesignError, InputError, InputNotEffectiveError, OptionError,
                      UnobservableError, capped)
from ..model.expressions import parse_expression
from .internal import InternalDynamics, analyze
from .stable_inversion import StableInversion, stable_inversion
from ..model.numeric import sample_domain
from ..support.budget import symbolic_deadline
from .calculus import Engine, is_small, tidy
from .forms import (U_F, FlatInputSystem, FlatIO, Note, OriginalIO, ZeroSet, input_symbol,
                    output_symbol)
from .report import design_to_dict, design_to_latex, design_to_markdown, design_to_text
from .report_html import design_to_html, design_to_html_fragment
from ..model.system import System, load_model
from .io_forms import InputOutputForms
from ..support.memo import Derived

_LARGE = 3000   # nodes; a design keeps the engine's form of larger expressions for printing

__all__ = ["design", "FlatInputDesign", "FlatIO", "OriginalIO", "FlatInputSystem",
           "ZeroSet", "output_symbol", "input_symbol", "U_F"]

@dataclass(frozen=True)
class DesignRecipe:
    """The arguments of :func:`design`: enough to rebuild the same design elsewhere."""

    system: System
    alpha: str | None = None
    backend: str = "auto"
    samples: int = 48
    seed: int = 0
    require_flat_input: bool = True

    def build(self) -> "FlatInputDesign":
        """The design this recipe describes."""
        return design(self.system, self.alpha, self.backend, self.samples, self.seed,
                      self.require_flat_input)

    @cached_property
    def _text(self) -> str:     # printing the expressions costs about a millisecond
        return repr([self.system.source, repr(self.system.dynamics), repr(self.system.output),
                     repr(self.system.drift), self.alpha, self.backend, self.samples,
                     self.seed, self.system.u_min, self.system.u_max, self.system.du_max,
                     self.require_flat_input])

    def fingerprint(self) -> str:
        """Text that changes whenever the design could."""
        return self._text


def design(system: System, alpha=None, backend: str = "auto", samples: int = 48,
           seed: int = 0, require_flat_input: bool = True) -> "FlatInputDesign":
    """Design the flat input and the dynamic compensator for ``system``.

    Parameters
    ----------
    system : System
        The model.
    alpha : str or sympy.Expr, optional
        Free nonzero factor of gamma; default the model's ``alpha``, else det Q.
    backend : {"auto", "symengine", "sympy"}
        Symbolic differentiation engine.
    samples : int
        Number of domain points for the numeric checks.
    seed : int
        Seed of the domain sampling.
    require_flat_input : bool
        False builds the design of a model whose drift is not observable (no flat
        input exists) for the controllers that need none (``nmpc``, the baselines):
        :attr:`FlatInputDesign.flat_input_problem` then says why, and the sections
        of the flat input are not derived.

    Returns
    -------
    FlatInputDesign

    Raises
    ------
    UnobservableError
        If det Q vanishes on the whole (sampled) domain (and ``require_flat_input``).
    InputNotEffectiveError
        If the input does not reach the output within n derivatives.
    AlphaError
        If alpha vanishes identically on the domain.

    Examples
    --------
    >>> from flatinput import load_model
    >>> d = design(load_model("pendulum"))
    >>> d.flat_input_vector_field.T
    Matrix([[0, 0, sin(x3)]])
    >>> d.io_flat.p_f
    1 - y_2**2
    """
    if not isinstance(system, System):
        raise OptionError(f"design() takes a System (flatinput.load_model(NAME or FILE)), got "
                         f"{system!r}"[:200], field="system")
    return FlatInputDesign(system, alpha=alpha, backend=backend, samples=samples, seed=seed,
                           require_flat_input=require_flat_input)


def as_design(value, require_flat_input: bool = True) -> "FlatInputDesign":
    """A design from a design, a :class:`System` or a model's name or file (designed
    with its defaults: a law that needs no flat input passes ``require_flat_input=False``
    and runs on a model that has none), else an OptionError: what
    :func:`flatinput.simulate` accepts."""
    if isinstance(value, FlatInputDesign):
        return value
    if isinstance(value, (str, os.PathLike)):
        value = load_model(value)
    if isinstance(value, System):
        return design(value, require_flat_input=require_flat_input)
    raise OptionError(f"expected a design, a System or a model's name or file, got "
                     f"{value!r}"[:200], field="design")


class FlatInputDesign(InputOutputForms, Derived):
    """Everything the flat-input method derives for one system.

    Build it with :func:`design`.  Properties hold SymPy objects in the
    model's names plus ``y_k``, ``u_k`` and ``u_f``: sections 1-2 (observability,
    alpha, gamma) come from :class:`~flatinput.symbolic.flat_input.ObservabilityForms`,
    sections 3-4 (the OCF, both I/O forms, the compensator) from
    :class:`~flatinput.symbolic.io_forms.InputOutputForms`.

    Attributes
    ----------
    observability_condition_sampled : float
        Largest condition number of Q over the sampled domain points: how close
        the design domain comes to losing observability.
    notes : list of str
        What the derivation decided on the way (branches, numeric inverses, ...).
    """

    def __init__(self, system: System, alpha=None, backend: str = "auto", samples: int = 48,
                 seed: int = 0, require_flat_input: bool = True):
        self.system = system
        self.engine = Engine(backend)
        #: What rebuilds this design elsewhere (a sweep's worker processes).
        self.recipe = DesignRecipe(system, None if alpha is None else str(alpha),
                                   self.engine.name, int(samples), int(seed),
                                   bool(require_flat_input))
        #: Why no flat input exists (a design built with ``require_flat_input=False``
        #: for a drift that is not observable), else None.
        self.flat_input_problem: str | None = None
        self.n = n = system.n
        self.notes: list[str] = []
        self.engine_forms: dict = {}   # id(large SymPy expr) -> (it, the engine's form)
        states, e = system.states, self.engine
        self._constants = system.nominal
        self._u = [input_symbol(j) for j in range(n + 1)]
        self._y = [output_symbol(k) for k in range(n + 1)]
        rng = np.random.default_rng(seed)
        self._samples = sample_domain(states, system.domain, self._constants, samples, rng)
        self._samples_with_inputs = np.column_stack(
            [self._samples, rng.uniform(-1.5, 1.5, (samples, n + 1))])

        # 1. Observability map and matrix of the drift.
        drift = [e.convert(fi) for fi in system.drift]
        lie = [e.convert(system.output)]
        for _ in range(n):
            lie.append(e.lie(lie[-1], drift, states))
        self._lie = lie                      # h, L_f0 h, ..., L_f0^n h (backend)
        self._Q = e.jacobian(lie[:n], states)
        self._Q_numeric = e.compile([q for row in self._Q for q in row], states, self._constants)
        self._check_observable()

        # 2. alpha, checked nonzero on the domain.
        self._alpha_given = alpha if alpha is not None else system.alpha
        self._alpha_b = (self._parse_alpha(self._alpha_given) if self._alpha_given is not None
                         else None)
        self._check_alpha()

        # 4. Output derivatives along the real system and the relative degree.
        self._phi_derivs, self.relative_degree = self._output_derivatives()
        self.m = n - self.relative_degree
        if self.m == 0:
            self.notes.append("the output is already flat (r = n): m = 0 and the compensator "
                              "is static, p(y, u_0) = p_f(y) u_f solved for u_0")

    # -- checks that decide applicability -----------------------------------
    def _check_observable(self) -> None:
        n = self.n
        Q = self._Q_numeric(self._samples).reshape(-1, n, n)
        finite = np.all(np.isfinite(Q), axis=(1, 2))
        if not finite.any():
            raise DesignError(f"{self.system.source}: the observability matrix is not finite "
                              "at any sampled point of the design domain")
        singular = np.linalg.svd(Q[finite], compute_uv=False)
        ratio = singular[:, -1] / np.maximum(singular[:, 0], 1e-300)
        if np.all(ratio < 1e-10):
            rank = int(np.median(np.sum(singular > 1e-10 * singular[:, :1], axis=1)))
            problem = (f"{self.system.source}: the drift f(x, 0) is not observable from "
                       f"y = {self.system.output}: det Q = 0 at every sampled point of the "
                       f"domain (numerical rank {rank} < n = {n}), so no flat input exists; "
                       "choose another output or check the model")
            if self.recipe.require_flat_input:
                raise UnobservableError(f"{problem} (NMPC and the baselines need none)")
            self.flat_input_problem = problem
        elif not self.recipe.require_flat_input:   # the same design, the same fingerprint
            self.recipe = replace(self.recipe, require_flat_input=True)
        self.observability_condition_sampled = float(np.max(1.0 / np.maximum(ratio, 1e-300)))

    def _parse_alpha(self, alpha):
        scope = {s.name: s for s in (*self.system.states, *self.system.parameters)}
        try:
            expr = (parse_expression(alpha, scope) if not isinstance(alpha, sp.Basic)
                    else self.system.adopt(alpha, scope))
        except InputError as exc:
            # a model file's alpha is located in the file; a given one by its name only
            source = self.system.source if self._alpha_given is self.system.alpha else None
            raise exc.located(source, "alpha", str(alpha)) from None
        return self.engine.convert(expr)

    def _check_alpha(self) -> None:
        if self._alpha_b is None:
            return  # det Q: regular on the domain by _check_observable
        values = self.engine.compile([self._alpha_b], self.system.states,
                                     self._constants)(self._samples)[:, 0]
        if np.all(np.abs(values) < 1e-12):
            raise AlphaError(f"{self.system.source}: alpha = {self._alpha_given} vanishes on the "
                             "whole sampled design domain; gamma = alpha Q^-1 e_n would be zero")
        if np.any(values > 0) and np.any(values < 0):
            self.notes.append(Note(sp.Eq(sp.Symbol("alpha"), self.alpha),
                                   " changes sign inside the domain: gamma vanishes there"))

    def _output_derivatives(self):
        e, n, states = self.engine, self.n, self.system.states
        f = [e.convert(fi.subs(self.system.input, self._u[0])) for fi in self.system.dynamics]
        u = [e.convert(s) for s in self._u]
        phis = [e.convert(self.system.output)]
        r = None
        for k in range(n):
            current = phis[-1]
            nxt = e.lie(current, f, states)
            for j in range(n):
                if u[j] in current.free_symbols:
                    nxt = nxt + e.diff(current, u[j]) * u[j + 1]
            phis.append(nxt)
            if r is None and self._input_matters(nxt, u[0]):
                r = k + 1
        if r is None:
            raise InputNotEffectiveError(
                f"{self.system.source}: the input {self.system.input} does not appear in the "
                f"first {n} derivatives of y = {self.system.output}, so it cannot steer the "
                "output (relative degree > n)")
        return phis, r

    def _input_matters(self, expr, u0) -> bool:
        if u0 not in expr.free_symbols:
            return False
        values = self.engine.compile([self.engine.diff(expr, u0)], [*self.system.states, *self._u],
                                     self._constants)(self._samples_with_inputs)[:, 0]
        return bool(np.any(np.abs(values[np.isfinite(values)]) > 1e-12))

    # -- SymPy forms of the engine's expressions, for the sections and reports --
    def _sympy(self, expr) -> sp.Expr:
        out = tidy(self.engine.to_sympy(expr))
        if out is not expr and not is_small(out, _LARGE):
            # Reports print large expressions from the engine's form: converting
            # the SymPy one back to SymEngine for printing takes seconds.
            self.engine_forms[id(out)] = (out, expr)
        return out

    def symbols_of(self, expr: sp.Expr) -> set:
        """``expr.free_symbols``; for a large expression from the engine's form, since
        SymPy walks the whole tree on every call."""
        form = self.engine_forms.get(id(expr))
        if form is None or form[0] is not expr:
            return expr.free_symbols
        names = {str(s) for s in form[1].free_symbols}
        known = {*self.system.states, *self.system.parameters, *self._u, *self._constants}
        return {s for s in known if s.name in names}

    def short_text(self, expr: sp.Expr) -> str:
        """The expression's string, or a size note for a large one."""
        if is_small(expr, 300):
            return str(expr)
        form = self.engine_forms.get(id(expr))
        if form is not None and form[0] is expr:
            return f"<expression of {len(str(form[1]))} characters>"
        return f"<expression of {sum(1 for _ in sp.preorder_traversal(expr))} nodes>"

    def derive(self) -> "FlatInputDesign":
        """Compute every symbolic section now (they are otherwise derived on first use).

        Bounded by :func:`~flatinput.support.budget.symbolic_seconds` (the command
        line's ``--time-budget``): past it, :class:`~flatinput.support.budget.OutOfTime`.
        """
        source = self.system.source
        named = capped(source if source != "<python>" else repr(self.system.name), 80)
        sections = (("output_derivatives", "relative_degree_singular_set")
                    if self.flat_input_problem else
                    ("flat_input_vector_field", "observability_zero_set", "io_flat",
                     "output_derivatives", "relative_degree_singular_set", "io_original",
                     "compensator", "psi_x"))
        with symbolic_deadline(f"the symbolic design of {named}"):
            for section in sections:
                getattr(self, section)
        return self

    # -- where the method applies ------------------------------------------------
    def internal_dynamics(self, output_values: Sequence[float] | None = None) -> InternalDynamics:
        """Equilibria and internal dynamics where the output is held at y*.

        For each y* (default: eleven values over the output's range on the design
        domain), every equilibrium branch in the domain with its input, the
        eigenvalues of the internal dynamics' linearisation (the transmission
        zeros there) and a verdict: ``stable``, ``marginal``, ``unstable`` or
        ``singular`` (the relative degree jumps at the point).  See
        :mod:`flatinput.symbolic.internal`.

        Examples
        --------
        >>> from flatinput import load_model
        >>> d = design(load_model("pendulum"))
        >>> [b.stability for b in d.internal_dynamics([0.25]).points[0].branches]
        ['singular']
        """
        return analyze(self, output_values)      # each held output is solved once

    def stable_inversion(self, reference, t_span: Sequence[float], **options) -> StableInversion:
        """The bounded input u*(t) and state x*(t) whose output is ``reference``
        over ``t_span``, through unstable internal dynamics too (pre-actuation
        before the reference moves).  See
        :func:`flatinput.symbolic.stable_inversion.stable_inversion` for the options.

        Examples
        --------
        >>> from flatinput import Transition, load_model
        >>> d = design(load_model("linear_nmp"))      # zero at s = +1
        >>> inv = d.stable_inversion(Transition(0.0, 1.0, duration=2.0), (0.0, 2.0))
        >>> inv.start["eigenvalues"], round(inv.preview_needed, 2)   # ln(1e10) / 1
        (((1+0j),), 23.03)
        >>> round(float(inv.input(-1.0)), 3)        # the input moves before the output does
        0.85
        """
        return stable_inversion(self, reference, t_span, **options)

    # -- output -----------------------------------------------------------------
    def to_dict(self) -> dict:
        """The stable JSON-ready description (see :mod:`flatinput.symbolic.report`)."""
        return design_to_dict(self)

    def to_text(self) -> str:
        return design_to_text(self)

    def to_markdown(self) -> str:
        return design_to_markdown(self)

    def to_latex(self, standalone: bool = False) -> str:
        return design_to_latex(self, standalone=standalone)

    def to_html(self, run=None) -> str:
        """The page of :func:`~flatinput.symbolic.report_html.design_to_html`, with ``run``'s figure."""
        return design_to_html(self, run)

    def _repr_latex_(self) -> str:
        return design_to_latex(self, notebook=True)

    def _repr_html_(self) -> str:
        return design_to_html_fragment(self)

    def __repr__(self) -> str:
        return (f"<FlatInputDesign {self.system.name!r}: n={self.n}, "
                f"r={self.relative_degree}, m={self.m}>")
