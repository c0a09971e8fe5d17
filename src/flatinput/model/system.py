"""The model: a smooth SISO system xdot = f(x, u), y = h(x).

A :class:`System` is built from Python (SymPy objects or expression strings)
or from a YAML model file (:func:`load_model`).  Strings always go through the
safe parser of :mod:`flatinput.model.expressions`.
"""

from __future__ import annotations

import keyword
import math
import os
import re
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import sympy as sp

from ..errors import InputError, ModelError
from .expressions import (CONSTANTS, FUNCTIONS, one_line, parse_expression, parse_inequalities,
                          parse_number)
from .builtin import builtin_path, list_examples, list_models
from .measured import parse_measured
from .numeric import domain_bounds
from .yaml_files import read_yaml

__all__ = ["System", "load_model", "RESERVED_NAMES", "is_reserved"]

#: Names a state, input or parameter may not take.
RESERVED_NAMES = frozenset({"t", "u_f", "I", "oo", "nan", "zoo", *CONSTANTS, *FUNCTIONS})
_DERIVATIVE_NAME = re.compile(r"^[uy]_\d+$")
_FIELDS = ("name", "description", "states", "input", "output", "parameters",
           "dynamics", "alpha", "domain", "initial_state", "operating_input", "u_min", "u_max",
           "du_max", "measured")
_REQUIRED = ("states", "input", "output", "dynamics")


def is_reserved(name: str) -> bool:
    """Whether ``name`` is reserved (``t``, ``u_f``, ``u_0``..., ``y_0``..., constants, functions)."""
    return name in RESERVED_NAMES or bool(_DERIVATIVE_NAME.match(name))


def _symbol(name: str) -> sp.Symbol:
    return sp.Symbol(name)


class System:
    """A smooth single-input single-output model.

    Parameters
    ----------
    states : sequence of str or sympy.Symbol
        State names, in order.
    input : str or sympy.Symbol
        Name of the single input.
    output : str or sympy.Expr
        Output map h(x) in states and parameters.
    dynamics : mapping or sequence
        One right-hand side per state, keyed by state name or in state order.
    parameters : mapping of str to float, optional
        Named parameters with their nominal values.
    alpha : str or sympy.Expr, optional
        The free factor of the flat input vector field (default: det Q).
    domain : sequence of str or sympy relations, optional
        Inequalities in states and parameters that define the design domain.
    initial_state : sequence of float or str, optional
        A default initial state.
    operating_input : float or str, optional
        u_op, a number or an expression in the parameters: the design then
        takes the drift f(x, u_op) (not f(x, 0), which may be a limit or far
        from any operating point) and expands the compensator around u_op;
        inputs stay in u everywhere the user sees them.  Default 0.
    u_min, u_max, du_max : float or str, optional
        The actuator's bounds on u and on its rate (per unit time), numbers or
        expressions in the parameters: every run's defaults.
    measured : sequence of str, optional
        What the sensors measure (expressions in states and parameters, ``y``
        for the output); default the whole state (:mod:`~flatinput.model.measured`).
    name : str, optional
        Human-readable name.
    description : str, optional
        One-line description.
    source : str, optional
        Where the model came from; error messages name it.
    identifier : str, optional
        Short name used for files and generated code (built-in name or file stem).

    Raises
    ------
    ModelError
        If a name is invalid, reserved or duplicated, an equation is missing or
        extra, or an expression is not in the safe expression language.

    Examples
    --------
    >>> sys = System(["x1", "x2"], "u", "x1", {"x1": "x2", "x2": "-x1 + u"})
    >>> sys.n, sys.dynamics
    (2, (x2, u - x1))
    """

    def __init__(self, states: Sequence, input, output, dynamics, parameters: Mapping | None = None,
                 alpha=None, domain: Iterable | None = None, initial_state: Sequence | None = None,
                 name: str | None = None, description: str = "", source: str = "<python>",
                 identifier: str | None = None, operating_input=None, u_min=None, u_max=None,
                 du_max=None, measured=None):
        self.source = source
        state_names = self._names("states", states)
        if not state_names:
            raise ModelError("at least one state is needed", source, "states")
        input_name = self._names("input", [input])[0]
        parameters = {} if parameters is None else parameters
        if not isinstance(parameters, Mapping):
            raise ModelError("expected a mapping 'name: nominal value'", source, "parameters")
        parameter_names = self._names("parameters", list(parameters))
        every = [*state_names, input_name, *parameter_names]
        duplicates = sorted({n for n in every if every.count(n) > 1})
        if duplicates:
            raise ModelError(f"name(s) {', '.join(duplicates)} declared more than once "
                             "among states, input and parameters", source)

        for field, text in (("name", name), ("description", description)):
            if text is not None and (isinstance(text, bool) or
                                     not isinstance(text, (str, int, float))):
                raise ModelError(f"expected text, got a {type(text).__name__} (quote it)",
                                 source, field)
        self.name = one_line("" if name is None else name) or "model"
        self.description = one_line(description or "", 2000)
        self.identifier = identifier or re.sub(r"\W", "_", self.name)
        self.states = tuple(_symbol(n) for n in state_names)
        self.input = _symbol(input_name)
        self.parameters = {}
        nominal_values: dict[str, float] = {}
        for key, value in zip(parameter_names, parameters.values()):
            field = f"parameters.{key}"
            try:
                nominal_values[key] = parse_number(value, nominal_values)
            except InputError as exc:
                raise exc.located(source, field, kind=ModelError) from None
            self.parameters[_symbol(key)] = nominal_values[key]

        state_scope = {s.name: s for s in (*self.states, *self.parameters)}
        full_scope = {**state_scope, self.input.name: self.input}
        self.dynamics = self._dynamics(dynamics, full_scope)
        self.output = self._expression("output", output, full_scope,
                                       "the output must not depend on the input")
        self.alpha = None if alpha is None else self._expression(
            "alpha", alpha, full_scope, "alpha must not depend on the input")
        self.domain = self._domain(domain, state_scope)
        for state, (low, high) in zip(self.states, domain_bounds(self.states, self.domain,
                                                                  self.parameters)):
            if low is not None and high is not None and low >= high:
                raise ModelError(f"the design domain is empty: it asks {low:g} < {state} < "
                                 f"{high:g}", source, "domain")
        self.initial_state = self._initial_state(initial_state, nominal_values)
        self.operating_input = (sp.Integer(0) if operating_input is None else self._expression(
            "operating_input", operating_input, {p.name: p for p in self.parameters}))
        value = self.operating_input.subs(self.parameters)
        if not (value.is_number and value.is_real and value.is_finite):
            raise ModelError("the operating input must be a finite real number (or an "
                             "expression in the parameters)", source, "operating_input",
                             str(operating_input))
        #: u_op as a number (nominal parameters).
        self.operating_value = float(value)
        #: The actuator's limits (None: no limit).
        self.u_min, self.u_max, self.du_max = (self._limit(field, v, nominal_values) for field, v
                                               in (("u_min", u_min), ("u_max", u_max),
                                                   ("du_max", du_max)))
        if self.u_min is not None and self.u_max is not None and not self.u_min < self.u_max:
            raise ModelError(f"u_min = {self.u_min:g} must be below u_max = {self.u_max:g}",
                             source, "u_min")
        if self.du_max is not None and not self.du_max > 0:
            raise ModelError(f"the rate limit must be positive, got {self.du_max:g}", source,
                             "du_max")
        #: The measured channels ((name, expression), ...), or None: the whole state.
        self.measured = parse_measured(self, measured)

    def _limit(self, field: str, value, nominal: dict) -> float | None:
        try:
            number = None if value is None else parse_number(value, nominal)
        except InputError as exc:
            raise exc.located(self.source, field, kind=ModelError) from None
        if number is not None and math.isnan(number):
            raise ModelError("expected a number", self.source, field, str(value))
        return number

    # -- construction helpers -------------------------------------------------
    def _names(self, field: str, values: Iterable) -> list[str]:
        if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable):
            raise ModelError("expected a list of names", self.source, field)
        names = []
        for value in values:
            name = value.name if isinstance(value, sp.Symbol) else value
            if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
                raise ModelError(f"{value!r} is not a valid name", self.source, field)
            if name.startswith("__"):
                raise ModelError(f"dunder name '{name}' is refused", self.source, field)
            if is_reserved(name):
                raise ModelError(f"'{name}' is a reserved name (t, u_f, u_k, y_k, constants "
                                 "and function names are taken)", self.source, field)
            if name in names:
                raise ModelError(f"duplicate name '{name}'", self.source, field)
            names.append(name)
        return names

    def _expression(self, field: str, value, scope: Mapping[str, sp.Symbol],
                    forbidden_input: str | None = None) -> sp.Expr:
        text = value if isinstance(value, str) else str(value)
        try:
            if isinstance(value, sp.Basic):
                expr = self.adopt(value, scope)
            else:
                expr = parse_expression(value, scope)
        except InputError as exc:
            raise exc.located(self.source, field, text, ModelError) from None
        if forbidden_input and expr.has(self.input):
            raise ModelError(forbidden_input, self.source, field, text)
        return sp.sympify(expr)

    def adopt(self, expr: sp.Basic, scope: Mapping[str, sp.Symbol]) -> sp.Expr:
        """Rename the free symbols of a user's SymPy expression to ours."""
        unknown = sorted(s.name for s in expr.free_symbols if s.name not in scope)
        if unknown:
            raise ModelError(f"unknown name(s) {', '.join(unknown)} "
                             f"(declared names: {', '.join(sorted(scope))})")
        foreign = [a for a in expr.atoms(sp.Function, sp.Derivative, sp.Integral)
                   if not isinstance(a, _FUNCTION_CLASSES)]
        if foreign or expr.has(sp.I, sp.zoo, sp.nan, sp.oo):
            raise ModelError("only real numbers and the smooth functions of the expression "
                             f"language may be used (found {foreign[0] if foreign else 'a non-real number'})")
        return expr.xreplace({s: scope[s.name] for s in expr.free_symbols})

    def _dynamics(self, dynamics, scope) -> tuple[sp.Expr, ...]:
        names = [s.name for s in self.states]
        if isinstance(dynamics, Mapping):
            keys = [k.name if isinstance(k, sp.Symbol) else str(k) for k in dynamics]
            extra = [k for k in keys if k not in names]
            if extra:
                raise ModelError(f"equation for '{extra[0]}', which is not a state "
                                 f"(states: {', '.join(names)})", self.source, "dynamics")
            missing = [n for n in names if n not in keys]
            if missing:
                raise ModelError(f"missing equation for state '{missing[0]}'",
                                 self.source, "dynamics")
            by_name = dict(zip(keys, dynamics.values()))
            values = [by_name[n] for n in names]
        elif isinstance(dynamics, Sequence) and not isinstance(dynamics, (str, bytes)):
            values = list(dynamics)
            if len(values) != len(names):
                raise ModelError(f"{len(values)} equations for {len(names)} states",
                                 self.source, "dynamics")
        else:
            raise ModelError("expected one equation per state ('state: expression')",
                             self.source, "dynamics")
        return tuple(self._expression(f"dynamics.{n}", v, scope) for n, v in zip(names, values))

    def _domain(self, domain, scope) -> tuple[sp.Rel, ...]:
        if domain is None:
            return ()
        if isinstance(domain, (str, sp.Rel)):
            domain = [domain]
        if not isinstance(domain, Iterable) or isinstance(domain, (bytes, Mapping)):
            raise ModelError("expected a list of inequalities", self.source, "domain")
        relations = []
        for index, entry in enumerate(domain):
            field = f"domain[{index}]"
            if isinstance(entry, sp.Rel):
                if not isinstance(entry, (sp.StrictLessThan, sp.StrictGreaterThan,
                                          sp.LessThan, sp.GreaterThan)):
                    raise ModelError("only <, >, <= and >= are allowed", self.source, field, str(entry))
                relations.append(type(entry)(self.adopt(entry.lhs, scope),
                                             self.adopt(entry.rhs, scope), evaluate=False))
                continue
            try:
                relations.extend(parse_inequalities(entry, scope))
            except InputError as exc:
                raise exc.located(self.source, field, str(entry), ModelError) from None
        return tuple(relations)

    def _initial_state(self, values, nominal) -> tuple[float, ...] | None:
        if values is None:
            return None
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            raise ModelError("expected a list, a value per state", self.source, "initial_state")
        if len(values) != self.n:
            raise ModelError(f"{len(values)} values for {self.n} states",
                             self.source, "initial_state")
        result = []
        for index, value in enumerate(values):
            try:
                result.append(parse_number(value, nominal))
            except InputError as exc:
                raise exc.located(self.source, f"initial_state[{index}]", None,
                                  ModelError) from None
        return tuple(result)

    # -- derived quantities ---------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def drift(self) -> tuple[sp.Expr, ...]:
        """The drift f(x, u_op): f(x, 0) unless the model declares an operating input."""
        return tuple(f.subs(self.input, self.operating_input) for f in self.dynamics)

    @property
    def nominal(self) -> dict[sp.Symbol, float]:
        """Substitution of nominal parameter values."""
        return dict(self.parameters)

    @property
    def names(self) -> dict[str, sp.Symbol]:
        """Every declared name with its symbol."""
        return {s.name: s for s in (*self.states, self.input, *self.parameters)}

    def __repr__(self) -> str:
        return (f"System(name={self.name!r}, states={[s.name for s in self.states]}, "
                f"input={self.input.name!r}, output={self.output})")

    # -- file input -----------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping, source: str = "<python>",
                  identifier: str | None = None) -> "System":
        """Build a system from the mapping a model file holds.

        Raises
        ------
        ModelError
            On a missing or unknown field or any invalid entry.
        """
        if not isinstance(data, Mapping):
            raise ModelError("a model file must hold a mapping of fields", source)
        unknown = [k for k in data if k not in _FIELDS]
        if unknown:
            raise ModelError(f"unknown field '{unknown[0]}' (fields: {', '.join(_FIELDS)})", source)
        for field in _REQUIRED:
            if field not in data:
                raise ModelError("required field is missing", source, field)
        states = data["states"]
        if isinstance(states, str):
            raise ModelError("expected a list of names like [x1, x2]", source, "states")
        return cls(states, data["input"], data["output"], data["dynamics"],
                   parameters=data.get("parameters"), alpha=data.get("alpha"),
                   domain=data.get("domain"), initial_state=data.get("initial_state"),
                   name=data.get("name"), description=data.get("description", ""),
                   source=source, identifier=identifier,
                   operating_input=data.get("operating_input"), u_min=data.get("u_min"),
                   u_max=data.get("u_max"), du_max=data.get("du_max"),
                   measured=data.get("measured"))

    @classmethod
    def from_yaml(cls, path: str | Path, identifier: str | None = None) -> "System":
        """Read a YAML model file; see :func:`load_model`."""
        path = Path(path)
        data = read_yaml(path)
        identifier = identifier or re.sub(r"\W", "_", path.stem)
        if identifier[:1].isdigit():
            identifier = "_" + identifier
        return cls.from_dict(data if data is not None else {}, str(path), identifier)


_FUNCTION_CLASSES = tuple(f for f, _ in FUNCTIONS.values() if isinstance(f, type))


def load_model(name_or_path: str | os.PathLike) -> System:
    """Load a built-in model by name or a YAML model file by path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A built-in or example name (see :func:`flatinput.model.builtin.list_models`
        and :func:`~flatinput.model.builtin.list_examples`) or a path.

    Returns
    -------
    System

    Raises
    ------
    ModelError
        If there is no such model or the file is invalid.

    Examples
    --------
    >>> load_model("pendulum").dynamics
    (x2, u**2*x1 - cos(x3), u)
    """

    path = Path(name_or_path)
    if path.is_file():
        return System.from_yaml(path)
    builtin = builtin_path(str(name_or_path))
    if builtin is not None:
        return System.from_yaml(builtin, identifier=str(name_or_path))
    raise ModelError(f"no model file and no built-in model of that name "
                     f"(built-in: {', '.join(list_models())}; examples: "
                     f"{', '.join(list_examples())})", str(name_or_path))
