"""pytest plugin of ``benchmarks/suite_time.py``: where each test's time goes.

Per test (its setup, call and teardown): the worker's own CPU seconds, its child
processes' CPU seconds (command lines, compilers, mypy, a notebook's kernel), numba's
compile CPU seconds in the worker (the outermost compile events, so a function's
callees count once) and the reference engine's CPU seconds (``run_python``, however it
is reached).  Per compiled function name: its own compile seconds (its callees'
subtracted) and how often it was compiled.  Each worker writes
``$FLATINPUT_SUITE_TIME/<worker>.json``.
"""

from __future__ import annotations

import collections
import json
import os
import resource
import sys
import time
from pathlib import Path

import pytest

_totals = {"compile": 0.0, "reference": 0.0}
_own: collections.Counter = collections.Counter()
_count: collections.Counter = collections.Counter()
_tests: list = []


def _cpu(who) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def _watch_compiles() -> None:
    """numba's compile events: the outermost one's CPU time, and each function's own."""
    from numba.core import event

    stack: list = []

    class Listener(event.Listener):
        def on_start(self, e):
            stack.append([e.data["dispatcher"].py_func.__qualname__, time.process_time(), 0.0])

        def on_end(self, e):
            name, started, callees = stack.pop()
            spent = time.process_time() - started
            _own[name] += spent - callees
            _count[name] += 1
            if stack:
                stack[-1][2] += spent
            else:
                _totals["compile"] += spent

    event.register("numba:compile", Listener())


def _watch_reference_engine() -> None:
    """``run_python`` timed wherever it was imported (an outer call only: it nests)."""
    import importlib

    from flatinput.engines import simulation
    for name in ("flatinput.sweeps.loops", "flatinput.sweeps.preparation"):
        importlib.import_module(name)       # (the modules that import it by name)

    original = simulation.run_python
    depth = [0]

    def timed(*args, **kwargs):
        if depth[0]:
            return original(*args, **kwargs)
        depth[0] += 1
        started = time.process_time()
        try:
            return original(*args, **kwargs)
        finally:
            depth[0] -= 1
            _totals["reference"] += time.process_time() - started

    for module in list(sys.modules.values()):
        if getattr(module, "run_python", None) is original:
            module.run_python = timed


def pytest_sessionstart(session):
    try:
        _watch_compiles()
    except ImportError:          # (no numba: nothing compiles)
        pass
    _watch_reference_engine()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    before = (_cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN),
              _totals["compile"], _totals["reference"], time.perf_counter())
    yield
    after = (_cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN),
             _totals["compile"], _totals["reference"], time.perf_counter())
    _tests.append([item.nodeid, *(b - a for a, b in zip(before, after))])


def pytest_sessionfinish(session):
    folder = os.environ.get("FLATINPUT_SUITE_TIME")
    if not folder:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    record = {"tests": _tests, "compiled": {k: [_own[k], _count[k]] for k in _own}}
    (Path(folder) / f"{worker}.json").write_text(json.dumps(record))
