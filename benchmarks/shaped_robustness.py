"""How robust is the shaped controller's count?  The hard public sines under tiny
perturbations of the initial state, against NMPC.

``python benchmarks/shaped_robustness.py`` runs the public pendulum sines that
the plain flat-input laws lose (A=0.4,w=1.5; A=0.2,w=1.5; A=0.8,w=0.7; and
A=0.8,w=1.5, which no controller tracks) from x1(0) = 0 + e, with e on 21
values in [-1e-6, 1e-6], with ``shaped`` (lookahead and implicit_lookahead, on
the compiled kernel) and NMPC (scalar engine), and counts the runs that track
by DESIGN.md's criterion (status ok, settled RMS error < 0.05).  A count that
holds only at e = 0 is an accident of round-off, not tracking.

Writes ``benchmarks/out/shaped_robustness.json`` and prints a Markdown table.
Needs numba and CasADi.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.reproduce import SINE_TOLERANCE, public_grid
from flatinput.sweep import sweep

CASES = ("A=0.4, w=1.5", "A=0.2, w=1.5", "A=0.8, w=0.7", "A=0.8, w=1.5")
PERTURBATIONS = [float(e) for e in np.linspace(-1e-6, 1e-6, 21)]
CONTROLLERS = (("shaped", "lookahead"), ("shaped", "implicit_lookahead"), ("nmpc", "exact"))


def perturbed(design, case, controller: str, compensator: str) -> dict:
    """Tracked runs and the settled RMS errors of one case over the perturbations."""
    table = sweep(design, case.reference, [f"{case.x0[0]!r} + e", repr(case.x0[1]),
                                           repr(case.x0[2])],
                  values={"e": PERTURBATIONS}, t_final=20.0, gains=[2, 6, 4],
                  controller=controller, compensator=compensator, jobs=2)
    rms = np.asarray(table["rms_error_settled"], dtype=float)
    tracked = (np.asarray(table["status"]) == "ok") & (rms < SINE_TOLERANCE)
    return {"tracked": int(tracked.sum()), "runs": len(rms),
            "rms_median": float(np.median(rms)), "rms_max": float(np.max(rms))}


def main() -> None:
    design = fi.design(fi.load_model("pendulum"))
    grid = {case.label: case for case in public_grid()}
    report = {f"{c}:{k}" if c == "shaped" else c:
              {label: perturbed(design, grid[label], c, k) for label in CASES}
              for c, k in CONTROLLERS}
    print("| controller | " + " | ".join(CASES) + " |")
    print("|---|" + "---|" * len(CASES))
    for name, rows in report.items():
        print(f"| {name} | " + " | ".join(
            f"{r['tracked']}/{r['runs']} (RMS {r['rms_median']:.3f})" for r in rows.values())
              + " |")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "shaped_robustness.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
