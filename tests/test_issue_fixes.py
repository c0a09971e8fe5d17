"""Runs that used to stop for the wrong reason: published models from examples/models/."""

import warnings
from pathlib import Path

import numpy as np
import sympy as sp
import pytest

import flatinput as fi
from flatinput import sweep

MODELS = Path(__file__).resolve().parents[1] / "examples" / "models"


def test_design_with_complex_inverse_branches_prints_no_numpy_warning():
    """x1' = x2^3 + u: the OCF inverse has complex cube-root branches; they are
    not real values (NaN), not a ComplexWarning."""
    system = fi.System(["x1", "x2"], "u", "x1", ["x2**3 + u", "-x1"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = fi.design(system)
    assert d.n == 2


def test_recording_u_f_never_stops_a_run():
    """Slotine & Li's example: the numeric phi^-1 fails at a few samples; the run
    goes on for its 20 s, tracks, and says where u_f was not recorded."""
    d = fi.design(fi.load_model(MODELS / "slotine_io3.yaml"))
    assert d.ocf_inverse is None          # only a numeric inverse
    r = fi.simulate(d, "0.2*sin(t)", [0, 0, 0], 20.0, dt=0.05, h=0.005, poles=[-2, -2, -2],
                    compensator="exact")
    assert r.status == "ok" and r.t[-1] == pytest.approx(20.0)
    assert r.metrics["rms_error_settled"] < 5e-3
    assert len(r.warnings) == 1 and "u_f is undefined" in r.warnings[0]
    assert np.all(np.isfinite(r.u_f))


@pytest.mark.parametrize("engine", ["python", "numba"])
def test_newton_starts_at_the_previous_input_when_r_equals_n(engine):
    """Coolant-flow CSTR (m = 0, u = qc non-polynomial): Newton from u[k-1] = 103.41,
    not from 0, where qc (1 - exp(-k3/qc)) is undefined."""
    d = fi.design(fi.load_model(MODELS / "cstr_coolant.yaml"))
    assert d.m == 0
    options = dict(t_final=20.0, poles=[-2, -2], u_init=103.41, compensator="exact")
    if engine == "python":
        r = fi.simulate(d, "0.1 + 0.005*sin(0.5*t)", [0.1, 438.54], **options)
        status, final = r.status, r.metrics["final_error"]
    else:
        table = sweep(d, "0.1 + 0.005*sin(0.5*t)", ["0.1", "438.54"], engine="numba",
                      **options)
        status, final = table["status"][0], table["final_error"][0]
    assert status == "ok" and final < 1e-3


def test_a_failing_numeric_step_names_the_expression():
    """Phi_1 = x2 + log(x1 + 2) is undefined at x1 = -3 (det Q = 1 there): the
    status message says which expression failed and where."""
    system = fi.System(["x1", "x2"], "u", "x1", ["x2 + log(x1 + 2)", "u"])
    d = fi.design(system)
    r = fi.simulate(d, "1", [-3.0, 0.0], 1.0, compensator="exact")
    assert r.status == "singular" and r.status_time == 0.0
    assert "Phi_0..Phi_1 undefined at x1 = -3, x2 = 0" in r.message


@pytest.mark.parametrize("x0, u_init", [((2.5, 1.0), 25.0), ((6.66667, 1.0), 233.333)])
def test_a_run_that_stays_in_the_domain_without_tracking_is_not_tracked(x0, u_init):
    """Van de Vusse CSTR on both branches at dt = 0.01 h, continuous law: status ok, the settled
    error is about half the reference's amplitude, so not tracked."""
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    r = fi.simulate(d, "1.0 + 0.05*sin(2*t)", x0, 5.0, dt=0.01, h=0.001, poles=[-10, -10],
                    u_init=u_init, compensator="exact", controller="feedback")
    assert r.status == "ok" and not r.tracked
    assert r.metrics["reference_range"] == pytest.approx(0.1, rel=1e-3)
    assert r.metrics["rms_error_settled"] > 0.005          # the default bound, 5 % of 0.1
    # a tolerance loose enough to accept it says so; the verdict follows the setting
    loose = fi.simulate(d, "1.0 + 0.05*sin(2*t)", x0, 5.0, dt=0.01, h=0.001,
                        poles=[-10, -10], u_init=u_init, compensator="exact", tolerance=1.0)
    assert loose.tracked and loose.to_dict()["settings"]["tolerance"]["relative"] == 1.0


def test_sweep_tables_carry_the_verdict_on_every_engine():
    d = fi.design(fi.load_model("pendulum"))
    kw = dict(values={"A": [0.2, 0.8], "w": [0.7, 1.5]}, t_final=20.0, gains=[2, 6, 4],
              compensator="exact", controller="feedback")    # (the verdict is the loop's)
    tables = {e: sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], engine=e, **kw)
              for e in ("python", "numba")}
    for table in tables.values():
        ok = table["status"] == "ok"
        bound = np.maximum(1e-3, 0.05 * table["reference_range"])
        assert table["tracked"].tolist() == (ok & (table["rms_error_settled"] <= bound)).tolist()
        np.testing.assert_allclose(table["reference_range"], tables["python"]["reference_range"],
                                   rtol=1e-9)
        assert table["tracked"].tolist() == tables["python"]["tracked"].tolist()
    assert tables["python"]["status"].tolist().count("ok") > int(tables["python"]["tracked"].sum())
    fewer = sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], metrics=["final_error"], **kw)
    assert "tracked" not in fewer
    with pytest.raises(fi.OptionError, match="tolerance"):
        sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], tolerance=-1, **kw)


def _canonical(numerator, denominator):
    """A controllable canonical form of numerator/denominator (coefficients, highest first)."""
    den = np.asarray(denominator, float) / denominator[0]
    num = np.asarray(numerator, float) / denominator[0]
    n = len(den) - 1
    num = np.concatenate([np.zeros(n - len(num) + 1), num])[1:]        # strictly proper
    states = [f"x{i}" for i in range(1, n + 1)]
    dynamics = [states[i + 1] for i in range(n - 1)]
    terms = [f"({float(-den[n - i])!r})*{states[i]}" for i in range(n)]
    dynamics.append(" + ".join([*terms, "u"]))
    output = " + ".join(f"({float(num[n - 1 - i])!r})*{states[i]}" for i in range(n))
    return fi.System(states, "u", output, dynamics)


@pytest.mark.parametrize("zeros", [(-1.0, -2.0), (-1.0, 2.0), (-0.5, 3.0)])
def test_internal_eigenvalues_of_linear_models_are_their_transmission_zeros(zeros):
    """(s - z1)(s - z2) / ((s+1.5)(s+3)(s+4)(s+5)): the internal eigenvalues are z1, z2
    (hand derivation: the zeros of the numerator), non-minimum phase ones unstable."""
    numerator = np.poly(zeros)
    denominator = np.poly([-1.5, -3.0, -4.0, -5.0])
    d = fi.design(_canonical(numerator, denominator))
    assert d.m == 2
    point = d.internal_dynamics([0.3]).points[0]
    assert len(point.branches) == 1
    branch = point.branches[0]
    found = sorted(e.real for e in branch.eigenvalues)
    np.testing.assert_allclose(found, sorted(zeros), rtol=1e-8, atol=1e-8)
    assert branch.stability == ("stable" if max(zeros) < 0 else "unstable")
    # the equilibrium: y* = G(0) u, the states those of the canonical form
    assert branch.input == pytest.approx(0.3 * np.polyval(denominator, 0) /
                                         np.polyval(numerator, 0), rel=1e-9)


def test_van_de_vusse_has_two_branches_with_opposite_internal_eigenvalues():
    """Hand derivation: with x2 = 1 held, u = 50 x1 - 100 and the internal dynamics
    x1' = -60 x1^2 + 550 x1 - 1000, of slope -120 x1 + 550: +250 at x1 = 2.5
    (u = 25) and -250 at x1 = 20/3 (u = 233.3)."""
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    branches = d.internal_dynamics([1.0]).points[0].branches
    assert [b.stability for b in branches] == ["unstable", "stable"]
    assert [b.input for b in branches] == pytest.approx([25.0, 700 / 3], rel=1e-9)
    assert [b.state[0] for b in branches] == pytest.approx([2.5, 20 / 3], rel=1e-9)
    assert [b.eigenvalues[0].real for b in branches] == pytest.approx([250.0, -250.0],
                                                                     rel=1e-8)


def test_pendulum_holds_are_singular_and_analyze_writes_json(tmp_path, capsys):
    """Holding x1 = c needs u = 0 (x3' = u), where b = 2 x1 u vanishes: singular."""
    import json
    from flatinput.cli import main
    d = fi.design(fi.load_model("pendulum"))
    point = d.internal_dynamics([0.5]).points[0]
    assert [b.stability for b in point.branches] == ["singular"]
    assert point.branches[0].state == pytest.approx((0.5, 0.0, np.pi / 2))
    out = tmp_path / "a.json"
    assert main(["analyze", str(MODELS / "cstr_vdv.yaml"), "--output-values", "1,0.5",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["order"] == 1 and [p["y"] for p in data["points"]] == [1.0, 0.5]
    assert {b["stability"] for b in data["points"][0]["branches"]} == {"stable", "unstable"}
    assert "unstable" in capsys.readouterr().out
    assert main(["analyze", "pendulum", "--output-range", "0:1"]) == 2


def test_simulate_warns_where_the_internal_dynamics_are_not_stable():
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    options = dict(dt=0.01, h=0.001, poles=[-10, -10], compensator="exact", controller="feedback")
    unstable = fi.simulate(d, "1.0 + 0.05*sin(2*t)", [2.5, 1.0], 5.0, u_init=25.0, **options)
    assert any("unstable branch" in w for w in unstable.warnings)
    assert any("fast for dt = 0.01" in w for w in unstable.warnings)   # |lambda| ~ 250-290
    assert unstable.to_dict()["warnings"] == unstable.warnings
    stable = fi.simulate(d, "1.0 + 0.05*sin(2*t)", [6.66667, 1.0], 5.0, u_init=233.333,
                         dt=0.001, h=0.0001, poles=[-10, -10], compensator="exact",
                         controller="feedback")
    assert not any("branch" in w or "fast" in w for w in stable.warnings)
    # next to the stable branch, |lambda| dt = 0.25: and yet the continuous law leaves
    # the domain, because its sampled loop does not hold the values (radius 1.16): the
    # probe of engines.holds says so, at the sine's least, middle and largest values
    assert stable.status == "left_domain" and not stable.tracked
    [held] = [w for w in stable.warnings if "does not hold" in w]
    assert held.startswith("the sampled loop does not hold y* = 0.95 at dt = 0.001: ")
    assert "the probe stopped (left_domain) at t = 0.06" in held
    assert held.endswith("; nor y* = 1.012, 1.05")
    # the sampled law predicts over the hold: at dt = 0.01 it tracks (1.9e-4), unwarned
    sampled = fi.simulate(d, "1.0 + 0.05*sin(2*t)", [6.66667, 1.0], 5.0, u_init=233.333,
                          dt=0.01, h=0.001, poles=[-10, -10], controller="sampled")
    assert sampled.tracked and not any("fast" in w for w in sampled.warnings)
    pendulum = fi.simulate(fi.design(fi.load_model("pendulum")), "0.25", [0.2, 0, np.pi / 2],
                           5.0, gains=[2, 6, 4], compensator="exact")
    # the seed's holds are singular, which the discrete compensators pass: no warning
    assert pendulum.status == "ok" and pendulum.warnings == []


def test_operating_input_moves_the_drift_and_the_default_initial_input():
    """The coolant-flow CSTR with operating_input: 103.41 tracks from its default
    u[-1] = u_op; without it, u[-1] = 0 lies where qc (1 - exp(-k3/qc)) is undefined."""
    import yaml
    data = yaml.safe_load((MODELS / "cstr_coolant.yaml").read_text())
    shifted = fi.design(fi.System.from_dict({**data, "operating_input": "103.41"}))
    plain = fi.design(fi.System.from_dict(data))
    qc, T = sp.Symbol("qc"), sp.Symbol("T")
    assert shifted.system.drift[1] == data_drift(plain.system, 103.41)
    assert not shifted.system.drift[1].has(qc)
    reference = "0.1 + 0.005*sin(0.5*t)"
    r = fi.simulate(shifted, reference, [0.1, 438.54], 20.0, poles=[-2, -2],
                    compensator="exact")
    assert r.settings["u_init"] == 103.41 and r.u[0] == pytest.approx(103.41, rel=0.05)
    assert r.status == "ok" and r.tracked and r.metrics["final_error"] < 1e-3
    at_zero = fi.simulate(plain, reference, [0.1, 438.54], 20.0, poles=[-2, -2],
                          compensator="exact")
    assert at_zero.status == "singular" and at_zero.status_time == 0.0
    assert shifted.to_dict()["operating_input"] == 103.41
    with pytest.raises(fi.ModelError, match="operating_input.*unknown name"):
        fi.System.from_dict({**data, "operating_input": "Ca + 1"})


def data_drift(system, value):
    """f(x, u) at u = value, substituted by hand."""
    return system.dynamics[1].subs(system.input, sp.Float(value))


def test_sweep_warns_about_the_internal_dynamics_of_its_references():
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    table = sweep(d, "1 + A*sin(2*t)", ["6.66667", "1"], values={"A": [0.02, 0.05]},
                  t_final=1.0, dt=0.01, h=0.001, poles=[-10, -10], u_init=233.333,
                  compensator="exact", engine="python", controller="feedback")
    assert len(table["status"]) == 2
    assert any("fast for dt = 0.01" in w for w in table.warnings)


def test_cli_sweep_prints_the_internal_dynamics_warnings(tmp_path, capsys):
    """Where the internal dynamics are faster than the samples (the Van de Vusse CSTR
    at y* = 1, eigenvalue 250, dt = 0.01); not on the seed's singular holds, which
    the run passes."""
    from flatinput.cli import main
    assert main(["sweep", str(MODELS / "cstr_vdv.yaml"), "--reference", "1 + A*sin(2*t)",
                 "--x0", "2.5,1.0", "--values", "A=0.02,0.05", "--t-final", "1", "--dt", "0.01",
                 "--h", "0.001", "--poles=-10,-10", "--u-init", "25", "--compensator", "exact",
                 "--controller", "feedback",
                 "--engine", "python", "--out", str(tmp_path / "v.csv")]) in (0, 1)
    captured = capsys.readouterr()
    assert ("warning: in some scenarios: an internal eigenvalue -250 (at y* = 1) is fast for "
            "dt = 0.01") in captured.err and "--controller sampled" in captured.err
    assert main(["sweep", "pendulum", "--reference", "c", "--x0", "0.1,0,pi/2", "--values",
                 "c=0.2,0.4", "--t-final", "2", "--engine", "python",
                 "--out", str(tmp_path / "s.csv")]) == 0
    captured = capsys.readouterr()
    assert "warning" not in captured.err and "tracked" in captured.out


def test_a_hold_is_judged_by_the_transition_it_asks_for(capsys):
    """Issue 25: a hold's reference has range 0, so the verdict read the 1e-3 floor,
    whatever the size of the transition.  From y(0) = 0 to y* = 0.5 (settled RMS
    0.0076, final error 2.4e-4) the band is 5 % of the initial error, 0.025."""
    from flatinput.cli import main
    assert main(["simulate", "pendulum", "--reference", "0.5", "--x0", "0,0,pi/2",
                 "--gains", "2,6,4", "--controller", "feedback"]) == 0
    out = capsys.readouterr().out
    assert "tracked: yes (settled RMS error 0.00757, tolerance 0.025)" in out
    assert "initial_error: 0.5" in out
    on_it = fi.simulate("pendulum", "0.5", [0.5, 0, 1.5707963], 20.0, gains=[2, 6, 4],
                        controller="feedback")
    assert on_it.metrics["initial_error"] < 1e-6 and on_it.tracked    # started on it
    far = fi.simulate("pendulum", "0.5", [0.0, 0, 1.5707963], 2.0, gains=[2, 6, 4],
                      controller="feedback")
    assert far.status == "ok" and not far.tracked          # stopped while still far away


def test_gains_whose_error_dynamics_are_unstable_are_refused(capsys):
    """Issue 25: --gains=-2,6,4 ran without a word and exited 0."""
    from flatinput.cli import main
    assert main(["simulate", "pendulum", "--reference", "0.5", "--x0", "0,0,pi/2",
                 "--gains=-2,6,4"]) == 2
    assert "s^3 + 4 s^2 + 6 s - 2 have a pole at 0.278" in capsys.readouterr().err
    with pytest.raises(fi.OptionError, match="pole at 0 "):
        sweep("pendulum", "0", ["y0", "0", "pi/2"], values={"y0": [0.1]}, gains=[0, 6, 4])


def test_a_sweep_says_how_many_warnings_it_left_out(monkeypatch):
    """Issue 25: a sweep showed four internal-dynamics warnings and dropped the rest
    without a word; it now counts them."""
    from flatinput.sweeps import preparation
    design = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    monkeypatch.setattr(preparation, "reference_warnings",
                        lambda d, reference, t_final, dt, predicts_hold, fast_modes: [
                            f"w{reference.derivatives(0, 0)[0]:.2f}"])
    table = np.array([[c] for c in (0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)])
    said = preparation.internal_warnings(design, "c", ["c"], table, {"t_final": 1.0}, {})
    assert said[:4] == [f"in some scenarios: w{c:.2f}" for c in table[:4, 0]]
    assert said[4:] == ["and 3 more such warnings (flatinput analyze)"]


def test_the_design_report_groups_held_values_alike():
    """Issue 25: `flatinput design pendulum` ended with eleven lines of 'u = 0,
    eigenvalues none: singular'; now one, and what singular means for the run."""
    text = fi.design(fi.load_model("pendulum")).to_text()
    section = text[text.index("7. Internal"):text.index("Notes")]
    assert "y* from -0.9781 to 0.9879 (11 values): u = 0, eigenvalues none: singular" in section
    assert section.count("singular") == 2 and "built to pass it" in section
    vdv = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml")).to_text()
    assert "y* from 1.574 to 4.971 (8 values): no equilibrium in the domain" in vdv
    assert "y* = 0.6036: u = 9.647, eigenvalues 632.6: unstable; u = 574.1" in vdv


def test_a_moving_reference_is_not_warned_about_as_a_hold():
    """A ramp passes through its values: no 'held at' warning, even where the
    equilibria there are unstable; the same values held are warned about."""
    from flatinput.engines.references import ExpressionReference
    from flatinput.symbolic.internal import reference_warnings
    design = fi.design(fi.load_model("linear_nmp"))       # NMP: no stable equilibrium
    held = reference_warnings(design, ExpressionReference("0.5").require(design.n), 10.0, 0.1)
    ramp = reference_warnings(design, ExpressionReference("0.1*t").require(design.n), 10.0, 0.1)
    assert any("held at" in w for w in held)
    assert not any("held at" in w for w in ramp)
