"""The README's pendulum hold map under the continuous and the predictive law.

    python benchmarks/hold_map.py [--quick]

The map of the README's sweep (y* = c from rest at y0, c and y0 on 50 points each
in [-0.9, 0.9], the seed's settings, ``implicit_lookahead``, the compiled kernel)
under ``feedback``, under ``predictive`` with NMPC's cost alone (``terminal_weight``
0, horizon 20) and under ``predictive`` with its terminal cost at its default horizon
(one time constant of the error dynamics: 22 samples) and at 20, 30 and 40: tracked runs (the ``tracked`` verdict), the runs that end more
than 0.5 from y* ("run away": y itself leaves), the largest final error and the
sweep's wall time with its kernel cached.  Then NMPC (the reference engine, its
default horizon 20) on a random sample of the runs NMPC's cost alone does not track
(and of the default's, where it misses any), and, side by side in the same run, the
predictive law's exported C step at each horizon (the seed sine, gcc -O2,
``sampled.c_step_s``) and NMPC's median step on the same run.  Needs numba, CasADi
and gcc; about ten minutes (``--quick``: a 20 x 20 map and 4 runs of each sample).
Writes ``benchmarks/out/hold_map.json``.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from pathlib import Path

import flatinput as fi
from flatinput.laws.predictive import default_horizon

from sampled import SYSTEMS, c_step_s          # benchmarks/sampled.py

HERE = Path(__file__).resolve().parent
HORIZONS = (20, 30, 40)
DEFAULT = default_horizon(0.1, [2, 6, 4])         # (22)
RUNAWAY = 0.5


def hold_map(design, side: int, controller: str, options: dict) -> dict:
    """Counts of one law over the side x side hold map, and the rows it does not track."""
    grid = {"c": (-0.9, 0.9, side), "y0": (-0.9, 0.9, side)}
    kw = dict(grid=grid, gains=[2, 6, 4], controller=controller, controller_options=options,
              engine="numba", progress=False)
    fi.sweep(design, "c", ["y0", "0", "pi/2"], **kw)          # compiles or loads the kernel
    start = time.perf_counter()
    table = fi.sweep(design, "c", ["y0", "0", "pi/2"], **kw)
    seconds = time.perf_counter() - start
    rows = table.to_pandas()
    missed = rows[~rows["tracked"].astype(bool)]
    return {"scenarios": len(rows), "tracked": int(rows["tracked"].astype(bool).sum()),
            "run_away": int((missed["final_error"] > RUNAWAY).sum()),
            "largest_final_error": float(missed["final_error"].max()) if len(missed) else 0.0,
            "seconds_cached": seconds,
            "missed": [(float(c), float(y0)) for c, y0 in zip(missed["c"], missed["y0"])]}


def runs_on(design, cases, controller: str = "nmpc") -> list[dict]:
    """``controller`` on each (c, y0): tracked and final error."""
    out = []
    for c, y0 in cases:
        run = fi.simulate(design, repr(c), [y0, 0.0, math.pi / 2], 20.0, gains=[2, 6, 4],
                          controller=controller)
        out.append({"c": c, "y0": y0, "tracked": run.tracked,
                    "final_error": run.metrics["final_error"]})
    return out


def steps(horizons) -> dict:
    """The predictive C step at each horizon and NMPC's median step, the seed sine."""
    name, model, settings = next(s for s in SYSTEMS if s[0].startswith("pendulum"))
    design = fi.design(fi.load_model(str(model)))
    nmpc = fi.simulate(design, controller="nmpc", **settings)
    out = {"nmpc_step_s": nmpc.metrics["step_time_median"]}
    for horizon in horizons:
        run = dict(settings, controller_options={"horizon": horizon})
        seconds, agreed, samples = c_step_s(design, run, "predictive",
                                            tuple(range(horizon + 1)))
        out[f"c_step_s_h{horizon}"] = seconds
        out[f"c_equal_h{horizon}"] = f"{agreed}/{samples}"
    return out


def main(quick: bool = False) -> dict:
    design = fi.design(fi.load_model("pendulum"))
    side = 20 if quick else 50
    laws = {"feedback": ("feedback", {}),
            "predictive h=20, NMPC's cost": ("predictive", {"terminal_weight": 0.0,
                                                            "horizon": 20})}
    laws[f"predictive (default, h={DEFAULT})"] = ("predictive", {})
    laws.update({f"predictive h={h}": ("predictive", {"horizon": h}) for h in HORIZONS})
    results: dict = {"side": side}
    for label, (controller, options) in laws.items():
        row = hold_map(design, side, controller, options)
        results[label] = row
        print(f"{label:29s} tracked {row['tracked']}/{row['scenarios']}, run away "
              f"{row['run_away']}, largest final error {row['largest_final_error']:.3g}, "
              f"{row['seconds_cached']:.1f} s cached", flush=True)
    for label in ("predictive h=20, NMPC's cost", f"predictive (default, h={DEFAULT})"):
        missed = results[label]["missed"]
        if not missed:
            continue
        sample = random.Random(1).sample(missed, min(len(missed), 4 if quick else 16))
        results[f"nmpc on {label}'s misses"] = runs = runs_on(design, sample)
        print(f"nmpc (horizon 20) on {len(sample)} runs {label} misses: tracks "
              f"{sum(r['tracked'] for r in runs)}", flush=True)
    results["steps"] = steps((DEFAULT, *HORIZONS))
    nmpc_step = results["steps"]["nmpc_step_s"]
    for h in (DEFAULT, *HORIZONS):
        c = results["steps"][f"c_step_s_h{h}"]
        print(f"predictive C step, horizon {h}: {c * 1e6:.1f} us, NMPC {nmpc_step * 1e3:.2f} ms "
              f"({nmpc_step / c:.0f}x), inputs equal {results['steps'][f'c_equal_h{h}']}",
              flush=True)
    for row in laws:
        results[row].pop("missed")
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "hold_map.json").write_text(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    unknown = set(sys.argv[1:]) - {"--quick"}
    if unknown:
        sys.exit(f"hold_map.py: unknown option(s) {', '.join(sorted(unknown))} "
                 "(usage: python benchmarks/hold_map.py [--quick])")
    main(quick="--quick" in sys.argv)
