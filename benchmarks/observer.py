"""The public grids as a rig sees them: only y measured, noise on it, an actuator that
saturates (issue 24).

``python benchmarks/observer.py`` runs DESIGN.md's 16 holds and 9 sines of the
pendulum (seed settings) and the ball and beam's grid, at the nominal plant and with
the gravity 10 % off, all with |u| <= 2 and |du/dt| <= 20, once per sensor
(:data:`SENSORS`): the whole state measured exactly, or only y (noise sigma 1e-3,
seed 1 + case index) through the extended Kalman filter (plain, or estimating the
gravity constant too, with or without the laws predicting with it) or the high-gain
observer (default options), which give every law its state, NMPC included.  The
pendulum is ``examples/models/pendulum_gravity.yaml`` throughout (g = 1: the
seed's).  It prints the tracked counts (DESIGN.md's criteria), the settled RMS error
summed over the tracked sines, and the median Python step time of NMPC (its
observer not counted); then, with gcc, the exported C step with each observer
(``<name>_controller_step_measured``, fed the simulator's noisy measurements, its
inputs checked against the simulator's to 1e-9) on one sine of the pendulum's grid.
Writes ``benchmarks/out/observer.json``.  Needs CasADi for the NMPC rows; about an
hour on 2 cores.  ``--sensors=ekf+gravity`` (names of :data:`SENSORS`) runs only
those sensors (``observer_<names>.json``).  ``--tuning`` instead runs the
observers' options against their defaults (:func:`tuning`, a few minutes).
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.program import python_functions
from flatinput.program.noise import measure, noise_rows, uniform
from flatinput.studies.reproduce import SEED_SETTINGS, grid_success, public_grid

sys.path.insert(0, str(Path(__file__).resolve().parent))
from nmpc import ballbeam_grid     # noqa: E402  (benchmarks/nmpc.py: the ball and beam's grid)
from shaped import C_PREAMBLE      # noqa: E402  (benchmarks/shaped.py: headers and clock)

HERE = Path(__file__).resolve().parent
LIMITS = {"u_min": -2.0, "u_max": 2.0, "du_max": 20.0}

#: (label, simulate options)
LAWS = [("feedback (implicit_lookahead)", {"compensator": "implicit_lookahead",
                                           "engine": "numba"}),
        ("sampled (lookahead)", {"controller": "sampled", "compensator": "lookahead",
                                 "engine": "numba"}),
        ("shaped (lookahead)", {"controller": "shaped", "compensator": "lookahead",
                                "engine": "numba"}),
        ("nmpc", {"controller": "nmpc", "compensator": "exact"})]


#: What the law sees: the state exactly, or y with noise through an observer (the
#: filter ``ekf+gravity`` estimates the gravity constant too, as the parameter
#: ``GRAVITY`` names it, from its nominal value: ``observer_options`` ``parameter``;
#: ``ekf+gravity+ce``, and the shaped search and NMPC predict with the estimate:
#: ``certainty_equivalence``).
SENSORS = ("state", "ekf", "highgain", "ekf+gravity", "ekf+gravity+ce")

#: The gravity constant's name in each model.
GRAVITY = {"variable-length pendulum with gravity g": "g", "ball and beam": "G"}


def sensing(design, case: int, sensor: str) -> dict:
    """The sensor of one grid case (one of :data:`SENSORS`)."""
    if sensor == "state":      # (whatever the model file says its sensors measure)
        return {"measured": [s.name for s in design.system.states]}
    noise = {"std": {"y": 1e-3}, "seed": 1 + case}
    if sensor.startswith("ekf+gravity"):
        return {"measured": ["y"], "observer": "ekf", "noise": noise, "observer_options": {
            "parameter": GRAVITY[design.system.name],
            "certainty_equivalence": int(sensor.endswith("+ce"))}}
    return {"measured": ["y"], "observer": sensor, "noise": noise}


PASSES = 20

#: Times the filtered C step over one run's measurements, the whole run per pass.
C_HARNESS = C_PREAMBLE + r"""
int main(int argc, char **argv)
{{
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    int count;
    if (argc < 3 || !in || !out || fread(&count, sizeof count, 1, in) != 1) return 2;
    double x0[{n}], *z = malloc(sizeof(double) * count), *ref = malloc(sizeof(double) *
        count * {row}), *us = malloc(sizeof(double) * count), best[{passes}];
    if (fread(x0, sizeof(double), {n}, in) != {n}
        || fread(z, sizeof(double), count, in) != (size_t)count
        || fread(ref, sizeof(double), (size_t)count * {row}, in) != (size_t)count * {row})
        return 2;
    for (int p = 0; p < {passes}; ++p) {{
        struct {name}_controller c;
        {name}_controller_init(&c, 0.0);
        c.u_min = -2.0; c.u_max = 2.0; c.du_max = 20.0;
{set_std}        {name}_controller_estimate_from(&c, x0);
        const double start = now();
        for (int k = 0; k < count; ++k)
            us[k] = {name}_controller_step_measured(&c, z + k, ref + (size_t)k * {row});
        best[p] = (now() - start) / count;
    }}
    fwrite(best, sizeof(double), {passes}, out);
    fwrite(us, sizeof(double), count, out);
    fclose(out);
    return 0;
}}
"""


def c_step(design, label: str, options: dict, case, seed: int, observer: str,
           constant: dict | None = None) -> float | None:
    """Seconds per C step with the observer (median of the passes' means) over ``case``,
    its inputs checked against the simulator's; None without gcc.  ``constant``: the
    filter's options for a constant it estimates too."""
    if shutil.which("gcc") is None:
        return None
    controller = options.get("controller", "feedback")
    observer_options = {"measurement_std": 1e-3, **(constant or {})} if observer == "ekf" \
        else {}
    settings = {**SEED_SETTINGS, **LIMITS, **options, "engine": "python",
                "measured": ["y"], "observer": observer, "observer_options": observer_options}
    run = fi.simulate(design, case.reference, case.x0, **settings,
                      noise={"std": 1e-3, "seed": seed})
    samples = round(SEED_SETTINGS["t_final"] / SEED_SETTINGS["dt"])
    draw = python_functions([uniform(), measure(design.n, 1)], {"sensor": lambda *x: (x[0],)})
    state = list(noise_rows([1e-3], [seed])[0, 1:])
    z = []
    for k in range(samples):
        value, *state = draw["measure"](*run.x[10 * k], *state, 1e-3)
        z.append(value)
    reference = fi.ExpressionReference(case.reference).require(design.n)
    # the rows the step reads: the shaped search's preview, the sampled law's window
    offsets = {"shaped": [j * 0.1 for j in range(21)], "sampled": [0.0, 0.05, 0.1]}.get(
        controller, [0.0])
    rows = len(offsets)
    ref = [v for k in range(samples) for a in offsets
           for v in reference.derivatives(0.1 * k + a, design.n)]
    with tempfile.TemporaryDirectory() as folder:
        header, source = fi.export_c(design, folder, compensator=options["compensator"],
                                     controller=controller, gains=SEED_SETTINGS["gains"],
                                     measured=["y"], observer=observer,
                                     observer_options=observer_options)
        name = header.stem.removesuffix("_controller")
        harness = Path(folder) / "harness.c"
        harness.write_text(C_HARNESS.format(
            name=name, n=design.n, row=rows * (design.n + 1), passes=PASSES,
            set_std="        c.measurement_std[0] = 1e-3;\n" if observer == "ekf" else ""))
        binary = Path(folder) / "harness"
        subprocess.run(["gcc", "-O2", "-std=c99", str(harness), str(source), "-lm", "-o",
                        str(binary)], check=True, cwd=folder)
        given, taken = Path(folder) / "in.bin", Path(folder) / "out.bin"
        with open(given, "wb") as f:
            np.array([samples], dtype=np.int32).tofile(f)
            np.array(case.x0, dtype=float).tofile(f)
            np.array(z, dtype=float).tofile(f)
            np.array(ref, dtype=float).tofile(f)
        subprocess.run([str(binary), str(given), str(taken)], check=True)
        out = np.fromfile(taken)
    np.testing.assert_allclose(out[PASSES:], run.u[::10][:samples], rtol=1e-9, atol=1e-12)
    return float(np.median(out[:PASSES]))


def tasks() -> list:
    """(label, design, grid, gains, plant parameters): the pendulum's public grid at the
    nominal plant and with g 10 % off (``examples/models/pendulum_gravity.yaml``, the
    controller designed at g = 1), the ball and beam's grid (``benchmarks/nmpc.py``,
    default poles) at the nominal plant and with G 10 % off."""
    gravity = fi.design(fi.load_model(str(HERE.parent / "examples" / "models" /
                                          "pendulum_gravity.yaml")))
    pendulum = gravity             # (the seed's pendulum: g = 1, but a parameter to estimate)
    ballbeam = fi.design(fi.load_model("ballbeam"))
    gains = SEED_SETTINGS["gains"]
    return [("pendulum", pendulum, public_grid(), gains, None),
            ("pendulum, g -10 %", gravity, public_grid(), gains, {"g": 0.9}),
            ("pendulum, g +10 %", gravity, public_grid(), gains, {"g": 1.1}),
            ("ball and beam", ballbeam, ballbeam_grid(), None, None),
            ("ball and beam, G -10 %", ballbeam, ballbeam_grid(), None, {"G": 0.9 * 9.81}),
            ("ball and beam, G +10 %", ballbeam, ballbeam_grid(), None, {"G": 1.1 * 9.81})]


def grid_row(design, cases, gains, plant, options: dict, sensor: str) -> dict:
    """Tracked holds and sines of one law on one grid, and its settled errors and steps."""
    if design.io_flat is None:     # the compiled single run needs a closed-form flat I/O form
        options = {k: v for k, v in options.items() if k != "engine"}
    rows = []
    for i, case in enumerate(cases):
        result = fi.simulate(design, case.reference, case.x0,
                             **{**SEED_SETTINGS, "gains": gains, **LIMITS, **options,
                                **sensing(design, i, sensor)}, plant_parameters=plant)
        rows.append((case, result, grid_success(case, result)))
    steps = [r.metrics["step_time_median"] for _, r, _ in rows
             if r.metrics.get("step_time_median") is not None]
    return {"holds": sum(ok for case, _, ok in rows if case.kind == "hold"),
            "sines": sum(ok for case, _, ok in rows if case.kind == "sine"),
            "settled_rms_tracked_sines": sum(r.metrics["rms_error_settled"]
                                             for case, r, ok in rows
                                             if ok and case.kind == "sine"),
            "step_median": statistics.median(steps) if steps else None,
            "failed": [case.label for case, _, ok in rows if not ok]}


def tuning() -> int:
    """``--tuning``: the observers' defaults against other settings, shaped and sampled
    (numba), y with sigma 1e-3, limits: the high-gain bandwidth on the nominal
    pendulum's grid, the EKF's process_std with g 10 % off.  Writes
    ``benchmarks/out/observer_tuning.json``."""
    nominal, gravity = tasks()[0][1], tasks()[1][1]
    laws = [(label, options) for label, options in LAWS
            if label.startswith(("shaped", "sampled"))]
    runs = [("pendulum", nominal, None, "highgain", "bandwidth", [k / 0.1 for k in
                                                                    (1.0, 0.5, 0.2, 0.1)])]
    runs += [(f"pendulum, g {share}", gravity, {"g": g}, "ekf", "process_std",
              [1e-3, 3e-3, 1e-2, 3e-2]) for share, g in (("-10 %", 0.9), ("+10 %", 1.1))]
    out = []
    print("| plant | controller | observer | option | holds | sines |")
    print("|---|---|---|---|---|---|")
    for system, design, plant, observer, key, values in runs:
        for label, options in laws:
            for value in values:
                row = grid_row(design, public_grid(), SEED_SETTINGS["gains"], plant,
                               {**options, "observer_options": {key: value}}, observer)
                print(f"| {system} | {label} | {observer} | {key} = {value:g} | "
                      f"{row['holds']}/16 | {row['sines']}/9 |", flush=True)
                out.append({"system": system, "controller": label, "observer": observer,
                            key: value, "holds": row["holds"], "sines": row["sines"]})
    path = HERE / "out" / "observer_tuning.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


def main(sensors=SENSORS) -> int:
    laws = LAWS if importlib.util.find_spec("casadi") else [
        law for law in LAWS if law[0] != "nmpc"]
    out = []
    print("| system | controller | measured | holds | sines | settled RMS, tracked sines "
          "(sum) | median step (Python) |")
    print("|---|---|---|---|---|---|---|")
    for system, design, cases, gains, plant in tasks():
        for label, options in laws:
            for sensor in sensors:
                row = grid_row(design, cases, gains, plant, options, sensor)
                what = "state, exact" if sensor == "state" else f"y, sigma 1e-3, {sensor}"
                step = row["step_median"]
                print(f"| {system} | {label} | {what} | {row['holds']}/16 | {row['sines']}/9 "
                      f"| {row['settled_rms_tracked_sines']:.3g} | "
                      f"{'-' if step is None else f'{step * 1e3:.3g} ms'} |", flush=True)
                out.append({"system": system, "controller": label, "sensor": sensor, **row})
    nmpc = [r["step_median"] for r in out if r["controller"] == "nmpc" and r["sensor"] == "ekf"]
    design = tasks()[0][1]
    case = [c for c in public_grid() if c.kind == "sine"][0]
    timings = {}
    for label, options in laws:
        for observer in SENSORS[1:3]:
            if label == "nmpc" or observer not in sensors:
                continue
            seconds = c_step(design, label, options, case, 1, observer)
            if seconds is None:
                break
            timings[f"{label}, {observer}"] = seconds
            ratio = (f", {statistics.median(nmpc) / seconds:,.0f}x below NMPC's median "
                     "(with the EKF)" if nmpc else "")
            print(f"C step with the {observer}, {label}, pendulum {case.label}: "
                  f"{seconds * 1e9:.3g} ns{ratio}")
    label, options = LAWS[2]            # the filter estimating g (the search predicting with it)
    for sensor in (s for s in SENSORS[3:] if s in sensors):
        seconds = c_step(design, label, options, case, 1, "ekf",
                         sensing(design, 0, sensor)["observer_options"])
        if seconds is not None:
            timings[f"{label}, {sensor}"] = seconds
            print(f"C step with the {sensor}, {label}, pendulum {case.label}: "
                  f"{seconds * 1e9:.3g} ns")
    suffix = "" if sensors == SENSORS else "_" + "_".join(sensors).replace("+", "_")
    path = HERE / "out" / f"observer{suffix}.json"
    path.write_text(json.dumps({"grids": out, "c_step_s": timings}, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    if "--tuning" in sys.argv[1:]:
        sys.exit(tuning())
    chosen = [a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--sensors=")]
    sys.exit(main(tuple(chosen[0].split(",")) if chosen else SENSORS))
