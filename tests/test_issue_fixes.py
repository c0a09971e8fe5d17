"""Runs that used to stop for the wrong reason: published models from examples/models/."""

import warnings
from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.sweep import sweep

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


@pytest.mark.parametrize("engine", ["python", "numpy"])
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
        table = sweep(d, "0.1 + 0.005*sin(0.5*t)", ["0.1", "438.54"], engine="numpy",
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
    """Van de Vusse CSTR on both branches at dt = 0.01 h: status ok, but the settled
    error is about half the reference's amplitude, so not tracked."""
    d = fi.design(fi.load_model(MODELS / "cstr_vdv.yaml"))
    r = fi.simulate(d, "1.0 + 0.05*sin(2*t)", x0, 5.0, dt=0.01, h=0.001, poles=[-10, -10],
                    u_init=u_init, compensator="exact")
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
              compensator="exact")
    tables = {e: sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], engine=e, **kw)
              for e in ("numpy", "scalar", "numba")}
    for table in tables.values():
        ok = table["status"] == "ok"
        bound = np.maximum(1e-3, 0.05 * table["reference_range"])
        assert table["tracked"].tolist() == (ok & (table["rms_error_settled"] <= bound)).tolist()
        np.testing.assert_allclose(table["reference_range"], tables["numpy"]["reference_range"],
                                   rtol=1e-9)
        assert table["tracked"].tolist() == tables["numpy"]["tracked"].tolist()
    assert tables["numpy"]["status"].tolist().count("ok") > int(tables["numpy"]["tracked"].sum())
    fewer = sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], metrics=["final_error"], **kw)
    assert "tracked" not in fewer
    with pytest.raises(fi.ModelError, match="tolerance"):
        sweep(d, "A*sin(w*t)", ["0", "A*w", "pi/2"], tolerance=-1, **kw)
