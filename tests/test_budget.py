"""Time budgets: a step that runs out falls back, a whole derivation that runs out
stops with one line, and deadlines nest without swallowing each other."""

import signal
import time

import pytest

from flatinput.support import budget
from flatinput.support.budget import OutOfTime, deadline, within


def _spin():
    while True:
        pass


def test_a_step_past_its_budget_reports_it_did_not_finish():
    start = time.perf_counter()
    assert within(0.2, _spin) == (False, None)
    assert time.perf_counter() - start < 5
    assert within(1.0, lambda: 42) == (True, 42)
    assert budget._stack == [] and signal.getsignal(signal.SIGPROF) in (signal.SIG_DFL, None)


def test_an_outer_deadline_is_not_swallowed_by_an_inner_fallback():
    with pytest.raises(OutOfTime, match="the outer work did not finish within 0.3 s"):
        with deadline(0.3, "the outer work"):
            within(30.0, _spin)          # the inner budget is longer: the outer one fires
    assert budget._stack == []


def test_an_inner_deadline_never_extends_an_outer_one():
    start = time.perf_counter()
    with pytest.raises(OutOfTime):
        with deadline(0.3, "outer"):
            with deadline(60.0, "inner"):
                _spin()
    assert time.perf_counter() - start < 5


def test_work_that_swallows_the_deadline_is_stopped_all_the_same():
    """Library code catching every Exception and carrying on (as SymPy does in places;
    a CI run hung 15 minutes in a solve that had swallowed it) gets it again."""
    swallowed = []

    def stubborn():
        while True:
            try:
                _spin()
            except OutOfTime:
                swallowed.append(time.perf_counter())
                if len(swallowed) == 3:
                    raise

    start = time.perf_counter()
    assert within(0.2, stubborn) == (False, None)
    assert len(swallowed) == 3 and time.perf_counter() - start < 5
    assert budget._stack == []


def test_no_budget_means_no_deadline():
    with deadline(0, "unbounded"):
        time.sleep(0.05)
    with deadline(None, "unbounded"):
        pass


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "abc", ""])
def test_bad_budgets_are_refused(value):
    with pytest.raises(budget.FlatInputError, match="seconds"):
        budget.check_seconds(value, "--time-budget")


def test_the_environment_sets_the_symbolic_budget(monkeypatch):
    monkeypatch.setenv("FLATINPUT_TIME_BUDGET", "7")
    assert budget.symbolic_seconds() == 7.0
    with budget.symbolic_budget(3.0):
        assert budget.symbolic_seconds() == 3.0
    assert budget.symbolic_seconds() == 7.0
    monkeypatch.delenv("FLATINPUT_TIME_BUDGET")
    assert budget.symbolic_seconds() == budget.DESIGN_SECONDS


def test_a_slow_solve_falls_back_to_the_numeric_inverse(monkeypatch):
    """sin(sin(...(x3))) keeps sympy.solve busy for minutes: past the step budget,
    the design goes on with its numeric phi^-1 and says why."""
    import flatinput as fi
    from flatinput.symbolic import inversion
    monkeypatch.setattr(inversion, "SOLVE_SECONDS", 0.5)
    nested = "x3"
    for _ in range(10):
        nested = f"sin({nested})"
    system = fi.System(["x1", "x2", "x3"], "u", "x1", ["x2", nested, "u"])
    d = fi.design(system)
    assert d.ocf_inverse is None and "did not finish within 0.5 s" in d.ocf_inverse_reason
    assert d.ocf_inverse_numeric([0.1, 0.2, 0.3]) is not None


def test_failing_exceptions_count_as_not_finished_but_an_outer_deadline_still_raises():
    def broken():
        raise ValueError("simplify gave up")
    assert within(1.0, broken, failing=(ValueError,)) == (False, None)
    with pytest.raises(ValueError):
        within(1.0, broken)
    with pytest.raises(OutOfTime, match="outer"):
        with deadline(0.3, "outer"):
            within(30.0, _spin, failing=(Exception,))   # OutOfTime is an Exception too


def test_the_budget_counts_cpu_time_not_waiting():
    """A block that waits (a loaded machine's other work, I/O) spends no budget: the
    deadline counts the process's CPU time."""
    start = time.perf_counter()
    with deadline(0.2, "waiting"):
        time.sleep(0.5)                 # 0.5 s on the wall, no CPU: no OutOfTime
    assert time.perf_counter() - start >= 0.5
    with pytest.raises(OutOfTime):
        with deadline(0.2, "spinning"):
            _spin()
