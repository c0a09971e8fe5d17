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
from typing import Callable

import numpy as np

from ..engines import codegen
from ..engines.holds import constant_warnings, hold_warnings, probes_apply
from ..engines.references import ExpressionReference, require_finite_derivatives
from ..engines.simulation import run_python
from ..errors import OptionError
from ..laws.registry import (CONTROLLERS, DEFAULT_COMPENSATOR, DEFAULT_CONTROLLER, ENGINES,
                             compensator_for, unsupported)
from ..laws.spec import LoopSpec
from ..program.loop import metric_selection, noise_level, noise_seed, steps_per_period
from ..results.metrics import METRIC_NAMES
from ..support.budget import symbolic_deadline
from ..symbolic.calculus import is_small
from ..symbolic.crossings import crossing_warnings
from ..symbolic.design import DesignRecipe, FlatInputDesign
from ..symbolic.internal import reference_values, reference_warnings
from ..symbolic.kernels import numeric_model
from .compiled import CompiledSweep
from .loops import compiled_sweep, spread_starts
from .plans import load_plan, plan_key, save_plan
from .scenarios import free_names, table_digest

__all__ = ["SweepSpec", "prepare", "choose_engine", "engine_reason", "PREFERENCE", "check_noise",
           "check_reference", "internal_warnings", "failure_warnings", "freeze"]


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
    compiled: CompiledSweep | None = None   # what the compiled kernel's chunks run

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
            jobs: int) -> tuple[SweepSpec, list[str], Callable[[], list[str]]]:
    """The sweep's job, its warnings, and what says what may explain untracked
    scenarios (:func:`failure_warnings`, called after the run where some did not
    track); sets ``options["engine"]``.

    What follows from the design and the options alone (the engine, the
    kernels' names, the warnings) is the plan, kept on disk
    (:mod:`flatinput.sweeps.plans`): a repeated sweep derives none of it again.
    """
    cache = codegen.cache_dir()
    key = plan_key(chosen.recipe.fingerprint(), reference, x0, names,
                   sorted((k, repr(freeze(v))) for k, v in options.items()),
                   list(metric_selection(metrics)))
    plan = load_plan(cache, key)
    saved = [json.dumps(plan, sort_keys=True)]

    def save() -> None:
        if json.dumps(plan, sort_keys=True) != saved[0]:
            save_plan(cache, key, plan)
            saved[0] = json.dumps(plan, sort_keys=True)
    with symbolic_deadline("the symbolic preparation of the sweep"):
        known = plan.get("engine")
        if known == "python" or (known == "numba" and codegen.numba_available()):
            options["engine"] = known
        else:
            options["engine"] = plan["engine"] = choose_engine(options, names, chosen, spec)
        compiled = options["engine"] == "numba"
        job = SweepSpec(chosen.recipe, reference, tuple(x0), tuple(names),
                        tuple(sorted((k, freeze(v)) for k, v in options.items())),
                        metric_selection(metrics),
                        table_digest(table),
                        threads=int(jobs) if compiled and jobs > 1 else 0)
        if compiled:
            job = _with_kernels(job, chosen, table, plan.setdefault("kernels", {}))
        said = plan.setdefault("warnings", {})
        warnings = internal_warnings(chosen, reference, names, table, options, said)
    save()

    def explain() -> list[str]:
        found = failure_warnings(chosen, reference, names, table, options, spec, said, x0)
        save()
        return [text for text in found if text not in warnings]
    return job, warnings, explain


def _with_kernels(job: SweepSpec, design, table, known: dict) -> SweepSpec:
    """``job`` with its compiled kernels, one per controller period: those ``known``
    (the plan's, updated here) are loaded, the others generated."""
    names = list(job.names)
    periods = sorted(set(table[:, names.index("dt")].tolist())) if "dt" in names else [None]
    job = replace(job, kernels=tuple((float(k), v) for k, v in known.items()))
    compiled = compiled_sweep(job, design, periods)
    known.update({repr(kernel.dt): kernel.name for kernel in compiled.periods})
    return replace(job, kernels=tuple((float(k), v) for k, v in known.items()),
                   compiled=compiled)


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


def internal_warnings(design, reference: str, names, table, options, known: dict,
                      fast_modes: bool = False) -> list[str]:
    """The internal-dynamics warnings of up to 20 scenarios spread over the table
    (their references' values, the largest swept dt), remembered per design and in
    ``known`` (the plan's, updated here); with ``fast_modes``, those that explain
    untracked runs too (:func:`~flatinput.symbolic.internal.reference_warnings`)."""
    controller = CONTROLLERS.get(options.get("controller", DEFAULT_CONTROLLER))
    if design.m == 0 or not len(table):
        return []
    dt, t_final = _probe_period(names, table, options), float(options["t_final"])
    predicts = bool(getattr(controller, "predicts_over_hold", False))
    # (a law that plans, NMPC, is told the reference's own limit only, as by simulate)
    integrates = getattr(controller, "integrates_internal_dynamics", True)
    found: list[str] = []
    for values, reference_of_row in _spread_references(reference, names, table):
        key = repr((reference, values, t_final, dt, predicts, fast_modes, integrates))
        warnings = design.derived("sweep_warnings", key, lambda: known[key] if key in known else
                                  reference_warnings(design, reference_of_row, t_final, dt,
                                                     predicts_hold=predicts,
                                                     fast_modes=fast_modes) if integrates
                                  else crossing_warnings(design, reference_of_row, t_final))
        known[key] = list(warnings)
        found += [text for text in warnings if text not in found]
    for stale in list(known)[:max(0, len(known) - _KNOWN_WARNINGS)]:
        del known[stale]              # random references add keys: the oldest go first
    more = [f"and {len(found) - 4} more such warnings (flatinput analyze)"] if found[4:] else []
    return [f"in some scenarios: {text}" for text in found[:4]] + more


def failure_warnings(design, reference: str, names, table, options, spec: LoopSpec,
                     known: dict, x0=()) -> list[str]:
    """What may explain a sweep's untracked scenarios: an internal mode fast against
    dt, whether the sampled loop holds the spread scenarios' reference values at
    the largest swept dt (:func:`flatinput.engines.holds.hold_warnings`), and where
    a filter's constant cannot be told from a state at the spread scenarios' starts
    ``x0`` (:func:`flatinput.engines.holds.constant_warnings`); remembered in
    ``known`` (the plan's, updated here)."""
    found = internal_warnings(design, reference, names, table, options, known, fast_modes=True)
    found += _constant_warnings(spec, x0, names, table, known)
    if not len(table) or not probes_apply(spec):
        return found
    try:
        probe = replace(spec, dt=_probe_period(names, table, options),
                        t_final=float(options["t_final"]))
        steps_per_period(probe.dt, probe.h)
    except OptionError:                       # (h does not divide the largest dt)
        return found
    references = _spread_references(reference, names, table)
    key = repr(("holds", reference, [values for values, _ in references], repr(probe)))
    if key not in known:
        values = [v for _, r in references for v in reference_values(r, probe.t_final)[0]]
        known[key] = [f"in some scenarios: {text}"
                      for text in hold_warnings(probe, values, run_python)]
    return found + known[key]


def _constant_warnings(spec: LoopSpec, x0, names, table, known: dict) -> list[str]:
    """:func:`~flatinput.engines.holds.constant_warnings` at the starts of the spread
    scenarios (:func:`_spread_rows`), each text once; remembered in ``known``."""
    if spec.sensing["constant"] is None or not len(table) or not len(x0):
        return []
    key = repr(("constant", list(x0), table[_spread_rows(table)].tolist(), repr(spec)))
    if key not in known:
        starts = spread_starts(spec.design.system, list(x0), names, table[_spread_rows(table)])
        texts = dict.fromkeys(text for start in starts for text in constant_warnings(spec, start))
        known[key] = [f"in some scenarios: {text}" for text in texts]
    return list(known[key])


def _probe_period(names, table, options) -> float:
    """The largest controller period of the sweep."""
    return float(table[:, names.index("dt")].max() if "dt" in names else options.get("dt", 0.1))


def _spread_references(reference: str, names, table) -> list:
    """The distinct references of the spread scenarios (:func:`_spread_rows`), each
    with the values of its swept names."""
    used = [k for k in names if k in free_names(reference)]
    rows = dict.fromkeys(tuple(float(table[r, names.index(k)]) for k in used)
                         for r in _spread_rows(table))
    return [(values, ExpressionReference(reference, dict(zip(used, values))))
            for values in rows]


#: Reference values whose warnings one plan record keeps.
_KNOWN_WARNINGS = 500


#: The engines ``engine="auto"`` tries, fastest first.
PREFERENCE = ("numba", "python")

_NO_NUMBA = "numba is not installed here (it comes with flatinput: pip install numba)"

_LARGE = ("this design's expressions are so large that its kernel compiles for minutes (the "
          "six-state cart's: 89 s, once; then 70x the Python engine's speed)")


def engine_reason(engine: str, options: dict, names, design=None,
                  spec: LoopSpec | None = None) -> str | None:
    """Why ``engine`` cannot run this sweep, or None where it can.

    The controller and compensator classes say which engines run them
    (:func:`~flatinput.laws.registry.unsupported`); with ``design`` (and ``spec``)
    the design may rule an engine out too: an equation the kernel cannot solve, a
    law's own reason.
    """
    controller = spec.controller if spec is not None else options.get("controller",
                                                                       DEFAULT_CONTROLLER)
    compensator = options.get("compensator", DEFAULT_COMPENSATOR)
    reason = unsupported(engine, controller, compensator, options.get("integrator", "rk4"))
    if reason is None and engine == "numba" and isinstance(design, FlatInputDesign) \
            and spec is not None:
        reason = compensator_for(numeric_model(design), spec).unsupported("numba")
    if reason is None and isinstance(design, FlatInputDesign) and controller in CONTROLLERS:
        reason = CONTROLLERS[controller].design_reason(design, engine)
    if reason is None and engine == "numba" and not codegen.numba_available():
        reason = _NO_NUMBA
    return reason


def compiles_slowly(design) -> bool:
    """Whether ``design``'s kernel would take minutes to compile (its expressions are
    large): ``engine="auto"`` then runs the sweep on the Python engine."""
    return isinstance(design, FlatInputDesign) and (
        design.is_large() or not is_small(design.output_derivatives[-1], 5000))


def choose_engine(options: dict, names, design=None, spec: LoopSpec | None = None) -> str:
    """The engine of a sweep: the one named in ``options`` (an OptionError says why it
    does not apply), or for ``engine="auto"`` the first of :data:`PREFERENCE` that
    applies (:func:`engine_reason`)."""
    engine = options.get("engine", "auto")
    if engine not in ("auto", *ENGINES):
        renamed = {"scalar": " (the 'scalar' engine is now called 'python')",
                   "numpy": " (the NumPy engine is retired: numba, the compiled kernel, runs "
                            "what it ran; python, the reference, where numba cannot)"
                   }.get(engine, "")
        raise OptionError(f"unknown engine {engine!r} (auto, {', '.join(ENGINES)}){renamed}",
                         field="engine")
    if engine != "auto":
        reason = engine_reason(engine, options, names, design, spec)
        if reason:
            raise OptionError(f"the {engine} engine does not apply: {reason}", field="engine")
        if engine == "numba" and compiles_slowly(design):
            _say_once(f"{_LARGE}: compiling")
        return engine
    for candidate in PREFERENCE:
        reason = engine_reason(candidate, options, names, design, spec)
        if candidate == "numba" and reason is None and compiles_slowly(design):
            _say_once(f"{_LARGE}: this sweep runs on the Python engine (engine='numba' "
                      "compiles it)")
            continue
        if reason is None:
            return candidate
        if reason == _NO_NUMBA:
            _say_once("numba is not installed here (it comes with flatinput; pip install "
                      "numba): sweeps run on the Python engine, tens to hundreds of times "
                      "slower (jobs=N runs N processes)")
    return "python"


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
