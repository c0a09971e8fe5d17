"""The first compiled sweep's time per law: numba's compile of a new kernel.

    python benchmarks/compile_time.py [LAW ...] [--against OLD_SRC] [--repeats K]

Each law (default: feedback, sampled, predictive) sweeps two pendulum holds of 4 s
on the compiled kernel in a fresh process with an empty kernel cache, its design
derived before the clock starts: what is timed is the kernel's printing, numba's
compile and the two runs (milliseconds).  ``feedback`` is the baseline of the same
run.  With ``--against OLD_SRC`` (the ``src`` folder of another checkout, e.g. a
``git worktree``), each law is timed K times (default 3) on this version and on that
one in turn, and the medians compared; so is its second kernel: a sweep of another
reference (c cos(0.1 t)) in a new process whose cache holds the first sweep's kernel,
which compiles only what kernels do not share; and, for a law other than ``feedback``,
its first kernel after the feedback law's (in a new process whose cache holds that
kernel of the same design: the functions both print are compiled once).  The comparison is of the process's CPU
time (wall time is printed beside it): on a shared host the wall clock also counts the
time the process waited for a core, 2.3 s of an 11-s sweep in one run here.  Needs
numba; about a minute (fifteen with ``--against``).  Writes
``benchmarks/out/compile_time.json``.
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

#: One process's work: the design first, then the timed sweep.
PROBE = """import sys, time
import flatinput as fi
design = fi.design(fi.load_model("pendulum"))
start, cpu = time.perf_counter(), time.process_time()
fi.sweep(design, sys.argv[2], ["0.2", "0", "pi/2"], values={"c": [0.1, 0.3]}, t_final=4.0,
         gains=[2, 6, 4], controller=sys.argv[1], engine="numba", progress=False)
print(time.perf_counter() - start, time.process_time() - cpu)
"""


def first_sweep(law: str, src: str | None = None, kind: str = "first") -> tuple:
    """Seconds (wall, CPU) of ``law``'s first compiled sweep, in a fresh process and
    cache (with the flatinput of ``src``, if given); with ``kind`` ``"second"``, of the
    sweep of another reference after it, and with ``"after feedback"``, of the sweep
    after the feedback law's, each in a new process with the same cache."""
    path = {"PYTHONPATH": src} if src else {}
    runs = {"first": [(law, "c")], "second": [(law, "c"), (law, "c*cos(0.1*t)")],
            "after feedback": [("feedback", "c"), (law, "c")]}[kind]
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "FLATINPUT_CACHE": cache, **path}
        for name, reference in runs:
            done = subprocess.run([sys.executable, "-c", PROBE, name, reference],
                                  capture_output=True, text=True, check=True, env=env)
    wall, cpu = done.stdout.split()[-2:]
    return float(wall), float(cpu)


def main(laws, against: str | None = None, repeats: int = 3) -> dict:
    rows = {law: first_sweep(law)[0] for law in laws}
    base = rows.get("feedback")
    for law, seconds in rows.items():
        ratio = f" ({seconds / base:.2f}x feedback's)" if base else ""
        print(f"{law:11s} first compiled sweep {seconds:6.2f} s{ratio}", flush=True)
    result: dict = {"first_sweep_s": rows}
    if against:
        here = str(HERE.parent / "src")
        for law in laws:
            for kind in ("first", "second", "after feedback")[:2 + (law != "feedback")]:
                times: dict = {"new": [], "old": []}
                for repeat in range(repeats):        # in turn, so that drift hits both,
                    # and each first as often: the second of a pair ran about 10 % faster
                    order = [("new", here), ("old", against)][::1 - 2 * (repeat % 2)]
                    for label, src in order:
                        times[label].append(first_sweep(law, src, kind))
                (new, old), (new_wall, old_wall) = (
                    [statistics.median(t[i] for t in times[k]) for k in ("new", "old")]
                    for i in (1, 0))
                result.setdefault(law, {})[kind] = {
                    "new_wall_cpu": times["new"], "old_wall_cpu": times["old"],
                    "ratio_new_over_old": new / old}
                print(f"{law:11s} {kind} kernel, CPU: this version {new:6.2f} s, {against}: "
                      f"{old:6.2f} s ({new / old:.2f}x); wall {new_wall:.2f} s and "
                      f"{old_wall:.2f} s", flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "compile_time.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("laws", nargs="*", default=["feedback", "sampled", "predictive"])
    parser.add_argument("--against", metavar="OLD_SRC")
    parser.add_argument("--repeats", type=int, default=3)
    given = parser.parse_args()
    main(given.laws, given.against, given.repeats)
