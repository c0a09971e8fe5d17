"""Running the chunks of a sweep: in this process, on local processes or on a
Dask cluster, each chunk on the compiled kernel or the reference simulator (the
Python engine)."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import sys
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import sympy as sp

from ..engines.codegen import (compiled_sweep_kernel, kernel_threads, load_kernel,
                               metrics_from_kernel, run_kernel, sampled_options,
                               shaped_options)
from ..program.records import settings_of
from ..errors import FlatInputError, OptionError, capped
from ..model.expressions import parse_expression
from ..symbolic.kernels import numeric_model
from ..program.loop import Status
from ..laws.compensators import COMPENSATORS
from ..laws.registry import compensator_for, sees_noise
from ..laws.sensing import loop_inputs
from ..results.metrics import METRIC_NAMES, TIMING_METRICS, TRACKING_METRICS, tracked
from ..engines.references import ExpressionReference
from .scenarios import SPECIAL_NAMES
from ..engines.simulation import run_python
from ..laws.spec import LoopSpec

__all__ = ["execute", "run_chunk", "register_design", "has_verdict", "loop_spec", "sweep_kernel"]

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


def execute(job, chunks, jobs: int, scheduler):
    """Yield the finished chunks of ``job`` in the order of ``chunks``: in this
    process (``jobs`` <= 1), on ``jobs`` local processes, or on a Dask scheduler.

    At most two chunks per worker are in flight, so memory stays bounded by
    the chunk size however many chunks there are.
    """
    if scheduler is not None:
        yield from _execute_dask(job, chunks, scheduler)
    elif jobs <= 1:
        for indices, values in chunks:
            yield run_chunk(job, indices, values)
    else:
        with ProcessPoolExecutor(max_workers=jobs, initializer=_exit_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            yield from _in_order(lambda i, v: pool.submit(run_chunk, job, i, v), chunks,
                                 2 * jobs)


def _exit_with_parent(parent: int) -> None:
    """Pool worker initializer: exit once the sweep that started the worker is gone.

    A sweep killed outright (SIGKILL) cannot stop its workers, and a forked
    worker, holding both ends of its task queue, would otherwise wait on it
    forever.
    """
    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)
    threading.Thread(target=watch, name="flatinput-orphan-guard", daemon=True).start()


def _in_order(submit, chunks, window: int):
    """Results of ``submit(indices, values)`` futures in submission order, with
    ``window`` of them in flight; pending ones are cancelled on an error or a stop."""
    pending: deque = deque()
    todo = iter(chunks)
    try:
        for indices, values in itertools.islice(todo, window):
            pending.append(submit(indices, values))
        while pending:
            result = pending.popleft().result()
            for indices, values in itertools.islice(todo, 1):
                pending.append(submit(indices, values))
            yield result
    finally:
        for future in pending:
            future.cancel()


def _execute_dask(job, chunks, scheduler):
    try:
        from distributed import Client
    except ImportError:
        raise OptionError("a Dask scheduler needs the optional dependency: "
                         "pip install 'flatinput[dask]'", field="scheduler") from None
    if isinstance(scheduler, Client):
        client = scheduler
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, ValueError, TypeError) as exc:    # no scheduler there, or no address
            raise OptionError(f"cannot reach the Dask scheduler {scheduler!r}: "
                             f"{capped(str(exc), 200)}", field="scheduler") from None
    try:
        if not client.nthreads():
            print(f"flatinput: waiting for a Dask worker to join {client.scheduler.address}",
                  file=sys.stderr, flush=True)
            client.wait_for_workers(1)
        threads = client.nthreads()
        workers = max(1, sum(threads.values()))
        # a compiled kernel uses as many threads as its worker has, not every core of the
        # machine: several worker processes on one machine would otherwise oversubscribe it
        job = dataclasses.replace(job, threads=max(1, min(threads.values(), default=1)))
        yield from _in_order(lambda i, v: client.submit(run_chunk, job, i, v, pure=False),
                             chunks, 2 * workers)
    finally:
        if client is not scheduler:
            client.close()


def run_chunk(job, indices, values) -> dict:
    """Simulate one chunk of scenarios of the sweep ``job`` (a
    :class:`~flatinput.sweeps.preparation.SweepSpec`; runs in a worker): column name -> array,
    rows in the order of ``indices``."""
    values = np.asarray(values, dtype=float).reshape(len(indices), len(job.names))
    indices = np.asarray(indices, dtype=int)
    if "dt" not in job.names:
        return _run_one_dt(job, indices, values)
    dt = values[:, job.names.index("dt")]
    groups = [dt == value for value in dict.fromkeys(dt.tolist())]
    if len(groups) == 1:
        return _run_one_dt(job, indices, values)
    parts = [_run_one_dt(job, indices[g], values[g]) for g in groups]   # one loop per dt
    order = np.argsort(np.concatenate([indices[g] for g in groups]), kind="stable")
    return {name: np.concatenate([p[name] for p in parts])[order] for name in parts[0]}


def loop_spec(job, design, dt: float | None = None) -> LoopSpec:
    """The loop of the sweep ``job`` at the controller period ``dt`` (default: its own)."""
    options = {k: v for k, v in job.options if k not in ("noise", "noise_seed", "engine")}
    if dt is not None:
        options["dt"] = float(dt)
    return LoopSpec.make(design, metrics=job.metrics, **options)


def _expression_symbols(job, system) -> dict:
    """The swept names the reference and x0 expressions use (not parameters, dt, noise)."""
    parameters = {p.name for p in system.parameters}
    return {k: sp.Symbol(k) for k in job.names
            if k not in SPECIAL_NAMES and k not in parameters}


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
                                           sensing=spec.sensing)[0]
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
                       sorted((shaped_options(spec) or sampled_options(spec) or {}).items()),
                       measured_with_noise(job, spec), spec.measured, spec.observer,
                       spec.sensing["constant"], spec.sensing["predicted"]],
                      default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _run_one_dt(job, indices, values) -> dict:
    """The result columns of the scenarios ``indices`` (their swept ``values``), all at
    one controller period, on the engine the sweep chose."""
    d = _design_for(job)
    system = d.system
    column = {name: values[:, j] for j, name in enumerate(job.names)}
    options = dict(job.options)
    S = len(indices)
    noise = column.get("noise", np.full(S, float(options.get("noise", 0.0) or 0.0)))
    noise_seed = int(options.get("noise_seed", 0))
    engine = options.get("engine", "python")
    spec = loop_spec(job, d, column["dt"][0] if "dt" in column else None)
    swept = {k: v for k, v in column.items() if k not in SPECIAL_NAMES}
    symbols = _expression_symbols(job, system)
    plant = np.column_stack([column.get(p.name, np.full(S, v))
                             for p, v in system.parameters.items()]) if system.parameters else None
    result = _CHUNK_RUNNERS[engine](job, spec, swept, symbols, plant, indices, noise,
                                    noise_seed)
    chunk = {"scenario": np.asarray(indices, dtype=int)}
    chunk.update({name: values[:, k].astype(float) for k, name in enumerate(job.names)})
    chunk["status"] = np.asarray(result["status"], dtype=object)
    chunk["status_time"] = np.asarray(result["status_time"], dtype=float)
    if has_verdict(job.metrics):
        chunk["tracked"] = tracked(chunk["status"], result["rms_error_settled"],
                                   result["reference_range"], spec.tolerance,
                                   result["initial_error"])
    chunk.update({name: np.asarray(result[name], dtype=float) for name in job.metrics})
    chunk.update({name: np.asarray(result[name], dtype=float) for name in TIMING_METRICS
                  if name in result})
    return chunk


def has_verdict(metrics) -> bool:
    """Whether the measured ``metrics`` include what the ``tracked`` column reads."""
    return all(name in metrics for name in TRACKING_METRICS)


def measured_with_noise(job, spec) -> bool:
    """Whether the sweep's law measures the state with noise (a noise option or column)."""
    return sees_noise(spec.controller, dict(job.options).get("noise") or "noise" in job.names)


def _run_compiled(job, spec, swept, symbols, plant, indices, noise, noise_seed):
    """The chunk through the generated numba kernel (see :mod:`flatinput.engines.codegen`),
    which evaluates the reference and x0 itself, with the noise rows of
    :func:`flatinput.laws.sensing.loop_inputs` where the law measures."""
    S = len(indices)
    inputs = loop_inputs(spec, noise, np.uint64(noise_seed) + indices.astype(np.uint64),
                         measured_with_noise(job, spec))
    module = sweep_kernel(job, spec)
    kernel_threads(job.threads)
    values = (np.column_stack([swept[k] for k in symbols]) if symbols else np.zeros((S, 0)))
    plant = plant if plant is not None else np.zeros((S, 0))
    raw = run_kernel(module, np.ascontiguousarray(values, dtype=float),
                     np.ascontiguousarray(plant, dtype=float), np.asarray(spec.gains, float),
                     settings_of(spec), *inputs)
    return metrics_from_kernel(raw, spec.h)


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


#: How each engine runs a chunk of scenarios at one controller period.
_CHUNK_RUNNERS = {"numba": _run_compiled, "python": _run_python}


def _evaluate(exprs, symbols, swept, S):
    args = list(symbols.values())
    function = sp.lambdify(args, exprs, modules="numpy")
    values = function(*[swept[k] for k in symbols])
    return np.column_stack([np.broadcast_to(np.asarray(v, float), (S,)) for v in values])
