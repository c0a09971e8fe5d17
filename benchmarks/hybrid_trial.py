"""A trial, not a law of flatinput: the sampled law's input offered to the shaped search.

    python benchmarks/hybrid_trial.py      # about four minutes (Python engine; NMPC)

On the seed's pendulum (relative degree singular at u = 0) the sampled law tracks the
easy sines to within 4x of NMPC but stalls from some starts, and the shaped search
reaches NMPC's grid count at the continuous law's accuracy.  The trial law runs both
each sample and keeps the sampled law's input where its rollout (the shaped search's:
the plain law after the first sample, 20 samples) scores at most ``factor`` times the
search's winner.  It is written here from the laws' own Python steps and the printed
``rollout``, on the Python engine only, to decide whether the combination is worth
writing into the step program (:mod:`flatinput.program.shaped`).

Prints, for ``shaped``, ``sampled``, the trial at factors 1 and 1.5, and NMPC: the
seed sine's settled RMS from the seed start and from the README's sensor start
x0 = (0.2, 0, pi/2), and the public grid's counts and the settled RMS of its sines;
writes ``out/hybrid_trial.json``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import flatinput as fi
from flatinput.laws import registry
from flatinput.laws.controllers import ShapedFeedbackController, Step, feedback_demand
from flatinput.laws.sampled import SampledFeedbackController
from flatinput.laws.search_pieces import search_namespace
from flatinput.program import python_functions
from flatinput.program.compensation import OK
from flatinput.program.shaped import shaped_functions
from flatinput.studies.reproduce import run_grid

HERE = Path(__file__).resolve().parent


class TrialLaw(SampledFeedbackController):
    """The sampled law where its rollout scores within ``factor`` of the shaped
    search's winner, else the search's input (class attribute, set per trial)."""

    name = "trial"
    factor = 1.0

    def __init__(self, model, comp, gains, u_init, x0=(),
                 limits=(-math.inf, math.inf, math.inf), **options):
        super().__init__(model, comp, gains, u_init, x0=x0, limits=limits, **options)
        self.search = ShapedFeedbackController(model, comp, gains, u_init, x0=x0,
                                               limits=limits)
        shaped = self.search.options
        self._rollout = python_functions(
            shaped_functions(model.n, comp.m, comp.program_degree, shaped,
                             comp.root_choice == "lookahead"),
            search_namespace(model, comp, shaped["substeps"]))["rollout"]

    def step(self, t, x, ref):
        comp, n, dt, search = self.comp, self.model.n, self.comp.dt, self.search
        reference, history = self.previewed(), self.history[:comp.m]
        y, v = feedback_demand(self.model, comp, self.gains, x, self.history, ref)
        for j in range(3):
            self._window[j * (n + 1):(j + 1) * (n + 1)] = reference.derivatives(
                t + j * dt / 2, n)
        u_s, flag_s, beta = self._step(*x, *history, *self.older, v, self.previous, dt,
                                       self._window, self.beta, *self._arrays, self.limits)
        preview = search._preview
        for j in range(search.options["horizon"] + 1):
            preview[j * (n + 1):(j + 1) * (n + 1)] = reference.derivatives(t + j * dt, n)
        u_h, flag_h, lead = search._search(*x, *history, v, self.previous, dt, preview,
                                           search._gains, self.limits, search.lead,
                                           *search._arrays)
        found, ranked, coeff, _ = search._arrays

        def score(u):
            return self._rollout(*x, *history, u, math.inf, dt, preview, search._gains,
                                 self.limits, found, ranked, coeff)
        sampled = score(u_s) if flag_s == OK else math.inf
        shaped = score(u_h) + 1e-3 * lead * lead if flag_h == OK else math.inf
        search.lead, self.beta = lead, beta
        if flag_s == OK and sampled <= self.factor * shaped:
            u = u_s
        elif flag_h == OK:
            u = u_h
        else:
            return self._taken(comp.step(x, self.history, v, self.previous, self.limits),
                               y, v)
        if self.older:
            self.older = [self.history[-1], *self.older[:-1]]
        return self._taken(Step(float(u)), y, v)


def _short(value) -> str:
    return "-" if value is None else f"{value:.2g}"


def main() -> dict:
    registry.CONTROLLERS["trial"] = TrialLaw
    design = fi.design(fi.load_model("pendulum"))
    results = {}
    laws = [("shaped", "shaped", None), ("sampled", "sampled", None),
            ("trial, factor 1", "trial", 1.0), ("trial, factor 1.5", "trial", 1.5),
            ("nmpc", "nmpc", None)]
    print("| law | seed sine | from (0.2, 0, pi/2) | grid holds | grid sines | sines' RMS |")
    print("|---|---|---|---|---|---|")
    for label, controller, factor in laws:
        TrialLaw.factor = factor or 1.0
        starts = {}
        for start, x0 in (("seed", [0, 0.25, math.pi / 2]), ("sensor", [0.2, 0, math.pi / 2])):
            run = fi.simulate(design, "0.5*sin(0.5*t)", x0, 20.0, gains=[2, 6, 4],
                              controller=controller)
            starts[start] = run.metrics["rms_error_settled"] if run.status == "ok" else None
        rows = run_grid(design, "implicit_lookahead", controller=controller)
        holds = [r for r in rows if r["kind"] == "hold"]
        sines = [r for r in rows if r["kind"] == "sine"]
        results[label] = {"seed_sine": starts["seed"], "sensor_start": starts["sensor"],
                          "holds": sum(r["success"] for r in holds),
                          "sines": sum(r["success"] for r in sines),
                          "sine_rms": {r["case"]: r["rms_error_settled"] for r in sines}}
        rms = ", ".join(_short(r["rms_error_settled"]) for r in sines)
        print(f"| {label} | {_short(starts['seed'])} | {_short(starts['sensor'])} | "
              f"{results[label]['holds']}/16 | {results[label]['sines']}/9 | {rms} |",
              flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "hybrid_trial.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
