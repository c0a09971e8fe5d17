"""The predictive law (laws/predictive.py, program/predictive.py)."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from sympy.codegen.ast import Return

import flatinput as fi
from flatinput.engines.codegen import numba_available
from flatinput.laws import registry
from flatinput.laws.compensators import make_compensator
from flatinput.laws.spec import LoopSpec
from flatinput.program.predictive import plan_arrays
from flatinput.symbolic.kernels import numeric_model

from conftest import cached_design

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
MODELS = BENCHMARKS.parent / "examples" / "models"
SENSOR = dict(reference="0.5*sin(0.5*t)", x0=[0.2, 0, math.pi / 2], gains=[2, 6, 4])


@pytest.fixture(scope="module")
def trial_module():
    """benchmarks/predictive_trial.py: the same plan in NumPy, written apart."""
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(BENCHMARKS))
        spec = importlib.util.spec_from_file_location("predictive_trial",
                                                      BENCHMARKS / "predictive_trial.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("weight, t_final", [(0.0, 1.5), (1.0, 1.0)])
def test_the_printed_plan_is_the_numpy_trials(trial_module, monkeypatch, weight, t_final):
    """The step program's plan (the tangent-linear Jacobian, the Riccati recursion,
    printed Python) and the trial's (central differences, NumPy's least squares) give
    the same inputs from the sensor start, to where the Gauss-Newton steps stop
    lowering the cost (at most the trial's five a sample), with and without the
    terminal cost (``--terminal``; the trial
    writes its terms as more outputs, the plan in the recursion's ends).  Measured:
    the inputs differ by 8.2e-9 at most without it, by 2.0e-8 with it (rounding and
    truncation, in two solvers, at the flat bottom of the cost).  With it, from 1.1 s
    they part by 1e-5 and more: the printed plan stops its steps where they settle
    (SETTLED) and the trial runs all five; its transient's plan is not unique to that
    digit (50 steps a sample move u by 0.5 there and leave the settled RMS as it is)."""
    monkeypatch.setitem(registry.CONTROLLERS, "numpy_trial", trial_module.PredictiveTrial)
    monkeypatch.setattr(trial_module, "TERMINAL", weight)
    design = cached_design("pendulum")
    steps = {"first_iterations": trial_module.FIRST, "iterations": trial_module.LATER,
             "horizon": trial_module.HORIZON}
    printed = fi.simulate(design, t_final=t_final, controller="predictive",
                          controller_options={"terminal_weight": weight, **steps}, **SENSOR)
    numpy = fi.simulate(design, t_final=t_final, controller="numpy_trial", **SENSOR)
    assert printed.status == numpy.status == "ok"
    assert np.ptp(printed.u) > 0.1                 # (the plan moves: not a held constant)
    assert np.abs(printed.u - numpy.u).max() < 1e-7


def test_it_tracks_from_the_sensor_start_where_the_continuous_law_lags():
    design = cached_design("pendulum")
    planned = fi.simulate(design, t_final=6.0, controller="predictive", **SENSOR)
    continuous = fi.simulate(design, t_final=6.0, controller="feedback", **SENSOR)
    assert planned.status == "ok" and planned.metrics["degraded_steps"] == 0
    assert planned.metrics["final_error"] < 1e-7            # measured 4.9e-9
    assert continuous.metrics["final_error"] > 1e3 * planned.metrics["final_error"]


def test_a_static_compensator_plans_too():
    """m = 0 (the maglev): the warm start's law is the static compensator."""
    design = fi.design(fi.load_model("examples/models/maglev.yaml"))
    kw = dict(poles=[-5, -5, -5], u_init=6.2642, dt=0.01, h=0.001)
    run = fi.simulate(design, "0.05 + 0.01*sin(t)", [0.05, 0, 6.2642], 0.3,
                      controller="predictive", controller_options={"first_iterations": 5},
                      **kw)
    held = fi.simulate(design, "0.05 + 0.01*sin(t)", [0.05, 0, 6.2642], 0.3,
                       controller="feedback", **kw)
    assert run.status == "ok"
    assert run.metrics["rms_error"] < 0.2 * held.metrics["rms_error"]


def test_the_default_horizon_is_one_time_constant_of_the_error_dynamics():
    """(s + 1)^3 has its time constant 1 s; s^3 + 4 s^2 + 6 s + 2 its slowest pole at
    -0.45631 (numpy.roots, written here apart): 2.19 s.  At least 20 samples; a
    horizon given is kept, and the loop at dt / 2 plans twice the samples."""
    design = cached_design("pendulum")

    def horizon(dt, **kw):
        spec = LoopSpec.make(design, 20 * dt, dt=dt, h=dt / 10, controller="predictive", **kw)
        return dict(spec.controller_options)["horizon"]
    assert [horizon(dt) for dt in (0.1, 0.05, 0.025)] == [20, 20, 40]   # poles -1, -1, -1
    slowest = -max(np.roots([1, 4, 6, 2]).real)
    assert [horizon(dt, gains=[2, 6, 4]) for dt in (0.1, 0.05, 0.025)] == \
        [round(1 / (slowest * dt)) for dt in (0.1, 0.05, 0.025)] == [22, 44, 88]
    assert horizon(0.1, gains=[2, 6, 4], controller_options={"horizon": 7}) == 7
    assert horizon(1e-4, gains=[2, 6, 4]) == 200 and horizon(10.0) == 20  # (its bounds)


def test_without_the_rate_weight_the_plan_still_runs():
    """input_rate_weight 0 leaves the normal equations only the 1e-12 ridge: a pivot may
    round to <= 0, which must not stop the run (the line search refuses that step)."""
    run = fi.simulate(cached_design("pendulum"), t_final=1.0, controller="predictive",
                      controller_options={"input_rate_weight": 0.0}, **SENSOR)
    assert run.status == "ok" and np.isfinite(run.u).all()


@pytest.mark.parametrize("options, says", [
    ({"horizon": 0}, "horizon must be a whole number in [1, 200]"),
    ({"iterations": 2.5}, "iterations must be a whole number"),
    ({"input_rate_weight": -1.0}, "input_rate_weight must be >= 0"),
    ({"domain_margin": math.nan}, "domain_margin must be a finite number"),
    ({"steps": 3}, "unknown predictive option(s) steps")])
def test_bad_options_are_named(options, says):
    with pytest.raises(fi.OptionError) as error:
        fi.simulate(cached_design("pendulum"), "0.3", [0.1, 0, math.pi / 2], 0.2,
                    controller="predictive", controller_options=options)
    assert says in str(error.value) and error.value.field == "controller_options"


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_kernel_runs_the_same_plan():
    """The compiled kernel prints the same plan_step: with the tangent-linear Jacobian
    and the line search's rounding rule (DECREASE) the two engines' plans agree to
    rounding (measured 3.6e-12 in u, 3.9e-13 in x over 20 s from the sensor start)."""
    design = cached_design("pendulum")
    kw = dict(t_final=20.0, controller="predictive", **SENSOR)
    kernel = fi.simulate(design, engine="numba", **kw)
    python = fi.simulate(design, engine="python", **kw)
    assert kernel.status == python.status == "ok"
    assert np.abs(kernel.u - python.u).max() < 1e-9
    assert np.abs(kernel.x - python.x).max() < 1e-9
    # and projected on the actuator's range (the same kernel: limits are settings;
    # measured: equal to the last bit)
    kw.update(u_min=-0.5, u_max=0.5, du_max=5)
    kernel = fi.simulate(design, engine="numba", **kw)
    python = fi.simulate(design, engine="python", **kw)
    assert kernel.metrics["time_at_limit"] > 0.3              # (measured 0.6 s)
    assert np.abs(kernel.u - python.u).max() < 1e-9
    assert np.abs(kernel.x - python.x).max() < 1e-9


def test_the_riccati_step_is_the_normal_equations_solution():
    """The plan's linearisation (the tangent-linear model through each RK4 stage) and
    its Gauss-Newton step by the Riccati recursion, against central differences of
    plan_outputs and NumPy's solve of the dense normal equations (J^T J + rho D^T D +
    1e-12 I) delta = -(J^T r + rho D^T d), on a random plan from a point off the
    reference; r and J with the terminal term's row (the pendulum has one, Phi_1)."""
    from flatinput.program import python_functions
    from flatinput.program.least_squares import factored, gradient, substituted
    from flatinput.program.nodes import definition
    from flatinput.program.predictive import PLAN_ARRAYS, _arrays, terminal_scales
    design = cached_design("pendulum")
    model = numeric_model(design)
    comp = make_compensator("implicit_lookahead", model, 0.1, [2, 6, 4])
    law = registry.CONTROLLERS["predictive"](model, comp, [2, 6, 4], 0.0)
    functions, plan, n = law.functions, law.plan_options, model.n
    horizon, rate, ends = plan["horizon"], plan["input_rate_weight"], plan["terminal"]
    assert ends == 1
    rows = horizon + ends
    work = dict(zip(PLAN_ARRAYS, [np.zeros(a.shape[0]) for a in plan_arrays(plan, n)]))
    rng = np.random.default_rng(1)
    work["plan"][:] = 0.1 * rng.standard_normal(horizon)
    previous, x, dt = 0.05, (0.1, 0.0, 1.0), 0.1
    preview = 0.1 * rng.standard_normal((horizon + 1) * (n + 1))
    functions["plan_linearised"](*x, work["plan"], dt, work["base"], work["transition"],
                                 work["slopes"])
    functions["plan_outputs"](*x, work["plan"], dt, work["outputs"])
    assert np.array_equal(work["base"], work["outputs"])
    a = _arrays(horizon, n, ends)
    scales = terminal_scales(horizon, plan["terminal_weight"], ends)
    names = ("plan", "gradient", "delta", "riccati", "transition", "slopes", "base")
    step = definition("step", [*(a[k] for k in names), sp.Symbol("previous"),
                               sp.IndexedBase("preview"), sp.Symbol("dt")],
                      [*gradient(n, horizon, rate, a, "base", scales),
                       *factored(n, horizon, rate, a, scales),
                       *substituted(n, horizon, rate, a, "base", scales),
                       Return(sp.Symbol("predicted"))])
    predicted = python_functions([step])["step"](*(work[k] for k in names), previous, preview,
                                                 dt)
    jacobian = np.zeros((rows, horizon))
    trial, outputs = np.empty(horizon), np.empty(rows)
    for k in range(horizon):
        for sign in (1, -1):
            trial[:] = work["plan"]
            trial[k] += sign * 1e-5
            functions["plan_outputs"](*x, trial, dt, outputs)
            jacobian[:, k] += sign * outputs / 2e-5
    assert np.abs(np.triu(jacobian[:horizon], 1)).max() < 1e-12   # no input moves the past
    assert np.abs(jacobian[horizon:]).min() > 1e-6       # (every input moves Phi_1(x_N))
    scale = float(scales[0].subs(sp.Symbol("dt"), dt))
    target = np.r_[preview[n + 1::n + 1], scale * preview[horizon * (n + 1) + 1]]
    residual = work["base"] - target
    D = np.eye(horizon) - np.eye(horizon, k=-1)
    rates = D @ work["plan"] - np.eye(horizon)[0] * previous
    half = jacobian.T @ residual + rate * D.T @ rates
    normal = jacobian.T @ jacobian + rate * D.T @ D + 1e-12 * np.eye(horizon)
    delta = np.linalg.solve(normal, -half)
    assert np.abs(work["gradient"] - half).max() < 1e-9 * np.abs(half).max()
    assert np.abs(work["delta"] - delta).max() < 1e-6 * np.abs(delta).max()
    assert predicted == pytest.approx(-half @ delta, rel=1e-6)
    assert np.abs(delta).max() > 1e-3                          # (a step that moves)
    # and the terminal row is its own term: without it the step is another
    assert np.abs(np.linalg.solve(normal - np.outer(jacobian[horizon], jacobian[horizon]),
                                  -(half - jacobian[horizon] * residual[horizon]))
                  - delta).max() > 1e-3 * np.abs(delta).max()


def test_det_q_keeps_its_sign_without_the_domain_margin():
    """NMPC's constraint: domain_margin applies to the domain's inequalities, not to
    det Q, a number in the model's units. The two tanks' |det Q| is 0.018 at the
    initial levels, below the margin 0.02: a plan asking the margin of det Q was
    refused at 1644 of 1800 samples (1.2e-3 settled, NMPC 3.8e-8)."""
    design = cached_design(str(MODELS / "twotank.yaml"))
    run = fi.simulate(design, reference="10 + 2*sin(2*pi*t/600)", x0=[10, 10],
                      poles=[-0.05, -0.05], t_final=60, dt=1.0, h=0.1,
                      controller="predictive")
    assert run.status == "ok" and run.metrics["degraded_steps"] == 0
    assert abs(run.metrics["final_error"]) < 1e-6


def test_the_plan_keeps_to_the_actuators_range():
    """The Gauss-Newton steps are projected on [u_min, u_max]: planned past the
    range, the hold from y0 = 0.2 to y* = -0.25 with |u| <= 2, |du/dt| <= 20 did
    not track (settled RMS 3.9; the grid 13/16 holds, now 15/16, NMPC 16/16)."""
    design = cached_design("pendulum")
    run = fi.simulate(design, "-0.25", [0.2, 0, math.pi / 2], t_final=20, gains=[2, 6, 4],
                      controller="predictive", u_min=-2, u_max=2, du_max=20)
    assert run.status == "ok" and run.tracked
    assert np.all(np.abs(run.u) <= 2)


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_a_compiled_sweep_runs_the_same_plan():
    """The sweep's parallel kernel prints the same plan: each scenario's final error
    is the reference engine's (measured: equal to the last bit)."""
    design = cached_design("pendulum")
    table = fi.sweep(design, "c", ["y0", "0", "pi/2"], values={"c": [-0.5, 0.25],
                                                                "y0": [0.5, -0.25]},
                     gains=[2, 6, 4], controller="predictive", t_final=2.0, engine="numba")
    assert list(table["status"]) == ["ok"] * 4           # (the values' product)
    for c, y0, final in zip(table["c"], table["y0"], table["final_error"]):
        run = fi.simulate(design, repr(float(c)), [float(y0), 0, math.pi / 2], t_final=2.0,
                          gains=[2, 6, 4], controller="predictive", engine="python")
        assert abs(final - run.metrics["final_error"]) < 1e-9
        assert run.metrics["final_error"] > 1e-4          # (still moving: not trivially 0)


def test_the_tangent_prints_the_models_constant_entries_as_numbers():
    """The pendulum's rhs_tangent: 9 of its 12 entries are numbers in the model (x1' = x2,
    x3' = u), and the printed tangent keeps a variable for the other 3 only."""
    from flatinput.program import python_source
    from flatinput.program.tangent import plan_tangent
    from flatinput.symbolic.kernels import tangent_constants
    constants = tangent_constants(cached_design("pendulum").system)
    assert sum(c is not None for c in constants) == 9
    text = python_source([plan_tangent(3, 2, constants)])
    assert {f"f0_{i}" for i in range(12) if f"f0_{i} " in text or f"f0_{i}," in text} == {
        "f0_4", "f0_6", "f0_7"}
