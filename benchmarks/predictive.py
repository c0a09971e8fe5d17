"""The predictive law against NMPC, in the same sampled loop, accuracy and cost.

``python benchmarks/predictive.py`` (needs CasADi, numba and gcc; about fifteen
minutes) runs each published system of ``benchmarks/sampled.py`` (the examples'
README settings) under ``predictive`` (the compiled kernel where it covers the
system, else the reference engine) and ``nmpc`` (the reference engine: IPOPT), at
dt, dt/2 and dt/4 (h scaled alike), and prints the settled RMS error and its
observed order in dt (log2 of consecutive ratios).  Then, side by side in the same
run, the exported C step of the predictive law (``export_c(...,
controller="predictive")``, gcc -O2, timed one step at a time along the simulator's
closed-loop run at dt, with how many samples its inputs equal the simulator's) and
NMPC's median step.  Last, the pendulum's public grid under both (tracked counts
by DESIGN.md's criteria, the sines' settled RMS).  Writes
``benchmarks/out/predictive.json``.

The law's options are its defaults; ``--rate W`` sets ``input_rate_weight`` (NMPC's
own, 1e-5, by default), which bounds how closely either tracks: the optimum trades
the output error against the input's rate.  ``--c-only`` measures the C steps beside
NMPC's at dt alone (about four minutes; the accuracy columns and the grid are left
out).  The predictive law's default horizon is one time constant of the error
dynamics (``default_horizon``), so it covers the same time at every dt; NMPC's is
20 samples, which cover half the time at dt/2.  ``--same-time`` runs only the
accuracy columns, with NMPC's horizon scaled as dt is too (40 samples at dt/2, 80
at dt/4).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import flatinput as fi
from flatinput.laws.predictive import PredictiveController
from flatinput.program.loop import resolve_gains
from flatinput.studies.reproduce import run_grid

from sampled import SCALES, SYSTEMS, c_step_row, order     # benchmarks/sampled.py

HERE = Path(__file__).resolve().parent


#: NMPC's default horizon, in samples.
HORIZON = 20


def measure(design, controller: str, settings: dict, scale: int, options: dict,
            same_time: bool = False) -> dict:
    """One run at dt / scale: status, tracked, settled RMS, degraded steps, median step;
    with ``same_time`` NMPC's horizon scaled as dt is (the same time planned, as the
    predictive law's default horizon does)."""
    if same_time and controller == "nmpc":
        options = {**options, "horizon": HORIZON * scale}
    run = dict(settings, dt=settings["dt"] / scale, h=settings["h"] / scale,
               controller=controller, controller_options=options)
    try:
        try:
            result = fi.simulate(design, engine="numba" if controller == "predictive"
                                 else "python", **run)
        except fi.OptionError:        # (what the compiled single run does not cover)
            result = fi.simulate(design, **run)
    except fi.FlatInputError as error:
        return {"status": f"refused: {error}"}
    return {"status": result.status, "tracked": result.tracked,
            "rms_error_settled": result.metrics["rms_error_settled"],
            "degraded_steps": result.metrics["degraded_steps"],
            "step_time_median": result.metrics["step_time_median"]}


def grid(design, controller: str, options: dict) -> dict:
    rows = run_grid(design, "implicit_lookahead", controller=controller,
                    controller_options=options)
    sines = [r for r in rows if r["kind"] == "sine"]
    return {"holds": sum(r["success"] for r in rows if r["kind"] == "hold"),
            "sines": sum(r["success"] for r in sines),
            "sine_rms": {r["case"]: r["rms_error_settled"] for r in sines if r["success"]}}


def main(rate: float | None = None, c_only: bool = False, same_time: bool = False) -> dict:
    options = {} if rate is None else {"input_rate_weight": rate}
    scales = SCALES[:1] if c_only else SCALES
    rows: dict = {"options": options, "same_time": same_time}
    print("| system | controller | settled RMS at dt, dt/2, dt/4 | order | degraded |")
    print("|---|---|---|---|---|")
    for name, model, settings in SYSTEMS:
        design = fi.design(fi.load_model(str(model)))
        for controller in ("nmpc",) if c_only else ("predictive", "nmpc"):
            runs = [measure(design, controller, settings, s,
                            options if controller == "predictive" else {}, same_time)
                    for s in scales]
            rows[f"{name}/{controller}"] = runs
            errors = [r.get("rms_error_settled") for r in runs]
            text = ", ".join(f"{e:.2g}" + ("" if r["tracked"] else " (untracked)")
                             if e is not None else r["status"] for e, r in zip(errors, runs))
            print(f"| {name} | {controller} | {text} | {order(errors)} | "
                  f"{runs[0].get('degraded_steps', '-')} |", flush=True)
    if same_time:
        return _written(rows, "predictive_same_time.json")
    print("\n| system | predictive C step | NMPC step | ratio | C = simulator |\n"
          "|---|---|---|---|---|")
    for name, model, settings in SYSTEMS:
        design = fi.design(fi.load_model(str(model)))
        gains = resolve_gains(design.n, settings.get("gains"), settings.get("poles"))
        horizon = PredictiveController.loop_options(options, settings["dt"], gains)["horizon"]
        rows[f"{name}/predictive horizon"] = horizon
        c_step_row(rows, name, design, {**settings, "controller_options": options},
                   "predictive", tuple(range(horizon + 1)))
    if c_only:
        return rows
    design = fi.design(fi.load_model("pendulum"))
    print("\n| pendulum grid | holds | sines | tracked sines' settled RMS |\n|---|---|---|---|")
    for controller in ("predictive", "nmpc"):
        row = rows[f"pendulum grid/{controller}"] = grid(
            design, controller, options if controller == "predictive" else {})
        print(f"| {controller} | {row['holds']}/16 | {row['sines']}/9 | "
              + ", ".join(f"{v:.3g}" for v in row["sine_rms"].values()) + " |", flush=True)
    return _written(rows, "predictive.json")


def _written(rows: dict, name: str) -> dict:
    out = HERE / "out" / name
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    arguments = sys.argv[1:]
    main(float(arguments[arguments.index("--rate") + 1]) if "--rate" in arguments else None,
         "--c-only" in arguments, "--same-time" in arguments)
