"""The first compiled sweep's time per law: numba's compile of a new kernel.

    python benchmarks/compile_time.py [LAW ...] [--against OLD_SRC]

Each law (default: feedback, sampled, predictive) sweeps two pendulum holds of 4 s
on the compiled kernel in a fresh process with an empty kernel cache, its design
derived before the clock starts: what is timed is the kernel's printing, numba's
compile and the two runs (milliseconds).  ``feedback`` is the baseline of the same
run.  With ``--against OLD_SRC`` (the ``src`` folder of another checkout, e.g. a
``git worktree``), each law is timed three times on this version and on that one in
turn, and the medians compared; so is its second kernel: a sweep of another reference
(c cos(0.1 t)) in a new process whose cache holds the first sweep's kernel, which
compiles only what kernels do not share.  Needs numba; about a minute (ten with
``--against``).  Writes ``benchmarks/out/compile_time.json``.
"""

from __future__ import annotations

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
start = time.perf_counter()
fi.sweep(design, sys.argv[2], ["0.2", "0", "pi/2"], values={"c": [0.1, 0.3]}, t_final=4.0,
         gains=[2, 6, 4], controller=sys.argv[1], engine="numba", progress=False)
print(time.perf_counter() - start)
"""


def first_sweep(law: str, src: str | None = None, second: bool = False) -> float:
    """Seconds of ``law``'s first compiled sweep, in a fresh process and cache (with
    the flatinput of ``src``, if given); with ``second``, of the sweep of another
    reference after it, in a new process with the same cache."""
    path = {"PYTHONPATH": src} if src else {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "FLATINPUT_CACHE": cache, **path}
        for reference in ("c", "c*cos(0.1*t)")[:1 + second]:
            done = subprocess.run([sys.executable, "-c", PROBE, law, reference],
                                  capture_output=True, text=True, check=True, env=env)
    return float(done.stdout.split()[-1])


def main(laws, against: str | None = None) -> dict:
    rows = {law: first_sweep(law) for law in laws}
    base = rows.get("feedback")
    for law, seconds in rows.items():
        ratio = f" ({seconds / base:.2f}x feedback's)" if base else ""
        print(f"{law:11s} first compiled sweep {seconds:6.2f} s{ratio}", flush=True)
    result: dict = {"first_sweep_s": rows}
    if against:
        here = str(HERE.parent / "src")
        for law in laws:
            for kind, second in (("first", False), ("second", True)):
                times: dict = {"new": [], "old": []}
                for _ in range(3):                   # in turn, so that drift hits both
                    times["new"].append(first_sweep(law, here, second))
                    times["old"].append(first_sweep(law, against, second))
                new, old = (statistics.median(times[k]) for k in ("new", "old"))
                result.setdefault(law, {})[kind] = {**times, "ratio_new_over_old": new / old}
                print(f"{law:11s} {kind} kernel: this version {new:6.2f} s, {against}: "
                      f"{old:6.2f} s ({new / old:.2f}x)", flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "compile_time.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    args = sys.argv[1:]
    old_src = None
    if "--against" in args:
        at = args.index("--against")
        old_src = args[at + 1]
        del args[at:at + 2]
    main(args or ["feedback", "sampled", "predictive"], old_src)
