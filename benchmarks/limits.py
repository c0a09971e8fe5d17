"""The public pendulum grid with an actuator that saturates: |u| <= 2, |du/dt| <= 20.

``python benchmarks/limits.py`` runs DESIGN.md's 16 holds and 9 sines (seed
settings, full state measured, no noise) under the flat-input controllers and NMPC,
without limits and with issue 24's actuator (``u_min=-2, u_max=2, du_max=20``), and
prints the tracked counts (DESIGN.md's criteria), the time at a limit summed over the
grid and the median step.  NMPC takes the same bounds as constraints.  Writes
``benchmarks/out/limits.json``.  Needs CasADi for the NMPC rows; a few minutes.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
from pathlib import Path

import flatinput as fi
from flatinput.studies.reproduce import run_grid

HERE = Path(__file__).resolve().parent
LIMITS = {"u_min": -2.0, "u_max": 2.0, "du_max": 20.0}

#: (label, compensator, simulate options)
LAWS = [("feedback (implicit_lookahead)", "implicit_lookahead", {}),
        ("feedback (lookahead)", "lookahead", {}),
        ("sampled (lookahead)", "lookahead", {"controller": "sampled"}),
        ("shaped (lookahead)", "lookahead", {"controller": "shaped", "engine": "numba"}),
        ("predictive (implicit_lookahead)", "implicit_lookahead",
         {"controller": "predictive", "engine": "numba"}),
        ("nmpc", "exact", {"controller": "nmpc"})]


def main() -> int:
    design = fi.design(fi.load_model("pendulum"))
    laws = LAWS if importlib.util.find_spec("casadi") else [
        law for law in LAWS if law[0] != "nmpc"]
    out = []
    print("| controller | actuator | holds | sines | time at a limit (s, grid) | median step |")
    print("|---|---|---|---|---|---|")
    for label, compensator, options in laws:
        for limited in (False, True):
            rows = run_grid(design, compensator, extra_metrics=("time_at_limit",
                                                                "step_time_median"),
                            **options, **(LIMITS if limited else {}))
            holds = sum(r["success"] for r in rows if r["kind"] == "hold")
            sines = sum(r["success"] for r in rows if r["kind"] == "sine")
            at_limit = sum(r["time_at_limit"] for r in rows)
            steps = [r["step_time_median"] for r in rows if r["step_time_median"] is not None]
            step = statistics.median(steps) if steps else None
            actuator = "|u| <= 2, |du/dt| <= 20" if limited else "unlimited"
            step_text = "-" if step is None else f"{step * 1e6:.3g} us"
            print(f"| {label} | {actuator} | {holds}/16 | {sines}/9 | {at_limit:.3g} | "
                  f"{step_text} |")
            out.append({"controller": label, "limited": limited, "holds": holds,
                        "sines": sines, "time_at_limit": at_limit, "step_median": step,
                        "failed": [r["case"] for r in rows if not r["success"]]})
    path = HERE / "out" / "limits.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
