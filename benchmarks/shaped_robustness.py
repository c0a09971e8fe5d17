"""How robust is the shaped controller's count?  The public pendulum grid under small
perturbations of the initial state, against NMPC.

``python benchmarks/shaped_robustness.py`` runs, with ``shaped`` (lookahead and
implicit_lookahead, on the compiled kernel; each also with ``refine=0``, the
search without its compass step) and NMPC (Python engine):

1. the public sines that the plain flat-input laws lose (A=0.4,w=1.5;
   A=0.2,w=1.5; A=0.8,w=0.7; and A=0.8,w=1.5, which no controller tracks) from
   x1(0) = 0 + e, with e on 21 values in [-1e-6, 1e-6];
2. every case of the grid (16 holds, 9 sines) from x1(0) + e, e in
   {-1e-4, -1e-6, 0, 1e-6, 1e-4}.

It counts the runs that track by DESIGN.md's criteria (status ok, and for holds
|y - y*| < 1e-2 at 20 s, for sines a settled RMS error < 0.05).  A count that
holds only at e = 0 is an accident of round-off, not tracking.

Writes ``benchmarks/out/shaped_robustness.json`` and prints two Markdown tables.
Needs numba and CasADi.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.studies.reproduce import HOLD_TOLERANCE, SINE_TOLERANCE, public_grid
from flatinput import sweep

CASES = ("A=0.4, w=1.5", "A=0.2, w=1.5", "A=0.8, w=0.7", "A=0.8, w=1.5")
PERTURBATIONS = [float(e) for e in np.linspace(-1e-6, 1e-6, 21)]
STARTS = [-1e-4, -1e-6, 0.0, 1e-6, 1e-4]
#: (row label, controller, compensator, controller options)
CONTROLLERS = (("shaped:lookahead", "shaped", "lookahead", {}),
               ("shaped:lookahead, refine=0", "shaped", "lookahead", {"refine": 0}),
               ("shaped:implicit_lookahead", "shaped", "implicit_lookahead", {}),
               ("shaped:implicit_lookahead, refine=0", "shaped", "implicit_lookahead",
                {"refine": 0}),
               ("nmpc", "nmpc", "exact", {}))


def _run(design, reference, x0, values, controller, compensator, options):
    return sweep(design, reference, x0, values=values, t_final=20.0, gains=[2, 6, 4],
                 controller=controller, compensator=compensator, jobs=2, progress=False,
                 **({"controller_options": options} if options else {}))


def perturbed(design, case, controller: str, compensator: str, options: dict) -> dict:
    """Tracked runs and the settled RMS errors of one sine over the perturbations."""
    table = _run(design, case.reference, [f"{case.x0[0]!r} + e", repr(case.x0[1]),
                                          repr(case.x0[2])],
                 {"e": PERTURBATIONS}, controller, compensator, options)
    rms = np.asarray(table["rms_error_settled"], dtype=float)
    tracked = (np.asarray(table["status"]) == "ok") & (rms < SINE_TOLERANCE)
    return {"tracked": int(tracked.sum()), "runs": len(rms),
            "rms_median": float(np.median(rms)), "rms_max": float(np.max(rms))}


def whole_grid(design, controller: str, compensator: str, options: dict) -> dict:
    """Tracked holds and sines of the grid, every case from the perturbed starts."""
    holds = _run(design, "c", ["y0 + e", "0", "pi/2"],
                 {"c": [-0.75, -0.25, 0.25, 0.75], "y0": [-0.8, -0.3, 0.2, 0.6],
                  "e": STARTS}, controller, compensator, options)
    sines = _run(design, "A*sin(w*t)", ["e", "A*w", "pi/2"],
                 {"A": [0.2, 0.4, 0.8], "w": [0.3, 0.7, 1.5], "e": STARTS},
                 controller, compensator, options)
    held = ((np.asarray(holds["status"]) == "ok")
            & (np.abs(np.asarray(holds["final_error"], dtype=float)) < HOLD_TOLERANCE))
    rms = np.asarray(sines["rms_error_settled"], dtype=float)
    tracked = (np.asarray(sines["status"]) == "ok") & (rms < SINE_TOLERANCE)
    missed = sorted({f"A={a:g},w={w:g}" for a, w, ok in
                     zip(sines["A"], sines["w"], tracked) if not ok}
                    | {f"c={c:g},y0={y:g}" for c, y, ok in
                       zip(holds["c"], holds["y0"], held) if not ok})
    return {"holds": int(held.sum()), "hold_runs": len(held), "sines": int(tracked.sum()),
            "sine_runs": len(tracked), "sine_rms_median": float(np.median(rms[tracked])),
            "missed": missed}


def main() -> None:
    design = fi.design(fi.load_model("pendulum"))
    grid = {case.label: case for case in public_grid()}
    report = {label: {"sines": {case: perturbed(design, grid[case], c, k, o) for case in CASES},
                      "grid": whole_grid(design, c, k, o)}
              for label, c, k, o in CONTROLLERS}
    print("| controller | " + " | ".join(CASES) + " |")
    print("|---|" + "---|" * len(CASES))
    for label, rows in report.items():
        print(f"| {label} | " + " | ".join(
            f"{r['tracked']}/{r['runs']} (RMS {r['rms_median']:.3f})"
            for r in rows["sines"].values()) + " |")
    print("\n| controller | holds | sines | settled RMS (median, tracked sines) | missed |")
    print("|---|---|---|---|---|")
    for label, rows in report.items():
        g = rows["grid"]
        print(f"| {label} | {g['holds']}/{g['hold_runs']} | {g['sines']}/{g['sine_runs']} | "
              f"{g['sine_rms_median']:.4f} | {', '.join(g['missed'])} |")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "shaped_robustness.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
