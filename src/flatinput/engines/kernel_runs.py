"""Running a compiled kernel: loading it from the cache, calling it, reading its rows.

What a run whose kernel is cached needs, and nothing that generates one: this
module imports no SymPy (:mod:`~flatinput.engines.codegen` writes the kernels).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .kernel_cache import import_kernel, kernel_modules, purge_compiled
from ..program.layout import ROW
from ..program.loop import Status
from ..results.metrics import METRIC_NAMES, MetricSums

__all__ = ["numba_available", "kernel_threads", "load_kernel", "call_kernel", "run_kernel",
           "metrics_from_kernel"]


def numba_available() -> bool:
    """Whether numba can be imported here."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def kernel_threads(count: int) -> int:
    """The threads a compiled kernel runs on for ``count`` (0: numba's thread count,
    the cores unless ``NUMBA_NUM_THREADS`` says otherwise, which is also the most)."""
    import numba
    most = numba.config.NUMBA_NUM_THREADS
    return most if count <= 0 else min(int(count), most)


def load_kernel(name: str | None, identity: str | None = None):
    """The cached kernel module ``name`` (imported once per process), or None when it
    is not in the cache (pruned, generated on another machine, damaged) or, with
    ``identity``, was generated for something else (see
    :func:`flatinput.engines.kernel_cache.import_kernel`)."""
    return import_kernel(name, identity)


def call_kernel(module, function: str, *args):
    """``module.function(*args)``; where numba's cached pieces of the kernel (or of the
    functions it shares) cannot be loaded (truncated, damaged), they are removed and the
    call compiles afresh."""
    try:
        return getattr(module, function)(*args)
    except Exception:
        if not any([purge_compiled(name) for name in kernel_modules(module)]):   # (all)
            raise                     # no cached pieces: the call's own error
    return getattr(module, function)(*args)


def run_kernel(module, values: np.ndarray, plant: np.ndarray, gains, settings,
               noise: np.ndarray | None = None, observer: np.ndarray | None = None, *,
               threads: int = 0) -> np.ndarray:
    """The result rows (layout :data:`ROW`) of every scenario, by ``module.run_rows``.

    The scenarios are shared out in ranges among ``threads`` threads
    (:func:`kernel_threads`; one without numba), each range run by one call, which
    releases the GIL.  A scenario that raises ends its call; its row still reads
    ``failed`` (the time of the last sample it started) and its range goes on after
    it.  ``noise`` is the noisy kernel's per-scenario noise rows, ``observer`` the
    filter's settings (:func:`flatinput.laws.sensing.observer_row`).
    """
    S = len(values)
    out = np.zeros((S, len(ROW)))
    out[:, ROW["status"]] = Status.FAILED
    inputs = (values, plant, gains, settings, *(() if noise is None else (noise,)),
              *(() if observer is None else (observer,)), out)
    call_kernel(module, "run_rows", 0, 0, *inputs)      # compiled or loaded, once

    def run_range(first: int, stop: int) -> None:
        while first < stop:
            try:
                module.run_rows(first, stop, *inputs)
                return
            except Exception:                  # the scenario's own failure: go on after it
                raised = np.flatnonzero(out[first:stop, ROW["status"]] == Status.FAILED)
                first += int(raised[0]) + 1 if len(raised) else stop - first

    count = min(kernel_threads(threads), S) if numba_available() else 1
    if count <= 1:
        run_range(0, S)
        return out
    # several ranges per thread, so that a thread with slow scenarios holds up no one
    bounds = np.linspace(0, S, min(S, 8 * count) + 1).astype(int)
    with ThreadPoolExecutor(count) as pool:
        list(pool.map(run_range, bounds[:-1].tolist(), bounds[1:].tolist()))
    return out


def metrics_from_kernel(raw: np.ndarray, h: float) -> dict:
    """Status and metric columns from the kernel's result rows (layout :data:`ROW`).

    A ``failed`` scenario's time is the last sample it started; its metrics are NaN.
    """
    sums = MetricSums.from_rows(raw, offset=ROW["status_time"] + 1)
    failed = raw[:, ROW["status"]] == Status.FAILED
    columns = {"status": Status.labels(raw[:, ROW["status"]]),
               "status_time": np.where(failed, raw[:, ROW["duration"]],
                                       raw[:, ROW["status_time"]]), **sums.columns(h)}
    if failed.any():
        for name in METRIC_NAMES:
            columns[name] = np.where(failed, np.nan, columns[name])
    return columns
