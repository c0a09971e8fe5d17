"""Baseline controllers pass the cases where they must work, and fail where they must."""

import math

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.laws.baselines import approximate_derivatives
from flatinput.studies.compare import compare, summarise
from flatinput.results.plotting import region_grid
from flatinput import read_table

from conftest import cached_design


def test_static_linearisation_tracks_minimum_phase_linear():
    errors = []
    for dt in (0.1, 0.01):
        r = fi.simulate(cached_design("linear3"), "sin(t)", [0, 0, 0], 20.0, dt=dt, h=dt / 10,
                        controller="static")
        assert r.status == "ok"
        errors.append(r.metrics["max_error_settled"])
    assert errors[1] < 0.02 and 8 < errors[0] / errors[1] < 12     # first order in dt


def test_static_linearisation_is_singular_at_rest_on_the_pendulum():
    """u = 0 makes dPhi_2/du = 2 x1 u vanish: the static law has no solution."""
    r = fi.simulate(cached_design("pendulum"), "0.25", [-0.3, 0, math.pi / 2], 5.0,
                    controller="static")
    assert (r.status, r.status_time) == ("singular", 0.0)


def test_approximate_derivatives_drop_the_singular_terms():
    d = cached_design("ballbeam")
    r, v, theta, w = d.system.states
    B, G = (p for p in d.system.parameters)
    phi = approximate_derivatives(d)
    assert sp.simplify(phi[3] - B * (v * w**2 - G * w * sp.cos(theta))) == 0   # no 2 B r w u
    assert phi[4].has(d.system.input) and not phi[3].has(d.system.input)
    pendulum = cached_design("pendulum").system
    x3, u = pendulum.states[2], pendulum.input
    assert sp.simplify(approximate_derivatives(cached_design("pendulum"))[3]
                       - sp.sin(x3) * u) == 0                                 # no x1 u^2


def test_approximate_linearisation_tracks_ballbeam():
    r = fi.simulate(cached_design("ballbeam"), "0.3*sin(0.5*t)", [0, 0.15, 0, 0], 20.0,
                    controller="approximate")
    assert r.status == "ok" and r.metrics["max_error"] < 1e-2


def test_switched_controller_passes_the_singularity():
    """From rest at x1 = -0.3 to y* = 0.25 the output crosses x1 = 0."""
    r = fi.simulate(cached_design("pendulum"), "0.25", [-0.3, 0, math.pi / 2], 20.0,
                    controller="switched")
    assert r.status == "ok" and r.metrics["final_error"] < 1e-4
    assert np.any(r.x[:, 0] < 0) and np.any(r.x[:, 0] > 0)


@pytest.mark.parametrize("model, reference, x0", [
    ("pendulum", "0.25", [0.2, 0, math.pi / 2]),
    ("ballbeam", "0.3", [0.2, 0, 0, 0]),
])
def test_linear_state_feedback_holds_near_equilibrium(model, reference, x0):
    r = fi.simulate(cached_design(model), reference, x0, 20.0, controller="linear")
    assert r.status == "ok" and r.metrics["final_error"] < 1e-4


def test_compare_report(tmp_path):
    d = cached_design("pendulum")
    summaries = compare(d, "c", ["y0", "0", "pi/2"], tmp_path,
                        controllers=["feedback:paper", "feedback:lookahead", "switched"],
                        values={"c": [-0.25, 0.25]}, grid={"y0": (-0.5, 0.5, 3)},
                        t_final=10.0, gains=[2, 6, 4], title="test")
    assert set(summaries) == {"feedback:paper", "feedback:lookahead", "switched"}
    for spec, summary in summaries.items():
        table = read_table(tmp_path / f"{spec.replace(':', '-')}.csv")
        timed = summarise(table)
        if "step_time" not in timed:            # timed by one more run of the first scenario
            assert summary.pop("step_time_from") == "the first scenario"
            timed.update({k: summary[k] for k in ("step_time", "solver_failures",
                                                    "step_overruns")})
        assert summary.pop("warnings") == []          # (the pendulum's holds: singular)
        assert summary == timed
        assert 0 < summary["step_time"]["median"] <= summary["step_time"]["max"]
        # tracked, recomputed from the columns by the documented rule
        ok = table["status"] == "ok"
        scale = np.fmax(table["reference_range"], table["initial_error"])
        within = table["rms_error_settled"] <= np.maximum(1e-3, 0.05 * scale)
        assert table["tracked"].tolist() == (ok & within).tolist()
        assert summary["tracked"] + summary["ok_not_tracked"] == summary["statuses"]["ok"]
        assert summary["scenarios"] == 6
        assert sum(summary["statuses"].values()) == 6
    report = (tmp_path / "report.md").read_text()
    assert "| feedback:paper |" in report and "status_map.png" in report
    assert "ok, not tracked" in report and "success" not in report
    page = (tmp_path / "report.html").read_text()
    assert "data:image/png;base64," in page and "<table>" in page
    # every table scrolls in its own box: eight controllers' columns overflow a page
    assert page.count("<table>") == page.count("<div class='wide'><table>") > 0
    assert (tmp_path / "status_map.png").stat().st_size > 5000


def test_region_grid_places_every_scenario():
    table = {"a": np.array([1.0, 1.0, 2.0, 2.0]), "b": np.array([0.0, 1.0, 0.0, 1.0]),
             "status": np.array(["ok", "singular", "ok", "diverged"], dtype=object),
             "final_error": np.array([0.1, 0.2, 0.3, 0.4])}
    xs, ys, grid = region_grid(table, "a", "b", "status")
    assert xs.tolist() == [1, 2] and ys.tolist() == [0, 1]
    assert grid.tolist() == [["ok", "ok"], ["singular", "diverged"]]
    _, _, errors = region_grid(table, "a", "b", "final_error")
    assert errors.tolist() == [[0.1, 0.3], [0.2, 0.4]]
