"""Sweeps: one closed loop evaluated over many scenarios, streamed to a file.

Swept names are the free names of the reference and initial-state
expressions, model parameters (plant mismatch), ``dt`` (controller period)
and ``noise`` (measurement-noise standard deviation).  Scenarios
(:mod:`flatinput.sweeps.scenarios`) run in chunks (:mod:`flatinput.sweeps.executors`) on
the compiled kernel or the reference simulator (the Python engine),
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
import os
from pathlib import Path
from typing import Literal, Mapping, Sequence, overload

import numpy as np

from ..errors import OptionError
from ..laws.registry import DEFAULT_CONTROLLER, needs_flat_input
from ..laws.spec import LoopSpec
from ..model.system import load_model
from ..results.metrics import METRIC_NAMES, TIMING_METRICS
from ..results.tables import table_format
from ..support.files import writable
from ..symbolic.design import FlatInputDesign, design
from .executors import has_verdict
from .loops import register_design
from .outcome import SweepSummary, SweepTable
from .preparation import check_noise, check_reference, prepare
from .scenarios import check_names, expand_scenarios
from .replay import record_replay, replayable
from .streaming import progress_and_chunks, stream_sweep

__all__ = ["sweep", "COLUMNS_AFTER_NAMES", "SWEEP_OPTIONS"]

#: CSV columns after the swept names, with every metric (``metrics`` selects fewer;
#: ``tracked`` is there when they include what it reads).
COLUMNS_AFTER_NAMES = ("status", "status_time", "tracked", *METRIC_NAMES)

#: Options of :func:`sweep` that reach the loop (besides the scenario axes).
SWEEP_OPTIONS = ("t_final", "dt", "h", "controller", "compensator", "gains", "poles", "u_init",
                 "integrator", "stop_at_domain_exit", "divergence_bound", "settle_time",
                 "baseline_poles", "rtol", "atol", "tolerance", "noise", "noise_seed", "engine",
                 "controller_options", "u_min", "u_max", "du_max", "measured", "observer",
                 "observer_options")


@overload
def sweep(design_or_system, reference: str, x0: Sequence, values: Mapping | None = None,
          grid: Mapping | None = None, random: Mapping | None = None,
          samples: int | None = None, seed: int | None = None, out: str | Path | None = None,
          resume: bool = False, jobs: int = 1, chunk_size: int | None = None,
          scheduler: str | None = None, progress: bool | None = None, alpha=None,
          metrics: Sequence[str] | None = None, keep: Literal[True] = True,
          replay: tuple[str, str] | None = None, **simulate_options) -> SweepTable: ...


@overload
def sweep(design_or_system, reference: str, x0: Sequence, values: Mapping | None = None,
          grid: Mapping | None = None, random: Mapping | None = None,
          samples: int | None = None, seed: int | None = None, out: str | Path | None = None,
          resume: bool = False, jobs: int = 1, chunk_size: int | None = None,
          scheduler: str | None = None, progress: bool | None = None, alpha=None,
          metrics: Sequence[str] | None = None, *, keep: Literal[False],
          replay: tuple[str, str] | None = None, **simulate_options) -> SweepSummary: ...


def sweep(design_or_system, reference: str, x0: Sequence, values: Mapping | None = None,
          grid: Mapping | None = None, random: Mapping | None = None,
          samples: int | None = None, seed: int | None = None, out: str | Path | None = None,
          resume: bool = False, jobs: int = 1, chunk_size: int | None = None,
          scheduler: str | None = None, progress: bool | None = None, alpha=None,
          metrics: Sequence[str] | None = None, keep: bool = True,
          replay: tuple[str, str] | None = None,
          **simulate_options) -> SweepTable | SweepSummary:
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
        Continue an interrupted sweep from ``OUT.partial/``; where ``OUT`` is the
        finished file of this very sweep (its provenance says so), read its rows
        back and run nothing.
    jobs : int
        Local worker processes on the Python engine (1: run in
        this process).  On the numba engine one process runs the compiled
        kernel, on ``jobs`` threads when ``jobs`` > 1, else on every core;
        Dask workers run it on as many threads as each worker has.
    chunk_size : int, optional
        Scenarios per chunk (default 100 on the Python engine,
        10,000 on the compiled kernel, or a twentieth of the sweep, at least
        1,000, when a progress bar is shown); memory grows with it.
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
    replay : (str, str), optional
        For the command line: the name of the record that lets the same command run
        again without the design (:mod:`flatinput.sweeps.replay`), and its model
        argument.
    **simulate_options
        ``t_final`` (default 20), ``dt``, ``h``, ``controller``, ``compensator``, ``gains``,
        ``poles``, ``u_init``, ``stop_at_domain_exit``, ``divergence_bound``,
        ``settle_time``, ``noise`` (a fixed standard deviation),
        ``noise_seed`` and ``engine``: ``"auto"`` (default: the compiled numba
        kernel where it applies, else Python), ``"numba"`` or ``"python"``
        (:func:`~flatinput.engines.simulation.simulate` per scenario; baselines
        always run here).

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
    chosen = _design_of(design_or_system, alpha,
                        needs_flat_input(simulate_options.get("controller", DEFAULT_CONTROLLER)))
    _check_arguments(x0, out, resume, chunk_size, jobs, keep, simulate_options)
    names, table = expand_scenarios(values, grid, random, samples, seed)
    check_names(chosen.system, reference, x0, names)
    check_noise(simulate_options.get("noise"), names, table,
                simulate_options.get("noise_seed", 0))
    options = {"t_final": 20.0, **simulate_options}
    loop = {k: v for k, v in options.items() if k not in ("noise", "noise_seed", "engine")}
    spec = LoopSpec.make(chosen, metrics=metrics, **loop)     # every option checked here once
    options["controller"] = spec.controller            # (the design's choice for "auto")
    check_reference(chosen, str(reference), names, table, options)   # before any kernel
    job, warnings, explain = prepare(chosen, str(reference), [str(v) for v in x0], names,
                                     table, options, metrics, spec, jobs)
    compiled = options["engine"] == "numba"
    show, chunks = progress_and_chunks(progress, compiled, len(table), chunk_size)
    if compiled:
        jobs = 1   # one process; the kernel runs its scenarios on ``jobs`` threads itself
    register_design(chosen.recipe.fingerprint(), chosen)
    verdict = ["tracked"] if has_verdict(job.metrics) else []
    # The Python engine also times each controller step (what NMPC costs online).
    timing = list(TIMING_METRICS) if options["engine"] == "python" else []
    columns = ["scenario", *names, "status", "status_time", *verdict, *job.metrics, *timing]
    provenance = _provenance(job, chosen, names, len(table)) if out is not None else None
    # the compiled kernel's chunks need no design, except on a cluster's workers, whose
    # caches may lack the kernels (they rebuild them from the recipe)
    runs = job.compiled if job.compiled is not None and scheduler is None else job
    if replay is not None and replayable(runs, out, keep, random, seed, chosen.system.source):
        explain = record_replay(replay[0], replay[1], chosen.system.source, runs,
                                dict(values=values, grid=grid, random=random, samples=samples,
                                     seed=seed),
                                table, columns, warnings, job.fingerprint(), provenance, out,
                                resume, chunk_size, progress, explain)
    return stream_sweep(runs, table, columns, warnings, job.fingerprint(), provenance, out,
                        resume, keep, chunks, jobs, scheduler, show, explain)


def _provenance(job, chosen, names, scenarios: int) -> dict:
    """What a result file's rows were made from (its metadata or sidecar)."""
    from .. import __version__
    design = hashlib.sha256(str(chosen.recipe.fingerprint()).encode()).hexdigest()[:16]
    return {"flatinput": __version__, "model": chosen.system.identifier,
            "model_name": chosen.system.name, "model_source": chosen.system.source,
            "design": design,
            "sweep": job.fingerprint(), "reference": job.reference, "x0": list(job.x0),
            "axes": list(names), "scenarios": scenarios, "metrics": list(job.metrics),
            "options": dict(job.options)}


def _design_of(design_or_system, alpha, require_flat_input: bool = True) -> FlatInputDesign:
    """The design a sweep runs: the one given, or one made of a system or model file
    (without a flat input where the law needs none and there is none)."""
    if isinstance(design_or_system, FlatInputDesign):
        if alpha is not None and str(alpha) != design_or_system.recipe.alpha:
            raise OptionError("alpha is given twice: by the design and by alpha=; "
                              "pass the system, or a design made with that alpha",
                              field="alpha")
        return design_or_system
    if isinstance(design_or_system, (str, os.PathLike)):     # a model's name or file
        design_or_system = load_model(design_or_system)
    return design(design_or_system, alpha=alpha, require_flat_input=require_flat_input)


def _check_arguments(x0, out, resume, chunk_size, jobs, keep, simulate_options) -> None:
    """An OptionError or FileError naming the first argument of sweep() that is wrong."""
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
    if out is not None:
        writable(out, field="out")
        table_format(out)
    if not keep and out is None:
        raise OptionError("keep=False needs a file to write the rows to (out=)", field="keep")
    unknown = sorted(set(simulate_options) - set(SWEEP_OPTIONS))
    if unknown:
        raise OptionError(f"unknown option(s) {', '.join(unknown)} (choose from "
                          f"{', '.join(SWEEP_OPTIONS)})", field="sweep")
