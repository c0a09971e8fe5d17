"""Where the test suite's time goes.

    python benchmarks/suite_time.py [PYTEST ARGUMENTS ...]

Runs the test suite as CI does (every core, a fresh kernel cache, ``MPLBACKEND=Agg``)
with ``benchmarks/suite_plugin.py`` and prints, for the whole run and per test file:
the workers' CPU seconds, their child processes' (command lines, compilers, mypy, the
notebook), numba's compile (in the workers; a command line's compile counts as its
process's CPU) and the reference engine's (``run_python``); then the longest tests and
the compiled functions that took longest, by name (their callees' time subtracted).
Extra arguments go to pytest (a file, ``-n 1``, ...).  The plugin's own cost is small
(one event per numba compile, one wrapper per reference run); the run takes as long as
the suite.  Writes ``benchmarks/out/suite_time.json``.
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
COLUMNS = ("CPU", "children", "compile", "reference")


def run(arguments: list[str]) -> dict:
    """Run pytest with the plugin; return the workers' records, merged, and the wall
    and CPU seconds of the whole run."""
    with tempfile.TemporaryDirectory() as scratch:
        records = Path(scratch) / "records"
        records.mkdir()
        env = {**os.environ, "MPLBACKEND": "Agg", "FLATINPUT_CACHE": str(Path(scratch) / "cache"),
               "FLATINPUT_SUITE_TIME": str(records),
               "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE),
                                                           os.environ.get("PYTHONPATH")]))}
        started = time.perf_counter()
        before = os.times()
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "suite_plugin",
                               "-p", "no:cacheprovider", *arguments], cwd=HERE.parent, env=env)
        after = os.times()
        merged: dict = {"tests": [], "compiled": collections.defaultdict(lambda: [0.0, 0])}
        for path in records.glob("*.json"):
            record = json.loads(path.read_text())
            merged["tests"] += record["tests"]
            for name, (seconds, count) in record["compiled"].items():
                merged["compiled"][name][0] += seconds
                merged["compiled"][name][1] += count
    return {"exit": done.returncode, "wall": time.perf_counter() - started,
            "cpu": (after.children_user + after.children_system
                    - before.children_user - before.children_system),
            "tests": merged["tests"], "compiled": dict(merged["compiled"])}


def by_file(tests: list) -> dict:
    """Per test file: the sums of the four columns and the number of tests."""
    files: dict = collections.defaultdict(lambda: [0.0] * len(COLUMNS) + [0])
    for nodeid, cpu, children, compiled, reference, _wall in tests:
        row = files[nodeid.split("::")[0]]
        for i, value in enumerate((cpu, children, compiled, reference)):
            row[i] += value
        row[-1] += 1
    return dict(files)


def main() -> int:
    result = run(sys.argv[1:])
    tests = result["tests"]
    if not tests:                # (a usage error, or nothing collected: pytest said why)
        print(f"no test ran (pytest exit {result['exit']})", file=sys.stderr)
        return result["exit"] or 1
    totals = [sum(t[i] for t in tests) for i in range(1, 5)]
    print(f"\npytest exit {result['exit']}: {result['wall']:.1f} s wall, {result['cpu']:.1f} "
          f"CPU-s in all; in the tests: " + ", ".join(
              f"{name} {value:.1f} s" for name, value in zip(COLUMNS, totals)))
    print(f"(the workers' start and collection: {result['cpu'] - totals[0] - totals[1]:.1f} "
          "CPU-s)\n")
    print(f"{'file':42s}" + "".join(f"{c:>10s}" for c in COLUMNS) + "  tests")
    files = by_file(tests)
    for name, row in sorted(files.items(), key=lambda kv: -(kv[1][0] + kv[1][1]))[:25]:
        print(f"{name:42s}" + "".join(f"{v:10.1f}" for v in row[:-1]) + f"  {row[-1]:5d}")
    print("\nlongest tests (CPU + children):")
    for nodeid, cpu, children, compiled, reference, _wall in sorted(
            tests, key=lambda t: -(t[1] + t[2]))[:20]:
        print(f"{cpu + children:7.1f}  {nodeid[:110]}")
    print("\ncompiled functions, own CPU seconds (count):")
    compiled = sorted(result["compiled"].items(), key=lambda kv: -kv[1][0])
    for name, (seconds, count) in compiled[:15]:
        print(f"{seconds:7.1f}  {name} ({count})")
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    (out / "suite_time.json").write_text(json.dumps(summary(result, files), indent=1))
    return result["exit"]


def summary(result: dict, files: dict) -> dict:
    """What the JSON keeps: the totals, every file (CPU, children, compile, reference,
    number of tests), the 50 longest tests (nodeid, CPU, children, compile, reference,
    wall) and every compiled function (own seconds, compiles)."""
    longest = sorted(result["tests"], key=lambda t: -(t[1] + t[2]))[:50]
    return {**{k: result[k] for k in ("exit", "wall", "cpu")},
            "columns": ["nodeid", *COLUMNS, "wall"], "files": files,
            "longest_tests": [[t[0], *(round(v, 3) for v in t[1:])] for t in longest],
            "compiled": result["compiled"]}


if __name__ == "__main__":
    sys.exit(main())
