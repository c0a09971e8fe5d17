"""What a sweep's chunks need from its design: the loop at a period, the compiled
kernel (generated where the cache lacks it), the plain-data form of a compiled sweep
(:class:`~flatinput.sweeps.compiled.CompiledSweep`) and the Python engine's runner."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import sympy as sp

from ..engines.codegen import (compiled_sweep_kernel, load_kernel, predictive_options,
                               sampled_options, shaped_options)
from .executors import has_verdict
from ..engines.references import ExpressionReference
from ..engines.simulation import run_python
from ..errors import FlatInputError
from ..laws.compensators import COMPENSATORS
from ..laws.registry import compensator_for, sees_noise
from ..laws.sensing import channels, observer_row
from ..laws.spec import LoopSpec
from ..model.expressions import parse_expression
from ..program.loop import Status
from ..program.records import settings_of
from ..results.metrics import METRIC_NAMES, TIMING_METRICS
from ..symbolic.kernels import numeric_model
from .compiled import CompiledSweep, PeriodKernel, chunk_columns
from .scenarios import SPECIAL_NAMES

__all__ = ["register_design", "loop_spec", "sweep_kernel", "compiled_sweep",
           "run_python_chunk", "measured_with_noise", "ensure_kernels", "spread_starts"]

_DESIGNS: dict = {}
_KERNELS: dict = {}


def register_design(recipe_key: str, design) -> None:
    """Make ``design`` the one that chunks of its recipe use in this process."""
    _DESIGNS[recipe_key] = design


def _design_for(job):
    key = job.recipe.fingerprint()
    if key not in _DESIGNS:       # a worker process: rebuild from the full recipe
        _DESIGNS[key] = job.recipe.build()
    return _DESIGNS[key]


def compiled_sweep(job, design, periods) -> CompiledSweep:
    """The plain-data form of the compiled sweep ``job`` of ``design`` at the controller
    ``periods`` (None: the option's), each period's kernel generated where the cache
    lacks it."""
    system = design.system
    options = dict(job.options)
    kernels = []
    spec = None
    for period in periods:
        spec = loop_spec(job, design, period)
        module = sweep_kernel(job, spec)
        kernels.append(PeriodKernel(
            float(spec.dt), module.__name__,
            _kernel_identity(job, spec, list(_expression_symbols(job, system))),
            float(spec.h), tuple(settings_of(spec).tolist()), tuple(map(float, spec.gains)),
            None if spec.observer == "none" else tuple(observer_row(spec).tolist())))
    assert spec is not None
    return CompiledSweep(
        tuple(job.names), tuple(_expression_symbols(job, system)),
        tuple((p.name, float(v)) for p, v in system.parameters.items()), tuple(job.metrics),
        has_verdict(job.metrics), (spec.tolerance.relative, spec.tolerance.floor),
        float(options.get("noise", 0.0) or 0.0), int(options.get("noise_seed", 0)),
        measured_with_noise(job, spec), len(channels(system, spec.measured)), tuple(kernels),
        job.threads)


def ensure_kernels(job) -> None:
    """Generate, from the recipe of the compiled sweep ``job``, the kernels this
    process's cache lacks (a worker of a Dask cluster on another machine)."""
    for kernel in job.compiled.periods:
        if load_kernel(kernel.name, kernel.identity) is None:
            sweep_kernel(job, loop_spec(job, _design_for(job), kernel.dt))


def run_python_chunk(job, indices, values, dt) -> dict:
    """The result columns of the scenarios ``indices`` (their swept ``values``), all at
    the controller period ``dt`` (None: the option's), on the Python engine."""
    d = _design_for(job)
    system = d.system
    column = {name: values[:, j] for j, name in enumerate(job.names)}
    options = dict(job.options)
    S = len(indices)
    noise = column.get("noise", np.full(S, float(options.get("noise", 0.0) or 0.0)))
    spec = loop_spec(job, d, dt)
    swept = {k: v for k, v in column.items() if k not in SPECIAL_NAMES}
    symbols = _expression_symbols(job, system)
    plant = np.column_stack([column.get(p.name, np.full(S, v))
                             for p, v in system.parameters.items()]) if system.parameters else None
    result = _run_python(job, spec, swept, symbols, plant, indices, noise,
                         int(options.get("noise_seed", 0)))
    return chunk_columns(job.names, indices, values, result, job.metrics,
                         spec.tolerance if has_verdict(job.metrics) else None)


def loop_spec(job, design, dt: float | None = None) -> LoopSpec:
    """The loop of the sweep ``job`` at the controller period ``dt`` (default: its own)."""
    options = {k: v for k, v in job.options if k not in ("noise", "noise_seed", "engine")}
    if dt is not None:
        options["dt"] = float(dt)
    return LoopSpec.make(design, metrics=job.metrics, **options)


def _expression_symbols(job, system) -> dict:
    """The swept names the reference and x0 expressions use (not parameters, dt, noise)."""
    return _swept_symbols(system, job.names)


def _swept_symbols(system, names) -> dict:
    parameters = {p.name for p in system.parameters}
    return {k: sp.Symbol(k) for k in names if k not in SPECIAL_NAMES and k not in parameters}


def sweep_kernel(job, spec):
    """The compiled kernel of the sweep ``job`` at the period of ``spec``, once per
    process: loaded by the name the sweep's plan recorded, else generated."""
    key = (job.fingerprint(), spec.dt)
    if key not in _KERNELS:
        symbols = _expression_symbols(job, spec.design.system)
        identity = _kernel_identity(job, spec, list(symbols))
        # the plan's name, if the kernel there was generated for this very loop
        module = load_kernel(dict(job.kernels).get(spec.dt), identity)
        if module is None:   # generating the source costs more than a chunk
            reference = parse_expression(job.reference, {"t": sp.Symbol("t"), **symbols})
            x0 = [parse_expression(e, symbols) for e in job.x0]
            compensator = compensator_for(numeric_model(spec.design), spec)
            module = compiled_sweep_kernel(spec.design, compensator, reference, x0,
                                           list(symbols), spec.metrics,
                                           shaped=shaped_options(spec), identity=identity,
                                           noisy=measured_with_noise(job, spec),
                                           feedforward=spec.controller == "feedforward",
                                           sampled=sampled_options(spec),
                                           sensing=spec.sensing,
                                           predictive=predictive_options(spec))[0]
        _KERNELS[key] = module
    return _KERNELS[key]


def _kernel_identity(job, spec, swept: list) -> str:
    """A digest of what a sweep's kernel source is made from (design, reference, x0,
    swept names, law, period, metrics), known without generating it.  The gains are
    arguments of the kernel, except where the compensator's equation or the sampled
    law's coefficients hold them."""
    baked = list(spec.law_gains) if COMPENSATORS[spec.compensator].needs_gains else None
    text = json.dumps([job.recipe.fingerprint(), job.reference, list(job.x0), swept,
                       spec.controller, spec.compensator, baked, spec.dt,
                       list(spec.metrics),
                       sorted((shaped_options(spec) or sampled_options(spec)
                               or predictive_options(spec) or {}).items()),
                       measured_with_noise(job, spec), spec.measured, spec.observer,
                       spec.sensing["constant"], spec.sensing["predicted"]],
                      default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def measured_with_noise(job, spec) -> bool:
    """Whether the sweep's law measures the state with noise (a noise option or column)."""
    return sees_noise(spec.controller, dict(job.options).get("noise") or "noise" in job.names)


def _run_python(job, spec, swept, symbols, plant, indices, noise, noise_seed):
    """The chunk through the reference simulator, one scenario at a time (baselines,
    cross-checks), scenario i's noise seeded with noise_seed + i."""
    x0 = _evaluate([parse_expression(e, symbols) for e in job.x0], symbols, swept,
                   len(indices))
    seeds = [noise_seed + i for i in indices]
    reference = job.reference
    names = [p.name for p in spec.design.system.parameters]
    columns: dict = {"status": [], "status_time": [],
                     **{k: [] for k in (*METRIC_NAMES, *TIMING_METRICS)}}
    for i in range(len(x0)):
        values = {k: float(swept[k][i]) for k in symbols}
        std = float(noise[i])
        try:
            result = run_python(
                spec, ExpressionReference(reference, values).require(spec.design.n),
                list(x0[i]), dict(zip(names, plant[i])) if plant is not None else None,
                std, seeds[i])
        except (FlatInputError, ArithmeticError, ValueError):
            # this scenario's reference or model cannot be evaluated (the sweep checked
            # only some scenarios): its own row says so, the others run
            columns["status"].append(Status.FAILED.label)
            for k in columns:
                if k != "status":
                    columns[k].append(np.nan)
            continue
        columns["status"].append(result.status)
        columns["status_time"].append(np.nan if result.status_time is None
                                      else result.status_time)
        for k in (*METRIC_NAMES, *TIMING_METRICS):
            value = result.metrics[k]
            columns[k].append(np.nan if value is None else value)
    return {k: np.asarray(v) for k, v in columns.items()}


def spread_starts(system, x0, names, rows) -> np.ndarray:
    """The initial states ``x0`` (expressions in the swept ``names``) of the scenario
    table's ``rows``, one state per row."""
    symbols = _swept_symbols(system, names)
    swept = {k: rows[:, list(names).index(k)] for k in symbols}
    return _evaluate([parse_expression(e, symbols) for e in x0], symbols, swept, len(rows))


def _evaluate(exprs, symbols, swept, S):
    args = list(symbols.values())
    function = sp.lambdify(args, exprs, modules="numpy")
    values = function(*[swept[k] for k in symbols])
    return np.column_stack([np.broadcast_to(np.asarray(v, float), (S,)) for v in values])
