"""A model designed again in a new process, with and without the kept answers of
SymPy's slow steps (tidy's simplification, the zero sets' and the inversions' solving).

    python benchmarks/kept_answers.py [--repeats K]

Three commands, each in a new process on one cache folder: the ball and beam's
``flatinput design --format json``, a C export of the pendulum and a compiled
``simulate`` of it (not replayed from their records: what a run with another option
does).  Each runs once to fill the cache, then K times (default 4) in turn with the
records of ``answers/`` removed first (the baseline of the same run: what a process did
before they were kept) and with them.  Prints the medians of the processes' CPU time and
their ratio, and checks that both print and write the same bytes.  About a minute.
Writes ``benchmarks/out/kept_answers.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

COMMANDS = {"design ballbeam --format json": ["design", "ballbeam", "--format", "json"],
            "export pendulum --c": ["export", "pendulum", "--c", "{out}"],
            "simulate pendulum --engine numba": [
                "simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0", "0,0.25,pi/2",
                "--engine", "numba", "--csv", "{out}/run.csv"]}


def one_run(argv: list[str], cache: Path, out: Path) -> tuple[float, bytes]:
    """CPU seconds of ``flatinput argv`` in a new process on ``cache``, and what it
    printed and wrote (the command's record removed first, so that it is not replayed)."""
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    for record in (cache / "plans").glob("replay-*.json"):
        record.unlink()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-m", "flatinput",
                           *(a.format(out=out) for a in argv)], capture_output=True,
                          check=True, env={**os.environ, "FLATINPUT_CACHE": str(cache)})
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    written = b"".join(p.read_bytes() for p in sorted(out.glob("*")))
    return (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime,
            done.stdout + written)


def main(repeats: int = 4) -> dict:
    result: dict = {}
    with tempfile.TemporaryDirectory() as scratch:
        cache, out = Path(scratch) / "cache", Path(scratch) / "out"
        for label, argv in COMMANDS.items():
            _, first = one_run(argv, cache, out)
            times: dict[str, list[float]] = {"without": [], "with": []}
            for _ in range(repeats):
                for kind in ("without", "with"):
                    if kind == "without":
                        shutil.rmtree(cache / "answers", ignore_errors=True)
                    seconds, made = one_run(argv, cache, out)
                    if made != first:
                        raise SystemExit(f"{label}: the output {kind} records differs")
                    times[kind].append(seconds)
            without, with_ = (statistics.median(times[k]) for k in ("without", "with"))
            result[label] = {"cpu_s": times, "ratio_with_over_without": with_ / without}
            print(f"{label}: {with_:.2f} s of CPU with the records, {without:.2f} s "
                  f"without ({with_ / without:.2f}x); the same output", flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "kept_answers.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=4)
    main(parser.parse_args().repeats)
