"""Non-minimum-phase tracking: the stable-inversion controller against the flat-input
feedback and NMPC, in the same sampled loop.

``python benchmarks/inversion.py`` runs two non-minimum-phase set-point changes:

* the Van de Vusse CSTR on its non-minimum-phase branch (``examples/models/cstr_vdv.yaml``,
  y* = 1 -> 1.05 at u ~ 25, internal eigenvalue +250 1/h), a rest-to-rest move over
  t in [0.2, 0.5] h, dt = 0.005 h;
* the boost converter's output voltage (``examples/models/boost.yaml``, 30 V -> 40 V over
  [0.08, 0.09] s, internal eigenvalue +375 1/s), dt = 1e-4 s;

under ``inversion`` (stable-inversion feedforward plus LQR along it), ``feedback``
(the flat-input law, which integrates the unstable compensator) and ``nmpc`` at two
horizons.  For each: status, tracked, the largest error over the run, the settled RMS
error, the input's range, the median step time (Python engine; NMPC's is its IPOPT
solve) and the one-off cost of the inversion (solve_bvp plus the Riccati recursion);
with gcc, the exported C step (``export_c(..., controller="inversion")``, its tables
for this reference) timed over the simulator's sampled states, its inputs checked
against the simulator's.
Then the preview: the loop starts at t = 0 and the reference moves at t0, so the
inversion has t0 of pre-actuation; the largest error for t0 from the needed preview
down to 0.  Writes ``benchmarks/out/inversion.json``.  Needs CasADi for the NMPC rows
(``pip install 'flatinput[nmpc]'``); about two minutes.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import flatinput as fi

from shaped import C_PREAMBLE      # benchmarks/shaped.py: headers and clock

HERE = Path(__file__).resolve().parent
OWN = HERE.parent / "examples" / "models"

#: (name, model, x0, transition (start, stop, t0, duration), loop settings, feedback poles)
TASKS = [
    ("Van de Vusse, u ~ 25", OWN / "cstr_vdv.yaml", [2.5, 1.0], (1.0, 1.05, 0.2, 0.3),
     dict(t_final=1.0, dt=0.005, h=0.0005), [-50, -50]),
    ("boost converter, vC", OWN / "boost.yaml", [2.0, 30.0], (30.0, 40.0, 0.08, 0.01),
     dict(t_final=0.15, dt=1e-4, h=1e-5, u_init=0.5), [-500, -500]),
]

CONTROLLERS = [("inversion", {}), ("feedback", {}), ("nmpc", {"horizon": 20}),
               ("nmpc", {"horizon": 60})]
PASSES = 21


def _row(design, reference, x0, settings, controller, options, poles) -> dict:
    extra = {"poles": poles} if controller == "feedback" else {}
    start = time.perf_counter()
    result = fi.simulate(design, reference, x0, controller=controller,
                         controller_options=options or None, **settings, **extra)
    wall = time.perf_counter() - start
    m = result.metrics
    return {"controller": controller + (f" N={options['horizon']}" if options else ""),
            "status": result.status, "tracked": bool(result.tracked),
            "max_error": m["max_error"], "rms_error_settled": m["rms_error_settled"],
            "u_min": float(result.u.min()), "u_max": float(result.u.max()),
            "step_median": m["step_time_median"], "wall": wall}


#: A C timing harness: the exported step over the simulator's sampled states, the whole
#: table per pass (one step is too short for a clock reading of its own).
C_HARNESS = C_PREAMBLE + r"""
int main(int argc, char **argv)
{{
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    int count;
    if (argc < 3 || !in || !out || fread(&count, sizeof count, 1, in) != 1) return 2;
    double *x = malloc(sizeof(double) * count * {n}), *us = malloc(sizeof(double) * count);
    if (fread(x, sizeof(double), (size_t)count * {n}, in) != (size_t)count * {n}) return 2;
    double best[{passes}];
    for (int p = 0; p < {passes}; ++p) {{
        struct {name}_controller c;
        {name}_controller_init(&c, {u_init});
        const double start = now();
        for (int k = 0; k < count; ++k) us[k] = {name}_controller_step(&c, x + k * {n});
        best[p] = (now() - start) / count;
    }}
    fwrite(best, sizeof(double), {passes}, out);
    fwrite(us, sizeof(double), count, out);
    fclose(out);
    return 0;
}}
"""


def c_step(design, path, reference, settings, run) -> float | None:
    """The exported inversion step's time (median of the passes' per-step means), its
    inputs checked against the simulator's to 1e-9; None without gcc."""
    if shutil.which("gcc") is None:
        return None
    with tempfile.TemporaryDirectory() as folder:
        header, _ = fi.export_c(design, folder, dt=settings["dt"], controller="inversion",
                                reference=reference, t_final=settings["t_final"])
        name = header.stem.removesuffix("_controller")
        every = int(round(settings["dt"] / settings["h"]))
        states = run.x[::every][:-1]
        expected = run.u[::every][:-1]
        harness = Path(folder) / "harness.c"
        harness.write_text(C_HARNESS.format(name=name, n=design.n, passes=PASSES,
                                            u_init=float(settings.get("u_init", 0.0))))
        binary = Path(folder) / "harness"
        subprocess.run(["gcc", "-O2", "-std=c99", str(harness),
                        str(Path(folder) / f"{name}_controller.c"), "-o", str(binary)],
                       check=True, cwd=folder)
        given, taken = Path(folder) / "in.bin", Path(folder) / "out.bin"
        with open(given, "wb") as f:
            np.array([len(states)], dtype=np.int32).tofile(f)
            np.ascontiguousarray(states, dtype=float).tofile(f)
        subprocess.run([str(binary), str(given), str(taken)], check=True)
        out = np.fromfile(taken)
    np.testing.assert_allclose(out[PASSES:], expected, rtol=1e-9, atol=1e-12)
    return float(np.median(out[:PASSES]))


def main() -> int:
    controllers = CONTROLLERS
    if importlib.util.find_spec("casadi") is None:
        print("CasADi is missing: the NMPC rows are left out (pip install 'flatinput[nmpc]')")
        controllers = [c for c in CONTROLLERS if c[0] != "nmpc"]
    out: dict = {"tasks": [], "preview": []}
    for name, path, x0, (a, b, t0, duration), settings, poles in TASKS:
        design = fi.design(fi.load_model(str(path)))
        reference = fi.Transition(a, b, t0=t0, duration=duration, smoothness=design.n + 1)
        start = time.perf_counter()
        inv = design.stable_inversion(reference, (0.0, settings["t_final"]), preview=0.0,
                                      post=0.0)
        solve = time.perf_counter() - start
        rows = [_row(design, reference, x0, settings, c, o, poles) for c, o in controllers]
        run = fi.simulate(design, reference, x0, controller="inversion", **settings)
        c_seconds = c_step(design, path, reference, settings, run)
        print(f"\n{name}: y* {a:g} -> {b:g} over [{t0:g}, {t0 + duration:g}], dt = "
              f"{settings['dt']:g}; stable inversion alone {solve:.2f} s; preview needed "
              f"{design.stable_inversion(reference, (t0, t0 + duration)).preview_needed:.3g}")
        print("| controller | status | tracked | max error | settled RMS | u range | step |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['controller']} | {r['status']} | {'yes' if r['tracked'] else 'no'} | "
                  f"{r['max_error']:.2g} | {r['rms_error_settled']:.2g} | "
                  f"{r['u_min']:.4g} .. {r['u_max']:.4g} | {r['step_median'] * 1e6:.3g} us |")
        nmpc = [r["step_median"] for r in rows if r["controller"].startswith("nmpc")]
        if c_seconds is not None:
            ratio = f", {min(nmpc) / c_seconds:,.0f}x below NMPC's fastest" if nmpc else ""
            print(f"exported C step (gcc -O2, inputs = the simulator's to 1e-9): "
                  f"{c_seconds * 1e9:.3g} ns{ratio}")
        out["tasks"].append({"name": name, "inversion_seconds": solve, "c_step_s": c_seconds,
                             "u_star_range": [float(inv.u[:, 0].min()),
                                              float(inv.u[:, 0].max())], "rows": rows})
        # The preview: the loop starts at 0, the reference moves at t0.
        needed = design.stable_inversion(reference, (t0, t0 + duration)).preview_needed
        print(f"preview (the reference moves at t0, the loop starts at 0; needed {needed:.3g}):")
        print("| t0 / needed | max error | settled RMS |")
        print("|---|---|---|")
        for fraction in (1.0, 0.5, 0.25, 0.1, 0.0):
            shifted = fi.Transition(a, b, t0=fraction * needed, duration=duration,
                                    smoothness=design.n + 1)
            end = fraction * needed + duration + settings["t_final"] / 2
            run = dict(settings, t_final=round(end / settings["dt"]) * settings["dt"])
            r = _row(design, shifted, x0, run, "inversion", {}, poles)
            print(f"| {fraction:g} | {r['max_error']:.2g} | {r['rms_error_settled']:.2g} |")
            out["preview"].append({"name": name, "fraction": fraction, "needed": needed, **r})
    path = HERE / "out" / "inversion.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
