"""The NumPy trial of the predictive law: NMPC's cost solved by Gauss-Newton, warm-started
by the flat-input law's own prediction.  The law (``--controller predictive``,
:mod:`flatinput.program.predictive`) is the plan written into the step program; this
trial, written apart (NumPy's least squares instead of Cholesky), is what
``tests/test_predictive.py`` checks it against.

    python benchmarks/predictive_trial.py        # about fifteen minutes (Python; NMPC)
    python benchmarks/predictive_trial.py --all  # every system of benchmarks/sampled.py
    python benchmarks/predictive_trial.py --later 2   # Gauss-Newton steps after the first
    python benchmarks/predictive_trial.py --terminal 1  # and a terminal cost (below)

On the seed's pendulum every one-period law stalls somewhere (docs/controllers.md):
past a peak of y no input held for one period lowers y'' enough, and at the zeros of
y* the input is pinned.  A plan over a horizon passes them.  This trial plans as
NMPC does (the same cost: ``output_weight`` (h(X_j) - y*(t + j dt))^2 over the
horizon plus ``input_rate_weight`` (U_j - U_{j-1})^2, predicted by RK4 at dt / 2,
the domain's inequalities at least ``domain_margin`` at every predicted sample), but
solves it by a few Gauss-Newton steps a sample (Jacobian by central differences, the
best of five step lengths) instead of IPOPT, and starts each sample from the better
of two plans: the last one shifted, and the inputs of the continuous flat-input law
(the design's default compensator) along its own nominal prediction.  That second
plan is what makes it start: without it the Gauss-Newton steps diverge from the
README's sensor start (settled RMS 9.8).

Written in NumPy on the Python engine (generic: the model's own expressions).  Prints,
for the maglev and the pendulum's sine of ``benchmarks/sampled.py`` (with ``--all``, every system
there), the settled RMS and the median step of this trial, the sampled law and NMPC,
and for the pendulum's public grid and sensor start those of the trial, ``shaped`` and
NMPC; writes ``out/predictive_trial.json``.  Needs CasADi for NMPC.  A step costs
30-90 ms here (small NumPy arrays); the cost that matters is the printed step's.

``--terminal S`` adds to NMPC's cost a terminal term at the horizon's end, t + T
(T = N dt): S W_i (Phi_i(X_N) - y*^(i)(t + T))^2 for each output derivative that the
input does not move (1 <= i < r, the design's relative degree), W_i = N T^(2i) /
((i!)^2 (2i + 1)): the output error that Phi_i's error, held, would leave over another
horizon.  It is zero on an exact trajectory, so it does not trade accuracy away.  The
law has it now (``terminal_weight``, program/predictive.py), and the tests check the
two against each other with it and without.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput.laws import registry
from flatinput.laws.compensator_base import Step
from flatinput.laws.controllers import FeedbackController, feedback_demand
from flatinput.laws.nmpc import NMPC_OPTIONS
from flatinput.model.numeric import compile_numeric
from flatinput.studies.reproduce import run_grid

from sampled import SYSTEMS       # benchmarks/sampled.py: the published systems' settings

HERE = Path(__file__).resolve().parent

#: Samples planned, Gauss-Newton steps at the first sample and at every later one.
HORIZON, FIRST, LATER = 20, 30, 5
#: The terminal cost's scale S (module docstring; 0: NMPC's cost alone).
TERMINAL = 0.0
RATE = NMPC_OPTIONS["input_rate_weight"] / NMPC_OPTIONS["output_weight"]
MARGIN = NMPC_OPTIONS["domain_margin"]


class PredictiveTrial(FeedbackController):
    """NMPC's cost, Gauss-Newton, warm-started by the flat-input law (module docstring)."""

    name = "predictive_trial"     # (beside the law it was written into, not over it)
    previews_reference = True

    def __init__(self, model, comp, gains, u_init, x0=(),
                 limits=(-math.inf, math.inf, math.inf), **options):
        super().__init__(model, comp, gains, u_init, x0=x0, limits=limits)
        system = model.design.system
        states, nominal = list(system.states), system.nominal
        self._rhs = compile_numeric(list(system.dynamics), [*states, system.input], nominal)
        self._output = compile_numeric([system.output], states, nominal)
        self._margins = (compile_numeric([g.gts - g.lts for g in system.domain], states,
                                         nominal) if system.domain else None)
        self.plan = None
        design, horizon = model.design, HORIZON * comp.dt
        lower = range(1, design.relative_degree) if TERMINAL > 0 else range(0)
        self._phi = (compile_numeric([design.output_derivatives[i] for i in lower], states,
                                     nominal) if lower else None)
        self._terminal = np.sqrt([TERMINAL * HORIZON * horizon ** (2 * i)
                                  / (math.factorial(i) ** 2 * (2 * i + 1)) for i in lower])

    def predict(self, x, plans: np.ndarray):
        """The outputs at t + dt, ..., t + N dt of each plan (rows) from x, and each
        plan's smallest domain margin at those samples."""
        rows, steps = plans.shape
        X = np.repeat(np.asarray(x, dtype=float)[None, :], rows, axis=0)
        h = self.comp.dt / 2
        Y, worst = np.empty((rows, steps)), np.full(rows, np.inf)

        def f(X, u):
            return self._rhs(np.column_stack([X, u])).reshape(rows, -1)
        with np.errstate(all="ignore"):
            for j in range(steps):
                u = plans[:, j]
                for _ in range(2):
                    k1 = f(X, u)
                    k2 = f(X + h / 2 * k1, u)
                    k3 = f(X + h / 2 * k2, u)
                    k4 = f(X + h * k3, u)
                    X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                Y[:, j] = self._output(X).reshape(-1)
                if self._margins is not None:
                    worst = np.minimum(worst, self._margins(X).reshape(rows, -1).min(axis=1))
            if self._phi is not None:       # (the terminal terms, as more outputs)
                Y = np.column_stack([Y, self._phi(X).reshape(rows, -1) * self._terminal])
        return Y, np.where(np.isfinite(Y).all(axis=1), worst, -np.inf)

    def cost(self, x, plans, target):
        Y, worst = self.predict(x, plans)
        rates = np.diff(np.column_stack([np.full(len(plans), self.previous), plans]), axis=1)
        value = ((Y - target) ** 2).sum(axis=1) + RATE * (rates ** 2).sum(axis=1)
        return np.where((worst >= MARGIN) & np.isfinite(value), value, np.inf)

    def law_plan(self, t, x) -> np.ndarray:
        """The continuous flat-input law's inputs along its own nominal prediction."""
        comp, model, dt = self.comp, self.model, self.comp.dt
        history, previous, x = list(self.history), self.previous, list(x)
        out = []
        for j in range(HORIZON):
            try:
                _, v = feedback_demand(model, comp, self.gains, x, history,
                                       self.previewed().derivatives(t + j * dt, model.n))
                step = comp.step(x, history, v, previous, self.limits)
                u = step.u if step.ok and math.isfinite(step.u) else previous
                x = list(model.advance(x, u, dt, 2))
            except (ValueError, ZeroDivisionError, OverflowError, fi.FlatInputError):
                u = previous
            out.append(u)
            history = [u, *history[:-1]] if model.m else history
            previous = u
        return np.array(out)

    def step(self, t, x, ref):
        dt, N = self.comp.dt, HORIZON
        y, v = feedback_demand(self.model, self.comp, self.gains, x, self.history, ref)
        target = np.array([self.previewed().derivatives(t + j * dt, 0)[0]
                           for j in range(1, N + 1)])
        if self._phi is not None:
            ends = self.previewed().derivatives(t + N * dt, len(self._terminal))
            target = np.r_[target, np.asarray(ends[1:]) * self._terminal]
        plans = [self.law_plan(t, x)]
        if self.plan is not None:
            plans.append(np.r_[self.plan[1:], self.plan[-1]])
        costs = self.cost(x, np.array(plans), target)
        plan, best = plans[int(np.argmin(costs))], float(costs.min())
        difference = np.eye(N) - np.eye(N, k=-1)
        for _ in range(FIRST if self.plan is None else LATER):
            if not math.isfinite(best):
                break
            # central differences (truncation ~1e-10): the printed plan's tangent-linear
            # Jacobian is exact, and a one-sided one moves the trial's optimum by ~1e-6
            eps = 1e-5 * (1 + np.abs(plan))
            Y, _ = self.predict(x, np.vstack([plan, plan + np.diag(eps), plan - np.diag(eps)]))
            jacobian = (Y[1:N + 1] - Y[N + 1:]).T / (2 * eps)
            rates = difference @ plan - np.r_[self.previous, np.zeros(N - 1)]
            A = np.vstack([jacobian, math.sqrt(RATE) * difference, 1e-6 * np.eye(N)])
            b = -np.concatenate([Y[0] - target, math.sqrt(RATE) * rates, np.zeros(N)])
            delta = np.linalg.lstsq(A, b, rcond=None)[0]
            lengths = 0.5 ** np.arange(5)
            tries = self.cost(x, plan[None, :] + lengths[:, None] * delta[None, :], target)
            if not tries.min() < best:
                break
            plan, best = plan + lengths[int(np.argmin(tries))] * delta, float(tries.min())
        self.plan = plan
        if not math.isfinite(best):       # no plan keeps the domain: the plain law's step
            return self._taken(self.comp.step(x, self.history, v, self.previous, self.limits),
                               y, v)
        return self._taken(Step(float(plan[0])), y, v)


def _short(value) -> str:
    return "-" if value is None else f"{value:.2g}"


def measure(design, controller: str, settings: dict) -> dict:
    try:
        run = fi.simulate(design, controller=controller, **settings)
    except fi.FlatInputError as error:
        return {"status": f"refused: {error}"}
    return {"status": run.status, "tracked": run.tracked,
            "rms_error_settled": run.metrics["rms_error_settled"],
            "step_time_median": run.metrics["step_time_median"]}


def main(every: bool) -> dict:
    registry.CONTROLLERS["predictive_trial"] = PredictiveTrial
    results: dict = {}
    systems = SYSTEMS if every else [s for s in SYSTEMS if s[0] in ("maglev", "pendulum sine")]
    print("| system | predictive | sampled | nmpc | predictive step | nmpc step |")
    print("|---|---|---|---|---|---|")
    for name, model, settings in systems:
        design = fi.design(fi.load_model(str(model)))
        row = {c: measure(design, c, settings) for c in ("predictive_trial", "sampled", "nmpc")}
        results[name] = row
        print(f"| {name} | " + " | ".join(_short(row[c].get("rms_error_settled"))
                                          for c in ("predictive_trial", "sampled", "nmpc"))
              + f" | {row['predictive_trial'].get('step_time_median', math.nan) * 1e3:.1f} ms"
              f" | {row['nmpc'].get('step_time_median', math.nan) * 1e3:.1f} ms |", flush=True)
    design = fi.design(fi.load_model("pendulum"))
    sensor = dict(reference="0.5*sin(0.5*t)", x0=[0.2, 0, math.pi / 2], gains=[2, 6, 4],
                  t_final=20)
    print("\n| pendulum | from (0.2, 0, pi/2) | grid holds | grid sines | sines' RMS |")
    print("|---|---|---|---|---|")
    for controller in ("predictive_trial", "shaped", "nmpc"):
        start = measure(design, controller, sensor)
        rows = run_grid(design, "implicit_lookahead", controller=controller)
        holds = [r for r in rows if r["kind"] == "hold"]
        sines = [r for r in rows if r["kind"] == "sine"]
        results[f"pendulum grid/{controller}"] = {
            "sensor_start": start.get("rms_error_settled"),
            "holds": sum(r["success"] for r in holds), "sines": sum(r["success"] for r in sines),
            "sine_rms": {r["case"]: r["rms_error_settled"] for r in sines},
            "hold_final": {r["case"]: r["final_error"] for r in holds}}
        got = results[f"pendulum grid/{controller}"]
        print(f"| {controller} | {_short(got['sensor_start'])} | {got['holds']}/16 | "
              f"{got['sines']}/9 | " + ", ".join(_short(r["rms_error_settled"]) for r in sines)
              + " |", flush=True)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "predictive_trial.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


if __name__ == "__main__":
    if "--later" in sys.argv[1:]:
        LATER = int(sys.argv[sys.argv.index("--later") + 1])
    if "--terminal" in sys.argv[1:]:
        TERMINAL = float(sys.argv[sys.argv.index("--terminal") + 1])
    sys.exit(0 if main("--all" in sys.argv[1:]) else 1)
