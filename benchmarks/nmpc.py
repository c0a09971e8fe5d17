"""NMPC against the flat-input controllers and the baselines on the seed's public grid.

``python benchmarks/nmpc.py`` runs every case of the public grid of DESIGN.md
(16 holds, 9 sines, seed settings) with every controller and counts the
tracked cases by DESIGN.md's criteria (``reproduce.grid_success``).  Per-sample
compute cost is measured three ways, in the same run:

* ``python step``: the median wall time of one controller step in the reference
  simulator (``step_time_median``, median over the grid's runs); NMPC's is its
  IPOPT solve (compiled code), the others' is Python;
* ``compiled sample``: for the laws the generated numba kernel covers, the wall
  time of a whole 20 s run ``simulate(engine="numba")`` divided by its 200
  samples, plant RK4 (10 substeps per sample) included: an upper bound of the
  law's own per-sample cost (median of 7 repeats, after warm-up);
* ``C step``: for the laws the C export covers, the exported controller step
  compiled with ``gcc -O2``, timed over the states and reference derivatives of
  the seed sine's closed-loop run (200 samples, repeated), in nanoseconds;
* the ratio of NMPC's median step to the C step.

Writes ``benchmarks/out/nmpc.json`` and prints a Markdown table.  Needs CasADi
(``pip install 'flatinput[nmpc]'``) and numba.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import flatinput as fi
from flatinput.laws.registry import unsupported
from flatinput.results.metrics import TIMING_METRICS
from flatinput.studies.reproduce import SEED_SETTINGS, Scenario, run_grid

COMPENSATORS = ("paper", "exact", "strict", "secant", "lookahead", "implicit",
                "implicit_lookahead")
BASELINES = ("static", "switched", "approximate", "linear", "nmpc")
SEED_SINE = ("0.5*sin(0.5*t)", (0.0, 0.25, 1.5707963267948966))


def ballbeam_grid() -> list[Scenario]:
    """The ball and beam's grid, by analogy with the pendulum's: holds r* = c from rest at
    r0, and sines A sin(w t) from (0, A w, 0, 0); same success criteria."""
    cases = [Scenario("hold", repr(c), (r0, 0.0, 0.0, 0.0), f"r*={c:g}, r0={r0:g}")
             for c in (-0.75, -0.25, 0.25, 0.75) for r0 in (-0.8, -0.3, 0.2, 0.6)]
    cases += [Scenario("sine", f"{a!r}*sin({w!r}*t)", (0.0, a * w, 0.0, 0.0),
                       f"A={a:g}, w={w:g}")
              for a in (0.2, 0.4, 0.8) for w in (0.3, 0.7, 1.5)]
    return cases


def grid_counts(design, controller: str, compensator: str = "exact", cases=None) -> dict:
    """Tracked holds and sines of a grid (default the pendulum's public grid; its
    rows from ``reproduce.run_grid``), and the median controller step.  The seed's
    gains on the pendulum, default poles elsewhere."""
    gains = SEED_SETTINGS["gains"] if cases is None else None
    rows = run_grid(design, compensator, cases, extra_metrics=TIMING_METRICS,
                    controller=controller, gains=gains)
    return {"holds": sum(r["success"] for r in rows if r["kind"] == "hold"),
            "sines": sum(r["success"] for r in rows if r["kind"] == "sine"),
            "python_step_s": statistics.median(r["step_time_median"] for r in rows
                                               if r["step_time_median"] is not None),
            "solver_failures": sum(r["solver_failures"] for r in rows),
            "step_overruns": sum(r["step_overruns"] for r in rows),
            "failed": [f"{r['kind']} {r['case']}: {r['status']}"
                       for r in rows if not r["success"]]}


def compiled_sample_s(design, compensator: str, repeats: int = 7) -> float | None:
    """Seconds per sample of the compiled single run (the seed sine, 200 samples)."""
    if unsupported("numba", "feedback", compensator) is not None:
        return None
    reference, x0 = SEED_SINE
    settings = dict(SEED_SETTINGS, compensator=compensator, engine="numba")
    try:
        fi.simulate(design, reference, x0, **settings)          # compile / load, warm up
    except fi.FlatInputError:
        return None
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fi.simulate(design, reference, x0, **settings)
        times.append(time.perf_counter() - start)
    return statistics.median(times) / round(SEED_SETTINGS["t_final"] / SEED_SETTINGS["dt"])


_HARNESS = """
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{name}_controller.h"
static const double X[{samples}][{n}] = {{{states}}};
static const double R[{samples}][{n1}] = {{{refs}}};
int main(void) {{
    struct {name}_controller c;
    struct timespec a, b;
    volatile double sink = 0.0;
    long passes = 0;
    clock_gettime(CLOCK_MONOTONIC, &a);
    do {{
        {name}_controller_init(&c, 0.0);
        for (int k = 0; k < {samples}; ++k) sink += {name}_controller_step(&c, X[k], R[k]);
        ++passes;
        clock_gettime(CLOCK_MONOTONIC, &b);
    }} while ((b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec) < 0.5);
    double seconds = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
    printf("%.6g %ld\\n", seconds / (passes * {samples}.0), c.singular_steps);
    return sink == 12345.0;
}}
"""


def c_step_s(design, compensator: str) -> float | None:
    """Seconds per step of the exported C controller (gcc -O2), on a real trajectory."""
    import shutil
    import subprocess
    import tempfile

    import numpy as np
    from flatinput.export.c_code import export_c
    from flatinput.engines.references import as_reference

    if shutil.which("gcc") is None or unsupported("c", "feedback", compensator) is not None:
        return None
    reference, x0 = SEED_SINE
    run = fi.simulate(design, reference, x0, compensator=compensator, **SEED_SETTINGS)
    every = round(SEED_SETTINGS["dt"] / SEED_SETTINGS["h"])
    states = run.x[:-1:every]
    n = design.n
    ref = as_reference(reference)
    refs = np.array([ref.derivatives(t, n) for t in run.t[:-1:every]])
    with tempfile.TemporaryDirectory() as folder:
        try:
            header, source = export_c(design, folder, compensator=compensator,
                                      dt=SEED_SETTINGS["dt"], gains=SEED_SETTINGS["gains"])
        except fi.FlatInputError:
            return None
        name = header.name[: -len("_controller.h")]
        rows = lambda a: ", ".join("{" + ", ".join(repr(float(v)) for v in r) + "}" for r in a)
        harness = Path(folder) / "harness.c"
        harness.write_text(_HARNESS.format(name=name, samples=len(states), n=n, n1=n + 1,
                                           states=rows(states), refs=rows(refs)))
        binary = Path(folder) / "harness"
        subprocess.run(["gcc", "-O2", "-std=c99", str(harness), str(source), "-o", str(binary),
                        "-lm"], check=True, cwd=folder)
        seconds, singular = subprocess.run([str(binary)], capture_output=True, text=True,
                                           check=True).stdout.split()
    if int(singular):      # a held step costs less than a solved one: the time would flatter
        raise RuntimeError(f"the exported {compensator} step had no solution on the trajectory")
    return float(seconds)


def main() -> None:
    design = fi.design(fi.load_model("pendulum"))
    rows = {}
    for compensator in COMPENSATORS:
        rows[f"feedback:{compensator}"] = {**grid_counts(design, "feedback", compensator),
                                           "compiled_sample_s": compiled_sample_s(
                                               design, compensator),
                                           "c_step_s": c_step_s(design, compensator)}
    for baseline in BASELINES:
        rows[baseline] = {**grid_counts(design, baseline), "compiled_sample_s": None,
                          "c_step_s": None}
    nmpc_step = rows["nmpc"]["python_step_s"]
    print("| controller | holds tracked | sines tracked | step (reference simulator) | "
          "sample, compiled kernel with plant | step, exported C | NMPC step / C step |")
    print("|---|---|---|---|---|---|---|")
    for name, row in rows.items():
        compiled, c_step = row["compiled_sample_s"], row["c_step_s"]
        row["nmpc_ratio"] = None if c_step is None else nmpc_step / c_step
        sample = "-" if compiled is None else f"{compiled * 1e6:.3g} us"
        c_text = "-" if c_step is None else f"{c_step * 1e9:.3g} ns"
        ratio = "-" if c_step is None else f"{row['nmpc_ratio']:.0f}x"
        print(f"| {name} | {row['holds']}/16 | {row['sines']}/9 | "
              f"{row['python_step_s'] * 1e6:.3g} us | {sample} | {c_text} | {ratio} |")
    print(f"\nNMPC: {rows['nmpc']['solver_failures']} solver failures and "
          f"{rows['nmpc']['step_overruns']} steps longer than dt over the 25 runs")
    ballbeam = fi.design(fi.load_model("ballbeam"))
    cases = ballbeam_grid()
    beam = {f"feedback:{c}": grid_counts(ballbeam, "feedback", c, cases) for c in COMPENSATORS}
    beam.update({b: grid_counts(ballbeam, b, cases=cases) for b in BASELINES})
    print("\nBall and beam (default poles, dt = 0.1, h = 0.01, 20 s):\n")
    print("| controller | holds tracked | sines tracked | step (reference simulator) |")
    print("|---|---|---|---|")
    for name, row in beam.items():
        print(f"| {name} | {row['holds']}/16 | {row['sines']}/9 | "
              f"{row['python_step_s'] * 1e6:.3g} us |")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "nmpc.json").write_text(json.dumps({"pendulum": rows, "ballbeam": beam}, indent=1))


if __name__ == "__main__":
    main()
