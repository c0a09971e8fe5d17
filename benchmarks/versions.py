"""Two versions of flatinput side by side: their compiled sweep kernels timed in one process.

Usage: python benchmarks/versions.py OLD_SRC NEW_SRC [--out benchmarks/out/versions.json]

OLD_SRC and NEW_SRC are ``src`` folders of two checkouts (e.g. a ``git worktree``
of the previous commit).  Each version generates, in its own subprocess and
kernel cache, the kernels of the benchmark's 10,000-scenario seed sweep
(``paper`` compensator, all metrics and ``final_error`` only); this process then
loads all of them and times their sweep of every scenario (``run``, or, since
the kernels run ranges of scenarios on threads, NEW_SRC's ``run_kernel``) interleaved,
one call of each per repeat, medians over the repeats, so that machine drift hits both versions
alike.  It also times ``simulate(engine="numba")`` in alternating subprocesses.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GENERATE = """
import flatinput as fi
from flatinput import sweep
if not callable(sweep):     # versions before the layer folders: the module of that name
    sweep = sweep.sweep
d = fi.design(fi.load_model("pendulum"))
for metrics in (None, ["final_error"]):
    sweep(d, "0", ["y0", "0", "pi/2"], random={"y0": (-1, 1)}, samples=100, seed=0,
          t_final=20.0, gains=[2, 6, 4], compensator="paper", controller="feedback",
          metrics=metrics, progress=False)
"""

SINGLE = """
import math, statistics, time, flatinput as fi
d = fi.design(fi.load_model("pendulum"))
run = lambda: fi.simulate(d, "0.25", [0.2, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                          compensator="paper", controller="feedback", engine="numba")
run()
times = []
for _ in range(200):
    t = time.perf_counter(); run(); times.append(time.perf_counter() - t)
print(statistics.median(times))
"""


def _environment(src: Path, cache: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(src), "FLATINPUT_CACHE": str(cache),
            "MPLBACKEND": "Agg"}


def _kernels(cache: Path) -> dict:
    """The sweep kernels in ``cache`` by kind: ``all`` metrics or ``final`` error only."""
    found = {}
    for path in sorted((cache / "kernels").glob("flatinput_kernel_*.py")):
        source = path.read_text()
        if "def run(" not in source and "def run_rows(" not in source:
            continue
        # run_record always measures everything; run measures the error only for "all"
        # (the running maximum as an if, or, since the loop is one function, as max(),
        # or, since a row's sums are a function of their own, that function's calls)
        updates = (source.count("max_e = e\n") + source.count("max_e = max(max_e, e)\n")
                   + source.count("= metric_row_e"))
        kind = "all" if updates >= 4 else "final"
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[path.stem] = module          # numba's cache finds the module by name
        spec.loader.exec_module(module)
        found[kind] = module
    return found


def main(argv=None) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "out" / "versions.json")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    scratch = Path(tempfile.mkdtemp())
    kernels = {}
    for label, src in (("old", args.old), ("new", args.new)):
        cache = scratch / label
        subprocess.run([sys.executable, "-c", GENERATE], env=_environment(src, cache),
                       check=True)
        os.environ["FLATINPUT_CACHE"] = str(cache)     # (where a kernel finds what it shares)
        for kind, module in _kernels(cache).items():
            kernels[(label, kind)] = module
    rng = np.random.default_rng(0)
    values = rng.uniform(-1, 1, (10_000, 1))
    plant, gains = np.zeros((10_000, 0)), np.array([2.0, 6.0, 4.0])
    # t_final, dt, h, u_init, stop at domain exit, divergence bound, settle time, then
    # the actuator's limits (none), which kernels before them do not read
    settings = np.array([20.0, 0.1, 0.01, 0.0, 1.0, 1e6, 10.0, -np.inf, np.inf, np.inf])
    sys.path.insert(0, str(args.new))
    from flatinput.engines.kernel_runs import run_kernel

    def sweep(module):
        if hasattr(module, "run"):                       # a kernel with its parallel loop
            return module.run(values, plant, gains, settings)
        return run_kernel(module, values, plant, gains, settings)

    for module in kernels.values():
        sweep(module)                                    # load from the cache
    seconds = {key: [] for key in kernels}
    for repeat in range(args.repeats):
        # (in turn forwards and backwards: a kernel is slower right after another's
        # threads, and a fixed order gave one version that place every time)
        order = list(kernels.items())
        for key, module in order if repeat % 2 == 0 else order[::-1]:
            start = time.perf_counter()
            sweep(module)
            seconds[key].append(time.perf_counter() - start)
    single = {"old": [], "new": []}
    for _ in range(3):                                   # alternating processes
        for label, src in (("old", args.old), ("new", args.new)):
            text = subprocess.run([sys.executable, "-c", SINGLE], check=True, text=True,
                                  capture_output=True,
                                  env=_environment(src, scratch / label)).stdout
            single[label].append(float(text.split()[-1]))
    result = {"kernel_run_s": {f"{label}_{kind}": statistics.median(v)
                               for (label, kind), v in seconds.items()},
              "kernel_ratio_new_over_old": {
                  kind: statistics.median(seconds[("new", kind)])
                  / statistics.median(seconds[("old", kind)])
                  for kind in ("all", "final")},
              "single_run_s": {k: statistics.median(v) for k, v in single.items()},
              "single_run_ratio_new_over_old": statistics.median(single["new"])
              / statistics.median(single["old"])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
