"""The sampled-data law (issue 23): u[k] from the nominal model's prediction over
the hold, against the continuous law in the same sampled loop."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.laws.sampled import sampled_order
from flatinput.cli import main
from flatinput.engines.codegen import numba_available
from flatinput.program.sampled import reconstruction, sampled_coefficients
from flatinput.symbolic.kernels import numeric_model

from conftest import cached_design

MODELS = Path(__file__).resolve().parent.parent / "examples" / "models"

#: Khalil's magnetic suspension on the shared examples' sine (r = n = 3, m = 0).
MAGLEV = dict(reference="0.05 + 0.01*sin(t)", x0=[0.05, 0, 6.2642], poles=[-5, -5, -5],
              u_init=6.2642, t_final=10, dt=0.01, h=0.001)
#: Khalil's field-controlled DC motor (r = 2, m = 1).
MOTOR = dict(reference="10 + sin(0.5*t)", x0=[1.12702, 8.87298, 10], poles=[-2, -2, -2],
             u_init=2.25403, t_final=20, dt=0.01, h=0.001)


def design_of(name: str):
    return cached_design(str(MODELS / f"{name}.yaml"))


def settled(design, controller: str, settings: dict, scale: int = 1, **extra) -> float:
    run = dict(settings, dt=settings["dt"] / scale, h=settings["h"] / scale, **extra)
    result = fi.simulate(design, controller=controller, **run)
    assert result.status == "ok", result.message
    return result.metrics["rms_error_settled"]


def test_the_hold_costs_maglev_its_accuracy_and_the_sampled_law_wins_it_back():
    """The continuous law's error halves with dt (first order); the sampled law's
    falls by at least 4 (second order or better) and is 1e4 times smaller."""
    d = design_of("maglev")
    held = [settled(d, "feedback", MAGLEV, s) for s in (1, 2)]
    sampled = [settled(d, "sampled", MAGLEV, s) for s in (1, 2)]
    assert 1.5 < held[0] / held[1] < 3
    assert sampled[0] / sampled[1] > 4
    assert sampled[0] < 1e-6 < 1e-3 < held[0]


def test_the_recorded_run_obeys_the_sampled_equation():
    """An independent check of what the law solves, from the simulator's recorded
    trajectory alone: with sigma = E_2 + 10 E_1 + 25 E_0 (poles -5, -5, -5: the filter
    (s + 5)^2 and mu = exp(-5 dt)) at every recorded step, and beta, sigma's mean over
    the period less the mean of its ends, by Simpson's composite rule over the ten
    recorded steps, sigma_{k+1} + beta_k = mu (sigma_k + beta_{k-1}) at every sample
    (the plant is the nominal model, integrated at the prediction's step)."""
    d = design_of("maglev")
    run = dict(MAGLEV, t_final=1.0)
    result = fi.simulate(d, controller="sampled", **run)
    model = numeric_model(d)
    reference = fi.ExpressionReference(run["reference"])
    every, dt, mu = 10, run["dt"], math.exp(-5 * run["dt"])

    def sigma(i):
        errors = np.subtract(model.phi_lower(*result.x[i]),
                             reference.derivatives(result.t[i], 3)[:3])
        return errors @ [25.0, 10.0, 1.0]

    beta_before, residuals = 0.0, []
    for k in range(round(run["t_final"] / dt)):
        values = [sigma(k * every + j) for j in range(every + 1)]
        start, end = values[0], values[-1]
        mean = (start + end + sum((4 if j % 2 else 2) * values[j] for j in range(1, every))
                ) / (3 * every)
        beta = mean - (start + end) / 2
        residuals.append(end + beta - mu * (start + beta_before))
        beta_before = beta
    assert max(map(abs, residuals)) < 1e-9 * max(1.0, abs(sigma(0)))
    assert abs(sigma(0)) > 1e-3          # (the run starts off the reference: not trivial)


def test_a_relative_degree_two_plant_with_an_internal_state():
    """m = 1: the compensator's part of the outputs reads the held inputs as period
    averages (read as is, the held input leaves 1.3e-3, first order: measured); the
    fourth-order reading, the default where the relative degree is regular on the
    domain as here, gains another factor of 100 on the second-order one."""
    d = design_of("dcmotor_field")
    assert d.relative_degree_singular_set.on_domain == "nonzero"
    held, default = settled(d, "feedback", MOTOR), settled(d, "sampled", MOTOR)
    second = settled(d, "sampled", MOTOR, controller_options={"order": 2})
    assert second < held / 100 and default < 1e-7 and default < second / 10


def test_the_fourth_order_reading_beats_the_third_on_slotine_and_lis_example():
    """The default reading where the relative degree is regular is of order 4: on
    Slotine & Li's example (r = 2, m = 1, dt = 0.05) it settles to 5.5e-7 against
    the third order's 1.2e-6 (measured; NMPC in the same loop 7.2e-8)."""
    d = design_of("slotine_io3")
    run = dict(reference="0.2*sin(t)", x0=[0, 0, 0], poles=[-2, -2, -2], t_final=20,
               dt=0.05, h=0.005)
    assert sampled_order(d, {"order": "auto"}) == 4
    default = settled(d, "sampled", run)
    third = settled(d, "sampled", run, controller_options={"order": 3})
    assert default < third / 2 and default < 7.2e-7


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_kernel_runs_the_same_step():
    d = design_of("maglev")
    run = dict(MAGLEV, t_final=2.0)
    python = fi.simulate(d, controller="sampled", engine="python", **run)
    kernel = fi.simulate(d, controller="sampled", engine="numba", **run)
    assert python.status == kernel.status == "ok"
    assert np.max(np.abs(python.u - kernel.u)) < 1e-9
    assert np.max(np.abs(python.x - kernel.x)) < 1e-9


def test_a_non_affine_input():
    """Ge, Hang & Zhang's example: x2' has 0.15 u^3 and sin(0.1 u) (the compensator's
    equation is solved by Newton, the sampled one by the secant); the continuous law
    ends 4.0e-3 away from sin(t), NMPC 1.1e-5 (benchmarks/sampled.py)."""
    d = design_of("ge_hang_zhang")
    run = dict(reference="sin(t)", x0=[0, 1], poles=[-2, -2], t_final=20, dt=0.05, h=0.005)
    held, sampled = settled(d, "feedback", run), settled(d, "sampled", run)
    assert held > 3e-3 and sampled < 1e-5


def test_the_seed_example_keeps_its_compensator(pendulum):
    """The pendulum (m = 1, relative degree singular at u = 0): the law keeps the
    n-th order error dynamics and the compensator.  Read as averages to second
    order (the default where the relative degree is singular, as here) the held inputs track the seed sine 2000 times closer than
    the continuous law; to third order the equation has no root near the
    compensator's answer in some steps of the transient, where that answer is
    taken and counted, never hidden."""
    seed = ("0.5*sin(0.5*t)", [0, 0.25, math.pi / 2], 20.0)
    held = fi.simulate(pendulum, *seed, gains=[2, 6, 4], controller="feedback")
    second = fi.simulate(pendulum, *seed, gains=[2, 6, 4], controller="sampled")
    third = fi.simulate(pendulum, *seed, gains=[2, 6, 4], controller="sampled",
                        controller_options={"order": 3})
    assert held.status == second.status == third.status == "ok"
    assert second.metrics["rms_error_settled"] < held.metrics["rms_error_settled"] / 1000
    assert second.metrics["degraded_steps"] == 0
    assert third.metrics["rms_error_settled"] < held.metrics["rms_error_settled"]
    assert third.metrics["degraded_steps"] > 0


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_a_compiled_sweep_reads_the_inputs_to_fourth_order_as_the_python_engine():
    """The DC motor (relative degree regular: the fourth-order reading, three inputs
    older than the history): a compiled sweep's row is the Python engine's run."""
    d = design_of("dcmotor_field")
    run = dict(MOTOR, t_final=5.0)
    single = fi.simulate(d, controller="sampled", engine="python", **run)
    table = fi.sweep(d, "10 + A*sin(0.5*t)", [str(v) for v in run["x0"]], values={"A": [1.0]},
                     t_final=5.0, dt=run["dt"], h=run["h"], poles=run["poles"],
                     u_init=run["u_init"], controller="sampled", engine="numba")
    assert sampled_order(d, {}) == 4 and table["status"][0] == "ok"
    for metric in ("final_error", "max_error", "rms_error", "max_abs_u"):
        assert table[metric][0] == pytest.approx(single.metrics[metric], rel=1e-9), metric


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_kernel_runs_the_same_step_with_a_compensator(pendulum):
    """(After 7.5 s of the seed sine, rounding differences between the engines'
    math libraries meet the third-order reading's alternating mode (the class's
    docstring), and the runs part at 1e-12, growing to 8e-8 by 10 s.)"""
    seed = ("0.5*sin(0.5*t)", [0, 0.25, math.pi / 2], 7.0)
    run = dict(gains=[2, 6, 4], controller="sampled", controller_options={"order": 3})
    python = fi.simulate(pendulum, *seed, **run)
    kernel = fi.simulate(pendulum, *seed, engine="numba", **run)
    assert python.metrics["degraded_steps"] == kernel.metrics["degraded_steps"] > 0
    assert np.max(np.abs(python.u - kernel.u)) < 1e-9
    assert np.max(np.abs(python.x - kernel.x)) < 1e-9


def test_the_poles_it_follows():
    # (s + 2)^3: sigma's filter (s + 2)^2 and mu = exp(-2 dt) (the triple root comes
    # back split by ~1e-5)
    assert sampled_coefficients([8, 12, 6], 0.1) == pytest.approx((4, 4, math.exp(-0.2)),
                                                                  rel=1e-4)
    # s^3 + 4 s^2 + 6 s + 2 (the seed's gains): -0.456 is sigma's, the pair c's
    c0, c1, mu = sampled_coefficients([2, 6, 4], 0.1)
    assert (c0, c1) == pytest.approx((1.7718445 ** 2 + 1.1151425 ** 2, 2 * 1.7718445))
    assert mu == pytest.approx(math.exp(-0.1 * 0.4563110), abs=1e-7)
    with pytest.raises(fi.OptionError, match="a real pole"):
        sampled_coefficients([2, 2], 0.1)          # -1 +- 1j: no real one
    with pytest.raises(fi.OptionError, match="stable"):
        sampled_coefficients([-1], 0.1)


def test_the_input_is_read_as_period_averages():
    """The reconstruction is exact for a polynomial input of degree m + 1: its
    averages over the last m + 2 periods give its value and derivatives."""
    for m in (1, 2, 3):
        coefficients = np.arange(1.0, m + 3)            # u(t) = 1 + 2 t + 3 t^2 + ...
        u = np.polynomial.Polynomial(coefficients)
        averages = [u.integ()(1 - c) - u.integ()(-c) for c in range(m + 2)]
        for at in (1.0, 0.5):
            got = reconstruction(m, at) @ averages
            assert got == pytest.approx([u.deriv(j)(at) for j in range(m)], rel=1e-10)


@pytest.mark.parametrize("options, needle", [
    ({"substeps": 3}, "even whole number"), ({"substeps": 0}, "even whole number"),
    ({"order": 5}, "order must be 2, 3 or 4 (or auto)"),
    ({"horizon": 5}, "unknown sampled option(s) horizon")])
def test_bad_options_are_named(pendulum, options, needle):
    with pytest.raises(fi.OptionError) as error:
        fi.simulate(pendulum, "0.2", [0, 0, 1.5], 0.5, controller="sampled",
                    controller_options=options)
    assert needle in str(error.value)


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_simulate_on_the_command_line_with_either_engine(tmp_path):
    model = str(MODELS / "maglev.yaml")
    args = ["simulate", model, "--reference", MAGLEV["reference"], "--x0", "0.05,0,6.2642",
            "--poles=-5,-5,-5", "--u-init", "6.2642", "--t-final", "2", "--dt", "0.01",
            "--h", "0.001", "--controller", "sampled"]
    runs = {}
    for engine in ("python", "numba"):
        out = tmp_path / f"{engine}.json"
        assert main([*args, "--engine", engine, "--json", str(out)]) == 0
        runs[engine] = json.loads(out.read_text())
    assert runs["python"]["status"] == runs["numba"]["status"] == "ok"
    assert np.max(np.abs(np.subtract(runs["python"]["u"], runs["numba"]["u"]))) < 1e-9


def test_the_default_is_the_sampled_law_where_the_relative_degree_is_regular(pendulum):
    """``auto``: maglev (regular) runs the sampled law, to its accuracy, and says so;
    the pendulum (singular at u = 0) the predictive law, and so does a regular plant
    whose poles have no real one (the sampled law needs one); the ball and beam, whose
    det Q also vanishes on the domain, the continuous law; a law's options need the
    law named."""
    from flatinput.errors import OptionError
    from flatinput.laws.registry import default_controller
    maglev, tanks = design_of("maglev"), design_of("twotank")
    run = fi.simulate(maglev, **MAGLEV)
    assert run.settings["controller"] == "sampled"
    assert run.metrics["rms_error_settled"] == settled(maglev, "sampled", MAGLEV) < 1e-6
    assert default_controller(pendulum, [2, 6, 4]) == "predictive"
    seed = fi.simulate(pendulum, "0.3", [0.2, 0, math.pi / 2], 4.0, gains=[2, 6, 4])
    assert seed.settings["controller"] == "predictive" and seed.status == "ok"
    assert default_controller(tanks, [2.0, 3.0]) == "sampled"         # poles -1, -2
    assert default_controller(tanks, [2.0, 2.0]) == "predictive"      # poles -1 +- 1j
    assert default_controller(cached_design("ballbeam"), [1, 4, 6, 4]) == "feedback"
    with pytest.raises(OptionError, match="name it") as error:
        fi.simulate(maglev, controller_options={"substeps": 4}, **MAGLEV)
    assert error.value.field == "controller_options"


def test_the_default_on_a_model_of_ones_own():
    """A Duffing oscillator written in Python (x1'' = -0.3 x1' - x1 - 0.5 x1^3 + u, y =
    x1), not a built-in: the default runs the sampled law, and at dt = 0.1 it settles
    on sin t over 200 times closer than the continuous law (1.1e-5 against 2.3e-3;
    NMPC in the same loop: 2.5e-6)."""
    duffing = fi.design(fi.System(["x1", "x2"], "u", "x1",
                                  ["x2", "-0.3*x2 - x1 - 0.5*x1**3 + u"], name="duffing"))
    runs = {law: fi.simulate(duffing, "sin(t)", [0, 0], 20.0, poles=[-2, -3], controller=law)
            for law in ("auto", "feedback")}
    assert runs["auto"].settings["controller"] == "sampled"
    assert all(run.status == "ok" and run.tracked for run in runs.values())
    errors = {law: run.metrics["rms_error_settled"] for law, run in runs.items()}
    assert errors["auto"] < 2e-5 and errors["feedback"] > 200 * errors["auto"]


def test_the_default_comparison_shows_the_default_law(pendulum):
    """compare's default set, on a design: the sampled law first on a regular plant (the
    law a run naming none runs there), without ``paper`` where m != 1 (maglev, m = 0,
    failed at once before); the predictive law first on the pendulum; a set the user
    names is left as it is."""
    from flatinput.studies.compare import DEFAULT_CONTROLLERS, default_set, parse_controller
    maglev, motor = design_of("maglev"), design_of("dcmotor_field")
    assert default_set(motor, DEFAULT_CONTROLLERS) == ["sampled", *DEFAULT_CONTROLLERS]
    assert default_set(maglev, DEFAULT_CONTROLLERS) == [
        "sampled", *(spec for spec in DEFAULT_CONTROLLERS if spec != "feedback:paper")]
    assert default_set(pendulum, DEFAULT_CONTROLLERS) == ["predictive", *DEFAULT_CONTROLLERS]
    assert default_set(maglev, ["nmpc"]) == ["nmpc"]
    assert parse_controller("auto") == {"controller": "auto"}     # compare takes it too
