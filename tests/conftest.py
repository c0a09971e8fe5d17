"""Shared fixtures: designs are cached per session, they are pure; and the helpers
of the tests that load an exported C controller through ctypes."""

from __future__ import annotations

import ctypes
import functools
import gc
from pathlib import Path

import pytest

import flatinput as fi


def pytest_configure(config):
    """Collect garbage less often: a worker's heap holds over a million objects (SymPy's
    caches, the compiled kernels), and the full collections of it took 28 s of each
    worker's run at the default thresholds (700, 10, 10); 1.5 s instead of 4 s of a
    serial 90-s run of four test files at these."""
    gc.set_threshold(50_000, 20, 20)


#: The test files that take longest (worker-seconds of a 2-core run, 10-76 s each, longest
#: first; the tutorial and mypy are single tests of 8-15 s). They run first, so that the
#: workers end together on short tests; in the alphabetical order the run ended on the
#: tutorial and mypy in one worker while the other had finished.
LONGEST_FIRST = ("test_replay.py", "test_codegen.py", "test_export_c.py", "test_observer.py",
                 "test_tables.py", "test_design_checks.py", "test_nothing_lost.py",
                 "test_kernel_cache.py", "test_sweep.py", "test_simulation.py",
                 "test_limits.py", "test_sampled.py", "test_issue_fixes.py", "test_holds.py",
                 "test_tutorial.py", "test_typing.py")


def pytest_collection_modifyitems(items):
    """The longest files first, each file's tests in their order (a stable sort)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


#: The cart's tests run in one worker (``--dist loadgroup``): its design and report
#: take about 20 s in each process that derives them.
on_the_cart_worker = pytest.mark.xdist_group("cart_double_pendulum")
CART = pytest.param("cart_double_pendulum", marks=on_the_cart_worker)


#: The sweeps of test_plans, the provenance test and the progress-bar test load one kernel
#: (the pendulum's default law from y0): on one worker it is compiled once, where two
#: workers starting them together compiled it side by side (about 10 CPU-s each).
on_the_default_kernel_worker = pytest.mark.xdist_group("pendulum_default_sweep")


@functools.lru_cache(maxsize=None)
def cached_design(name: str, backend: str = "auto"):
    return fi.design(fi.load_model(name), backend=backend)


@pytest.fixture(scope="session")
def pendulum():
    return cached_design("pendulum")


def size_source(folder: Path, name: str) -> str:
    """A C file in ``folder`` defining ``<name>_controller_size()``, the size of the
    exported ``struct <name>_controller``, to compile with the controller for
    :func:`mirrored`."""
    path = Path(folder) / "size.c"
    path.write_text(f'#include <stddef.h>\n#include "{name}_controller.h"\n'
                    f"size_t {name}_controller_size(void);\n"
                    f"size_t {name}_controller_size(void) "
                    f"{{ return sizeof(struct {name}_controller); }}\n")
    return str(path)


def mirrored(lib, name: str, struct):
    """A ``struct`` (a ctypes mirror of the exported one) after checking it is as large
    as C's: a shorter one would let the library write past its end, into the
    interpreter's memory (a later crash anywhere in the process)."""
    size = getattr(lib, f"{name}_controller_size")
    size.restype = ctypes.c_size_t
    assert ctypes.sizeof(struct) == size()
    return struct()
