"""Sweeps: one closed loop evaluated over many scenarios, streamed to a file.

Swept names are the free names of the reference and initial-state
expressions, model parameters (plant mismatch), ``dt`` (controller period)
and ``noise`` (measurement-noise standard deviation).  Scenarios run in
chunks through the vectorised engine (:mod:`flatinput.batch`), on local
processes (``jobs``) or on a Dask cluster (``scheduler``).  Finished chunks
are appended to ``OUT.partial`` and flushed at once, so an interrupted sweep
keeps every finished row; ``resume=True`` runs only the missing scenarios, and
the final file appears atomically, sorted by scenario.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import ModelError
from .files import atomic_write
from .expressions import parse_expression
from .metrics import METRIC_NAMES
from .system import System

__all__ = ["sweep", "expand_scenarios", "SweepSpec", "COLUMNS_AFTER_NAMES", "read_table"]

#: CSV columns after the swept names, with every metric (``metrics`` selects fewer).
COLUMNS_AFTER_NAMES = ("status", "status_time", *METRIC_NAMES)
_SPECIAL = ("dt", "noise")


@dataclass(frozen=True)
class SweepSpec:
    """What one sweep runs: everything a worker needs, picklable."""

    system: System
    alpha: object
    reference: str
    x0: tuple
    names: tuple
    options: tuple      # simulate options as sorted (key, value) pairs
    metrics: tuple = METRIC_NAMES   # the metric columns, in METRIC_NAMES order

    def fingerprint(self) -> str:
        text = json.dumps([self.system.source, repr(self.system.dynamics), str(self.alpha),
                           self.reference, list(self.x0), list(self.names),
                           [list(map(str, kv)) for kv in self.options], list(self.metrics)])
        return hashlib.sha256(text.encode()).hexdigest()[:16]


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
    every = [*(values or {}), *(grid or {}), *(random or {})]
    duplicates = {n for n in every if every.count(n) > 1}
    if duplicates:
        raise ModelError(f"name(s) swept twice: {', '.join(sorted(duplicates))}", field="sweep")
    axes: dict[str, np.ndarray] = {}
    for name, vals in (values or {}).items():
        axes[name] = np.asarray([float(v) for v in vals])
    for name, spec in (grid or {}).items():
        start, stop, count = spec
        if int(count) < 1:
            raise ModelError(f"grid count must be >= 1, got {count}", field=f"grid {name}")
        axes[name] = np.linspace(float(start), float(stop), int(count))
    names = list(axes)
    product = (np.array(list(itertools.product(*axes.values())), dtype=float)
               if axes else np.zeros((1, 0)))
    random = random or {}
    if random:
        if not samples or samples < 1:
            raise ModelError("random sampling needs samples >= 1", field="samples")
        rng = np.random.default_rng(seed)
        lows = np.array([float(r[0]) for r in random.values()])
        highs = np.array([float(r[1]) for r in random.values()])
        draws = rng.uniform(lows, highs, size=(samples, len(random)))
        product = np.column_stack([np.repeat(product, samples, axis=0),
                                   np.tile(draws, (len(product), 1))])
        names += list(random)
    return names, product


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
        The design (its system and alpha are used) or the model.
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
    dict
        Column name -> numpy array, one entry per scenario, sorted by
        ``scenario``: the swept names, ``status``, ``status_time`` and the
        requested metrics.

    Raises
    ------
    ModelError
        If a swept name is not used anywhere, an expression uses an unswept
        name, a metric name is unknown, or the partial file belongs to
        another sweep.
    """
    from .design import FlatInputDesign

    if isinstance(design_or_system, FlatInputDesign):
        system, alpha = design_or_system.system, (alpha if alpha is not None else
                                                  design_or_system._alpha_given)
    else:
        system = design_or_system
    names, table = expand_scenarios(values, grid, random, samples, seed)
    _check_names(system, reference, x0, names)
    options = {"t_final": 20.0, **simulate_options}
    options["engine"] = _engine(options, names, design_or_system)
    if options["engine"] == "numba":
        jobs = 1   # the kernel runs its scenarios on all cores itself (numba prange)
    spec = SweepSpec(system, None if alpha is None else str(alpha), str(reference),
                     tuple(str(v) for v in x0), tuple(names),
                     tuple(sorted((k, _freeze(v)) for k, v in options.items())),
                     _metric_names(metrics))
    columns = ["scenario", *names, "status", "status_time", *spec.metrics]
    partial = Path(str(out) + ".partial") if out is not None else None
    finished = [_open_partial(partial, spec, columns, resume)] if partial is not None else []
    done = set(finished[0]["scenario"].tolist()) if finished and finished[0] else set()
    todo = np.arange(len(table))
    if done:
        todo = np.setdiff1d(todo, np.fromiter(done, int, len(done)))
    chunks = _chunks(todo, table, names, chunk_size)
    show = sys.stderr.isatty() if progress is None else progress
    bar = _Progress(len(table), len(done), enabled=show)
    previous_handler = _raise_on_sigterm()
    try:
        for chunk in _execute(spec, chunks, jobs, scheduler):
            finished.append(chunk)
            if partial is not None:
                _append(partial, columns, chunk)
            bar.advance(len(chunk["scenario"]))
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        bar.close()
    result = _concatenate([f for f in finished if f], columns)
    if out is not None:
        _write_final(Path(out), columns, result)
        partial.unlink()
    return result


def read_table(path: str | Path) -> dict:
    """Read a sweep CSV into column arrays (strings stay strings)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(row for row in handle if not row.startswith("#")))
    if not rows:
        return {}
    return _columns_from_rows(rows, list(rows[0]))


# -- helpers -------------------------------------------------------------------
def _freeze(value):
    return tuple(value) if isinstance(value, (list, np.ndarray)) else value


def _free_names(text) -> set[str]:
    import ast
    try:
        tree = ast.parse(str(text).strip(), mode="eval")
    except SyntaxError:
        return set()
    return {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}


def _check_names(system: System, reference, x0, names) -> None:
    from .expressions import CONSTANTS, FUNCTIONS
    parameters = {p.name for p in system.parameters}
    used = _free_names(reference) | set().union(*(_free_names(v) for v in x0))
    used -= {"t", *CONSTANTS, *FUNCTIONS}
    for name in names:
        if name not in used and name not in parameters and name not in _SPECIAL:
            raise ModelError(f"swept name '{name}' appears in neither the reference, x0, "
                             f"the model parameters ({', '.join(sorted(parameters)) or 'none'}) "
                             "nor dt/noise", field="sweep")
    unswept = sorted(used - set(names))
    if unswept:
        raise ModelError(f"the reference or x0 uses unswept name(s) {', '.join(unswept)}",
                         field="sweep")
    if len(x0) != system.n:
        raise ModelError(f"x0 has {len(x0)} entries for {system.n} states", field="x0")


def _metric_names(metrics) -> tuple:
    """Requested metric names, checked, in METRIC_NAMES order."""
    if metrics is None:
        return METRIC_NAMES
    wanted = [metrics] if isinstance(metrics, str) else list(metrics)
    unknown = [m for m in wanted if m not in METRIC_NAMES]
    if unknown:
        raise ModelError(f"unknown metric(s) {', '.join(map(repr, unknown))}; choose from "
                         f"{', '.join(METRIC_NAMES)}", field="metrics")
    return tuple(m for m in METRIC_NAMES if m in wanted)


def _engine(options: dict, names, design=None) -> str:
    """Resolve ``engine="auto"``: numba where it applies, else NumPy; baselines run scalar."""
    from .baselines import BASELINES
    from .codegen import numba_available, supports
    from .design import FlatInputDesign
    from .symbolic import is_small

    engine = options.get("engine", "auto")
    if engine not in ("auto", "numba", "numpy", "scalar"):
        raise ModelError(f"unknown engine {engine!r} (auto, numba, numpy, scalar)",
                         field="engine")
    controller = options.get("controller", "feedback")
    noisy = bool(options.get("noise")) or "noise" in names
    if controller in BASELINES:
        if engine in ("numba", "numpy"):
            raise ModelError(f"baseline '{controller}' runs on the scalar engine only",
                             field="engine")
        return "scalar"
    compiled = supports(controller, options.get("compensator", "paper"), noisy)
    if compiled and isinstance(design, FlatInputDesign):
        # The kernel needs the compensator equation as a polynomial; a huge Phi_n
        # (the six-state model) is solved by Newton on the NumPy path instead.
        compiled = not design.is_large() and is_small(design.output_derivatives[-1], 5000)
    if engine == "numba" and not (compiled and numba_available()):
        raise ModelError("the numba engine needs numba installed and feedback control with "
                         "a compensator other than secant and no noise",
                         field="engine")
    if engine == "auto":
        return "numba" if compiled and numba_available() else "numpy"
    return engine


def _chunks(todo, table, names, size):
    """Chunks of scenario indices; scenarios with different dt never share one."""
    if "dt" in names:
        column = table[todo, names.index("dt")]
        lists = [todo[column == value] for value in dict.fromkeys(column.tolist())]
    else:
        lists = [todo]
    chunks = []
    for indices in lists:
        for start in range(0, len(indices), size):
            part = indices[start:start + size]
            chunks.append((part, table[part]))
    return chunks


def _execute(spec, chunks, jobs, scheduler):
    if scheduler is not None:
        yield from _execute_dask(spec, chunks, scheduler)
    elif jobs <= 1 or len(chunks) <= 1:
        for indices, values in chunks:
            yield run_chunk(spec, indices, values)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(run_chunk, spec, i, v) for i, v in chunks]
            try:
                for future in as_completed(futures):
                    yield future.result()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise


def _execute_dask(spec, chunks, scheduler):
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise ModelError("a Dask scheduler needs the optional dependency: "
                         "pip install 'flatinput[dask]'", field="scheduler") from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = [client.submit(run_chunk, spec, i, v, pure=False) for i, v in chunks]
        for future in dask_completed(futures):
            yield future.result()
    finally:
        if client is not scheduler:
            client.close()


_DESIGNS: dict = {}
_KERNELS: dict = {}


def _design_for(spec: SweepSpec):
    key = spec.fingerprint()
    if key not in _DESIGNS:
        from .design import design
        _DESIGNS[key] = design(spec.system, alpha=spec.alpha)
    return _DESIGNS[key]


def run_chunk(spec: SweepSpec, indices, values) -> dict:
    """Simulate one chunk of scenarios (runs in a worker): column name -> array."""
    from .batch import simulate_batch
    from .simulation import gains_from_poles

    d = _design_for(spec)
    system = d.system
    values = np.asarray(values, dtype=float).reshape(len(indices), len(spec.names))
    column = {name: values[:, j] for j, name in enumerate(spec.names)}
    options = dict(spec.options)
    S, n = len(indices), d.n
    dt = float(column["dt"][0]) if "dt" in column else float(options.pop("dt", 0.1))
    options.pop("dt", None)
    h = float(options.pop("h", 0.01))
    if "dt" in column and abs(round(dt / h) * h - dt) > 1e-9 * dt:
        raise ModelError(f"swept dt = {dt} is not a multiple of h = {h}", field="dt")
    gains, poles = options.pop("gains", None), options.pop("poles", None)
    lam = list(gains) if gains is not None else gains_from_poles(poles or [-1.0] * n)
    noise = column.get("noise", np.full(S, float(options.pop("noise", 0.0) or 0.0)))
    options.pop("noise", None)
    noise_seed = int(options.pop("noise_seed", 0))
    swept = {k: v for k, v in column.items() if k not in _SPECIAL}
    symbols = {k: sp.Symbol(k) for k in swept if k not in {p.name for p in system.parameters}}
    plant = np.column_stack([column.get(p.name, np.full(S, v))
                             for p, v in system.parameters.items()]) if system.parameters else None
    engine = options.pop("engine", "numpy")
    if engine == "numba":      # the kernel evaluates reference and x0 itself
        result = _run_compiled(d, spec, swept, symbols, dt, h, lam, plant, options, S)
    else:
        x0 = _evaluate([parse_expression(e, symbols) for e in spec.x0], symbols, swept, S)
        seeds = [noise_seed + i for i in indices]
        if engine == "scalar":
            result = _run_scalar(d, spec.reference, x0, swept, symbols, dt, h, lam, plant,
                                 noise, seeds, options)
        else:
            reference = _vector_reference(spec.reference, symbols, swept, S, n)
            result = simulate_batch(d, reference, x0, dt=dt, h=h, gains=lam,
                                    plant_parameters=plant, noise_std=noise,
                                    noise_seeds=seeds, **options)
    chunk = {"scenario": np.asarray(indices, dtype=int)}
    chunk.update({name: values[:, k].astype(float) for k, name in enumerate(spec.names)})
    chunk["status"] = np.asarray(result["status"], dtype=object)
    chunk.update({name: np.asarray(result[name], dtype=float)
                  for name in ("status_time", *spec.metrics)})
    return chunk


def _run_compiled(d, spec, swept, symbols, dt, h, gains, plant, options, S):
    """The chunk through the generated numba kernel (see :mod:`flatinput.codegen`)."""
    from .codegen import compiled_sweep_kernel
    from .compensators import make_compensator
    from .simulation import _numeric_model

    name = options.get("compensator", "paper")
    key = (spec.fingerprint(), name)
    if key not in _KERNELS:   # generating the source costs more than a chunk: once per process
        t = sp.Symbol("t")
        reference = parse_expression(spec.reference, {"t": t, **symbols})
        x0 = [parse_expression(e, symbols) for e in spec.x0]
        compensator = make_compensator(name, _numeric_model(d, None), dt, gains)
        _KERNELS[key] = compiled_sweep_kernel(d, compensator, reference, x0, list(symbols),
                                              spec.metrics)[0]
    module = _KERNELS[key]
    values = (np.column_stack([swept[k] for k in symbols]) if symbols else np.zeros((S, 0)))
    plant = plant if plant is not None else np.zeros((S, 0))
    t_final = float(options.get("t_final", 20.0))
    settle = options.get("settle_time")
    settings = np.array([t_final, dt, h, float(options.get("u_init", 0.0)),
                         float(options.get("stop_at_domain_exit", True)),
                         float(options.get("divergence_bound", 1e6)),
                         t_final / 2 if settle is None else float(settle)])
    raw = module.run(np.ascontiguousarray(values, dtype=float),
                     np.ascontiguousarray(plant, dtype=float), np.asarray(gains, float), settings)
    return metrics_from_kernel(raw, h)


def metrics_from_kernel(raw: np.ndarray, h: float) -> dict:
    """Status and metric columns from the compiled kernel's result rows."""
    from types import SimpleNamespace

    from .batch import STATUS_CODES, metric_columns
    sums = SimpleNamespace(            # the row layout of codegen._loop
        max_error=raw[:, 1], sum_sq=raw[:, 2], max_settled=raw[:, 3],
        sum_sq_settled=raw[:, 4], max_abs_u=raw[:, 5], max_du=raw[:, 6],
        min_distance=raw[:, 7], min_det=raw[:, 8], inside=raw[:, 9], degraded=raw[:, 10],
        duration=raw[:, 11], final_error=raw[:, 12], count=raw[:, 14],
        count_settled=raw[:, 15])
    return {"status": np.array(STATUS_CODES, dtype=object)[raw[:, 0].astype(int)],
            "status_time": raw[:, 13], **metric_columns(sums, h)}


def _run_scalar(d, reference, x0, swept, symbols, dt, h, gains, plant, noise, seeds, options):
    """The chunk through simulate(), one scenario at a time (baselines, cross-checks)."""
    from .references import ExpressionReference
    from .simulation import simulate

    names = [p.name for p in d.system.parameters]
    columns: dict = {"status": [], "status_time": [], **{k: [] for k in METRIC_NAMES}}
    for i in range(len(x0)):
        values = {k: float(swept[k][i]) for k in symbols}
        result = simulate(d, ExpressionReference(reference, values), x0[i], dt=dt, h=h,
                          gains=gains, noise={"std": float(noise[i]), "seed": seeds[i]},
                          plant_parameters=(dict(zip(names, plant[i])) if plant is not None
                                            else None), **options)
        columns["status"].append(result.status)
        columns["status_time"].append(np.nan if result.status_time is None
                                      else result.status_time)
        for k in METRIC_NAMES:
            value = result.metrics[k]
            columns[k].append(np.nan if value is None else value)
    return {k: np.asarray(v) for k, v in columns.items()}


def _evaluate(exprs, symbols, swept, S):
    args = list(symbols.values())
    function = sp.lambdify(args, exprs, modules="numpy")
    values = function(*[swept[k] for k in symbols])
    return np.column_stack([np.broadcast_to(np.asarray(v, float), (S,)) for v in values])


def _vector_reference(text, symbols, swept, S, n):
    t = sp.Symbol("t")
    expr = parse_expression(text, {"t": t, **symbols})
    derivatives = [expr]
    for _ in range(n):
        derivatives.append(sp.diff(derivatives[-1], t))
    function = sp.lambdify([t, *symbols.values()], derivatives, modules="numpy")
    arrays = [swept[k] for k in symbols]

    def reference(time):
        with np.errstate(all="ignore"):
            values = function(time, *arrays)
        return np.column_stack([np.broadcast_to(np.asarray(v, float), (S,)) for v in values])

    return reference


def _open_partial(partial: Path, spec: SweepSpec, columns, resume: bool) -> dict:
    """Start or reopen OUT.partial; returns the finished scenarios as columns."""
    header = f"# flatinput sweep {spec.fingerprint()}\n"
    if not (resume and partial.exists()):
        with open(partial, "w", newline="") as handle:
            handle.write(header)
            csv.writer(handle).writerow(columns)
            handle.flush()
            os.fsync(handle.fileno())
        return {}
    text = partial.read_text()
    if not text.startswith(header):
        raise ModelError("the partial file belongs to a different sweep; remove it or run "
                         "without --resume", str(partial))
    complete = text[: text.rfind("\n") + 1]          # a torn last line is dropped
    if complete != text:
        partial.write_text(complete)
    lines = complete.splitlines()[1:]
    if lines and lines[0].split(",") != list(columns):
        raise ModelError("the partial file has other columns; remove it", str(partial))
    rows = {int(row["scenario"]): row for row in csv.DictReader(lines)}  # repeated rows once
    return _columns_from_rows(list(rows.values()), columns) if rows else {}


def _formatted(column: np.ndarray) -> list[str]:
    if column.dtype == object:
        return [str(v) for v in column]
    if column.dtype.kind in "iu":
        return [str(int(v)) for v in column]
    return ["" if np.isnan(v) else repr(float(v)) for v in column]


def _write_rows(handle, columns, table) -> None:
    csv.writer(handle).writerows(zip(*(_formatted(table[c]) for c in columns)))


def _append(partial: Path, columns, chunk) -> None:
    with open(partial, "a", newline="") as handle:
        _write_rows(handle, columns, chunk)
        handle.flush()
        os.fsync(handle.fileno())


def _write_final(path: Path, columns, table) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as handle:
            csv.writer(handle).writerow(columns)
            _write_rows(handle, columns, table)
    atomic_write(path, write)


def _concatenate(parts, columns) -> dict:
    """Join column chunks and order them by scenario."""
    if not parts:
        return {c: np.array([], dtype=object if c == "status" else float) for c in columns}
    joined = ({c: parts[0][c] for c in columns} if len(parts) == 1 else
              {c: np.concatenate([p[c] for p in parts]) for c in columns})
    scenario = joined["scenario"]
    if np.all(scenario[1:] > scenario[:-1]):     # one chunk, or chunks in order
        return joined
    order = np.argsort(scenario, kind="stable")
    return {c: v[order] for c, v in joined.items()}


def _columns_from_rows(rows, columns) -> dict:
    """CSV rows (strings) -> typed columns: scenario int, status str, the rest float."""
    out = {}
    for c in columns:
        raw = [r[c] for r in rows]
        if c == "status":
            out[c] = np.array(raw, dtype=object)
        elif c == "scenario":
            out[c] = np.array([int(v) for v in raw], dtype=int)
        else:
            try:
                out[c] = np.array([float(v) if v != "" else np.nan for v in raw])
            except ValueError:
                out[c] = np.array(raw, dtype=object)
    return out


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
