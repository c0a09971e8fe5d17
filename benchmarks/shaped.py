"""The shaped controller in C against NMPC, step by step, on the seed's public grid.

``python benchmarks/shaped.py`` runs every case of DESIGN.md's public pendulum
grid (16 holds, 9 sines, seed settings) and of the ball and beam's grid by
analogy (``benchmarks/nmpc.py``, default poles) with ``--controller shaped``
in the reference simulator, for each compensator given (default
``lookahead`` and ``implicit_lookahead``), and with NMPC, and counts the
tracked cases by DESIGN.md's criteria (``reproduce.grid_success``).

The per-sample cost of ``shaped`` is its exported C step (``export_c(...,
controller="shaped")``, gcc -O2), timed one step at a time along the states and
reference previews of every grid run (each step's median over five passes, the
clock's own cost subtracted); the C inputs are checked against the simulator's
(relative 1e-9) before any time counts.  NMPC's is its IPOPT solve in the same
run (``step_time_median``, ``step_time_mean``, ``step_time_max`` of each run).
Both are summarised the same way: the median over the runs of each run's
median step, the mean over all steps, and the longest step of all.  The ratio
NMPC / shaped is the issue's "1000x" measure.

Writes ``benchmarks/out/shaped.json`` and prints a Markdown table.  Needs gcc
and CasADi (``pip install 'flatinput[nmpc]'``).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.export.c_code import export_c
from flatinput.results.metrics import TIMING_METRICS
from flatinput.engines.references import as_reference
from flatinput.studies.reproduce import SEED_SETTINGS, grid_success, public_grid, run_grid
from flatinput.laws.controllers import SHAPED_OPTIONS

from nmpc import ballbeam_grid     # benchmarks/nmpc.py: the ball and beam's grid

PASSES = 5

#: What every C timing harness starts with: the headers and a monotonic clock
#: (``benchmarks/sampled.py`` and ``benchmarks/inversion.py`` use it too).
C_PREAMBLE = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{name}_controller.h"

static double now(void)
{{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}}
"""

#: The C timing harness (``benchmarks/sampled.py`` uses it too).
C_HARNESS = C_PREAMBLE + r"""
int main(int argc, char **argv)
{{
    /* input: runs, then per run its steps, then per step x[{n}] and the preview */
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    int runs, total = 0;
    if (argc < 3 || !in || !out || fread(&runs, sizeof runs, 1, in) != 1) return 2;
    int *steps = malloc(sizeof(int) * runs);
    if (fread(steps, sizeof(int), runs, in) != (size_t)runs) return 2;
    for (int r = 0; r < runs; ++r) total += steps[r];
    const int row = {n} + {preview};
    double *data = malloc(sizeof(double) * total * row);
    double *times = malloc(sizeof(double) * total * {passes}), *us = malloc(sizeof(double) * total);
    if (fread(data, sizeof(double), (size_t)total * row, in) != (size_t)total * row) return 2;
    double clock_cost = 1e300;
    for (int i = 0; i < 1000; ++i) {{
        const double a = now(), b = now();
        if (b - a < clock_cost) clock_cost = b - a;
    }}
    struct {name}_controller c;
    for (int pass = 0; pass < {passes}; ++pass) {{
        int i = 0;
        for (int r = 0; r < runs; ++r) {{
            {name}_controller_init(&c, {u_init});
            for (int k = 0; k < steps[r]; ++k, ++i) {{
                const double *x = data + (size_t)i * row;
                const double a = now();
                us[i] = {name}_controller_step(&c, x, x + {n});
                const double b = now();
                times[(size_t)pass * total + i] = b - a - clock_cost;
            }}
        }}
    }}
    fwrite(times, sizeof(double), (size_t)total * {passes}, out);
    fwrite(us, sizeof(double), total, out);
    fclose(out);
    return 0;
}}
"""


#: The grids: the pendulum's public one with the seed's gains, the ball and beam's
#: (benchmarks/nmpc.py) with the default poles.
GRIDS = {"pendulum": (public_grid, SEED_SETTINGS["gains"]),
         "ballbeam": (ballbeam_grid, None)}


def settings(gains) -> dict:
    """The seed's loop settings with ``gains`` (None: the default poles)."""
    return {**SEED_SETTINGS, "gains": gains}


def shaped_runs(design, compensator: str, cases, gains):
    """The grid rows and runs of ``shaped`` with ``compensator``."""
    rows, runs = [], []
    for case in cases:
        result = fi.simulate(design, case.reference, case.x0, compensator=compensator,
                             controller="shaped", **settings(gains))
        rows.append({"kind": case.kind, "case": case.label,
                     "success": grid_success(case, result)})
        runs.append((case, result))
    return rows, runs


def c_steps(design, compensator: str, runs, gains) -> dict:
    """Per-step seconds of the exported shaped C step along ``runs``, checked against
    the simulator's inputs."""
    n, horizon = design.n, SHAPED_OPTIONS["horizon"]
    dt, every = SEED_SETTINGS["dt"], round(SEED_SETTINGS["dt"] / SEED_SETTINGS["h"])
    counts, data, expected = [], [], []
    for case, result in runs:
        reference = as_reference(case.reference).require(n)
        samples = int(round(result.t[-1] / dt))
        counts.append(samples)
        for k in range(samples):
            preview = [v for j in range(horizon + 1)
                       for v in reference.derivatives(k * dt + j * dt, n)]
            data.append([*result.x[k * every], *preview])
            expected.append(result.u[k * every])
    with tempfile.TemporaryDirectory() as folder:
        header, source = export_c(design, folder, compensator=compensator, dt=dt,
                                  gains=gains, controller="shaped")
        name = header.name[: -len("_controller.h")]
        harness = Path(folder) / "harness.c"
        harness.write_text(C_HARNESS.format(name=name, n=n, preview=(horizon + 1) * (n + 1),
                                            passes=PASSES, u_init=0.0))
        binary = Path(folder) / "harness"
        subprocess.run(["gcc", "-O2", "-std=c99", str(harness), str(source), "-o",
                        str(binary), "-lm"], check=True, cwd=folder)
        given, taken = Path(folder) / "in.bin", Path(folder) / "out.bin"
        with open(given, "wb") as f:
            np.array([len(counts), *counts], dtype=np.int32).tofile(f)
            np.array(data, dtype=float).tofile(f)
        subprocess.run([str(binary), str(given), str(taken)], check=True)
        out = np.fromfile(taken)
    count = len(expected)
    # each step's median over the passes: robust to a pass the machine slowed, and not
    # biased low as their least would be (NMPC's steps are timed once each)
    seconds = np.median(out[:count * PASSES].reshape(PASSES, count), axis=0)
    us = out[count * PASSES:]
    np.testing.assert_allclose(us, expected, rtol=1e-9, atol=1e-12)   # the same controller
    per_run = np.split(seconds, np.cumsum(counts)[:-1])
    return {"median_s": statistics.median(float(np.median(r)) for r in per_run),
            "mean_s": float(seconds.mean()), "max_s": float(seconds.max()),
            "steps": len(seconds)}


def grid_report(model: str, compensators) -> dict:
    """NMPC and ``shaped`` with each compensator on ``model``'s grid, in one run."""
    design = fi.design(fi.load_model(model))
    grid, gains = GRIDS[model]
    cases = grid()
    nmpc = run_grid(design, "exact", cases, extra_metrics=(*TIMING_METRICS, "duration"),
                    controller="nmpc", gains=gains)
    report = {"nmpc": {"holds": sum(r["success"] for r in nmpc if r["kind"] == "hold"),
                       "sines": sum(r["success"] for r in nmpc if r["kind"] == "sine"),
                       "median_s": statistics.median(r["step_time_median"] for r in nmpc),
                       # every step weighs the same (a run that stops early has fewer)
                       "mean_s": (sum(r["step_time_mean"] * r["duration"] for r in nmpc)
                                  / sum(r["duration"] for r in nmpc)),
                       "max_s": max(r["step_time_max"] for r in nmpc)}}
    for compensator in compensators:
        rows, runs = shaped_runs(design, compensator, cases, gains)
        report[f"shaped:{compensator}"] = {
            "holds": sum(r["success"] for r in rows if r["kind"] == "hold"),
            "sines": sum(r["success"] for r in rows if r["kind"] == "sine"),
            "failed": [r["case"] for r in rows if not r["success"]],
            "python_median_s": statistics.median(r.metrics["step_time_median"]
                                                 for _, r in runs),
            **c_steps(design, compensator, runs, gains)}
    base = report["nmpc"]
    print(f"\n{model}:\n")
    print("| controller | holds | sines | step median | step mean | longest step | "
          "NMPC / it (median) | NMPC / it (mean) | NMPC / it (longest) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| nmpc (IPOPT) | {base['holds']}/16 | {base['sines']}/9 | "
          f"{base['median_s'] * 1e3:.3g} ms | {base['mean_s'] * 1e3:.3g} ms | "
          f"{base['max_s'] * 1e3:.3g} ms | 1x | 1x | 1x |")
    for name, row in report.items():
        if name == "nmpc":
            continue
        row["ratio_median"] = base["median_s"] / row["median_s"]
        row["ratio_mean"] = base["mean_s"] / row["mean_s"]
        row["ratio_max"] = base["max_s"] / row["max_s"]
        print(f"| {name} (C) | {row['holds']}/16 | {row['sines']}/9 | "
              f"{row['median_s'] * 1e6:.3g} us | {row['mean_s'] * 1e6:.3g} us | "
              f"{row['max_s'] * 1e6:.3g} us | {row['ratio_median']:,.0f}x | "
              f"{row['ratio_mean']:,.0f}x | {row['ratio_max']:,.0f}x |")
    return report


def main(compensators=("lookahead", "implicit_lookahead")) -> None:
    report = {model: grid_report(model, compensators) for model in GRIDS}
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "shaped.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(tuple(sys.argv[1:]) or ("lookahead", "implicit_lookahead"))
