"""References: derivatives, smoothness, refusals."""

import numpy as np
import pytest

import flatinput as fi
from flatinput.errors import ExpressionError, OptionError
from flatinput.engines.references import Constant, Segments, Sinusoid, Transition, as_reference


def _finite_difference(reference, t, order, eps=1e-5):
    plus, minus = reference.derivatives(t + eps, order), reference.derivatives(t - eps, order)
    return (plus - minus)[:-1] / (2 * eps)


@pytest.mark.parametrize("reference", [
    as_reference("0.5*sin(0.5*t) + exp(-t)"), Sinusoid(0.4, 0.7, 0.3, 0.1),
    Transition(-0.5, 0.5, t0=1.0, duration=3.0, smoothness=4), Constant(0.3),
])
def test_derivatives_by_finite_differences(reference):
    for t in (0.3, 1.7, 2.9):
        values = reference.derivatives(t, 4)
        np.testing.assert_allclose(values[1:], _finite_difference(reference, t, 4),
                                   rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("reference", [
    as_reference("0.5*sin(0.5*t) + exp(-t)"), as_reference("2 + 0*t"), as_reference("t**3"),
    Sinusoid(0.4, 0.7, 0.3, 0.1), Constant(0.3),
    Transition(-0.5, 0.5, t0=1.0, duration=3.0, smoothness=4)])
def test_samples_are_the_derivatives_at_each_time(reference):
    """A whole run's rows at once (the crossing search's 4,001) are the derivatives one
    by one, constant derivatives included: to rounding (NumPy's exp and powers are not
    always the math module's to the last bit)."""
    times = np.linspace(0.0, 20.0, 401)
    rows = reference.samples(times, 3)
    assert rows.shape == (401, 4)
    np.testing.assert_allclose(rows, [reference.derivatives(t, 3) for t in times],
                               rtol=1e-14, atol=1e-15)


def test_samples_where_a_derivative_is_not_finite_say_so_as_one_by_one():
    reference = as_reference("sqrt(1 - t)")
    np.testing.assert_array_equal(reference.samples(np.array([0.0, 0.5]), 1),
                                  [reference.derivatives(t, 1) for t in (0.0, 0.5)])
    with pytest.raises(OptionError, match="cannot evaluate at t = 2"):
        reference.samples(np.array([0.0, 2.0]), 1)


def test_transition_is_rest_to_rest():
    tr = Transition(1.0, 3.0, t0=2.0, duration=4.0, smoothness=3)
    np.testing.assert_allclose(tr.derivatives(2.0, 3), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tr.derivatives(6.0, 3), [3, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tr.derivatives(4.0, 0), [2.0])
    with pytest.raises(OptionError, match="only 3 times"):
        tr.require(4)


def test_segments_continuity_checked():
    smooth = Segments([(0.0, Constant(0.0)), (1.0, Transition(0.0, 1.0, 1.0, 2.0, 3)),
                       (3.0, Constant(1.0))])
    assert smooth.require(3) is smooth
    assert smooth(2.0) == pytest.approx(0.5)
    jump = Segments([(0.0, Constant(0.0)), (1.0, Constant(1.0))])
    with pytest.raises(OptionError, match="derivative 0 jumps"):
        jump.require(3)
    kink = Segments([(0.0, Constant(0.0)), (1.0, as_reference("t - 1"))])
    with pytest.raises(OptionError, match="derivative 1 jumps"):
        kink.require(3)


def test_refusals():
    with pytest.raises(ExpressionError, match="unknown name 'x'"):
        as_reference("x*t")
    with pytest.raises(ExpressionError, match="dunder"):
        as_reference("__import__('os')")
    with pytest.raises(OptionError, match="duration must be positive"):
        Transition(0, 1, duration=0)
    # swept names are allowed when declared
    assert as_reference("a*t", {"a": 2.0}).derivatives(1.0, 1).tolist() == [2.0, 2.0]


def test_simulation_refuses_rough_reference():
    d = fi.design(fi.load_model("pendulum"))
    rough = Segments([(0.0, Constant(0.0)), (1.0, Transition(0.0, 0.2, 1.0, 1.0, 2))])
    with pytest.raises(OptionError, match="only 2 times"):
        fi.simulate(d, rough, [0, 0, 1.5], 2.0)
