"""Running a compiled kernel: loading it from the cache, calling it, reading its rows.

What a run whose kernel is cached needs, and nothing that generates one: this
module imports no SymPy (:mod:`~flatinput.engines.codegen` writes the kernels).
"""

from __future__ import annotations

import numpy as np

from .kernel_cache import import_kernel, purge_compiled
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
    """Run compiled kernels on ``count`` threads (0: numba's thread count, the cores
    by default, which is also the most); returns the number set."""
    import numba
    most = numba.config.NUMBA_NUM_THREADS
    count = most if count <= 0 else min(int(count), most)
    numba.set_num_threads(count)
    return count


def load_kernel(name: str | None, identity: str | None = None):
    """The cached kernel module ``name`` (imported once per process), or None when it
    is not in the cache (pruned, generated on another machine, damaged) or, with
    ``identity``, was generated for something else (see
    :func:`flatinput.engines.kernel_cache.import_kernel`)."""
    return import_kernel(name, identity)


def call_kernel(module, function: str, *args):
    """``module.function(*args)``; where numba's cached pieces of the kernel cannot be
    loaded (truncated, damaged), they are removed and the call compiles afresh."""
    try:
        return getattr(module, function)(*args)
    except Exception:
        if not purge_compiled(module.__name__):
            raise                     # no cached pieces: the call's own error
    return getattr(module, function)(*args)


def run_kernel(module, values: np.ndarray, plant: np.ndarray, gains, settings,
               noise: np.ndarray | None = None, observer: np.ndarray | None = None
               ) -> np.ndarray:
    """The result rows of ``module.run`` (layout :data:`ROW`) for every scenario.

    numba drops an exception raised inside its parallel loop, and with it the
    rest of that thread's scenarios, whose rows then still read ``failed``.
    Those rows are run again: the first alone (if it fails again, the failure
    is its own), the others together, until every row is a scenario's own.
    ``noise`` is the noisy kernel's per-scenario noise rows, ``observer`` the
    filter's settings (:func:`flatinput.laws.sensing.observer_row`).
    """
    def rows(index):
        return (values[index], plant[index], gains, settings,
                *(() if noise is None else (noise[index],)),
                *(() if observer is None else (observer,)))
    raw = call_kernel(module, "run", *rows(slice(None)))
    pending = np.flatnonzero(raw[:, ROW["status"]] == Status.FAILED)
    while len(pending):
        first, rest = pending[:1], pending[1:]
        raw[first] = module.run(*rows(first))
        if len(rest):
            raw[rest] = module.run(*rows(rest))
        pending = rest[raw[rest, ROW["status"]] == Status.FAILED]
    return raw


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
