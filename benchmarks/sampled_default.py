"""Why ``sampled`` is not the default law: where it stalls and where it wins.

    python benchmarks/sampled_default.py

The seed sine 0.5 sin(0.5 t) from x0 = (0.2, 0, pi/2) (the README's sensor start),
gains 2, 6, 4, dt = 0.1, compiled kernel: ``feedback`` against ``sampled`` (with the
state, and behind the EKF from y alone), ``sampled`` with other options, the time
each law's input stops changing sign every sample, and runs restarted from the
sampled run's states.  Then other systems, each law in the same loop.  Prints
settled RMS, tracked (the verdict) and degraded steps; writes
``out/sampled_default.json``.
"""

import json
import math
from pathlib import Path

import numpy as np

import flatinput as fi

HERE = Path(__file__).resolve().parent
SINE = dict(reference="0.5*sin(0.5*t)", x0=[0.2, 0, math.pi / 2], t_final=20.0,
            gains=[2, 6, 4], engine="numba")


def row(run) -> dict:
    rms = run.metrics["rms_error_settled"]
    return {"status": run.status, "tracked": bool(run.tracked), "settled_rms": rms,
            "degraded_steps": run.metrics["degraded_steps"]}


def alternation_ends(run, dt: float = 0.1, size: float = 0.1) -> float:
    """The last sample time at which the held input changed sign between two inputs
    larger than ``size`` (the crossings of a small input through zero are not
    counted)."""
    held = run.u[::round(dt / 0.01)]
    flips = np.flatnonzero((np.sign(held[1:]) * np.sign(held[:-1]) < 0)
                           & (np.abs(held[1:]) > size) & (np.abs(held[:-1]) > size))
    return float((flips[-1] + 1) * dt) if len(flips) else 0.0


def small_input_from(run, dt: float = 0.1, size: float = 0.1, samples: int = 10) -> float:
    """The first sample time from which the held input stays within ``size`` for
    ``samples`` samples (nan: never)."""
    small = np.abs(run.u[::round(dt / 0.01)]) < size
    for k in range(len(small) - samples):
        if small[k:k + samples].all():
            return k * dt
    return math.nan


def main() -> None:
    pendulum = fi.design(fi.load_model("pendulum"))
    out: dict = {"seed sine from x1(0) = 0.2": {}, "restarts": {}, "other systems": {}}
    runs = out["seed sine from x1(0) = 0.2"]
    cases = {"feedback": {}, "sampled": dict(controller="sampled"),
             "sampled, EKF from y": dict(controller="sampled", measured=["y"], observer="ekf"),
             "sampled, order=3": dict(controller="sampled", controller_options={"order": 3}),
             "sampled, substeps=2": dict(controller="sampled",
                                         controller_options={"substeps": 2}),
             "sampled, lookahead": dict(controller="sampled", compensator="lookahead")}
    kept = {}
    for name, options in cases.items():
        kept[name] = run = fi.simulate(pendulum, **SINE, **options)
        runs[name] = {**row(run), "alternation_ends_s": alternation_ends(run),
                      "small_input_from_s": small_input_from(run),
                      "largest_input_before": float(np.abs(run.u[:int(
                          alternation_ends(run) / 0.01)]).max(initial=0.0))}
        print(name, runs[name], flush=True)
    sampled = kept["sampled"]
    for start in (0.8, 1.0, 1.2, 1.6):
        i = int(round(start / 0.01))
        x, u = [float(v) for v in sampled.x[i]], float(sampled.u[i - 1])
        for law in ("feedback", "sampled", "shaped"):
            run = fi.simulate(pendulum, f"0.5*sin(0.5*(t + {start}))", x, 20.0 - start,
                              gains=[2, 6, 4], controller=law, u_init=u, engine="numba")
            out["restarts"][f"{law} from t = {start}"] = row(run)
            print(law, start, row(run), flush=True)
    systems = {
        "linear3, sin(t), dt 0.1": ("linear3", dict(reference="sin(t)", x0=[0, 0, 0],
                                                    t_final=20.0, dt=0.1, h=0.01)),
        "linear3, y* = 1, poles -40, exact, dt 0.1": (
            "linear3", dict(reference="1", x0=[0, 0, 0], t_final=20.0, dt=0.1, h=0.01,
                            compensator="exact", poles=[-40, -40, -40])),
        "cstr_coolant, dt 0.1": ("cstr_coolant", dict(
            reference="0.1 + 0.005*sin(0.2*t)", x0=[0.1, 438.54], t_final=40.0, dt=0.1,
            h=0.01, u_init=103.41)),
        "ballbeam, dt 0.1 (Python engine)": ("ballbeam", dict(
            reference="0.5 + 0.2*sin(0.5*t)", x0=[0.5, 0, 0, 0], t_final=20.0, dt=0.1,
            h=0.01, engine="python")),
    }
    for name, (model, settings) in systems.items():
        design = fi.design(fi.load_model(model))
        settings = {"engine": "numba", **settings}
        for law in ("feedback", "sampled"):
            run = fi.simulate(design, controller=law, **settings)
            out["other systems"][f"{name}: {law}"] = row(run)
            print(name, law, row(run), flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "sampled_default.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
