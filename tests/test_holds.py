"""Does the sampled loop hold an equilibrium?  The probe of flatinput.engines.holds,
checked against the spectral radius of the loop's one-sample map, and its warnings in
simulate and sweep."""

from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.engines.holds import GROWTH, probe_hold
from flatinput.engines.references import Constant
from flatinput.engines.simulation import run_python
from flatinput.laws.spec import LoopSpec
from flatinput.sweeps.runner import sweep

MODELS = Path(__file__).resolve().parents[1] / "examples" / "models"
#: Khalil's magnetic suspension held at x1 = 0.05: x2 = 0, x3 = u = sqrt(2 m g (a + x1)^2
#: / (L0 a)) (worked from the model's x2 equation; R x3 = u from the x3 equation).
HELD = (0.05, 0.0, float(np.sqrt(2 * 0.1 * 9.81 * 0.1 ** 2 / (0.01 * 0.05))))


@pytest.fixture(scope="module")
def maglev():
    return fi.design(fi.load_model(MODELS / "maglev.yaml"))


def _radius(design, dt: float, poles) -> float:
    """The spectral radius of the feedback loop's one-sample map at HELD, by central
    differences of one-period runs.  With m = 0 the compensator is static: the state
    is the loop's whole state."""
    spec = LoopSpec.make(design, dt, dt, dt / 10, "feedback", poles=poles, u_init=HELD[2])

    def step(x):
        return np.asarray(run_python(spec, Constant(0.05), list(x)).x)[-1]
    scale = np.array([0.05, 1.0, 6.0])
    columns = [(step(HELD + 1e-6 * scale * e) - step(HELD - 1e-6 * scale * e)) / (2e-6 * scale @ e)
               for e in np.eye(3)]
    return float(max(abs(np.linalg.eigvals(np.column_stack(columns)))))


@pytest.mark.parametrize("poles, dt, radius", [((-1, -2, -3), 0.005, 1.0035),
                                               ((-1, -2, -3), 0.001, 0.9994),
                                               ((-1, -1, -1), 0.0025, 1.0036)])
def test_the_probe_agrees_with_the_loops_spectral_radius(maglev, poles, dt, radius):
    """Khalil's magnetic suspension under the continuous law: its sampled loop's
    radius (measured here by central differences, 1e-4 apart from the values given)
    is above 1 at dt = 0.005 for poles -1, -2, -3 and below at 0.001, where the
    designed exp(p dt) are all below 1.  The probe says the same.  It runs ten of the
    slowest time constants: with poles -1, -1, -1 at dt = 0.0025, 4,000 samples; in
    100 the offset grows only 5 times.  (A triple pole is left out at 0.001: its
    Jacobian's eigenvalues are too ill-conditioned for differences to decide.)"""
    assert _radius(maglev, dt, poles) == pytest.approx(radius, abs=1e-4)
    assert all(np.exp(np.array(poles) * dt) < 1)
    spec = LoopSpec.make(maglev, 1.0, dt, dt / 10, "feedback", poles=poles)
    probe = probe_hold(spec, 0.05, HELD, HELD[2], run_python)
    assert probe.samples == min(5000, round(10 / (1 * dt)))      # at most SAMPLES[1]
    assert probe.holds == (radius < 1)
    if probe.holds:
        assert probe.status == "ok" and probe.rate < 1.1
    elif probe.status == "ok":                    # grows, and is still growing at the end
        assert probe.growth > GROWTH and probe.rate > 1.1
        assert f"grew {probe.growth:.3g} times in {probe.samples} samples, and grows" in (
            probe.text(dt))
    else:
        assert probe.status == "left_domain" and probe.status_time > 100 * dt


def test_a_run_that_does_not_track_says_its_loop_does_not_hold(maglev):
    """The continuous law at dt = 0.01 s does not hold the suspension: the run's
    warning says so; the sampled law tracks, and its probe (not run for a tracked run)
    holds."""
    x0 = list(maglev.system.initial_state)               # (0.05, 0, 6.2642): next to HELD
    run = fi.simulate(maglev, "0.05", x0, 2.0, dt=0.01, h=0.001, controller="feedback")
    assert not run.tracked
    [warning] = run.warnings
    assert warning.startswith("the sampled loop does not hold y* = 0.05 at dt = 0.01: from "
                              "1e-06 of the domain's extent off its stable equilibrium "
                              "(x = (0.05, 0, 6.264), u = 6.264), the probe stopped "
                              "(left_domain) at t = 2.2")
    sampled = fi.simulate(maglev, "0.05", x0, 2.0, dt=0.01, h=0.001,
                          controller="sampled")
    assert sampled.tracked and sampled.warnings == []
    spec = LoopSpec.make(maglev, 1.0, 0.01, 0.001, "sampled")
    assert probe_hold(spec, 0.05, HELD, HELD[2], run_python).holds


def test_a_fast_internal_mode_is_no_warning_where_the_run_tracks(tmp_path):
    """The boost converter with y = iL at iL = 2 A: internal eigenvalue -3333 1/s,
    |lambda| dt = 1.67 at dt = 5e-4 s.  The run tracks, so nothing is said; the same
    rule still explains the Van de Vusse CSTR's coarse run (test_issue_fixes)."""
    text = (MODELS / "boost.yaml").read_text().replace("output: x2", "output: x1")
    (tmp_path / "boost_current.yaml").write_text(text)
    d = fi.design(fi.load_model(tmp_path / "boost_current.yaml"))
    run = fi.simulate(d, "2.0", [2.0, 30.0], 0.05, dt=5e-4, h=5e-5)
    assert run.tracked and run.warnings == []


def test_an_untracked_sweep_says_which_values_its_loop_does_not_hold():
    """The Van de Vusse CSTR next to its stable branch at dt = 0.001 h under the
    continuous law: the scenarios leave the domain; the sweep's warning says the loop
    does not hold the sines' values."""
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    table = sweep(d, "1 + A*sin(2*t)", ["6.66667", "1"], values={"A": [0.02, 0.05]},
                  t_final=0.5, dt=0.001, h=0.0001, poles=[-10, -10], u_init=233.333,
                  compensator="exact", engine="python", controller="feedback")
    assert not table["tracked"].any()
    held = [w for w in table.warnings if "does not hold" in w]
    assert len(held) == 1 and held[0].startswith(
        "in some scenarios: the sampled loop does not hold y* = 1 at dt = 0.001: ")
    assert held[0].endswith("; nor y* = 1.014, 1.042")       # (sin(2 t) to t = 0.5)


def test_compare_says_each_controllers_warnings(tmp_path):
    """A comparison showed no warning at all: the continuous law's 0/2 on the Van de
    Vusse CSTR at dt = 0.001 h came without its cause. Now each controller's sweep
    warnings are in its summary, on the report and (CLI) on stderr."""
    from flatinput.studies.compare import compare
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    summaries = compare(d, "1 + A*sin(2*t)", ["6.66667", "1"], tmp_path,
                        controllers=["feedback:exact", "sampled"], values={"A": [0.02, 0.05]},
                        t_final=0.5, dt=0.001, h=0.0001, poles=[-10, -10], u_init=233.333,
                        engine="python", progress=False)
    assert summaries["feedback:exact"]["tracked"] == 0 == len(summaries["sampled"]["warnings"])
    [held] = summaries["feedback:exact"]["warnings"]
    assert held.startswith("in some scenarios: the sampled loop does not hold y* = 1 at dt = ")
    report = (tmp_path / "report.md").read_text()
    assert "## Warnings" in report and "- feedback:exact: in some scenarios: the sampled" in report


def test_the_compare_command_prints_the_warnings(tmp_path, capsys, monkeypatch):
    """The CLI prints them (on the Python engine here: compare has no --engine, and a
    kernel for this test alone would compile for longer than the comparison runs)."""
    from flatinput.cli import commands, main
    from flatinput.studies.compare import compare
    monkeypatch.setattr(commands, "compare", lambda *a, **kw: compare(*a, engine="python",
                                                                      **kw))
    assert main(["compare", str(MODELS / "cstr_vdv.yaml"), "--reference", "1 + A*sin(2*t)",
                 "--x0", "6.66667,1", "--values", "A=0.02,0.05", "--t-final", "0.5",
                 "--dt", "0.001", "--h", "0.0001", "--poles=-10,-10", "--u-init", "233.333",
                 "--controllers", "feedback:exact", "--out", str(tmp_path)]) == 0
    assert ("flatinput: warning: feedback:exact: in some scenarios: the sampled loop does "
            "not hold y* = 1") in capsys.readouterr().err


def test_a_run_from_rest_with_another_initial_input_is_told_which_input_rests():
    """The DC motor held at its initial state, which rests with u = a x1 = 2.254
    (x1' = -a x1 + u; the other two rates vanish there): from the default
    u_init = 0 the run does not track, and the warning names the input; from it, the
    run tracks."""
    d = fi.design(fi.load_model(MODELS / "dcmotor_field.yaml"))
    x0 = list(d.system.initial_state)
    run = fi.simulate(d, "10", x0, 5.0, dt=0.01, h=0.001)
    assert not run.tracked
    [hint] = [w for w in run.warnings if "rests" in w]
    u = 2 * x0[0]
    assert hint == (f"x(0) rests with u = {u:.6g}, but the compensator's history starts at "
                    f"u_init = 0: --u-init {u:.6g} (u_init={u:.6g}) starts the loop at rest")
    at_rest = fi.simulate(d, "10", x0, 5.0, dt=0.01, h=0.001, u_init=u)
    assert at_rest.tracked and at_rest.metrics["rms_error_settled"] < 1e-4
    assert run.metrics["rms_error_settled"] > 1e-3                 # (1.1e-2 from u = 0)
    assert at_rest.warnings == []


def test_a_probe_that_stops_at_once_says_nothing():
    """An equilibrium on the domain's boundary starts its offset outside: the probe
    stops at t = 0, which is no evidence that the loop does not hold it."""
    from flatinput.engines.holds import HoldProbe
    at_once = HoldProbe(1.0, (1.0,), 0.0, 100, float("inf"), float("inf"), "left_domain", 0.0)
    later = HoldProbe(1.0, (1.0,), 0.0, 100, float("inf"), float("inf"), "left_domain", 0.5)
    assert at_once.holds and not later.holds


def test_steps_without_a_real_root_are_said_where_they_matter():
    """The seed's sine at dt = 0.025 (h = dt/10): the compensator's equation has no
    real root at 362 of 800 samples; the run passes the verdict's 5 % band (settled
    RMS 1.4e-2) but the designed error dynamics did not hold there, so it is said.
    At the seed's dt = 0.1 there are none, and nothing is said."""
    d = fi.design(fi.load_model("pendulum"))
    kw = dict(gains=[2, 6, 4], engine="python", controller="feedback")
    fine = fi.simulate(d, "0.5*sin(0.5*t)", [0, 0.25, np.pi / 2], 20.0, dt=0.025, h=0.0025,
                       **kw)
    degraded = fine.metrics["degraded_steps"]
    assert fine.tracked and degraded > 0.05 * 800
    assert (f"at {degraded} of 800 samples the law's equation for u[k] had no real root"
            in " ".join(fine.warnings))
    seed = fi.simulate(d, "0.5*sin(0.5*t)", [0, 0.25, np.pi / 2], 20.0, **kw)
    assert seed.metrics["degraded_steps"] == 0 and seed.warnings == []


def test_a_huge_x0_leaves_the_domain_without_a_numpy_warning():
    """x0 = 1e300 on the DC motor: the run stops at t = 0, and the search for the
    branch nearest x0 overflowed in numpy's norm with a RuntimeWarning on stderr."""
    import warnings
    d = fi.design(fi.load_model(MODELS / "dcmotor_field.yaml"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run = fi.simulate(d, "10", [1e300, 8.0, 10.0], 1.0)
    assert run.status == "left_domain" and run.status_time == 0.0
