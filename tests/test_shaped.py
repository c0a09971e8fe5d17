"""The shaped feedback controller: a short rollout search over the demand, on the
flat-input law (issue 11; benchmarks/shaped.py measures the grids)."""

import math

import numpy as np
import pytest

import flatinput as fi
from flatinput.cli import main
from flatinput.laws.controllers import refinement_steps
from flatinput.studies.reproduce import grid_success, public_grid
from flatinput.engines.codegen import numba_available
from flatinput import sweep

from conftest import cached_design

#: The public-grid sine A=0.4, w=1.5, exactly as the grid starts it.
CASE = next(c for c in public_grid() if c.label == "A=0.4, w=1.5")
SINE = (CASE.reference, list(CASE.x0))


def test_it_tracks_a_sine_the_plain_law_loses():
    d = cached_design("pendulum")
    kw = dict(gains=[2, 6, 4], compensator="lookahead")
    plain = fi.simulate(d, *SINE, 20.0, controller="feedback", **kw)
    shaped = fi.simulate(d, *SINE, 20.0, controller="shaped", **kw)
    assert plain.status == "ok" and not plain.tracked
    assert plain.metrics["rms_error_settled"] > 0.5
    assert grid_success(CASE, shaped)          # DESIGN.md's: settled RMS < 0.05
    assert shaped.metrics["rms_error_settled"] < 0.05
    assert shaped.metrics["step_time_median"] > 0        # the search is timed per step


def test_a_hold_the_plain_law_misses_settles():
    """y* = 0.25 from y0 = 0.6: lookahead ends 0.0106 away (above DESIGN.md's 1e-2)."""
    d = cached_design("pendulum")
    kw = dict(gains=[2, 6, 4], compensator="lookahead")
    plain = fi.simulate(d, "0.25", [0.6, 0.0, math.pi / 2], 20.0, controller="feedback", **kw)
    shaped = fi.simulate(d, "0.25", [0.6, 0.0, math.pi / 2], 20.0, controller="shaped", **kw)
    assert plain.status == "ok" and plain.metrics["final_error"] > 1e-2
    assert shaped.status == "ok" and shaped.metrics["final_error"] < 1e-4


@pytest.mark.parametrize("options, needle", [
    ({"horizon": 0}, "horizon must be a number in [1, 1000]"),
    ({"horizon": 2.5}, "horizon must be a whole number"),
    ({"delta": -1}, "delta must be a number"),
    ({"substeps": 1e9}, "substeps must be a number in [1, 100]"),
    ({"refine": 1.5}, "refine must be a whole number"),
    ({"refine": -1}, "refine must be a number in [0, 30]"),
    ({"speed": 1}, "unknown shaped option(s) speed")])
def test_bad_options_are_named(options, needle):
    d = cached_design("pendulum")
    with pytest.raises(fi.OptionError) as error:
        fi.simulate(d, *SINE, 1.0, controller="shaped", controller_options=options)
    assert needle in str(error.value)


def test_it_runs_from_the_command_line_and_in_sweeps(capsys):
    assert main(["simulate", "pendulum", "--reference", "0.2*sin(0.3*t)", "--x0",
                 "0,0.06,pi/2", "--t-final", "2", "--controller", "shaped",
                 "--controller-options", "horizon=5", "--gains", "2,6,4"]) == 0
    assert "status: ok" in capsys.readouterr().out
    d = cached_design("pendulum")
    table = sweep(d, "c", ["0.1", "0", "pi/2"], values={"c": [0.1, 0.2]}, t_final=1.0,
                  controller="shaped", controller_options={"horizon": 3}, engine="python")
    assert list(table["status"]) == ["ok", "ok"] and "step_time_median" in table


@pytest.mark.skipif(not numba_available(), reason="numba not installed")
@pytest.mark.parametrize("reference, x0, options", [
    ("0.25", [0.6, 0.0, math.pi / 2], {}),                # the hold the plain law misses
    ("0.2*sin(0.3*t)", [0.0, 0.06, math.pi / 2], {}),
    ("0.2*sin(0.3*t)", [0.0, 0.06, math.pi / 2], {"refine": 3}),
    ("0.2*sin(0.3*t)", [0.0, 0.06, math.pi / 2], {"delta": 0})])   # no offsets, no steps
def test_the_compiled_kernel_runs_the_same_search(reference, x0, options):
    """engine="numba" prints the search into the kernel: the same inputs as the
    reference simulator (where no choice is near a tie, as on these runs)."""
    d = cached_design("pendulum")
    kw = dict(gains=[2, 6, 4], compensator="lookahead", controller="shaped",
              controller_options=options)
    python = fi.simulate(d, reference, x0, 20.0, **kw)
    compiled = fi.simulate(d, reference, x0, 20.0, engine="numba", **kw)
    assert compiled.status == python.status == "ok"
    np.testing.assert_allclose(compiled.u, python.u, rtol=1e-8, atol=1e-10)
    assert compiled.metrics["final_error"] == pytest.approx(python.metrics["final_error"],
                                                            rel=1e-6, abs=1e-12)


@pytest.mark.skipif(not numba_available(), reason="numba not installed")
def test_a_shaped_sweep_runs_compiled_and_tracks_what_the_simulator_tracks():
    """The grid sine the plain law loses, swept on the kernel (the default engine for
    shaped where numba is installed); a chaotic case, so the verdicts are compared."""
    d = cached_design("pendulum")
    table = sweep(d, "A*sin(1.5*t)", ["0", "A*1.5", "pi/2"], values={"A": [0.4]},
                  t_final=20.0, gains=[2, 6, 4], compensator="lookahead", controller="shaped")
    assert "step_time_median" not in table          # the kernel times no single step
    assert list(table["status"]) == ["ok"] and table["rms_error_settled"][0] < 0.05



@pytest.mark.skipif(not numba_available(), reason="numba not installed")
def test_the_compass_polls_make_a_hard_sine_robust_to_its_start():
    """A=0.4, w=1.5 from x1(0) = e: with the search's offsets alone (refine=0, the
    search before the compass polls) some of these starts settle above DESIGN.md's
    0.05; with the defaults (the last winner tried first, then up to two polls around
    the winner) every start tracks (settled RMS 0.008 to 0.022 measured; the search is
    sensitive to rounding: the step program's RK4 moved one start from 0.019 to 0.022;
    benchmarks/shaped_robustness.py measures more)."""
    d = cached_design("pendulum")
    starts = {"e": [-1e-4, -1e-6, 0.0, 1e-6, 1e-4]}
    kw = dict(t_final=20.0, gains=[2, 6, 4], compensator="lookahead", controller="shaped",
              engine="numba")
    rms = {str(options): np.asarray(sweep(d, "0.4*sin(1.5*t)", ["e", "0.6", "pi/2"],
                                          values=starts, controller_options=options, **kw)
                                    ["rms_error_settled"])
           for options in ({"refine": 0}, {})}
    assert (rms[str({"refine": 0})] > 0.05).any()
    assert (rms["{}"] < 0.05).all()


def test_the_compass_steps_halve_and_vanish_without_offsets():
    assert refinement_steps(1.0, 2) == (0.5, 0.25)
    assert refinement_steps(2.0, 1) == (1.0,)
    assert refinement_steps(0.0, 3) == () and refinement_steps(1.0, 0) == ()


def test_an_implicit_compensator_holds_the_gains_of_the_shaped_law():
    """The implicit equation contains the feedback law; the shaped law is feedback, so
    its compensator holds the gains (it was built with zeros, as for feedforward, which
    made shaped:implicit_lookahead the same controller as shaped:lookahead)."""
    d = cached_design("pendulum")
    kw = dict(gains=[2, 6, 4], controller="shaped")
    x0 = [0.3, 0.0, math.pi / 2]
    implicit = fi.simulate(d, "0.25", x0, 0.3, compensator="implicit_lookahead", **kw)
    plain = fi.simulate(d, "0.25", x0, 0.3, compensator="lookahead", **kw)
    assert implicit.u[0] != pytest.approx(plain.u[0], rel=1e-6)


def test_the_far_root_is_tried_only_near_the_boundary():
    """root_margin: inside a rollout the far root is predicted only where the nearest
    ends within it of the boundary; a huge one always predicts it.  On the public sine
    A=0.4, w=1.5 both track, and the choices differ."""
    d = cached_design("pendulum")
    runs = {margin: fi.simulate(d, *SINE, 20.0, gains=[2, 6, 4], compensator="lookahead",
                                controller="shaped",
                                controller_options={"root_margin": margin})
            for margin in (0.5, 1e300)}
    assert all(grid_success(CASE, r) for r in runs.values())
    assert not (runs[0.5].u == runs[1e300].u).all()


def test_the_search_takes_a_newton_solved_compensator_through_its_step():
    """A compensator that prints nothing (its equation solved by Newton) plugs into the
    printed search as Python callables, and chooses what the polynomial one chooses."""
    import math
    from flatinput.laws.compensators import StrictCompensator
    from flatinput.laws.controllers import ShapedFeedbackController
    from flatinput.symbolic.kernels import numeric_model
    from flatinput.engines.references import as_reference
    model = numeric_model(cached_design("pendulum"))
    reference, x = as_reference("0.3"), [0.2, 0.0, math.pi / 2]
    chosen = {}
    for solver in ("auto", "newton"):
        comp = StrictCompensator(model, 0.1, solver=solver)
        law = ShapedFeedbackController(model, comp, [2, 6, 4], 0.0, x0=x)
        law.preview(reference)
        chosen[comp.solution] = law.step(0.0, x, reference.derivatives(0.0, 3))[0]
    assert chosen["newton"].ok and chosen["polynomial"].ok
    assert chosen["newton"].u == pytest.approx(chosen["polynomial"].u, rel=1e-12)
