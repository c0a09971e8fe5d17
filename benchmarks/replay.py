"""Repeated command lines: run from their records (no design, no SymPy) against the
same commands with the records removed (the plan and kernels cached, the design made
again), as fresh processes, interleaved, in the same run.

    python benchmarks/replay.py [--repeats N]

The sweep: the README's pendulum holds, 10 x 10 scenarios, 20 s each, to CSV; the
export: the README's ``export pendulum --c out/ --gains 2,6,4``; the single run: the
seed sine on the compiled kernel, 20 s, to CSV.  Prints, for each,
the median wall times, their ratio and the range of per-repeat ratios, and whether
a replayed process imported SymPy; writes ``out/replay.json``.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SWEEP = ["sweep", "pendulum", "--reference", "c", "--x0", "y0,0,pi/2", "--grid",
         "c=-0.9:0.9:10", "--grid", "y0=-0.9:0.9:10", "--gains", "2,6,4", "--out",
         "rows.csv", "--no-progress"]
EXPORT = ["export", "pendulum", "--c", "out", "--gains", "2,6,4"]
SIMULATE = ["simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0", "0,0.25,pi/2",
            "--gains", "2,6,4", "--t-final", "20", "--engine", "numba", "--csv", "run.csv"]
PROBE = ("import sys\nfrom flatinput.cli import main\ncode = main(sys.argv[1:])\n"
         "print('sympy' in sys.modules, file=sys.stderr)\nsys.exit(code)")


def timed(folder: Path, env: dict, command: list) -> tuple[float, bool]:
    """Wall seconds of one process running ``command``, and whether it imported SymPy."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", PROBE, *command], cwd=folder, env=env,
                          capture_output=True, text=True, check=True)
    return time.perf_counter() - start, done.stderr.strip().splitlines()[-1] == "True"


def measure(folder: Path, env: dict, command: list, repeats: int) -> dict:
    """``command`` derived (its record removed) and replayed, interleaved."""
    before = set((folder / "cache" / "plans").glob("replay-*.json"))
    timed(folder, env, command)            # (compiles the kernel,) writes the record
    records = set((folder / "cache" / "plans").glob("replay-*.json")) - before
    saved = {path: path.read_bytes() for path in records}
    derived, replayed, imported = [], [], []
    for _ in range(repeats):
        for path in records:
            path.unlink()
        derived.append(timed(folder, env, command)[0])     # (writes the record again)
        for path, data in saved.items():
            path.write_bytes(data)
        seconds, sympy = timed(folder, env, command)
        replayed.append(seconds)
        imported.append(sympy)
    ratios = [d / r for d, r in zip(derived, replayed)]
    return {"derived_median_s": statistics.median(derived),
            "replayed_median_s": statistics.median(replayed),
            "ratio_of_medians": statistics.median(derived) / statistics.median(replayed),
            "per_repeat_ratio": [min(ratios), max(ratios)],
            "replayed_imported_sympy": any(imported), "repeats": repeats}


def main() -> None:
    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 5
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        env = dict(os.environ, FLATINPUT_CACHE=str(folder / "cache"))
        for name, command in (("sweep", SWEEP), ("export", EXPORT), ("simulate", SIMULATE)):
            result = results[name] = measure(folder, env, command, repeats)
            print(f"{name}: derived (plan and kernel cached) {result['derived_median_s']:.2f} s, "
                  f"replayed {result['replayed_median_s']:.2f} s, "
                  f"{result['ratio_of_medians']:.2f}x (per repeat "
                  f"{result['per_repeat_ratio'][0]:.2f}-{result['per_repeat_ratio'][1]:.2f}x); "
                  f"the replayed runs imported SymPy: {result['replayed_imported_sympy']}")
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "replay.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
