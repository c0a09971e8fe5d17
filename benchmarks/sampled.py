"""The sampled-data law against the continuous one and NMPC, in the same sampled loop.

``python benchmarks/sampled.py`` runs each published system of
``examples/models`` with the settings the shared examples' README gives, under three controllers: ``feedback`` (the continuous law with the
default compensator, held), ``sampled`` (the law that predicts over the hold)
and ``nmpc``, and says which of them the default, ``auto``, runs there.  For each it prints the settled RMS error at dt, dt/2 and dt/4
(the integrator step h scaled alike), the observed order of the error in dt
(log2 of the ratio of consecutive errors), and the median step time of the
Python reference engine (NMPC's is its IPOPT solve).  Then, with gcc, the
exported C step of the sampled law (``export_c(..., controller="sampled")``, gcc
-O2) timed one step at a time along the simulator's closed-loop run at dt, beside
NMPC's median step, with the number of samples its inputs equal the simulator's
(see :func:`c_step_s`).  Writes
``benchmarks/out/sampled.json``.  Needs CasADi (``pip install 'flatinput[nmpc]'``);
about ten minutes.

The seed's pendulum sine is there too: its relative degree is singular at u = 0,
where the sampled equation can lack a root near the compensator's answer, which
is then taken (counted degraded).
"""

from __future__ import annotations

import json
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.engines.references import as_reference
from flatinput.laws.registry import default_controller
from flatinput.laws.sampled import sampled_order
from flatinput.program.loop import resolve_gains

from shaped import C_HARNESS, PASSES      # benchmarks/shaped.py: the C timing harness

HERE = Path(__file__).resolve().parent
OWN = HERE.parent / "examples" / "models"

#: (name, model, simulate settings): the examples' own README settings.
SYSTEMS = [
    ("maglev", OWN / "maglev.yaml",
     dict(reference="0.05 + 0.01*sin(t)", x0=[0.05, 0, 6.2642], poles=[-5, -5, -5],
          u_init=6.2642, t_final=10, dt=0.01, h=0.001)),
    ("two tanks", OWN / "twotank.yaml",
     dict(reference="10 + 2*sin(2*pi*t/600)", x0=[10, 10], poles=[-0.05, -0.05],
          t_final=1800, dt=1.0, h=0.1)),
    ("DC motor", OWN / "dcmotor_field.yaml",
     dict(reference="10 + sin(0.5*t)", x0=[1.12702, 8.87298, 10], poles=[-2, -2, -2],
          u_init=2.25403, t_final=20, dt=0.01, h=0.001)),
    ("Slotine & Li", OWN / "slotine_io3.yaml",
     dict(reference="0.2*sin(t)", x0=[0, 0, 0], poles=[-2, -2, -2], t_final=20, dt=0.05,
          h=0.005)),
    ("Ge, Hang & Zhang", OWN / "ge_hang_zhang.yaml",
     dict(reference="sin(t)", x0=[0, 1], poles=[-2, -2], t_final=20, dt=0.05, h=0.005)),
    ("Van de Vusse", OWN / "cstr_vdv.yaml",
     dict(reference="1.0 + 0.05*sin(2*t)", x0=[6.66667, 1.0], poles=[-10, -10],
          u_init=233.333, t_final=5, dt=0.01, h=0.001)),
    ("pendulum sine", "pendulum",
     dict(reference="0.5*sin(0.5*t)", x0=[0, 0.25, math.pi / 2], gains=[2, 6, 4],
          t_final=20, dt=0.1, h=0.01)),
]

#: (label, controller, its options); the orders of the inputs' reading both where the
#: law reads inputs (m >= 1; "sampled" is the default order, 3 or 2 by the design)
CONTROLLERS = (("feedback", "feedback", {}), ("sampled", "sampled", {}),
               ("sampled order=2", "sampled", {"order": 2}),
               ("sampled order=3", "sampled", {"order": 3}), ("nmpc", "nmpc", {}))
SCALES = (1, 2, 4)


def measure(design, controller: str, options: dict, settings: dict, scale: int) -> dict:
    """One run at dt / scale: its status, settled RMS error and median step."""
    run = dict(settings, dt=settings["dt"] / scale, h=settings["h"] / scale)
    try:
        result = fi.simulate(design, controller=controller, controller_options=options, **run)
    except fi.FlatInputError as error:
        return {"status": f"refused: {error}"}
    return {"status": result.status, "rms_error_settled": result.metrics["rms_error_settled"],
            "degraded_steps": result.metrics["degraded_steps"],
            "step_time_median": result.metrics["step_time_median"]}


def order(errors: list) -> str:
    """log2 of consecutive error ratios, as text."""
    out = []
    for a, b in zip(errors, errors[1:]):
        out.append(f"{math.log2(a / b):.1f}" if a and b and a > 0 and b > 0 else "-")
    return ", ".join(out)


def c_step_s(design, settings: dict, controller: str = "sampled",
             rows: tuple = (0.0, 0.5, 1.0)) -> tuple[float, int, int] | None:
    """Median seconds of the exported C step of ``controller`` (the sampled law, or
    another law whose ``ref`` is rows of the reference) along the simulator's
    closed-loop run at dt (None without gcc), and for how many of its samples the C
    inputs equal the simulator's (to 1e-9), of how many.  ``rows``: the times of
    ``ref``'s rows after the sample, in periods (the sampled law's: t, t + dt/2, t + dt).

    The C step is fed the simulator's states: its own memory (the history, beta)
    moves on from its own inputs, not the simulator's.  Where the law's input
    recursion with the state held is unstable (the Van de Vusse CSTR: a difference
    grows about four times a sample), rounding differences part the two after a
    dozen samples, however right the step; a printing error parts them at once.
    At least ten samples must agree."""
    if shutil.which("gcc") is None:
        return None
    result = fi.simulate(design, controller=controller, **settings)
    n, dt = design.n, settings["dt"]
    every = round(dt / settings["h"])
    reference = as_reference(settings["reference"]).require(n)
    samples = round(settings["t_final"] / dt)
    data = [[*result.x[k * every], *(v for j in rows
                                     for v in reference.derivatives(k * dt + j * dt, n))]
            for k in range(samples)]
    with tempfile.TemporaryDirectory() as folder:
        header, source = fi.export_c(design, folder, dt=dt, gains=settings.get("gains"),
                                     poles=settings.get("poles"), controller=controller,
                                     controller_options=settings.get("controller_options"),
                                     name="plant")
        harness = Path(folder) / "harness.c"
        harness.write_text(C_HARNESS.format(name="plant", n=n, preview=len(rows) * (n + 1),
                                            passes=PASSES, u_init=settings.get("u_init", 0.0)))
        binary = Path(folder) / "harness"
        subprocess.run(["gcc", "-O2", "-std=c99", str(harness), str(source), "-o",
                        str(binary), "-lm"], check=True, cwd=folder)
        given, taken = Path(folder) / "in.bin", Path(folder) / "out.bin"
        with open(given, "wb") as f:
            np.array([1, samples], dtype=np.int32).tofile(f)
            np.array(data, dtype=float).tofile(f)
        subprocess.run([str(binary), str(given), str(taken)], check=True)
        out = np.fromfile(taken)
    seconds = np.median(out[:samples * PASSES].reshape(PASSES, samples), axis=0)
    expected = result.u[:samples * every:every]
    close = np.isclose(out[samples * PASSES:], expected, rtol=1e-9, atol=1e-12)
    agreed = samples if close.all() else int(np.argmin(close))
    np.testing.assert_allclose(out[samples * PASSES:][:10], expected[:10], rtol=1e-9,
                               atol=1e-12)
    return float(statistics.median(seconds)), agreed, samples


def c_step_row(rows: dict, name: str, design, settings: dict, controller: str = "sampled",
               offsets: tuple = (0.0, 0.5, 1.0)) -> None:
    """Time ``controller``'s exported C step on ``name`` (:func:`c_step_s`) and print
    its table row beside NMPC's median step (``rows[name + "/nmpc"]``, at dt), keeping
    both in ``rows``."""
    try:
        c_step = c_step_s(design, settings, controller, offsets)
    except fi.DesignError as error:         # (a compensator solved by Newton)
        print(f"| {name} | not exported: {error} | | | |")
        return
    nmpc = rows[f"{name}/nmpc"][0].get("step_time_median")
    if c_step and nmpc:
        rows[f"{name}/{controller} C step"], agreed, samples = c_step
        rows[f"{name}/{controller} C samples equal"] = [agreed, samples]
        rows[f"{name}/nmpc over C"] = nmpc / c_step[0]
        print(f"| {name} | {c_step[0] * 1e6:.2f} us | {nmpc * 1e3:.2f} ms | "
              f"{nmpc / c_step[0]:,.0f}x | {agreed} of {samples} samples |", flush=True)


def main(names=None) -> dict:
    rows = {}
    print("| system | controller | settled RMS at dt, dt/2, dt/4 | order | degraded | step |")
    print("|---|---|---|---|---|---|")
    for name, model, settings in SYSTEMS:
        if names and name not in names:
            continue
        design = fi.design(fi.load_model(str(model)))
        rows[f"{name}/default"] = default = default_controller(
            design, resolve_gains(design.n, settings.get("gains"), settings.get("poles")))
        print(f"| {name} | (the default, auto, runs {default}) | | | | |")
        for label, controller, options in CONTROLLERS:
            if controller == "sampled" and options and (
                    design.m == 0 or options["order"] == sampled_order(design, {})):
                continue            # (no inputs to read, or the default's own order)
            runs = [measure(design, controller, options, settings, s) for s in SCALES]
            rows[f"{name}/{label}"] = runs
            errors = [r.get("rms_error_settled") for r in runs]
            text = ", ".join(f"{e:.2g}" if e is not None else r["status"]
                             for e, r in zip(errors, runs))
            step = runs[0].get("step_time_median")
            step_text = f"{step * 1e6:.0f} us" if step else "-"
            print(f"| {name} | {label} | {text} | {order(errors)} | "
                  f"{runs[0].get('degraded_steps', '-')} | {step_text} |", flush=True)
    print("\n| system | sampled C step | NMPC step | ratio | C = simulator |\n"
          "|---|---|---|---|---|")
    for name, model, settings in SYSTEMS:
        if names and name not in names or f"{name}/nmpc" not in rows:
            continue
        c_step_row(rows, name, fi.design(fi.load_model(str(model))), settings)
    out = HERE / "out" / "sampled.json"
    out.parent.mkdir(exist_ok=True)
    # (a run of some systems updates their rows and keeps the others)
    kept = json.loads(out.read_text()) if names and out.exists() else {}
    out.write_text(json.dumps({**kept, **rows}, indent=1))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:] or None)
