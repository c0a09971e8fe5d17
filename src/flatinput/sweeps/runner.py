"""Sweeps: one closed loop evaluated over many scenarios, streamed to a file.

Swept names are the free names of the reference and initial-state
expressions, model parameters (plant mismatch), ``dt`` (controller period)
and ``noise`` (measurement-noise standard deviation).  Scenarios
(:mod:`flatinput.sweeps.scenarios`) run in chunks (:mod:`flatinput.sweeps.executors`) on
the compiled kernel, the vectorised NumPy engine or the reference simulator,
in this process, on local processes (``jobs``) or on a Dask cluster
(``scheduler``).  Finished chunks are appended, in scenario order, to the
folder ``OUT.partial/`` and flushed at once (:mod:`flatinput.results.tables`), so an
interrupted sweep keeps every finished row; ``resume=True`` runs only the
missing scenarios, and the final CSV, Parquet or Feather file appears
atomically.  With ``keep=False`` the rows go to the file only, and memory
stays bounded by the chunk size whatever the number of scenarios.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import signal
import sys
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..engines import codegen
from ..symbolic.design import DesignRecipe, FlatInputDesign, design
from ..model.system import load_model
from ..errors import FileError, OptionError
from ..support.budget import symbolic_deadline
from .executors import execute, has_verdict, loop_spec, register_design, sweep_kernel
from ..symbolic.internal import reference_warnings
from ..engines.references import ExpressionReference, require_finite_derivatives
from ..results.run import require_pandas
from .scenarios import free_names as _free_names
from ..symbolic.kernels import numeric_model
from ..laws.registry import CONTROLLERS, DEFAULT_COMPENSATOR, ENGINES, compensator_for, unsupported
from ..program.loop import metric_selection, noise_level
from ..results.metrics import METRIC_NAMES, TIMING_METRICS
from .plans import load_plan, plan_key, save_plan
from .scenarios import check_names, chunks, expand_scenarios
from ..laws.spec import LoopSpec
from ..symbolic.calculus import is_small
from .partials import PartialTable
from ..results.tables import concatenate, read_table, table_format

__all__ = ["sweep", "expand_scenarios", "SweepSpec", "SweepTable", "SweepSummary",
           "COLUMNS_AFTER_NAMES",
           "read_table", "choose_engine", "SWEEP_OPTIONS"]

#: CSV columns after the swept names, with every metric (``metrics`` selects fewer;
#: ``tracked`` is there when they include what it reads).
COLUMNS_AFTER_NAMES = ("status", "status_time", "tracked", *METRIC_NAMES)

#: Options of :func:`sweep` that reach the loop (besides the scenario axes).
SWEEP_OPTIONS = ("t_final", "dt", "h", "controller", "compensator", "gains", "poles", "u_init",
                 "integrator", "stop_at_domain_exit", "divergence_bound", "settle_time",
                 "baseline_poles", "rtol", "atol", "tolerance", "noise", "noise_seed", "engine",
                 "controller_options")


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


def sweep(design_or_system, reference: str, x0: Sequence, values: Mapping | None = None,
          grid: Mapping | None = None, random: Mapping | None = None,
          samples: int | None = None, seed: int | None = None, out: str | Path | None = None,
          resume: bool = False, jobs: int = 1, chunk_size: int | None = None,
          scheduler: str | None = None, progress: bool | None = None, alpha=None,
          metrics: Sequence[str] | None = None, keep: bool = True,
          **simulate_options) -> "SweepTable | SweepSummary":
    """Evaluate one closed loop over many scenarios.

    Parameters
    ----------
    design_or_system : FlatInputDesign or System
        The design (used as it is here, and rebuilt from its full recipe in
        worker processes) or the model (designed with ``alpha``).
    reference : str
        y*(t) as an expression in ``t`` and swept names.
    x0 : sequence of str or float
        Initial state entries, expressions in swept names.
    values, grid, random, samples, seed
        Scenario expansion, see :func:`expand_scenarios`.
    out : str or Path, optional
        The file to write: ``.csv``, or ``.parquet``, ``.feather``/``.arrow``
        (these need pyarrow).  Rows stream to the folder ``OUT.partial/`` and
        become ``OUT`` when the sweep completes.
    resume : bool
        Continue an interrupted sweep from ``OUT.partial/``.
    jobs : int
        Local worker processes on the NumPy and Python engines (1: run in
        this process).  On the numba engine one process runs the compiled
        kernel, on ``jobs`` threads when ``jobs`` > 1, else on every core;
        Dask workers run it on as many threads as each worker has.
    chunk_size : int, optional
        Scenarios per chunk (default 500 on the NumPy and Python engines,
        10,000 on the compiled kernel); memory grows with it.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``), or a
        ``distributed.Client``.
    progress : bool, optional
        A progress bar (tqdm) with scenarios/s and time left, on stderr or in
        the notebook (default: when stderr is a terminal, or in Jupyter).
    metrics : sequence of str, optional
        The metric columns to measure, names of
        :data:`~flatinput.results.metrics.METRIC_NAMES` (default: all).  The compiled
        kernel then skips the per-step work of the others, which pays when
        only, say, ``final_error`` matters in a large Monte Carlo run.
    keep : bool
        Keep the rows in memory and return them (default).  ``False`` needs
        ``out``: the rows go to the file only, memory stays bounded by
        ``chunk_size``, and a :class:`SweepSummary` is returned.
    **simulate_options
        ``t_final`` (default 20), ``dt``, ``h``, ``controller``, ``compensator``, ``gains``,
        ``poles``, ``u_init``, ``stop_at_domain_exit``, ``divergence_bound``,
        ``settle_time``, ``noise`` (a fixed standard deviation),
        ``noise_seed`` and ``engine``: ``"auto"`` (default: the compiled numba
        kernel where it applies, else NumPy), ``"numba"``, ``"numpy"`` (the
        vectorised engine) or ``"python"`` (:func:`~flatinput.engines.simulation.simulate`
        per scenario; baselines always run here).

    Returns
    -------
    SweepTable or SweepSummary
        A dict: column name -> numpy array, one entry per scenario, sorted by
        ``scenario``: the swept names, ``status``, ``status_time``,
        ``tracked`` (when the metrics include what it reads) and the
        requested metrics; its ``warnings`` say where the scenarios'
        references meet internal dynamics that are not stable or too fast,
        and its ``summary`` counts the outcomes.  With ``keep=False``, only
        that summary.

    Raises
    ------
    OptionError
        If a swept name is not used anywhere, an expression uses an unswept
        name, an option or metric name is unknown or its value invalid, or
        the partial file belongs to another sweep.
    """
    if isinstance(design_or_system, FlatInputDesign):
        if alpha is not None and str(alpha) != design_or_system.recipe.alpha:
            raise OptionError("alpha is given twice: by the design and by alpha=; "
                             "pass the system, or a design made with that alpha",
                             field="alpha")
        chosen = design_or_system
    elif isinstance(design_or_system, (str, os.PathLike)):     # a model's name or file
        chosen = design(load_model(design_or_system), alpha=alpha)
    else:
        chosen = design(design_or_system, alpha=alpha)
    system = chosen.system
    if isinstance(x0, (str, bytes)) or not isinstance(x0, (Sequence, np.ndarray)):
        raise OptionError(f"x0 must be a list of expressions or numbers, got {x0!r}"[:200],
                         field="x0")
    if out is not None and not isinstance(out, (str, os.PathLike)):
        raise OptionError(f"out must be a file path, got {out!r}"[:200], field="out")
    if resume and out is None:
        raise OptionError("resume=True continues the partial rows of a file: give out=",
                         field="resume")
    if chunk_size is not None and not (isinstance(chunk_size, (int, np.integer))
                                       and chunk_size >= 1):
        raise OptionError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}",
                         field="chunk_size")
    if not (isinstance(jobs, (int, np.integer)) and jobs >= 1):
        raise OptionError(f"jobs must be a whole number >= 1, got {jobs!r}", field="jobs")
    if out is not None and not Path(out).resolve().parent.is_dir():
        raise FileError(f"the folder of {out} does not exist", field="out")
    if out is not None and Path(out).is_dir():
        raise FileError(f"cannot write {out}: it is a folder", field="out")
    if out is not None:
        table_format(out)
    if not keep and out is None:
        raise OptionError("keep=False needs a file to write the rows to (out=)", field="keep")
    unknown = sorted(set(simulate_options) - set(SWEEP_OPTIONS))
    if unknown:
        raise OptionError(f"unknown option(s) {', '.join(unknown)} (choose from "
                         f"{', '.join(SWEEP_OPTIONS)})", field="sweep")
    names, table = expand_scenarios(values, grid, random, samples, seed)
    check_names(system, reference, x0, names)
    _check_noise(simulate_options.get("noise"), names, table)
    options = {"t_final": 20.0, **simulate_options}
    loop = {k: v for k, v in options.items() if k not in ("noise", "noise_seed", "engine")}
    spec = LoopSpec.make(chosen, metrics=metrics, **loop)     # every option checked here once
    _check_reference(chosen, str(reference), names, table, options)   # before any kernel
    job, warnings = _prepare(chosen, str(reference), [str(v) for v in x0], names, table,
                             options, metrics, spec, jobs)
    compiled = options["engine"] == "numba"
    if chunk_size is None:     # the kernel threads over a chunk: larger ones keep cores busy
        chunk_size = 10_000 if compiled else 500
    if compiled:
        jobs = 1   # one process; the kernel runs its scenarios on ``jobs`` threads itself
    register_design(chosen.recipe.fingerprint(), chosen)
    verdict = ["tracked"] if has_verdict(job.metrics) else []
    # The Python engine also times each controller step (what NMPC costs online).
    timing = list(TIMING_METRICS) if options["engine"] == "python" else []
    columns = ["scenario", *names, "status", "status_time", *verdict, *job.metrics, *timing]
    summary = SweepSummary(warnings=warnings, path=None if out is None else Path(out),
                           tracked=0 if verdict else None)
    partial = (PartialTable(Path(out), job.fingerprint(), columns, resume)
               if out is not None else None)
    kept = []
    show = (sys.stderr.isatty() or "ipykernel" in sys.modules) if progress is None else progress
    previous_handler = _raise_on_sigterm()
    try:
        if partial is not None:
            done = partial.recover(columns if keep else ["scenario", "status", *verdict])
            summary.add(done)
            if keep:
                kept.append(done)
        start = partial.done if partial is not None else 0
        # no more local processes than cores, nor than chunks to run
        jobs = max(1, min(jobs, len(os.sched_getaffinity(0)),
                          -(-(len(table) - start) // chunk_size)))
        with _progress_bar(len(table), start, show) as bar:
            for chunk in execute(job, chunks(np.arange(start, len(table)), table, chunk_size),
                                 jobs, scheduler):
                if partial is not None:
                    partial.append(chunk)
                summary.add(chunk)
                if keep:
                    kept.append(chunk)
                bar.update(len(chunk["scenario"]))
        if partial is not None:
            partial.finish()
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        if partial is not None:
            partial.close()
    if not keep:
        return summary
    return SweepTable(concatenate([k for k in kept if len(k["scenario"])], columns), warnings)


@dataclass
class SweepSummary:
    """The outcome of a sweep without its rows: what ``sweep(keep=False)`` returns
    and what :attr:`SweepTable.summary` says.

    Attributes
    ----------
    scenarios : int
        How many scenarios ran.
    statuses : dict of str to int
        How many ended in each status.
    tracked : int or None
        How many tracked (None when the metrics do not include what the
        verdict reads).
    warnings : list of str
        What the internal dynamics say about the scenarios' references.
    path : Path or None
        The file written.
    """

    scenarios: int = 0
    statuses: dict = field(default_factory=dict)
    tracked: int | None = None
    warnings: list = field(default_factory=list)
    path: Path | None = None

    def add(self, chunk: dict) -> None:
        """Count the rows of one chunk."""
        self.scenarios += len(chunk["scenario"])
        labels, counts = np.unique(np.asarray(chunk["status"], dtype=str), return_counts=True)
        for label, count in zip(labels.tolist(), counts.tolist()):
            self.statuses[label] = self.statuses.get(label, 0) + count
        if self.tracked is not None:
            self.tracked += int(np.count_nonzero(chunk["tracked"]))

    def __str__(self) -> str:
        # "ok" is a status (the run stayed in the domain), not the verdict: say both
        untracked = self.statuses.get("ok", 0) - (self.tracked or 0)
        followed = ("" if self.tracked is None else
                    f"tracked {self.tracked} (ok but not tracked {untracked}); ")
        wrote = "" if self.path is None else f"; wrote {self.path}"
        return (f"{self.scenarios} scenarios: {followed}ended " +
                ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items())) + wrote)


class SweepTable(dict):
    """Column name -> array, one entry per scenario; ``warnings`` lists what the
    internal dynamics say about the scenarios' references (see
    :func:`flatinput.symbolic.internal.reference_warnings`)."""

    def __init__(self, columns: dict, warnings: list | None = None):
        super().__init__(columns)
        self.warnings = list(warnings or [])

    @property
    def summary(self) -> SweepSummary:
        """The counts of the outcomes (see :class:`SweepSummary`)."""
        counted = SweepSummary(warnings=self.warnings,
                               tracked=0 if "tracked" in self else None)
        if "status" in self:
            counted.add(self)
        return counted

    def to_pandas(self):
        """The table as a ``pandas.DataFrame``, one row per scenario (pandas is optional).
        polars: ``polars.DataFrame(dict(table))``; xarray: ``table.to_pandas().to_xarray()``."""
        return require_pandas().DataFrame(dict(self))


def _prepare(chosen, reference: str, x0: list, names, table, options: dict, metrics, spec,
             jobs: int) -> tuple[SweepSpec, list[str]]:
    """The sweep's job and warnings; sets ``options["engine"]``.

    What follows from the design and the options alone (the engine, the
    kernels' names, the warnings) is the plan, kept on disk
    (:mod:`flatinput.sweeps.plans`): a repeated sweep derives none of it again.
    """
    cache = codegen.cache_dir()
    key = plan_key(chosen.recipe.fingerprint(), reference, x0, names,
                   sorted((k, repr(_freeze(v))) for k, v in options.items()),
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
                        tuple(sorted((k, _freeze(v)) for k, v in options.items())),
                        metric_selection(metrics),
                        hashlib.sha256(np.ascontiguousarray(table).tobytes()).hexdigest()[:16],
                        threads=int(jobs) if compiled and jobs > 1 else 0)
        if compiled:
            job = _with_kernels(job, chosen, table, plan.setdefault("kernels", {}))
        warnings = _internal_warnings(chosen, reference, names, table, options,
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


def _check_noise(noise, names, table) -> None:
    """The noise option and a swept ``noise`` column are standard deviations: >= 0."""
    for level in ([] if noise is None else [noise]) + (
            np.unique(table[:, names.index("noise")]).tolist() if "noise" in names else []):
        noise_level(level)


def _spread_rows(table) -> np.ndarray:
    """Up to 20 scenarios spread over the table: those a sweep checks before it runs."""
    return np.unique(np.linspace(0, len(table) - 1, min(20, len(table))).astype(int))


def _check_reference(design, reference: str, names, table, options) -> None:
    """The reference's n derivatives are finite at every sample of the spread scenarios
    (else an OptionError: no scenario could run); the engines report the others'."""
    if not len(table):
        return
    used = [k for k in names if k in _free_names(reference)]
    rows = _spread_rows(table)
    dt = float(table[:, names.index("dt")].min()) if "dt" in names else float(
        options.get("dt", 0.1))
    times = np.arange(0.0, float(options["t_final"]), dt)
    require_finite_derivatives(reference, design.n, times,
                               {k: table[rows, names.index(k)] for k in used})


def _internal_warnings(design, reference: str, names, table, options, known: dict) -> list[str]:
    """The internal-dynamics warnings of up to 20 scenarios spread over the table
    (their references' values, the largest swept dt), remembered per design and in
    ``known`` (the plan's, updated here)."""
    if design.m == 0 or not len(table):
        return []
    used = [k for k in names if k in _free_names(reference)]
    rows = _spread_rows(table)
    dt = float(table[:, names.index("dt")].max() if "dt" in names else options.get("dt", 0.1))
    t_final, found = float(options["t_final"]), []      # (found: list of str)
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
    for a law that NumPy does not run: the shaped law, the baselines).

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
    noisy = bool(options.get("noise")) or "noise" in names
    engines = CONTROLLERS[controller].engines
    if not engines & {"numba", "numpy"}:
        if engine in ("numba", "numpy"):
            raise OptionError(f"the '{controller}' controller runs on the python engine only",
                             field="engine")
        return "python"
    if engine == "numpy" and "numpy" not in engines:
        raise OptionError(f"the '{controller}' controller runs on the "
                         f"{' and '.join(sorted(engines))} engines only",
                         field="engine")
    reason = unsupported("numba", controller, compensator, noisy,
                         options.get("integrator", "rk4"))
    if reason is None and isinstance(design, FlatInputDesign):
        # The kernel prints SymPy expressions: a huge model stays on the NumPy path.
        if design.is_large() or not is_small(design.output_derivatives[-1], 5000):
            reason = "the design's expressions are too large to compile"
        elif spec is not None:
            reason = compensator_for(numeric_model(design), spec).unsupported("numba")
    if reason is None and not codegen.numba_available():
        reason = "numba is not installed here (it comes with flatinput: pip install numba)"
        if engine == "auto":
            _say_once("numba is not installed here (it comes with flatinput; pip install "
                      "numba): sweeps run on the NumPy engine, tens to hundreds of times slower")
    if engine == "numba" and reason:
        raise OptionError(f"the numba engine does not apply: {reason}", field="engine")
    if engine == "auto":
        if reason is None:
            return "numba"
        return "numpy" if "numpy" in engines else "python"
    return engine


_SAID: set = set()


def _say_once(message: str) -> None:
    """``message`` on stderr, the first time this process says it."""
    if message not in _SAID:
        _SAID.add(message)
        print(f"flatinput: {message}", file=sys.stderr)


def _freeze(value):
    if isinstance(value, dict):
        return tuple(sorted(value.items()))
    return tuple(value) if isinstance(value, (list, np.ndarray)) else value


def _raise_on_sigterm():
    def handler(signum, frame):
        raise KeyboardInterrupt("terminated")
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        return signal.getsignal(signal.SIGTERM)


def _progress_bar(total: int, done: int, enabled: bool):
    """A tqdm bar (scenarios, scenarios/s, time left): a widget in a notebook that
    has ipywidgets, text on stderr elsewhere."""
    if enabled and "ipykernel" in sys.modules and importlib.util.find_spec("ipywidgets"):
        from tqdm.notebook import tqdm
    else:
        from tqdm import tqdm
    return tqdm(total=total, initial=done, unit=" scenarios", unit_scale=True,
                disable=not enabled or total == 0, file=sys.stderr, smoothing=0.3,
                dynamic_ncols=True)
