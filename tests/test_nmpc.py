"""The NMPC baseline (issue 11): CasADi + IPOPT in the same sampled-data loop.

Run only where CasADi is installed (the test extra installs it)."""

import math

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

import flatinput as fi  # noqa: E402
from flatinput.cli import main  # noqa: E402
from flatinput.laws.nmpc import NMPC_OPTIONS, check_options  # noqa: E402
from flatinput.studies.reproduce import SEED_SETTINGS, grid_success, public_grid  # noqa: E402


def test_nmpc_tracks_the_seed_sine_and_times_its_steps(pendulum):
    settings = {k: v for k, v in SEED_SETTINGS.items()
                if k not in ("t_final", "gains", "controller")}
    r = fi.simulate(pendulum, "0.5*sin(0.5*t)", [0, 0.25, math.pi / 2], 20.0, controller="nmpc",
                    **settings)
    assert r.status == "ok" and r.tracked and r.metrics["rms_error_settled"] < 1e-3
    m = r.metrics
    assert 0 < m["step_time_median"] <= m["step_time_max"]
    assert m["solver_failures"] == 0 and m["step_overruns"] >= 0
    assert r.settings["controller_options"] == NMPC_OPTIONS


@pytest.mark.parametrize("index", [0, 3, 12, 15])      # the grid's corners
def test_nmpc_tracks_the_corner_holds_of_the_public_grid(pendulum, index):
    scenario = [s for s in public_grid() if s.kind == "hold"][index]
    settings = {k: v for k, v in SEED_SETTINGS.items() if k not in ("gains", "controller")}
    r = fi.simulate(pendulum, scenario.reference, scenario.x0, controller="nmpc", **settings)
    assert grid_success(scenario, r), (scenario.label, r.status, r.metrics["final_error"])


def test_nmpc_respects_the_domain_margin_and_input_bounds(pendulum):
    """A hold whose NMPC run takes x3 down to 0.14: a margin of 0.3 keeps it at 0.3,
    and input bounds hold."""
    x0 = [-0.8, 0, math.pi / 2]
    free = fi.simulate(pendulum, "0.75", x0, 20.0, controller="nmpc")
    held = fi.simulate(pendulum, "0.75", x0, 20.0, controller="nmpc",
                       controller_options={"domain_margin": 0.3})
    assert np.min(free.x[:, 2]) < 0.25 and free.tracked
    assert np.min(held.x[:, 2]) > 0.3 - 1e-6 and held.tracked   # to IPOPT's tolerance
    bounded = fi.simulate(pendulum, "0.75", x0, 20.0, controller="nmpc",
                          controller_options={"u_min": -0.5, "u_max": 0.5})
    assert np.max(np.abs(free.u)) > 1 and np.max(np.abs(bounded.u)) <= 0.5 + 1e-6


def test_nmpc_options_are_checked():
    assert check_options({"horizon": 5})["horizon"] == 5
    for bad in ({"horizon": 0}, {"horizon": 2.5}, {"bogus": 1}, {"u_max": math.nan},
                {"output_weight": -1}, {"prediction_step": 0}):
        with pytest.raises(fi.OptionError, match="nmpc option"):
            check_options(bad)


def test_nmpc_on_the_command_line_and_in_a_sweep(tmp_path, capsys):
    assert main(["simulate", "pendulum", "--controller", "nmpc", "--reference", "0.25",
                 "--x0", "0.2,0,pi/2", "--t-final", "5",
                 "--controller-options", "horizon=10"]) == 0
    out = capsys.readouterr().out
    assert "step_time_median" in out and "solver_failures: 0" in out
    from flatinput import sweep
    d = fi.design(fi.load_model("pendulum"))
    table = sweep(d, "c", ["0", "0", "pi/2"], values={"c": [0.1, 0.2]}, t_final=3.0,
                  controller="nmpc", controller_options={"horizon": 8}, jobs=1,
                  out=tmp_path / "s.csv")
    assert table["step_time_median"].shape == (2,) and np.all(table["step_time_median"] > 0)
    assert "step_time_median" in (tmp_path / "s.csv").read_text().splitlines()[0]


def test_without_casadi_a_clear_message(monkeypatch, pendulum):
    import builtins
    real = builtins.__import__

    def no_casadi(name, *args, **kwargs):
        if name == "casadi":
            raise ImportError("no casadi here")
        return real(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_casadi)
    with pytest.raises(fi.DesignError, match="pip install 'flatinput\\[nmpc\\]'"):
        fi.simulate(pendulum, "0.1", [0, 0, math.pi / 2], 1.0, controller="nmpc")


def test_a_baseline_is_not_stopped_where_only_the_flat_input_is_singular():
    """det Q = 0 inside the ball and beam's domain matters to gamma, not to the plant:
    NMPC crosses it and tracks; the run is bounded by the model's domain alone."""
    from flatinput.symbolic.kernels import numeric_model
    d = fi.design(fi.load_model("ballbeam"))
    r = fi.simulate(d, "0.5", [0, 0, 0, 0], 20.0, controller="nmpc")
    det = [numeric_model(d).det_q(*x)[0] for x in r.x]
    assert r.status == "ok" and r.tracked
    assert min(det) < 0 < max(det)                 # the flat input's singular set was crossed


def test_nmpc_predicts_on_the_filters_model():
    """Only r measured on a ball and beam whose G is 10 % high, holding r* = -0.75: NMPC
    whose prediction takes the filter's estimate of G (certainty_equivalence) ends
    within 0.15 of it, behind
    the plain filter 2 off; with G held at its nominal value the two are the same run
    (to IPOPT's tolerance)."""
    design = fi.design(fi.load_model("ballbeam"))
    settings = dict(reference="-0.75", x0=[0.6, 0.0, 0.0, 0.0], t_final=20.0,
                    controller="nmpc", compensator="exact", measured=["y"], observer="ekf",
                    u_min=-2.0, u_max=2.0, du_max=20.0, noise={"std": {"y": 1e-3}, "seed": 7},
                    plant_parameters={"G": 1.1 * 9.81})
    plain = fi.simulate(design, **settings)
    certain = {"parameter": "G", "certainty_equivalence": 1}
    estimating = fi.simulate(design, **settings, observer_options=certain)
    held = fi.simulate(design, **settings, observer_options={
        **certain, "constant_std": 0.0, "constant_initial_std": 0.0})
    assert plain.metrics["final_error"] > 1.0
    assert estimating.metrics["final_error"] < 0.15
    np.testing.assert_allclose(held.u, plain.u, rtol=0, atol=1e-7)
