"""The sampled-data loop: integrators, tracking, statuses, the public grid, the CLI."""

import json
import math

import numpy as np
import pytest

import flatinput as fi
from flatinput.cli import main
from flatinput.studies.reproduce import public_grid, run_grid

from conftest import cached_design, on_the_cart_worker


def _no_nan(result):
    for array in (result.t, result.x, result.u, result.u_f, result.y, result.y_ref, result.error):
        assert np.all(np.isfinite(array))
    assert len(result.t) == len(result.x) == len(result.u) == len(result.y)


def test_rk4_against_solve_ivp_open_loop():
    """Feedforward is open loop: the input sequence is the same for both integrators."""
    d = cached_design("pendulum")
    # (dt = 0.2, so that RK4's errors, 8e-10 to 3e-12, stay above the reference's: at
    # dt = 0.1 the ratio from h = 0.05 to 0.025 came out 10.0 with SciPy 1.17)
    options = dict(reference="0.3*sin(0.5*t)", x0=[0, 0.15, math.pi / 2], t_final=10.0,
                   dt=0.2, controller="feedforward", compensator="exact")
    reference = fi.simulate(d, h=0.02, integrator="DOP853", rtol=1e-12, atol=1e-13, **options)
    errors = []
    for h in (0.2, 0.1, 0.05):
        rk4 = fi.simulate(d, h=h, **options)
        step = round(0.2 / h)
        np.testing.assert_allclose(rk4.u[::step], reference.u[::10], rtol=1e-12)
        errors.append(np.max(np.abs(rk4.x[::step] - reference.x[:: 10])))
    ratios = [a / b for a, b in zip(errors, errors[1:])]
    assert all(10 < r < 22 for r in ratios), (errors, ratios)   # 2^4 = 16: fourth order
    assert errors[-1] < 1e-9


def test_linear_tracking_converges_with_dt():
    """Feedback + exact compensator on the minimum-phase linear3: error O(dt)."""
    d = cached_design("linear3")
    errors = []
    for dt in (0.1, 0.05, 0.025, 0.0125):
        r = fi.simulate(d, "sin(t)", [0, 0, 0], 20.0, dt=dt, h=dt / 10, compensator="exact",
                        poles=[-2, -2, -2], controller="feedback")
        assert r.status == "ok"
        errors.append(r.metrics["max_error_settled"])
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(0.8 < p < 1.2 for p in orders), (errors, orders)


def test_a_finite_escape_diverges_at_its_time_on_every_integrator():
    """x' = x^2 from 1 escapes at t = 1 (open loop: u = 0 on the reference y* = 0):
    the SciPy integrator, restarted at each sample inside the one closed loop, says
    that it failed there; RK4 steps past it and leaves the bound a step later."""
    d = fi.design(fi.System(["x1"], "u", "x1", {"x1": "x1**2 + u"}))
    options = dict(dt=0.5, h=0.05, controller="feedforward", divergence_bound=1e300)
    scipy = fi.simulate(d, "0", [1.0], 2.0, integrator="RK45", **options)
    assert (scipy.status, scipy.status_time) == ("diverged", 1.0)
    assert scipy.message.startswith("integrator failed: ") and len(scipy.t) == 20
    assert np.all(np.isfinite(scipy.x)) and scipy.x[-1, 0] > 19  # 1 / (1 - 0.95)
    rk4 = fi.simulate(d, "0", [1.0], 2.0, **options)
    assert rk4.status == "diverged" and rk4.status_time == pytest.approx(1.15)
    np.testing.assert_allclose(rk4.x[:10, 0], 1 / (1 - rk4.t[:10]), rtol=1e-5)


def test_m_equals_two_model_tracks():
    # 45 (s + 1)(s + 2) / ((s + 1.5)(s + 3)(s + 4)(s + 5)): n = 4, r = 2, m = 2, minimum phase
    den = np.poly([-1.5, -3, -4, -5])
    system = fi.System(["x1", "x2", "x3", "x4"], "u", "90*x1 + 135*x2 + 45*x3",
                       {"x1": "x2", "x2": "x3", "x3": "x4",
                        "x4": f"-({den[4]})*x1 - ({den[3]})*x2 - ({den[2]})*x3 - ({den[1]})*x4 + u"})
    d = fi.design(system)
    assert (d.relative_degree, d.m) == (2, 2)
    hold = fi.simulate(d, "0.5", [0] * 4, 40.0, dt=0.02, h=0.004, compensator="exact",
                       poles=[-2] * 4)
    assert hold.status == "ok" and hold.metrics["final_error"] < 1e-3
    errors = []
    for dt in (0.02, 0.01, 0.005):
        r = fi.simulate(d, "0.5*sin(0.5*t)", [0] * 4, 30.0, dt=dt, h=dt / 5,
                        compensator="exact", poles=[-2] * 4)
        assert r.status == "ok"
        errors.append(r.metrics["max_error_settled"])
    # Converges, but slowly (order about 0.6; see the issue note): assert the trend only.
    assert errors[0] > errors[1] > errors[2]
    with pytest.raises(fi.DesignError, match="m = 1"):
        fi.simulate(d, "0", [0] * 4, 1.0, compensator="paper")


def test_feedforward_converges_on_linear3():
    d = cached_design("linear3")
    errors = []
    for dt in (0.1, 0.05, 0.025):
        r = fi.simulate(d, "sin(t)", [0, 0, 0], 20.0, dt=dt, h=dt / 10, compensator="exact",
                        controller="feedforward")
        assert r.status == "ok"
        errors.append(r.metrics["max_error_settled"])
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(0.8 < p < 1.2 for p in orders), (errors, orders)


def test_left_domain_reported_at_the_right_time():
    d = cached_design("pendulum")
    # the seed's rule leaves the domain here (the default compensator does not)
    r = fi.simulate(d, "-0.75", [0.2, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                    compensator="paper")
    assert r.status == "left_domain"
    x3 = r.x[:, 2]
    assert not 0 < x3[-1] < math.pi and np.all((x3[:-1] > 0) & (x3[:-1] < math.pi))
    assert r.status_time == pytest.approx(r.t[-1])
    assert "domain" in r.message
    _no_nan(r)
    # continuing past the exit keeps the first exit time and integrates on
    on = fi.simulate(d, "-0.75", [0.2, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                     stop_at_domain_exit=False, compensator="paper")
    assert on.status_time == pytest.approx(r.status_time)
    assert on.t[-1] > r.t[-1]
    assert on.metrics["time_in_domain"] < on.t[-1]
    _no_nan(on)


def test_diverging_run_is_reported():
    d = cached_design("linear3")
    r = fi.simulate(d, "1", [0, 0, 0], 20.0, dt=0.1, h=0.01, compensator="exact",
                    poles=[-40, -40, -40], controller="feedback")
    assert r.status == "diverged"
    assert 0 < r.status_time < 20
    assert np.max(np.abs(r.x)) <= 1e6
    _no_nan(r)
    # the default law there, which predicts over the hold, holds it
    held = fi.simulate(d, "1", [0, 0, 0], 20.0, dt=0.1, h=0.01, compensator="exact",
                       poles=[-40, -40, -40])
    assert held.settings["controller"] == "sampled" and held.tracked


def test_initial_state_outside_domain():
    d = cached_design("pendulum")
    r = fi.simulate(d, "0", [0, 0, -0.1], 5.0)
    assert (r.status, r.status_time) == ("left_domain", 0.0)
    assert len(r.t) == 1
    _no_nan(r)


def test_feedback_on_ballbeam():
    d = cached_design("ballbeam")   # numeric phi^-1: u_f comes from Newton on phi
    for compensator in ("paper", "exact", "lookahead"):
        fb = fi.simulate(d, "0.3*sin(0.5*t)", [0, 0.15, 0, 0], 20.0, compensator=compensator,
                         poles=[-1] * 4)
        assert fb.status == "ok" and fb.metrics["max_error"] < 1e-2
        assert np.all(np.isfinite(fb.u_f)) and np.max(np.abs(fb.u_f)) > 0


def test_mismatch_and_noise():
    d = cached_design("ballbeam")
    base = dict(reference="0.3", x0=[0.2, 0, 0, 0], t_final=20.0, compensator="exact",
                poles=[-1] * 4)
    nominal = fi.simulate(d, **base)
    mismatch = fi.simulate(d, plant_parameters={"B": 0.8}, **base)
    assert nominal.status == mismatch.status == "ok"
    assert mismatch.settings["plant_parameters"]["B"] == 0.8
    assert not np.allclose(nominal.x, mismatch.x)
    noisy = [fi.simulate(d, noise={"std": 1e-3, "seed": 4}, **base) for _ in range(2)]
    np.testing.assert_array_equal(noisy[0].x, noisy[1].x)          # seeded
    assert not np.allclose(noisy[0].x, nominal.x)
    with pytest.raises(fi.OptionError, match="unknown parameter 'C'"):
        fi.simulate(d, plant_parameters={"C": 1.0}, **base)


@pytest.mark.parametrize("bad, match", [
    (dict(x0=[0, 0]), "x0 has 2 values"),
    (dict(dt=0.1, h=0.03), "not an integer multiple"),
    (dict(gains=[1, 2]), "2 gains"),
    (dict(poles=[1, -1, -1]), "left half plane"),
    (dict(reference="t**2 + z"), "unknown name 'z'"),
    (dict(controller="magic"), "unknown controller"),
])
def test_invalid_options(bad, match):
    options = dict(reference="0", x0=[0.1, 0, 1.5], t_final=1.0)
    options.update(bad)
    # (a reference outside the expression language is an ExpressionError)
    with pytest.raises((fi.OptionError, fi.ExpressionError), match=match):
        fi.simulate(cached_design("pendulum"), **options)


def test_public_grid():
    """Tracked cases (DESIGN.md's criteria: staying in the domain is not tracking).
    paper 2/16 holds and 5/9 sines, exact 14/16 and 5/9, as DESIGN.md's independent
    implementation measured; lookahead better; implicit_lookahead every hold."""
    d = cached_design("pendulum")
    counts = {}
    for compensator in ("paper", "exact", "lookahead", "implicit_lookahead"):
        rows = run_grid(d, compensator)
        assert len(rows) == len(public_grid()) == 25
        counts[compensator] = (sum(r["success"] for r in rows if r["kind"] == "hold"),
                               sum(r["success"] for r in rows if r["kind"] == "sine"))
    assert counts["paper"] == (2, 5)
    assert counts["exact"] == (14, 5)
    assert sum(counts["lookahead"]) > sum(counts["exact"])
    assert counts["lookahead"] == (14, 6)
    assert counts["implicit_lookahead"] == (16, 5)


def test_cli_simulate_json_csv(tmp_path, capsys):
    out_json, out_csv, out_png = tmp_path / "r.json", tmp_path / "r.csv", tmp_path / "r.png"
    code = main(["simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0", "0,0.25,pi/2",
                 "--gains", "2,6,4", "--compensator", "lookahead", "--json", str(out_json),
                 "--csv", str(out_csv), "--plot", str(out_png)])
    assert code == 0
    assert "status: ok" in capsys.readouterr().out
    data = json.loads(out_json.read_text())
    assert {"t", "x", "u", "y", "y_ref", "status", "status_time", "message", "metrics"} <= set(data)
    assert len(data["x"]) == len(data["t"]) == 2001 and data["status"] == "ok"
    header, first = out_csv.read_text().splitlines()[:2]
    assert header.startswith("t,x1,x2,x3,u")
    assert float(first.split(",")[3]) == pytest.approx(math.pi / 2)
    assert out_png.stat().st_size > 10_000


def test_cli_simulate_errors(capsys):
    assert main(["simulate", "pendulum", "--reference", "sin(", "--x0", "0,0,1"]) == 2
    assert "reference" in capsys.readouterr().err
    assert main(["simulate", "pendulum", "--reference", "0", "--x0", "0,0,__x__"]) == 2
    assert "--x0" in capsys.readouterr().err
    # a failed run exits 1 and says why
    assert main(["simulate", "pendulum", "--reference", "-0.75", "--x0", "0.2,0,pi/2",
                 "--gains", "2,6,4", "--compensator", "paper"]) == 1
    assert "left_domain" in capsys.readouterr().out


def test_reproduce_writes_everything(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    summary = (tmp_path / "summary.md").read_text()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["counts"]["paper"] == {"holds": 2, "hold_cases": 16, "sines": 5,
                                          "sine_cases": 9}
    assert "| paper | 2/16 | 5/9 |" in summary
    for compensator in ("paper", "exact", "lookahead"):
        assert (tmp_path / f"fig4_tracking_{compensator}.png").stat().st_size > 10_000
        assert (tmp_path / f"fig5_offsets_{compensator}.png").stat().st_size > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


@on_the_cart_worker
def test_six_state_model_runs_on_engine_native_kernels():
    """The cart with a double pendulum: kernels from SymEngine, compensator by Newton."""
    import sympy as sp
    from flatinput.symbolic.kernels import numeric_model
    d = cached_design("cart_double_pendulum")
    assert d.is_large()
    model = numeric_model(d)
    point = [0.1, 0.2, -0.1, 0.05, 0.3, -0.2, 0.4, 0.1, 0.0, 0.0]     # x, then u_0..u_3
    reference = sp.lambdify([*d.system.states, *d.input_derivative_symbols[:d.m]],
                            [e.subs(d.system.nominal) for e in d.output_derivatives[:d.n]])
    np.testing.assert_allclose(model.phi_lower(*point[:6 + d.m]), reference(*point[:6 + d.m]),
                               rtol=1e-10, atol=1e-12)
    r = fi.simulate(d, "0.1*sin(0.5*t)", [0] * 6, 1.0, dt=0.05, h=0.005, compensator="exact")
    assert r.status == "ok" and r.metrics["max_error"] < 0.1
    _no_nan(r)
    # the implicit equation is built in SymEngine too (through SymPy it took 20 s)
    r = fi.simulate(d, "0.1*sin(0.5*t)", [0] * 6, 1.0, dt=0.05, h=0.005, compensator="implicit")
    assert r.status == "ok" and r.metrics["max_error"] < 0.1


def test_every_command_takes_alpha_and_backend(tmp_path, capsys):
    """--alpha reaches simulate (u_f changes, u does not); --backend is accepted everywhere."""
    runs = {}
    for label, extra in (("default", []), ("alpha", ["--alpha", "sin(x3)"])):
        path = tmp_path / f"{label}.json"
        assert main(["simulate", "pendulum", "--reference", "0.3*sin(0.5*t)", "--x0",
                     "0,0.15,pi/2", "--gains", "2,6,4", "--compensator", "exact",
                     "--t-final", "5", "--backend", "sympy", "--json", str(path),
                     *extra]) == 0
        runs[label] = json.loads(path.read_text())
    np.testing.assert_allclose(runs["alpha"]["u"], runs["default"]["u"], rtol=1e-12)
    # u_f = (v - q) / alpha(xbar): alpha = sin(x3) instead of sin(x3)^2 scales it by
    # sin(xbar_3), which lies in (0, 1] on the domain
    new, old = np.array(runs["alpha"]["u_f"]), np.array(runs["default"]["u_f"])
    assert np.max(np.abs(new - old)) > 1e-6
    ratio = new[np.abs(old) > 1e-9] / old[np.abs(old) > 1e-9]
    assert np.all((ratio > 0) & (ratio <= 1 + 1e-12))
    assert main(["export", "pendulum", "--c", str(tmp_path / "c"), "--alpha", "sin(x3)**2",
                 "--backend", "sympy"]) == 0
    assert main(["simulate", "pendulum", "--reference", "0", "--alpha", "0*x1"]) == 2
    assert "alpha" in capsys.readouterr().err


def test_x0_on_det_q_zero_is_not_called_outside_the_domain():
    """y = x1^2 / 2 has det Q = x1^2: x0 = (0, 0) is in the (unbounded) domain, on det Q = 0."""
    d = fi.design(fi.System(["x1", "x2"], "u", "x1**2/2", {"x1": "x2", "x2": "-x1 + u"}))
    r = fi.simulate(d, "0.3", [0.0, 0.0], 2.0)
    assert r.status == "left_domain" and r.status_time == 0
    assert "x0 lies on det Q = 0" in r.message
    outside = fi.simulate(fi.design(fi.load_model("pendulum")), "0.3", [0.2, 0, -1.0], 2.0)
    assert outside.message == "x0 is outside the design domain"
