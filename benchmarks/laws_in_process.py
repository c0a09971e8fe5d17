"""Compiled sweeps of several laws on one design in one process: what a study, a
notebook, ``flatinput compare`` or the test suite compiles.

    python benchmarks/laws_in_process.py [--against OLD_SRC] [--repeats K]

In a fresh process with an empty kernel cache, the pendulum's design derived before
the clock starts, five sweeps of 8 random holds of 2 s on the compiled kernel: the
feedback, predictive and sampled laws, then feedback and predictive again from
another family of initial states.  Prints each sweep's CPU time and their sum.  With
``--against OLD_SRC`` (the ``src`` folder of another checkout) each version runs K
times (default 3), each first in turn, and the medians of the sums are compared.
Needs numba; about 30 s per process.  Writes ``benchmarks/out/laws_in_process.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: One process's work: the design first, then the five timed sweeps.
PROBE = """import json, time
import flatinput as fi
design = fi.design(fi.load_model("pendulum"))
times = {}
for law, x1 in [("feedback", "0"), ("predictive", "0"), ("sampled", "0"),
                ("feedback", "0.01"), ("predictive", "0.01")]:
    cpu = time.process_time()
    fi.sweep(design, "0", ["y0", x1, "pi/2"], random={"y0": (-1, 1)}, samples=8, seed=0,
             gains=[2, 6, 4], t_final=2.0, engine="numba", progress=False, controller=law)
    times[f"{law} (x2(0) = {x1})"] = time.process_time() - cpu
print(json.dumps(times))
"""


def one_process(src: str | None = None) -> dict:
    """CPU seconds of each sweep, in a fresh process and cache (the flatinput of ``src``,
    if given)."""
    path = {"PYTHONPATH": src} if src else {}
    with tempfile.TemporaryDirectory() as cache:
        done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                              check=True, env={**os.environ, "FLATINPUT_CACHE": cache, **path})
    return json.loads(done.stdout.splitlines()[-1])


def main(against: str | None = None, repeats: int = 3) -> dict:
    here = str(HERE.parent / "src")
    runs: dict = {"new": [], "old": []}
    versions = [("new", here)] + ([("old", against)] if against else [])
    for repeat in range(repeats if against else 1):
        for label, src in versions[::1 - 2 * (repeat % 2)]:   # each first in turn
            runs[label].append(one_process(src))
            print(label, " ".join(f"{k}: {v:.2f} s" for k, v in runs[label][-1].items()),
                  flush=True)
    result: dict = {"runs": runs}
    medians = {k: statistics.median(sum(r.values()) for r in v) for k, v in runs.items() if v}
    result["median_total_cpu_s"] = medians
    if against:
        result["ratio_new_over_old"] = medians["new"] / medians["old"]
        print(f"five sweeps, CPU: this version {medians['new']:.2f} s, {against}: "
              f"{medians['old']:.2f} s ({medians['new'] / medians['old']:.2f}x)")
    else:
        print(f"five sweeps, CPU: {medians['new']:.2f} s")
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "laws_in_process.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="OLD_SRC")
    parser.add_argument("--repeats", type=int, default=3)
    given = parser.parse_args()
    main(given.against, given.repeats)
