"""The seed paper's pendulum example, regenerated and measured.

Settings of the seed: classical RK4 at h = 10 ms, controller period
dt = 100 ms, lambda = (2, 6, 4), x3(0) = pi/2, u[-1] = 0, 20 s.  The public
development grid of docs/method.md tests where the literal scheme works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from functools import partial
from typing import Any, Sequence

from ..symbolic.design import design as make_design
from ..support.files import atomic_text, atomic_write, json_text
from ..engines.simulation import simulate
from ..model.system import load_model

__all__ = ["SEED_SETTINGS", "Scenario", "public_grid", "grid_success", "run_grid",
           "reproduce"]

#: The seed's simulation settings.
SEED_SETTINGS: dict[str, Any] = {"t_final": 20.0, "dt": 0.1, "h": 0.01, "gains": (2.0, 6.0, 4.0),
                                 "u_init": 0.0, "controller": "feedback"}
HOLD_LEVELS = (-0.75, -0.25, 0.25, 0.75)
HOLD_STARTS = (-0.8, -0.3, 0.2, 0.6)
SINE_AMPLITUDES = (0.2, 0.4, 0.8)
SINE_FREQUENCIES = (0.3, 0.7, 1.5)
#: Final-error tolerance of a tracked hold (docs/method.md).
HOLD_TOLERANCE = 1e-2
#: RMS tolerance of y* - y over t >= 10 s of a tracked sine (docs/method.md).
SINE_TOLERANCE = 0.05


@dataclass(frozen=True)
class Scenario:
    """One case of the public grid."""

    kind: str          # "hold" or "sine"
    reference: str
    x0: tuple
    label: str


def public_grid() -> list[Scenario]:
    """The 16 holds and 9 sines of the public grid (docs/method.md)."""
    cases = [Scenario("hold", repr(c), (y0, 0.0, math.pi / 2), f"y*={c:g}, y0={y0:g}")
             for c in HOLD_LEVELS for y0 in HOLD_STARTS]
    cases += [Scenario("sine", f"{a!r}*sin({w!r}*t)", (0.0, a * w, math.pi / 2),
                       f"A={a:g}, w={w:g}")
              for a in SINE_AMPLITUDES for w in SINE_FREQUENCIES]
    return cases


def grid_success(scenario: Scenario, result) -> bool:
    """the public grid's criterion (docs/method.md) of a tracked grid case.

    Finite and 0 < x3 < pi throughout (status ``ok``), and for holds
    |y - y*| < 1e-2 at t = 20 s, for sines an RMS of y* - y over t >= 10 s
    below 0.05.  Staying in the domain alone is not tracking.
    """
    if result.status != "ok":
        return False
    if scenario.kind == "hold":
        return result.metrics["final_error"] < HOLD_TOLERANCE
    settled = result.metrics["rms_error_settled"]     # t >= t_final / 2 = 10 s
    return settled is not None and settled < SINE_TOLERANCE


def run_grid(design, compensator: str, cases: Sequence[Scenario] | None = None,
             extra_metrics: Sequence[str] = (), **options) -> list[dict]:
    """Simulate every grid case (default :func:`public_grid`) with the seed settings,
    ``options`` overriding them; one row per case, carrying ``extra_metrics`` too
    (the step times, say, which the regenerated example leaves out: they vary)."""
    settings = {**SEED_SETTINGS, **options}
    rows = []
    for scenario in public_grid() if cases is None else cases:
        result = simulate(design, scenario.reference, scenario.x0, compensator=compensator,
                          **settings)
        rows.append({"compensator": compensator, "kind": scenario.kind,
                     "case": scenario.label, "status": result.status,
                     "status_time": result.status_time,
                     "final_error": result.metrics["final_error"],
                     "max_error": result.metrics["max_error"],
                     "max_abs_u": result.metrics["max_abs_u"],
                     "rms_error_settled": result.metrics["rms_error_settled"],
                     "degraded_steps": result.metrics["degraded_steps"],
                     **{k: result.metrics[k] for k in extra_metrics},
                     "success": grid_success(scenario, result)})
    return rows


def _counts(rows, compensator):
    mine = [r for r in rows if r["compensator"] == compensator]
    holds = [r for r in mine if r["kind"] == "hold"]
    sines = [r for r in mine if r["kind"] == "sine"]
    return (sum(r["success"] for r in holds), len(holds),
            sum(r["success"] for r in sines), len(sines))


def _failure_text(rows, compensator) -> str:
    failed = [r for r in rows if r["compensator"] == compensator and not r["success"]]
    if not failed:
        return "every case tracks"
    parts = []
    for status in ("left_domain", "singular", "diverged", "ok"):
        group = [r for r in failed if r["status"] == status]
        if not group:
            continue
        if status == "ok":
            holds = [r for r in group if r["kind"] == "hold"]
            sines = [r for r in group if r["kind"] == "sine"]
            if holds:
                worst = max(r["final_error"] for r in holds)
                parts.append(f"{len(holds)} hold(s) stay in the domain but miss the 1e-2 final "
                             f"tolerance (final error up to {worst:.3g})")
            if sines:
                worst = max(r["rms_error_settled"] for r in sines)
                parts.append(f"{len(sines)} sine(s) stay in the domain but do not track (RMS "
                             f"error over t >= 10 s up to {worst:.3g}, tolerance 0.05)")
            continue
        times = [r["status_time"] for r in group]
        what = {"left_domain": "leave the design domain 0 < x3 < pi",
                "singular": "hit a compensator step without solution",
                "diverged": "diverge"}[status]
        parts.append(f"{len(group)} {what} (t = {min(times):.2f} to {max(times):.2f} s)")
    return "; ".join(parts)


def reproduce(out: str | Path = "reproduce-out",
              compensators=("paper", "exact", "lookahead", "implicit_lookahead")) -> dict:
    """Regenerate the seed's figures and measure the public grid.

    Writes ``fig4_tracking.png`` (tracking through y = 0), ``fig5_offsets.png``
    (initial offsets), one pair per compensator, ``metrics.md``,
    ``metrics.json`` and ``summary.md`` into ``out``.  Each file appears
    complete or not at all (written to a temporary name, then renamed).

    Returns
    -------
    dict
        The counts per compensator and the grid rows.
    """

    from ..results.plotting import plot_family, plot_run   # matplotlib only when figures are drawn

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    design = make_design(load_model("pendulum"))
    settings = dict(SEED_SETTINGS)
    rows, figures = [], []
    for compensator in compensators:
        tracking = simulate(design, "0.5*sin(0.5*t)", (0.0, 0.25, math.pi / 2),
                            compensator=compensator, **settings)
        name = f"fig4_tracking_{compensator}.png"
        atomic_write(out / name, partial(
            plot_run, tracking,
            title=f"Fig. 4: y* = 0.5 sin(0.5 t), compensator {compensator}: {tracking.status}"))
        offsets = [simulate(design, "0", (y0, 0.0, math.pi / 2), compensator=compensator,
                            **settings) for y0 in (-0.8, -0.4, 0.4, 0.8)]
        name5 = f"fig5_offsets_{compensator}.png"
        atomic_write(out / name5, partial(
            plot_family, offsets, [f"y0={y0:g}" for y0 in (-0.8, -0.4, 0.4, 0.8)], state_index=2,
            title=f"Fig. 5: y* = 0 from initial offsets, compensator {compensator}"))
        figures += [name, name5]
        rows += run_grid(design, compensator)
    counts = {c: dict(zip(("holds", "hold_cases", "sines", "sine_cases"), _counts(rows, c)))
              for c in compensators}
    table = ["| compensator | case | status | t | tracked | final error | settled RMS error | "
             "max error | max abs u |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = "" if r["status_time"] is None else f"{r['status_time']:.2f}"
        settled = "-" if r["rms_error_settled"] is None else f"{r['rms_error_settled']:.3g}"
        table.append(f"| {r['compensator']} | {r['kind']} {r['case']} | {r['status']} | {t} | "
                     f"{'yes' if r['success'] else 'no'} | {r['final_error']:.3g} | {settled} | "
                     f"{r['max_error']:.3g} | {r['max_abs_u']:.3g} |")
    atomic_text(out / "metrics.md", "# Public grid, seed settings\n\n" + "\n".join(table) + "\n")
    atomic_text(out / "metrics.json", json_text({"settings": settings, "counts": counts,
                                                 "rows": rows}, indent=2))
    lines = ["# Reproduction of the seed's pendulum example", "",
             "Settings: RK4 at h = 10 ms, controller at dt = 100 ms, lambda = (2, 6, 4), "
             "x3(0) = pi/2, u[-1] = 0, 20 s.", "",
             "Public grid (docs/method.md): 16 holds y* = c from x1(0) = y0 (tracked: stays in "
             "0 < x3 < pi and |y - y*| < 1e-2 at 20 s) and 9 sines y* = A sin(w t) "
             "(tracked: stays in 0 < x3 < pi and the RMS of y* - y over t >= 10 s is "
             "below 0.05).", "",
             "| compensator | holds tracked | sines tracked |", "|---|---|---|"]
    for c in compensators:
        k = counts[c]
        lines.append(f"| {c} | {k['holds']}/{k['hold_cases']} | {k['sines']}/{k['sine_cases']} |")
    lines += ["", "Where the cases fail:", ""]
    lines += [f"- **{c}**: {_failure_text(rows, c)}." for c in compensators]
    lines += ["", "Why: at rest (u[-1] = 0) with x1 != 0 the continuous compensator is "
              "singular (its u' coefficient 2 x1 u vanishes), and with y held constant the "
              "internal dynamics of x3 are only marginally stable, so x3 drifts towards the "
              "boundary of D_o where sin x3 = 0.  The seed's claim that the controller 'acts "
              "well in a wide range' holds for mild cases only.", "",
             "Figures: " + ", ".join(figures) + "."]
    atomic_text(out / "summary.md", "\n".join(lines) + "\n")
    return {"counts": counts, "rows": rows}
