"""Where a reference meets the compensator's singular set (symbolic/crossings.py)."""

import math

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.engines.references import as_reference
from flatinput.symbolic.crossings import (CrossingEquation, crossing_equation, crossing_times,
                                          crossing_warnings, has_real_input)

from conftest import cached_design


@pytest.mark.parametrize("A", [0.2, 0.4, 0.8])
@pytest.mark.parametrize("w", [0.3, 0.7, 1.5])
def test_the_pendulum_sines_without_an_exact_trajectory_are_named(A, w):
    """Worked by hand: along y = A sin(w t), with x1 = y, x2 = y', y'' = x1 u^2 - cos x3
    and x3' = u, at a zero of y (x1 = 0, so cos x3 = -y'' = 0 and sin x3 = 1) the
    derivative y''' = u sin x3 + x2 u^2 + 2 x1 u u' reads A w u^2 + u + A w^3 = 0 (up to
    the crossing's sign): a real u exists only where 1 - 4 A^2 w^4 >= 0."""
    warnings = crossing_warnings(cached_design("pendulum"), as_reference(f"{A}*sin({w}*t)"),
                                 20.0)
    exact = 1 - 4 * A * A * w ** 4 >= 0
    assert (warnings == []) == exact
    if not exact:
        # the zeros of the sine in [0, 20], each without a real input
        zeros = math.floor(20.0 * w / math.pi) + 1
        assert warnings[0].startswith("y* has no exact trajectory: at t = 0 s (and "
                                      f"{zeros - 1} more of the {zeros} such instants")
        assert "y_0 = 0" in warnings[0] and "no real u_0" in warnings[0]


def test_a_crossing_between_samples_is_found_where_it_is():
    design = cached_design("pendulum")
    times = crossing_times(crossing_equation(design), as_reference("0.4*sin(1.5*t + 0.3)"), 5.0)
    expected = [(k * math.pi - 0.3) / 1.5 for k in (1, 2)]
    assert np.allclose(times, expected, atol=1e-9)
    warning, = crossing_warnings(design, as_reference("0.4*sin(1.5*t + 0.3)"), 5.0)
    assert "at t = 1.894 s" in warning and "-0.6*u_0**2 + u_0 - 1.35 = 0" in warning


@pytest.mark.parametrize("expression", ["0.5 + 0.2*sin(t)", "0", "0.3", "0.2*sin(1.5*t)"])
def test_references_the_compensator_passes_get_no_warning(expression):
    """An offset sine never meets y = 0; y* = 0 rests on it (u = 0 solves it there);
    0.2 sin(1.5 t) crosses it with 2 A w^2 = 0.9 <= 1."""
    assert crossing_warnings(cached_design("pendulum"), as_reference(expression), 20.0) == []


@pytest.mark.parametrize("name", ["linear3", "examples/models/maglev.yaml"])
def test_a_design_without_such_a_factor_has_no_crossing_equation(name):
    """linear3's coefficient of u_1 is a constant; the maglev has m = 0."""
    assert crossing_equation(fi.design(fi.load_model(name))) is None


def test_an_equation_not_polynomial_in_the_input_is_scanned():
    y, u = sp.symbols("y_0 u_0")
    equation = CrossingEquation((y,), y, sp.exp(u) + y, (y,), u, values=None)
    assert has_real_input(equation, [1.0]) is False        # exp(u) = -1
    assert has_real_input(equation, [-2.0]) is True        # u = ln 2
    assert has_real_input(CrossingEquation((y,), y, sp.sqrt(y) + u, (y,), u, values=None),
                          [-1.0]) is None                  # not real there


def test_simulate_says_it_where_the_reference_has_no_exact_trajectory():
    design = cached_design("pendulum")
    kw = dict(t_final=4.0, gains=[2, 6, 4], controller="feedback")
    hard = fi.simulate(design, "0.4*sin(1.5*t)", [0, 0.6, math.pi / 2], **kw)
    easy = fi.simulate(design, "0.2*sin(1.5*t)", [0, 0.3, math.pi / 2], **kw)
    assert any(w.startswith("y* has no exact trajectory") for w in hard.warnings)
    assert not any(w.startswith("y* has no exact trajectory") for w in easy.warnings)


def test_nmpc_is_told_too():
    """The limit is the reference's: a law that does not run the internal dynamics (NMPC,
    whose runs get no internal-dynamics warnings) is told it as well."""
    pytest.importorskip("casadi")
    run = fi.simulate(cached_design("pendulum"), "0.4*sin(1.5*t)", [0, 0.6, math.pi / 2],
                      t_final=1.0, controller="nmpc")
    assert [w for w in run.warnings if w.startswith("y* has no exact trajectory: at t = 0 s")]


def test_a_predictive_sweep_is_told_too():
    """The sweep says what simulate says, for a law that plans as well."""
    table = fi.sweep(cached_design("pendulum"), "0.4*sin(1.5*t)", ["e", "0.6", "pi/2"],
                     values={"e": [0.0]}, t_final=0.3, controller="predictive", engine="python")
    assert any("y* has no exact trajectory" in text for text in table.warnings)
