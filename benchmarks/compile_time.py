"""The first compiled sweep's time per law: numba's compile of a new kernel.

    python benchmarks/compile_time.py [LAW ...]

Each law (default: feedback, sampled, predictive) sweeps two pendulum holds of 4 s
on the compiled kernel in a fresh process with an empty kernel cache, its design
derived before the clock starts: what is timed is the kernel's printing, numba's
compile and the two runs (milliseconds).  ``feedback`` is the baseline of the same
run.  Needs numba; about a minute.  Writes ``benchmarks/out/compile_time.json``.
"""

from __future__ import annotations

import json
import os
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
fi.sweep(design, "c", ["0.2", "0", "pi/2"], values={"c": [0.1, 0.3]}, t_final=4.0,
         gains=[2, 6, 4], controller=sys.argv[1], engine="numba", progress=False)
print(time.perf_counter() - start)
"""


def first_sweep(law: str) -> float:
    """Seconds of ``law``'s first compiled sweep, in a fresh process and cache."""
    with tempfile.TemporaryDirectory() as cache:
        done = subprocess.run([sys.executable, "-c", PROBE, law], capture_output=True,
                              text=True, check=True,
                              env={**os.environ, "FLATINPUT_CACHE": cache})
    return float(done.stdout.split()[-1])


def main(laws) -> dict:
    rows = {law: first_sweep(law) for law in laws}
    base = rows.get("feedback")
    for law, seconds in rows.items():
        ratio = f" ({seconds / base:.2f}x feedback's)" if base else ""
        print(f"{law:11s} first compiled sweep {seconds:6.2f} s{ratio}", flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "compile_time.json").write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:] or ["feedback", "sampled", "predictive"])
