"""Sweeps: scenario expansion, rows against simulate(), resume, Dask."""

import importlib.util
import os

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput import read_table, sweep
from flatinput.results.metrics import TIMING_METRICS
from flatinput.sweeps.scenarios import expand_scenarios

from conftest import cached_design, on_the_cart_worker, on_the_default_kernel_worker


def test_expansion_is_exact_and_seeded():
    names, table = expand_scenarios(values={"a": [1, 2, 3]}, grid={"b": (0, 1, 5)})
    assert names == ["a", "b"] and table.shape == (15, 2)
    assert table[:5, 0].tolist() == [1] * 5 and table[:5, 1].tolist() == [0, .25, .5, .75, 1]
    names, table = expand_scenarios(values={"a": [1, 2]}, random={"r": (-1, 1)}, samples=4,
                                    seed=7)
    assert names == ["a", "r"] and table.shape == (8, 2)
    draws = np.random.default_rng(7).uniform([-1], [1], size=(4, 1))[:, 0]
    np.testing.assert_array_equal(table[:4, 1], draws)
    np.testing.assert_array_equal(table[4:, 1], draws)
    _, again = expand_scenarios(values={"a": [1, 2]}, random={"r": (-1, 1)}, samples=4, seed=7)
    np.testing.assert_array_equal(table, again)
    with pytest.raises(fi.OptionError, match="swept twice"):
        expand_scenarios(values={"a": [1]}, grid={"a": (0, 1, 2)})
    with pytest.raises(fi.OptionError, match="samples"):
        expand_scenarios(random={"a": (0, 1)})


def test_sweep_matches_single_runs_with_mismatch_noise_and_dt():
    d = cached_design("ballbeam")
    table = sweep(d, "A*sin(0.5*t)", ["0", "0.5*A", "0", "0"],
                  values={"A": [0.1, 0.3], "B": [0.7143, 0.8], "dt": [0.1, 0.05]},
                  t_final=10.0, compensator="exact", poles=[-1] * 4, noise=1e-3, noise_seed=5)
    assert len(table["scenario"]) == 8
    for i in range(8):
        a, b, dt = (float(table[k][i]) for k in ("A", "B", "dt"))
        single = fi.simulate(d, f"{a!r}*sin(0.5*t)", [0, 0.5 * a, 0, 0], 10.0, dt=dt,
                             compensator="exact", poles=[-1] * 4, plant_parameters={"B": b},
                             noise={"std": 1e-3, "seed": 5 + i})
        assert table["status"][i] == single.status
        assert table["max_error"][i] == pytest.approx(single.metrics["max_error"], rel=1e-9)
        assert table["max_abs_u"][i] == pytest.approx(single.metrics["max_abs_u"], rel=1e-9)


def test_sweep_name_checks():
    d = cached_design("pendulum")
    with pytest.raises(fi.OptionError, match="appears in neither"):
        sweep(d, "0", ["0.1", "0", "1.5"], values={"q": [1]})
    with pytest.raises(fi.OptionError, match="unswept name"):
        sweep(d, "c*t", ["y0", "0", "1.5"], values={"y0": [1]})
    # a model parameter sets the plant: in the reference it is refused before any work
    bb = cached_design("ballbeam")
    with pytest.raises(fi.OptionError, match="uses the model parameter"):
        sweep(bb, "B*sin(t)", ["0", "0", "0", "0"], values={"B": [0.5, 0.7]})


def test_resume_refuses_another_sweep(tmp_path):
    d = cached_design("pendulum")
    out = tmp_path / "s.csv"
    partial = tmp_path / "s.csv.partial"
    partial.write_text("# flatinput sweep 0000\nscenario\n")     # flatinput 0.1's layout
    with pytest.raises(fi.FileError, match="older flatinput"):
        sweep(d, "c", ["0.1", "0", "1.5"], values={"c": [0.1]}, out=out, resume=True,
              t_final=1.0)
    partial.unlink()
    partial.mkdir()
    (partial / "sweep.json").write_text('{"flatinput sweep": "0000", "version": 2}')
    (partial / "rows.csv").write_text("scenario\n")
    with pytest.raises(fi.FileError, match="different sweep"):
        sweep(d, "c", ["0.1", "0", "1.5"], values={"c": [0.1]}, out=out, resume=True,
              t_final=1.0)
    assert (partial / "rows.csv").read_text() == "scenario\n" and not out.exists()


def test_dask_local_cluster_gives_the_same_table():
    distributed = pytest.importorskip("distributed")
    d = cached_design("pendulum")
    # (the loop of test_codegen's public grid: one kernel compiled for both)
    options = dict(values={"c": [-0.25, 0.25]}, grid={"y0": (-0.5, 0.5, 6)}, t_final=5.0,
                   gains=[2, 6, 4], compensator="exact", controller="feedback", chunk_size=4)
    local = sweep(d, "c", ["y0", "0", "pi/2"], **options)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True) as cluster:
        remote = sweep(d, "c", ["y0", "0", "pi/2"], scheduler=cluster.scheduler_address,
                       **options)
    assert list(remote) == list(local)
    for key in local:
        if local[key].dtype == object:
            assert list(remote[key]) == list(local[key])
        else:
            np.testing.assert_array_equal(remote[key], local[key])


def test_cli_sweep_and_read_table(tmp_path, capsys):
    from flatinput.cli import main
    out = tmp_path / "s.csv"
    assert main(["sweep", "pendulum", "--reference", "A*sin(w*t)", "--x0", "0,A*w,pi/2",
                 "--values", "A=0.2,0.4", "--random", "w=0.3:1.5", "--samples", "3",
                 "--gains", "2,6,4", "--compensator", "lookahead", "--out", str(out),
                 "--jobs", "2", "--controller", "feedback"]) == 0   # (test_codegen's kernel)
    assert "6 scenarios" in capsys.readouterr().out
    table = read_table(out)
    assert list(table)[:4] == ["scenario", "A", "w", "status"]
    assert len(table["status"]) == 6 and set(table["status"]) <= set(fi.engines.simulation.STATUSES)
    assert np.all((table["w"] >= 0.3) & (table["w"] <= 1.5))


def test_cli_sweep_metrics_option(tmp_path, capsys):
    from flatinput.cli import main
    out = tmp_path / "s.csv"
    args = ["sweep", "pendulum", "--reference", "0", "--x0", "y0,0,pi/2", "--values",
            "y0=0.1,-0.2", "--t-final", "2", "--out", str(out)]
    assert main([*args, "--metrics", "final_error,max_abs_u"]) == 0
    assert list(read_table(out)) == ["scenario", "y0", "status", "status_time", "final_error",
                                      "max_abs_u"]
    capsys.readouterr()
    assert main([*args, "--metrics", "final_error,overshoot"]) == 2
    error = capsys.readouterr().err
    assert "metrics" in error and "'overshoot'" in error and "Traceback" not in error


def test_result_files_get_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "s.csv"
        # (the loop of test_t_final_defaults_to_twenty_seconds_on_every_engine: one kernel)
        sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], values={"c": [0.1]},
              gains=[2, 6, 4], compensator="lookahead", t_final=1.0, out=out)
        assert (out.stat().st_mode & 0o777) == 0o644
    finally:
        os.umask(old)


@on_the_cart_worker
def test_six_state_model_sweeps_on_the_python_engine():
    d = cached_design("cart_double_pendulum")
    table = sweep(d, "A*sin(0.5*t)", ["0"] * 6, values={"A": [0.05, 0.1]}, t_final=1.0,
                  dt=0.05, h=0.005, compensator="exact")
    for a, max_error in zip((0.05, 0.1), table["max_error"]):
        single = fi.simulate(d, f"{a}*sin(0.5*t)", [0] * 6, 1.0, dt=0.05, h=0.005,
                             compensator="exact")
        assert single.status == "ok"
        assert max_error == pytest.approx(single.metrics["max_error"], rel=1e-9)


def test_t_final_defaults_to_twenty_seconds_on_every_engine():
    d = cached_design("pendulum")
    for engine in ("numba", "python"):
        table = sweep(d, "c", ["0.1", "0", "pi/2"], values={"c": [0.1]}, gains=[2, 6, 4],
                      compensator="lookahead", engine=engine)
        assert table["status"][0] == "ok" and table["duration"][0] == pytest.approx(20.0)


def test_sweep_uses_the_design_it_is_given_and_workers_rebuild_its_recipe():
    """A design made with another backend, samples and seed is not replaced."""
    from flatinput.sweeps import loops
    system = fi.load_model("pendulum")
    d = fi.design(system, alpha="sin(x3)**2", backend="sympy", samples=16, seed=3)
    kw = dict(grid={"y0": (-0.3, 0.3, 4)}, t_final=2.0, gains=[2, 6, 4], compensator="exact",
              engine="python", chunk_size=2)
    here = sweep(d, "0.1", ["y0", "0", "pi/2"], **kw)
    assert loops._DESIGNS[d.recipe.fingerprint()] is d
    rebuilt = d.recipe.build()
    assert (rebuilt.engine.name, rebuilt.recipe) == ("sympy", d.recipe)
    assert rebuilt.alpha == d.alpha == sp.sin(sp.Symbol("x3")) ** 2
    # worker processes rebuild the same design from the recipe: the same table
    loops._DESIGNS.clear()
    there = sweep(d, "0.1", ["y0", "0", "pi/2"], jobs=2, **kw)
    assert list(there) == list(here)
    for key in (k for k in here if k not in TIMING_METRICS):    # (step times: the runs' own)
        np.testing.assert_array_equal(there[key], here[key])
    with pytest.raises(fi.OptionError, match="alpha is given twice"):
        sweep(d, "0.1", ["y0", "0", "pi/2"], alpha="sin(x3)", **kw)
    with pytest.raises(fi.OptionError, match="unknown option.*t_end"):
        sweep(d, "0.1", ["y0", "0", "pi/2"], t_end=3.0, **kw)


def test_mismatch_is_a_grid_axis_of_the_plants_parameter(tmp_path, capsys):
    """--mismatch k=-10%:10%:3 sweeps the plant's k at 0.9, 1 and 1.1 times nominal; the
    controller keeps the nominal (the nominal row is the unmismatched run)."""
    from pathlib import Path
    from flatinput.cli import main

    model = str(Path(__file__).resolve().parent.parent / "examples" / "models" / "maglev.yaml")
    out = tmp_path / "m.csv"
    args = ["sweep", model, "--reference", "0.05 + 0.01*sin(t)", "--x0", "0.05,0,6.2642",
            "--poles=-5,-5,-5", "--u-init", "6.2642", "--t-final", "10", "--dt", "0.01",
            "--h", "0.001", "--controller", "sampled", "--engine", "python", "--jobs", "1",
            "--out", str(out)]
    assert main([*args, "--mismatch", "k=-10%:10%:3"]) == 0
    table = read_table(out)
    assert np.allclose(table["k"], [0.0009, 0.001, 0.0011])
    nominal = fi.simulate(cached_design(model), "0.05 + 0.01*sin(t)", [0.05, 0, 6.2642], 10.0,
                          dt=0.01, h=0.001, poles=[-5, -5, -5], u_init=6.2642,
                          controller="sampled")
    assert table["final_error"][1] == pytest.approx(nominal.metrics["final_error"], rel=1e-6)
    # (measured: 1.2e-6 both sides against 1.5e-8)
    assert min(table["final_error"][0], table["final_error"][2]) > 10 * table["final_error"][1]
    assert main([*args, "--mismatch", "q=-10%:10%:3"]) == 2
    assert "a parameter of the model (m, k, g" in capsys.readouterr().err
    assert main([*args, "--mismatch", "k=-10%:10%:3", "--grid", "k=0.001:0.002:2"]) == 2


@on_the_default_kernel_worker
def test_a_result_file_says_what_made_it(tmp_path):
    """Provenance: the CSV's sidecar and the Parquet/Feather schema metadata hold the
    model, reference, x0, options and version."""
    import json
    from flatinput import __version__
    design = fi.design(fi.load_model("pendulum"))
    outs = [tmp_path / "r.csv"]
    if importlib.util.find_spec("pyarrow"):
        outs += [tmp_path / "r.parquet", tmp_path / "r.feather"]
    for out in outs:
        # (the sweep of test_plans: its kernel)
        fi.sweep(design, "0", ["y0", "0", "pi/2"], values={"y0": [0.1, 0.3]}, t_final=2.0,
                 gains=[2, 6, 4], out=out, keep=False)
        if out.suffix == ".csv":
            text = (tmp_path / "r.csv.provenance.json").read_text()
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq
            schema = (pq.read_schema(out) if out.suffix == ".parquet" else
                      pa.ipc.open_file(out).schema)
            text = schema.metadata[b"flatinput"].decode()
        made = json.loads(text)
        assert made["model"] == "pendulum" and made["reference"] == "0"
        assert made["x0"] == ["y0", "0", "pi/2"] and made["scenarios"] == 2
        assert made["options"]["gains"] == [2, 6, 4] and made["flatinput"] == __version__
        assert fi.read_table(out)["scenario"].tolist() == [0, 1]
