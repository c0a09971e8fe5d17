"""What a sweep settles before it runs: the engine, the job a worker runs, the names of
its compiled kernels, the checks of its reference and the internal-dynamics warnings.

What follows from the design and the options alone is the plan, kept on disk
(:mod:`flatinput.sweeps.plans`), so a repeated sweep derives none of it again.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..engines import codegen
from ..engines.references import ExpressionReference, require_finite_derivatives
from ..errors import OptionError
from ..laws.registry import (CONTROLLERS, DEFAULT_COMPENSATOR, ENGINES, compensator_for,
                             sees_noise, unsupported)
from ..laws.spec import LoopSpec
from ..program.loop import metric_selection, noise_level, noise_seed
from ..results.metrics import METRIC_NAMES
from ..support.budget import symbolic_deadline
from ..symbolic.calculus import is_small
from ..symbolic.design import DesignRecipe, FlatInputDesign
from ..symbolic.internal import reference_warnings
from ..symbolic.kernels import numeric_model
from .executors import loop_spec, sweep_kernel
from .plans import load_plan, plan_key, save_plan
from .scenarios import free_names

__all__ = ["SweepSpec", "prepare", "choose_engine", "check_noise", "check_reference",
           "internal_warnings", "freeze"]


@dataclass(frozen=True)
class SweepSpec:
    """What one sweep runs: everything a worker needs, picklable.

    ``recipe`` rebuilds the very design the sweep was given (system, alpha,
    backend, domain samples and seed).
    """

    recipe: DesignRecipe
    reference: str
    x0: tuple
    names: tuple
    options: tuple      # loop options as sorted (key, value) pairs
    metrics: tuple = METRIC_NAMES   # the metric columns, in METRIC_NAMES order
    scenarios: str = ""             # digest of the scenario table (values, seed, samples)
    threads: int = 0                # the compiled kernel's threads (0: numba's default)
    kernels: tuple = ()             # (dt, kernel module name) pairs known from the plan

    @cached_property
    def _digest(self) -> str:
        text = json.dumps([self.recipe.fingerprint(), self.reference, list(self.x0),
                           list(self.names), [list(map(str, kv)) for kv in self.options],
                           list(self.metrics), self.scenarios])
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def fingerprint(self) -> str:
        """A digest of everything the sweep's rows depend on (computed once)."""
        return self._digest


def prepare(chosen, reference: str, x0: list, names, table, options: dict, metrics, spec,
             jobs: int) -> tuple[SweepSpec, list[str]]:
    """The sweep's job and warnings; sets ``options["engine"]``.

    What follows from the design and the options alone (the engine, the
    kernels' names, the warnings) is the plan, kept on disk
    (:mod:`flatinput.sweeps.plans`): a repeated sweep derives none of it again.
    """
    cache = codegen.cache_dir()
    key = plan_key(chosen.recipe.fingerprint(), reference, x0, names,
                   sorted((k, repr(freeze(v))) for k, v in options.items()),
                   list(metric_selection(metrics)))
    plan = load_plan(cache, key)
    before = json.dumps(plan, sort_keys=True)
    with symbolic_deadline("the symbolic preparation of the sweep"):
        known = plan.get("engine")
        if known in ("numpy", "python") or (known == "numba" and codegen.numba_available()):
            options["engine"] = known
        else:
            options["engine"] = plan["engine"] = choose_engine(options, names, chosen, spec)
        compiled = options["engine"] == "numba"
        job = SweepSpec(chosen.recipe, reference, tuple(x0), tuple(names),
                        tuple(sorted((k, freeze(v)) for k, v in options.items())),
                        metric_selection(metrics),
                        hashlib.sha256(np.ascontiguousarray(table).tobytes()).hexdigest()[:16],
                        threads=int(jobs) if compiled and jobs > 1 else 0)
        if compiled:
            job = _with_kernels(job, chosen, table, plan.setdefault("kernels", {}))
        warnings = internal_warnings(chosen, reference, names, table, options,
                                      plan.setdefault("warnings", {}))
    if json.dumps(plan, sort_keys=True) != before:
        save_plan(cache, key, plan)
    return job, warnings


def _with_kernels(job: SweepSpec, design, table, known: dict) -> SweepSpec:
    """``job`` with the names of its compiled kernels, one per controller period:
    those ``known`` (the plan's, updated here) are loaded, the others generated."""
    names = list(job.names)
    periods = sorted(set(table[:, names.index("dt")].tolist())) if "dt" in names else [None]
    job = replace(job, kernels=tuple((float(k), v) for k, v in known.items()))
    for period in periods:
        spec = loop_spec(job, design, period)
        known[repr(spec.dt)] = sweep_kernel(job, spec).__name__
    return replace(job, kernels=tuple((float(k), v) for k, v in known.items()))


def check_noise(noise, names, table, seed=0) -> None:
    """The noise option and a swept ``noise`` column are standard deviations: >= 0; the
    seed a whole number >= 0."""
    noise_seed(seed)
    for level in ([] if noise is None else [noise]) + (
            np.unique(table[:, names.index("noise")]).tolist() if "noise" in names else []):
        noise_level(level)


def _spread_rows(table) -> np.ndarray:
    """Up to 20 scenarios spread over the table: those a sweep checks before it runs."""
    return np.unique(np.linspace(0, len(table) - 1, min(20, len(table))).astype(int))


def check_reference(design, reference: str, names, table, options) -> None:
    """The reference's n derivatives are finite at every sample of the spread scenarios
    (else an OptionError: no scenario could run); the engines report the others'."""
    if not len(table):
        return
    used = [k for k in names if k in free_names(reference)]
    rows = _spread_rows(table)
    dt = float(table[:, names.index("dt")].min()) if "dt" in names else float(
        options.get("dt", 0.1))
    times = np.arange(0.0, float(options["t_final"]), dt)
    require_finite_derivatives(reference, design.n, times,
                               {k: table[rows, names.index(k)] for k in used})


def internal_warnings(design, reference: str, names, table, options, known: dict) -> list[str]:
    """The internal-dynamics warnings of up to 20 scenarios spread over the table
    (their references' values, the largest swept dt), remembered per design and in
    ``known`` (the plan's, updated here)."""
    if design.m == 0 or not len(table):
        return []
    used = [k for k in names if k in free_names(reference)]
    rows = _spread_rows(table)
    dt = float(table[:, names.index("dt")].max() if "dt" in names else options.get("dt", 0.1))
    t_final = float(options["t_final"])
    found: list[str] = []
    for values in dict.fromkeys(tuple(float(table[r, names.index(k)]) for k in used)
                                for r in rows):
        key = repr((reference, values, t_final, dt))
        warnings = design.derived("sweep_warnings", key, lambda: known[key] if key in known else
                                  reference_warnings(design, ExpressionReference(
                                      reference, dict(zip(used, values))), t_final, dt))
        known[key] = list(warnings)
        found += [text for text in warnings if text not in found]
    for stale in list(known)[:max(0, len(known) - _KNOWN_WARNINGS)]:
        del known[stale]              # random references add keys: the oldest go first
    more = [f"and {len(found) - 4} more such warnings (flatinput analyze)"] if found[4:] else []
    return [f"in some scenarios: {text}" for text in found[:4]] + more


#: Reference values whose warnings one plan record keeps.
_KNOWN_WARNINGS = 500


def choose_engine(options: dict, names, design=None, spec: LoopSpec | None = None) -> str:
    """Resolve ``engine="auto"``: numba where it applies, else NumPy (the Python engine
    for a law that NumPy does not run, the baselines, and for measurement noise).

    The controller and compensator classes say which engines run them; with
    ``design`` (and ``spec``) the compensator built for it may rule the
    compiled kernel out too (an equation solved by Newton, a huge model).
    """
    engine = options.get("engine", "auto")
    if engine not in ("auto", *ENGINES):
        renamed = " (the 'scalar' engine is now called 'python')" if engine == "scalar" \
            else ""
        raise OptionError(f"unknown engine {engine!r} (auto, {', '.join(ENGINES)}){renamed}",
                         field="engine")
    controller = options.get("controller", "feedback")
    compensator = options.get("compensator", DEFAULT_COMPENSATOR)
    law = CONTROLLERS[controller]
    noisy = sees_noise(controller, options.get("noise") or "noise" in names)
    engines = law.engines
    if not engines & {"numba", "numpy"}:
        if engine in ("numba", "numpy"):
            raise OptionError(f"the '{controller}' controller runs on the python engine only",
                             field="engine")
        return "python"
    if engine == "numpy" and "numpy" not in engines:
        raise OptionError(f"the '{controller}' controller runs on the "
                         f"{' and '.join(sorted(engines))} engines only",
                         field="engine")
    if engine == "numpy" and noisy:
        raise OptionError(f"the numpy engine does not apply: "
                          f"{unsupported('numpy', controller, compensator, noisy)}",
                          field="engine")
    reason = unsupported("numba", controller, compensator, noisy,
                         options.get("integrator", "rk4"))
    if reason is None and isinstance(design, FlatInputDesign):
        # A huge model stays on the NumPy path: its kernel compiles for minutes (the
        # six-state cart's: 89 s, then 2.4x the NumPy engine's speed).
        if design.is_large() or not is_small(design.output_derivatives[-1], 5000):
            reason = ("the design's expressions are so large that its kernel would compile "
                      "for minutes")
        elif spec is not None:
            reason = compensator_for(numeric_model(design), spec).unsupported("numba")
        reason = reason or law.design_reason(design, "numba")
    if reason is None and not codegen.numba_available():
        reason = "numba is not installed here (it comes with flatinput: pip install numba)"
        if engine == "auto":
            _say_once("numba is not installed here (it comes with flatinput; pip install "
                      "numba): sweeps run on the NumPy engine, tens to hundreds of times slower")
    if engine == "numba" and reason:
        raise OptionError(f"the numba engine does not apply: {reason}", field="engine")
    numpy_reason = isinstance(design, FlatInputDesign) and law.design_reason(design, "numpy")
    if engine == "numpy" and numpy_reason:
        raise OptionError(f"the numpy engine does not apply: {numpy_reason}", field="engine")
    if engine == "auto":
        if reason is None:
            return "numba"
        return "numpy" if "numpy" in engines and not noisy and not numpy_reason else "python"
    return engine


_SAID: set = set()


def _say_once(message: str) -> None:
    """``message`` on stderr, the first time this process says it."""
    if message not in _SAID:
        _SAID.add(message)
        print(f"flatinput: {message}", file=sys.stderr)


def freeze(value):
    if isinstance(value, dict):
        return tuple(sorted(value.items()))
    return tuple(value) if isinstance(value, (list, np.ndarray)) else value
