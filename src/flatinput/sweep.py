"""Sweeps: one closed loop evaluated over many scenarios, streamed to a file.

Swept names are the free names of the reference and initial-state
expressions, model parameters (plant mismatch), ``dt`` (controller period)
and ``noise`` (measurement-noise standard deviation).  Scenarios
(:mod:`flatinput.scenarios`) run in chunks (:mod:`flatinput.executors`) on
the compiled kernel, the vectorised NumPy engine or the scalar simulator,
in this process, on local processes (``jobs``) or on a Dask cluster
(``scheduler``).  Finished chunks are appended to ``OUT.partial`` and
flushed at once (:mod:`flatinput.tables`), so an interrupted sweep keeps
every finished row; ``resume=True`` runs only the missing scenarios, and the
final file appears atomically, sorted by scenario.
"""

from __future__ import annotations

import hashlib
import json
import signal
import sys
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from . import codegen
from .design import DesignRecipe, FlatInputDesign, design
from .errors import ModelError
from .executors import execute, has_verdict, register_design
from .internal import reference_warnings
from .references import ExpressionReference
from .results import require_pandas
from .scenarios import free_names as _free_names
from .kernels import numeric_model
from .laws import CONTROLLERS, compensator_for, unsupported
from .loop import metric_selection
from .metrics import METRIC_NAMES, TIMING_METRICS
from .scenarios import check_names, chunks, expand_scenarios
from .spec import LoopSpec
from .symbolic import is_small
from .tables import append_rows, concatenate, open_partial, read_table, write_final

__all__ = ["sweep", "expand_scenarios", "SweepSpec", "SweepTable", "COLUMNS_AFTER_NAMES",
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
          resume: bool = False, jobs: int = 1, chunk_size: int = 500,
          scheduler: str | None = None, progress: bool | None = None, alpha=None,
          metrics: Sequence[str] | None = None, **simulate_options) -> dict:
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
        CSV file to write (streamed to ``OUT.partial``, renamed when complete).
    resume : bool
        Continue an interrupted sweep from ``OUT.partial``.
    jobs : int
        Local worker processes (1: run in this process).
    chunk_size : int
        Scenarios per vectorised chunk.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``), or a
        ``distributed.Client``.
    progress : bool, optional
        Progress bar on stderr (default: when stderr is a terminal).
    metrics : sequence of str, optional
        The metric columns to measure, names of
        :data:`~flatinput.metrics.METRIC_NAMES` (default: all).  The compiled
        kernel then skips the per-step work of the others, which pays when
        only, say, ``final_error`` matters in a large Monte Carlo run.
    **simulate_options
        ``t_final`` (default 20), ``dt``, ``h``, ``controller``, ``compensator``, ``gains``,
        ``poles``, ``u_init``, ``stop_at_domain_exit``, ``divergence_bound``,
        ``settle_time``, ``noise`` (a fixed standard deviation),
        ``noise_seed`` and ``engine``: ``"auto"`` (default: the compiled numba
        kernel where it applies, else NumPy), ``"numba"``, ``"numpy"`` (the
        vectorised engine) or ``"scalar"`` (:func:`~flatinput.simulation.simulate`
        per scenario; baselines always run here).

    Returns
    -------
    SweepTable
        A dict: column name -> numpy array, one entry per scenario, sorted by
        ``scenario``: the swept names, ``status``, ``status_time``,
        ``tracked`` (when the metrics include what it reads) and the
        requested metrics; its ``warnings`` say where the scenarios'
        references meet internal dynamics that are not stable or too fast.

    Raises
    ------
    ModelError
        If a swept name is not used anywhere, an expression uses an unswept
        name, an option or metric name is unknown or its value invalid, or
        the partial file belongs to another sweep.
    """
    if isinstance(design_or_system, FlatInputDesign):
        if alpha is not None and str(alpha) != design_or_system.recipe.alpha:
            raise ModelError("alpha is given twice: by the design and by alpha=; "
                             "pass the system, or a design made with that alpha",
                             field="alpha")
        chosen = design_or_system
    else:
        chosen = design(design_or_system, alpha=alpha)
    system = chosen.system
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise ModelError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}",
                         field="chunk_size")
    if not (isinstance(jobs, (int, np.integer)) and jobs >= 1):
        raise ModelError(f"jobs must be a whole number >= 1, got {jobs!r}", field="jobs")
    if out is not None and not Path(out).resolve().parent.is_dir():
        raise ModelError(f"the folder of {out} does not exist", field="out")
    if out is not None and Path(out).is_dir():
        raise ModelError(f"cannot write {out}: it is a folder", field="out")
    unknown = sorted(set(simulate_options) - set(SWEEP_OPTIONS))
    if unknown:
        raise ModelError(f"unknown option(s) {', '.join(unknown)} (choose from "
                         f"{', '.join(SWEEP_OPTIONS)})", field="sweep")
    names, table = expand_scenarios(values, grid, random, samples, seed)
    check_names(system, reference, x0, names)
    options = {"t_final": 20.0, **simulate_options}
    loop = {k: v for k, v in options.items() if k not in ("noise", "noise_seed", "engine")}
    spec = LoopSpec.make(chosen, metrics=metrics, **loop)     # every option checked here once
    options["engine"] = choose_engine(options, names, chosen, spec)
    if options["engine"] == "numba":
        jobs = 1   # the kernel runs its scenarios on all cores itself (numba prange)
    job = SweepSpec(chosen.recipe, str(reference), tuple(str(v) for v in x0), tuple(names),
                    tuple(sorted((k, _freeze(v)) for k, v in options.items())),
                    metric_selection(metrics),
                    hashlib.sha256(np.ascontiguousarray(table).tobytes()).hexdigest()[:16])
    register_design(chosen.recipe.fingerprint(), chosen)
    verdict = ["tracked"] if has_verdict(job.metrics) else []
    # The scalar engine also times each controller step (what NMPC costs online).
    timing = list(TIMING_METRICS) if options["engine"] == "scalar" else []
    columns = ["scenario", *names, "status", "status_time", *verdict, *job.metrics, *timing]
    partial = Path(str(out) + ".partial") if out is not None else None
    finished = ([open_partial(partial, job.fingerprint(), columns, resume)]
                if partial is not None else [])
    done = set(finished[0]["scenario"].tolist()) if finished and finished[0] else set()
    todo = np.arange(len(table))
    if done:
        todo = np.setdiff1d(todo, np.fromiter(done, int, len(done)))
    parts = chunks(todo, table, names, chunk_size)
    show = sys.stderr.isatty() if progress is None else progress
    bar = _Progress(len(table), len(done), enabled=show)
    previous_handler = _raise_on_sigterm()
    try:
        for chunk in execute(job, parts, jobs, scheduler):
            finished.append(chunk)
            if partial is not None:
                append_rows(partial, columns, chunk)
            bar.advance(len(chunk["scenario"]))
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        bar.close()
    result = SweepTable(concatenate([f for f in finished if f], columns),
                        _internal_warnings(chosen, str(reference), names, table, options))
    if out is not None:
        write_final(Path(out), columns, result)
        partial.unlink()
    return result


class SweepTable(dict):
    """Column name -> array, one entry per scenario; ``warnings`` lists what the
    internal dynamics say about the scenarios' references (see
    :func:`flatinput.internal.reference_warnings`)."""

    def __init__(self, columns: dict, warnings: list | None = None):
        super().__init__(columns)
        self.warnings = list(warnings or [])

    def to_pandas(self):
        """The table as a ``pandas.DataFrame``, one row per scenario (pandas is optional).
        polars: ``polars.DataFrame(dict(table))``; xarray: ``table.to_pandas().to_xarray()``."""
        return require_pandas().DataFrame(dict(self))


def _internal_warnings(design, reference: str, names, table, options) -> list[str]:
    """The internal-dynamics warnings of up to 20 scenarios spread over the table
    (their references' values, the largest swept dt), remembered per design."""
    if design.m == 0 or not len(table):
        return []
    used = [k for k in names if k in _free_names(reference)]
    rows = np.unique(np.linspace(0, len(table) - 1, min(20, len(table))).astype(int))
    dt = float(table[:, names.index("dt")].max()) if "dt" in names else float(
        options.get("dt", 0.1))
    cache = design.__dict__.setdefault("_sweep_warnings", {})
    found: list[str] = []
    for values in dict.fromkeys(tuple(float(table[r, names.index(k)]) for k in used)
                                for r in rows):
        key = (reference, values, float(options["t_final"]), dt)
        if key not in cache:
            ref = ExpressionReference(reference, dict(zip(used, values)))
            cache[key] = reference_warnings(design, ref, float(options["t_final"]), dt)
        found += [text for text in cache[key] if text not in found]
    return [f"in some scenarios: {text}" for text in found[:4]]


def choose_engine(options: dict, names, design=None, spec: LoopSpec | None = None) -> str:
    """Resolve ``engine="auto"``: numba where it applies, else NumPy; baselines run scalar.

    The controller and compensator classes say which engines run them; with
    ``design`` (and ``spec``) the compensator built for it may rule the
    compiled kernel out too (an equation solved by Newton, a huge model).
    """
    engine = options.get("engine", "auto")
    if engine not in ("auto", "numba", "numpy", "scalar"):
        raise ModelError(f"unknown engine {engine!r} (auto, numba, numpy, scalar)",
                         field="engine")
    controller = options.get("controller", "feedback")
    compensator = options.get("compensator", "paper")
    noisy = bool(options.get("noise")) or "noise" in names
    if "numpy" not in CONTROLLERS[controller].engines:
        if engine in ("numba", "numpy"):
            raise ModelError(f"baseline '{controller}' runs on the scalar engine only",
                             field="engine")
        return "scalar"
    reason = unsupported("numba", controller, compensator, noisy,
                         options.get("integrator", "rk4"))
    if reason is None and isinstance(design, FlatInputDesign):
        # The kernel prints SymPy expressions: a huge model stays on the NumPy path.
        if design.is_large() or not is_small(design.output_derivatives[-1], 5000):
            reason = "the design's expressions are too large to compile"
        elif spec is not None:
            reason = compensator_for(numeric_model(design), spec).unsupported("numba")
    if reason is None and not codegen.numba_available():
        reason = "numba is not installed (pip install 'flatinput[numba]')"
    if engine == "numba" and reason:
        raise ModelError(f"the numba engine does not apply: {reason}", field="engine")
    if engine == "auto":
        return "numpy" if reason else "numba"
    return engine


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


class _Progress:
    """A minimal progress bar on stderr."""

    def __init__(self, total, done, enabled):
        self.total, self.done, self.enabled = total, done, enabled and total > 0
        self.start = time.monotonic()
        self.first = done

    def advance(self, count):
        self.done += count
        if not self.enabled:
            return
        fraction = self.done / self.total
        elapsed = time.monotonic() - self.start
        rate = (self.done - self.first) / elapsed if elapsed > 0 else 0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        bar = "#" * int(30 * fraction)
        sys.stderr.write(f"\r[{bar:<30}] {self.done}/{self.total} ETA {eta:5.0f} s")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")
