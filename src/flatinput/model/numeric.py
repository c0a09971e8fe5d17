"""Numeric evaluation of symbolic expressions and sampling of the design domain."""

from __future__ import annotations

import functools
import itertools
from typing import Callable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..errors import DesignError

__all__ = ["compile_numeric", "lambdified", "sample_domain", "domain_box", "domain_bounds",
           "search_region", "angle_states", "turn_starts", "wide_starts", "OPEN_SPAN"]


def lambdified(args: Sequence[sp.Symbol], exprs: Sequence[sp.Expr], modules: str,
               cse: bool = False) -> Callable:
    """``sympy.lambdify(args, exprs, modules, cse=cse)``, made once per process for
    equal arguments and expressions.

    The same expressions come back often: every design of one model (the command
    line derives one per command, a notebook one per cell), every compensator of a
    design, every run of one reference.  lambdify costs about a millisecond (tens
    with ``cse`` on a large expression); the function it makes is pure, so that
    one serves them all.  (A list of expressions gives a new list at every call.)

    Examples
    --------
    >>> x = sp.Symbol("x")
    >>> square = lambdified([x], [x**2], "math")
    >>> square(3.0), square is lambdified([x], [x**2], "math")
    ([9.0], True)
    """
    return _lambdified(tuple(args), tuple(exprs), modules, cse)


@functools.lru_cache(maxsize=1024)
def _lambdified(args: tuple, exprs: tuple, modules: str, cse: bool) -> Callable:
    return sp.lambdify(list(args), list(exprs), modules=modules, cse=cse)


def compile_numeric(exprs: Sequence[sp.Expr], args: Sequence[sp.Symbol],
                    constants: dict | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """Compile SymPy expressions into a vectorised NumPy function.

    Parameters
    ----------
    exprs : sequence of sympy.Expr
        Expressions to evaluate.
    args : sequence of sympy.Symbol
        Their arguments, in the column order of the input array.
    constants : dict, optional
        Symbols to replace by numbers first (nominal parameter values).

    Returns
    -------
    callable
        ``f(points)`` with ``points`` of shape ``(N, len(args))`` returning an
        array of shape ``(N, len(exprs))``.

    Notes
    -----
    Arguments are renamed to private symbols before code generation, so that
    model names can never collide with generated temporaries (SymEngine's
    ``x0, x1, ...`` or SymPy's CSE names).
    """
    private = [sp.Symbol(f"_arg{i}_") for i in range(len(args))]
    replace = {a: p for a, p in zip(args, private)}
    replace.update({sp.Symbol(str(k)) if not isinstance(k, sp.Basic) else k: sp.Float(v)
                    for k, v in (constants or {}).items()})
    exprs = [sp.sympify(e).xreplace(replace) for e in exprs]
    function = lambdified(private, exprs, "numpy", cse=True)

    def evaluate(points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(np.asarray(points, dtype=float))
        with np.errstate(all="ignore"):
            values = function(*points.T)
        return np.column_stack([np.broadcast_to(_real(v), (points.shape[0],)) for v in values])

    return evaluate


def _real(value) -> np.ndarray:
    """Float values; a complex value (a complex branch, such as a cube root's) is
    NaN unless its imaginary part is round-off."""
    value = np.asarray(value)
    if not np.iscomplexobj(value):
        return value.astype(float)
    real = np.abs(value.imag) <= 1e-12 * (1.0 + np.abs(value.real))
    return np.where(real, value.real, np.nan)


def domain_box(states: Sequence[sp.Symbol], domain: Sequence[sp.Rel],
               constants: dict, default: float = 1.0) -> np.ndarray:
    """Per-state sampling interval from the constant bounds of the domain.

    A state bounded on both sides by ``x > a`` and ``x < b`` gets ``[a, b]``;
    one bound gives an interval of width ``2 * default`` beside it; none gives
    ``[-default, default]``.
    """
    box = np.tile([-default, default], (len(states), 1)).astype(float)
    for i, (lo, hi) in enumerate(domain_bounds(states, domain, constants)):
        if lo is not None and hi is not None:
            box[i] = (lo, hi)
        elif lo is not None:
            box[i] = (lo, lo + 2 * default)
        elif hi is not None:
            box[i] = (hi - 2 * default, hi)
    return box


def sample_domain(states: Sequence[sp.Symbol], domain: Sequence[sp.Rel], constants: dict,
                  count: int, rng: np.random.Generator, extra: int = 0) -> np.ndarray:
    """Random points strictly inside the design domain.

    Parameters
    ----------
    states, domain, constants
        State symbols, domain relations, nominal parameter values.
    count : int
        Number of points.
    rng : numpy.random.Generator
        Source of randomness (seeded by the caller).
    extra : int
        Number of additional standard-normal columns appended to each point
        (values for input derivatives u_0, u_1, ...).

    Raises
    ------
    DesignError
        If rejection sampling finds too few points inside the domain.
    """
    box = domain_box(states, domain, constants)
    width = box[:, 1] - box[:, 0]
    inner = np.column_stack([box[:, 0] + 1e-3 * width, box[:, 1] - 1e-3 * width])
    checks = compile_numeric([r.gts - r.lts for r in domain], states, constants) if domain else None
    found: list[np.ndarray] = []
    total = 0
    for _ in range(50):
        candidates = rng.uniform(inner[:, 0], inner[:, 1], size=(4 * count, len(states)))
        if checks is not None:
            candidates = candidates[np.all(checks(candidates) > 0, axis=1)]
        found.append(candidates)
        total += len(candidates)
        if total >= count:
            break
    points = np.concatenate(found)[:count]
    if len(points) < count:
        raise DesignError("could not sample points inside the design domain "
                          f"({', '.join(map(str, domain))}); is it empty?")
    if extra:
        points = np.column_stack([points, rng.standard_normal((count, extra))])
    return points


def domain_bounds(states: Sequence[sp.Symbol], domain: Sequence[sp.Rel],
                  constants: Mapping) -> list[tuple[float | None, float | None]]:
    """Constant lower and upper bounds of each state that the domain states directly.

    Only relations in a single state, linear in it (``x3 > 0``, ``2*x3 < pi``),
    give bounds; ``None`` where there is none.
    """
    lower: list[float | None] = [None] * len(states)
    upper: list[float | None] = [None] * len(states)
    for relation in domain:
        difference = (relation.gts - relation.lts).subs(constants)  # > 0 inside
        for i, state in enumerate(states):
            slope = sp.diff(difference, state)
            if difference.free_symbols == {state} and slope.is_number and slope != 0:
                root = -float(difference.subs(state, 0)) / float(slope)   # linear in it
                low, high = lower[i], upper[i]
                if slope > 0:
                    lower[i] = root if low is None else max(low, root)
                else:
                    upper[i] = root if high is None else min(high, root)
    return list(zip(lower, upper))


#: How far beyond its scale an equilibrium search goes where the domain is open.
OPEN_SPAN = 100.0


def search_region(states: Sequence[sp.Symbol], domain: Sequence[sp.Rel], constants: Mapping,
                  expressions: Sequence[sp.Expr], anchor: Sequence[float] | None,
                  samples: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Where equilibria are searched: per state ``[low, high]`` and the text of the
    states whose extent is not the domain's.

    A bound the domain states directly (:func:`domain_bounds`) is kept.  An open
    side reaches :data:`OPEN_SPAN` times the state's scale (the largest of 1, its
    ``anchor`` value, its bounds and its domain samples) beyond the anchor; a state
    the ``expressions`` use only through sin and cos of integer multiples of it (an
    angle) and the domain leaves open on both sides spans one turn around the anchor,
    where the equilibria repeat every 2 pi.
    """
    bounds = domain_bounds(states, domain, constants)
    at = np.zeros(len(states)) if anchor is None else np.asarray(anchor, dtype=float)
    region, opened = np.empty((len(states), 2)), []
    for i, (state, (low, high)) in enumerate(zip(states, bounds)):
        known = [abs(v) for v in (low, high, at[i]) if v is not None]
        scale = max(1.0, *known, float(np.max(np.abs(samples[:, i]))))
        if low is None and high is None and _angle(state, expressions):
            low, high = at[i] - np.pi, at[i] + np.pi
        elif low is None or high is None:
            low = at[i] - OPEN_SPAN * scale if low is None else low
            high = at[i] + OPEN_SPAN * scale if high is None else high
        else:                          # the domain's own extent
            region[i] = low, high
            continue
        region[i] = low, high
        opened.append(f"{state} in [{low + 0.0:.4g}, {high + 0.0:.4g}]")
    return region, opened


def _angle(state: sp.Symbol, expressions: Sequence[sp.Expr]) -> bool:
    """Whether ``expressions`` use ``state`` only as sin(k state + ..) or cos(k state + ..)
    with integer k."""
    trig = {a for e in expressions for a in e.atoms(sp.sin, sp.cos) if state in a.free_symbols}
    if not trig or not all(sp.diff(a.args[0], state).is_integer for a in trig):
        return False
    masks = {a: sp.Dummy() for a in trig}
    return not any(state in e.xreplace(masks).free_symbols for e in expressions)


def angle_states(states: Sequence[sp.Symbol], expressions: Sequence[sp.Expr]) -> list[int]:
    """The indices of the states that ``expressions`` use only through sin and cos of
    integer multiples of them (angles: the model repeats every 2 pi in them)."""
    return [i for i, s in enumerate(states) if _angle(s, expressions)]


def turn_starts(angles: Sequence[int], anchor: np.ndarray) -> np.ndarray:
    """Starts at ``anchor`` with each of the ``angles`` turned by 0 or pi, every
    combination of up to four: a pendulum's rest points hang down or stand up, and
    random starts rarely find them all."""
    angles = list(angles)[:4]
    turns = np.array(list(itertools.product((0.0, np.pi), repeat=len(angles))))
    points = np.tile(anchor, (len(turns), 1))
    if angles:
        points[:, angles] += turns
    return points


def wide_starts(region: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points over ``region`` at every scale: each coordinate a random sign
    times a log-uniform magnitude up to the region's reach, clipped into it."""
    reach = np.maximum(np.abs(region).max(axis=1), 1e-12)
    magnitude = reach * 10.0 ** rng.uniform(-5.0, 0.0, size=(count, len(region)))
    points = np.where(rng.random((count, len(region))) < 0.5, -magnitude, magnitude)
    return np.clip(points, region[:, 0], region[:, 1])
