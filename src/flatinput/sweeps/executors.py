"""Running the chunks of a sweep: in this process, on local processes or on a
Dask cluster, each chunk on the compiled kernel or the reference simulator (the
Python engine)."""

from __future__ import annotations

import dataclasses
import itertools
import os
import sys
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor

from ..errors import OptionError, capped
from ..results.metrics import TRACKING_METRICS
from .compiled import CompiledSweep, by_period

__all__ = ["execute", "run_chunk", "has_verdict"]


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
    """Simulate one chunk of scenarios of the sweep ``job`` (runs in a worker): column
    name -> array, rows in the order of ``indices``.  ``job`` is a
    :class:`~flatinput.sweeps.compiled.CompiledSweep` (the compiled kernel, which
    needs no design) or a :class:`~flatinput.sweeps.preparation.SweepSpec` (the
    Python engine, on the design its recipe rebuilds)."""
    if isinstance(job, CompiledSweep):
        return job.run_chunk(indices, values)
    from .loops import ensure_kernels, run_python_chunk     # (the design's layers: SymPy)
    if job.compiled is not None:           # a worker of a cluster, whose cache may lack it
        ensure_kernels(job)
        return dataclasses.replace(job.compiled, threads=job.threads).run_chunk(indices, values)
    return by_period(job.names, indices, values,
                     lambda i, v, dt: run_python_chunk(job, i, v, dt))


def has_verdict(metrics) -> bool:
    """Whether the measured ``metrics`` include what the ``tracked`` column reads."""
    return all(name in metrics for name in TRACKING_METRICS)


