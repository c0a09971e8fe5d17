"""Scenario tables of a sweep: expansion of value lists, grids and random draws,
the check of swept names, and the chunks that engines run."""

from __future__ import annotations

import ast
import hashlib
import itertools
import math
import numbers
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..errors import OptionError
from ..program.loop import number, numbers_list

if TYPE_CHECKING:
    from ..model.system import System

__all__ = ["expand_scenarios", "check_names", "chunks", "SPECIAL_NAMES"]

#: Swept names that are loop options, not expression names.
SPECIAL_NAMES = ("dt", "noise")

#: The most scenarios one sweep expands (their values alone take 8 bytes each per name).
MAX_SCENARIOS = 50_000_000


def _finite(value, name: str) -> float:
    return number(value, f"sweep {name}")


def expand_scenarios(values: Mapping | None = None, grid: Mapping | None = None,
                     random: Mapping | None = None, samples: int | None = None,
                     seed: int | None = None) -> tuple[list[str], np.ndarray]:
    """The scenario table of a sweep.

    Parameters
    ----------
    values : mapping of name to sequence of float, optional
        Explicit value lists.
    grid : mapping of name to (start, stop, count), optional
        ``numpy.linspace`` grids.
    random : mapping of name to (low, high), optional
        Uniform random values, ``samples`` draws from ``numpy.random.default_rng(seed)``.

    Returns
    -------
    (list of str, numpy.ndarray)
        Names and an array of shape (scenarios, names): the Cartesian product
        of the value lists and grids (first name slowest), each point combined
        with every random draw.

    Examples
    --------
    >>> names, table = expand_scenarios(values={"a": [1, 2]}, grid={"b": (0, 1, 3)})
    >>> names, table.tolist()
    (['a', 'b'], [[1.0, 0.0], [1.0, 0.5], [1.0, 1.0], [2.0, 0.0], [2.0, 0.5], [2.0, 1.0]])
    """
    for label, axes_given, width in (("values", values, None), ("grid", grid, 3),
                                     ("random", random, 2)):
        if axes_given is not None and not isinstance(axes_given, Mapping):
            raise OptionError(f"{label} must map swept names to {label} specifications, got "
                             f"{axes_given!r}"[:200], field=label)
        for name, spec in (axes_given or {}).items():
            shape = ("a list of values" if width is None else
                     "(start, stop, count)" if width == 3 else "(low, high)")
            if (isinstance(spec, (str, bytes, Mapping))
                    or not isinstance(spec, (Sequence, np.ndarray))
                    or (width is not None and len(spec) != width)
                    or (width is None and len(spec) == 0)):
                raise OptionError(f"expected {shape}, got {spec!r}"[:200],
                                 field=f"{label} {name}")
    every = [*(values or {}), *(grid or {}), *(random or {})]
    duplicates = {n for n in every if every.count(n) > 1}
    if duplicates:
        raise OptionError(f"name(s) swept twice: {', '.join(sorted(duplicates))}", field="sweep")
    counts = [len(v) for v in (values or {}).values()]
    for name, spec in (grid or {}).items():
        count = spec[2]
        if (isinstance(count, (bool, np.bool_)) or not isinstance(count, numbers.Real)
                or not (math.isfinite(count) and float(count).is_integer() and float(count) >= 1)):
            raise OptionError(f"grid count must be a whole number >= 1, got {count}",
                             field=f"grid {name}")
        counts.append(int(float(count)))
    # the size is refused before anything of that size is allocated
    size = float(np.prod(counts, dtype=float)) * (float(samples or 1) if random else 1.0)
    if size > MAX_SCENARIOS:
        gib = size * 8 * (len(counts) + len(random or {})) / 2**30
        raise OptionError(f"{size:.3g} scenarios (about {gib:.3g} GiB of scenario values "
                         f"alone); at most {MAX_SCENARIOS:.0e} in one sweep", field="sweep")
    axes: dict[str, np.ndarray] = {}
    for name, vals in (values or {}).items():
        axes[name] = np.asarray(numbers_list(vals, f"values {name}"))
    for name, (start, stop, count) in (grid or {}).items():
        axes[name] = np.linspace(_finite(start, name), _finite(stop, name), int(count))
    for name, axis in axes.items():
        if not np.all(np.isfinite(axis)):
            raise OptionError("values must be finite numbers", field=f"values {name}")
    names = list(axes)
    product = (np.array(list(itertools.product(*axes.values())), dtype=float)
               if axes else np.zeros((1, 0)))
    random = random or {}
    if random:
        if not samples or samples < 1:
            raise OptionError("random sampling needs samples >= 1", field="samples")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise OptionError(f"the seed must be a whole number >= 0, got {seed!r}", field="seed")
        rng = np.random.default_rng(seed)
        lows = np.array([_finite(r[0], k) for k, r in random.items()])
        highs = np.array([_finite(r[1], k) for k, r in random.items()])
        for name, low, high in zip(random, lows, highs):
            if low > high:
                raise OptionError(f"low {low:g} is above high {high:g}", field=f"random {name}")
        draws = rng.uniform(lows, highs, size=(samples, len(random)))
        product = np.column_stack([np.repeat(product, samples, axis=0),
                                   np.tile(draws, (len(product), 1))])
        names += list(random)
    return names, product


def free_names(text) -> set[str]:
    """The names an expression uses (empty where it does not parse)."""
    try:
        tree = ast.parse(str(text).strip(), mode="eval")
    except SyntaxError:
        return set()
    return {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}


def check_names(system: System, reference, x0, names) -> None:
    """Every swept name is used, and every name used is swept (else an OptionError)."""
    parameters = {p.name for p in system.parameters}
    used = free_names(reference) | set().union(*(free_names(v) for v in x0))
    from ..model.expressions import CONSTANTS, FUNCTIONS    # (SymPy: the slow path only)
    used -= {"t", *CONSTANTS, *FUNCTIONS}
    for name in names:
        if name not in used and name not in parameters and name not in SPECIAL_NAMES:
            raise OptionError(f"swept name '{name}' appears in neither the reference, x0, "
                             f"the model parameters ({', '.join(sorted(parameters)) or 'none'}) "
                             "nor dt/noise", field="sweep")
    shared = sorted(used & parameters)
    if shared:       # a swept parameter retunes the plant: it has no value in y* or x0
        raise OptionError(f"the reference or x0 uses the model parameter(s) "
                          f"{', '.join(shared)}, which a sweep sets in the plant only; give "
                          "the reference's or x0's own number another name", field="sweep")
    unswept = sorted(used - set(names))
    if unswept:
        raise OptionError(f"the reference or x0 uses unswept name(s) {', '.join(unswept)}",
                         field="sweep")
    if len(x0) != system.n:
        raise OptionError(f"x0 has {len(x0)} entries for {system.n} states", field="x0")


def chunks(todo, table, size):
    """Chunks of ``size`` scenario indices of ``todo``, in order, with their values
    (a generator: no copy of the whole table)."""
    for start in range(0, len(todo), size):
        yield todo[start:start + size], table[todo[start:start + size]]


def table_digest(table) -> str:
    """A digest of a scenario table's values (what a sweep's fingerprint and its replay
    record hold of its scenarios)."""
    return hashlib.sha256(np.ascontiguousarray(table, dtype=float).tobytes()).hexdigest()[:16]
