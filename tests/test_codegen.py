"""Generated closed-loop kernels: numba and the Python engine agree, the fallback works."""

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.results.metrics import METRIC_NAMES, TIMING_METRICS
from flatinput.engines import codegen
from flatinput.laws.compensators import make_compensator
from flatinput.model.expressions import parse_expression
from flatinput.symbolic.kernels import numeric_model
from flatinput import sweep

from conftest import cached_design, on_the_cart_worker

FAMILIES = [
    ("c", ["y0", "0", "pi/2"], {"c": [-0.75, -0.25, 0.25, 0.75], "y0": [-0.8, -0.3, 0.2, 0.6]}),
    ("A*sin(w*t)", ["0", "A*w", "pi/2"], {"A": [0.2, 0.4, 0.8], "w": [0.3, 0.7, 1.5]}),
]


def _assert_tables_equal(a, b, rtol=1e-9):
    """Equal results; the Python engine's own step times are not results (left out)."""
    timing = set(TIMING_METRICS)
    assert [k for k in a if k not in timing] == [k for k in b if k not in timing]
    for key in (k for k in a if k not in timing):
        if a[key].dtype == object:
            assert list(a[key]) == list(b[key]), key
        else:
            np.testing.assert_allclose(a[key], b[key], rtol=rtol, atol=1e-12, err_msg=key)


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
@pytest.mark.parametrize("compensator", ["paper", "strict", "exact", "implicit", "lookahead",
                                         "implicit_lookahead"])
@pytest.mark.parametrize("family", range(len(FAMILIES)))
def test_numba_equals_python_on_public_grid(compensator, family):
    reference, x0, values = FAMILIES[family]
    d = cached_design("pendulum")
    options = dict(values=values, t_final=20.0, gains=[2, 6, 4], compensator=compensator,
                   controller="feedback")
    _assert_tables_equal(sweep(d, reference, x0, engine="numba", **options),
                         sweep(d, reference, x0, engine="python", **options))


def test_plain_python_fallback_and_cache(tmp_path, monkeypatch, capsys):
    """Without numba the generated module runs as Python, equal to the Python engine."""
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "numba_available", lambda: False)
    d = cached_design("pendulum")
    names = ["c", "y0"]
    symbols = {k: sp.Symbol(k) for k in names}
    reference = parse_expression("c", {"t": sp.Symbol("t"), **symbols})
    x0 = [parse_expression(e, symbols) for e in ("y0", "0", "pi/2")]
    compensator = make_compensator("exact", numeric_model(d), 0.1)
    module, _ = codegen.compiled_sweep_kernel(d, compensator, reference, x0, names)
    assert list(tmp_path.glob("kernels/flatinput_kernel_*.py"))
    again, seconds = codegen.compiled_sweep_kernel(d, compensator, reference, x0, names)
    assert again is module and seconds == 0.0
    values = np.array([[0.25, -0.3], [-0.25, 0.6]])
    raw = codegen.run_kernel(module, values, np.zeros((2, 0)), np.array([2.0, 6.0, 4.0]),
                             np.array([5.0, 0.1, 0.01, 0.0, 1.0, 1e6, 2.5, -np.inf, np.inf,
                                       np.inf]))
    table = sweep(d, "c", ["y0", "0", "pi/2"], values={"c": [0.25]}, grid={"y0": (-0.3, -0.3, 1)},
                  t_final=5.0, gains=[2, 6, 4], compensator="exact", engine="python",
                  controller="feedback")
    assert raw[0, codegen.ROW["max_error"]] == pytest.approx(table["max_error"][0], rel=1e-9)
    assert raw[0, codegen.ROW["final_error"]] == pytest.approx(table["final_error"][0],
                                                             rel=1e-9, abs=1e-14)
    # and the automatic engine choice falls back to the Python engine, saying so once
    from flatinput.sweeps import preparation as sweep_module
    monkeypatch.setattr(sweep_module, "_SAID", set())
    assert sweep_module.choose_engine({"compensator": "exact"}, []) == "python"
    assert sweep_module.choose_engine({"compensator": "lookahead"}, []) == "python"
    said = capsys.readouterr().err
    assert said.count("numba is not installed here") == 1 and "Python engine" in said


def test_engine_choice():
    from flatinput.sweeps.preparation import choose_engine as _engine
    assert _engine({"controller": "switched"}, []) == "python"
    # secant is declared like exact: every engine runs it (it moved to the declared form last)
    assert _engine({"compensator": "secant"}, []) == ("numba" if codegen.numba_available()
                                                      else "python")
    assert _engine({"compensator": "exact", "noise": 0.01}, []) == (
        "numba" if codegen.numba_available() else "python")     # noise: the step program's
    with pytest.raises(fi.OptionError, match="python engine only"):
        _engine({"controller": "linear", "engine": "numba"}, [])
    with pytest.raises(fi.OptionError, match="unknown engine 'numpy'.*NumPy engine is retired"):
        _engine({"engine": "numpy"}, [])
    with pytest.raises(fi.OptionError, match="unknown engine"):
        _engine({"engine": "gpu"}, [])


def test_kernel_source_names_model_symbols_safely():
    """States named like generated temporaries (x0, x1, _c0) cannot collide."""
    system = fi.System(["x0", "x1"], "u", "x0", ["x1", "-x0 + u"])
    d = fi.design(system)
    table = sweep(d, "0.5", ["a", "0"], values={"a": [0.0, 0.2]}, t_final=5.0, dt=0.05,
                  h=0.005, compensator="exact", engine="python")
    single = fi.simulate(d, "0.5", [0.2, 0], 5.0, dt=0.05, h=0.005, compensator="exact")
    assert table["final_error"][1] == pytest.approx(single.metrics["final_error"], rel=1e-9)
    if codegen.numba_available():
        compiled = sweep(d, "0.5", ["a", "0"], values={"a": [0.0, 0.2]}, t_final=5.0, dt=0.05,
                         h=0.005, compensator="exact", engine="numba")
        _assert_tables_equal(compiled, table)


@on_the_cart_worker
def test_large_models_sweep_on_the_python_engine_unless_told(monkeypatch, capsys):
    """A design whose kernel compiles for minutes runs on the Python engine by default,
    saying why once; engine="numba" compiles it (said too)."""
    from flatinput.sweeps import preparation
    monkeypatch.setattr(preparation, "_SAID", set())
    d = cached_design("cart_double_pendulum")
    assert preparation.choose_engine({"compensator": "exact"}, [], d) == "python"
    assert preparation.choose_engine({"compensator": "exact"}, [], d) == "python"
    said = capsys.readouterr().err
    assert said.count("compiles for minutes") == 1 and "runs on the Python engine" in said
    if codegen.numba_available():
        assert preparation.choose_engine({"compensator": "exact", "engine": "numba"}, [],
                                         d) == "numba"
        assert "compiles for minutes" in capsys.readouterr().err


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
@pytest.mark.parametrize("compensator", ["paper", "exact", "implicit_lookahead", "secant"])
def test_compiled_single_run_equals_reference_simulator(compensator):
    """simulate(engine="numba") against simulate() on the public grid: same trajectories,
    to 1e-9 or, where the run itself amplifies rounding more, to ten times what one ulp
    of x(0) changes in it (implicit_lookahead on 0.4 sin(0.7 t) turns 3e-16 at the
    first sample into 1.1e-10 in u: the engines print their model functions apart)."""
    from flatinput.studies.reproduce import public_grid
    d = cached_design("pendulum")
    for scenario in public_grid():
        a = fi.simulate(d, scenario.reference, scenario.x0, 20.0, gains=[2, 6, 4],
                        compensator=compensator, controller="feedback")
        b = fi.simulate(d, scenario.reference, scenario.x0, 20.0, gains=[2, 6, 4],
                        compensator=compensator, engine="numba", controller="feedback")
        nudged = list(scenario.x0)
        big = int(np.argmax(np.abs(nudged)))          # one ulp of its largest entry
        nudged[big] = np.nextafter(nudged[big], np.inf)
        c = fi.simulate(d, scenario.reference, nudged, 20.0, gains=[2, 6, 4],
                        compensator=compensator, engine="numba", controller="feedback")
        assert (a.status, a.status_time) == (b.status, b.status_time)
        assert len(a.t) == len(b.t)
        for name in ("x", "u", "u_f", "y", "y_ref"):
            ulp = np.abs(getattr(c, name) - getattr(b, name)) if len(c.t) == len(b.t) else 0
            allowed = 1e-9 * np.abs(getattr(a, name)) + 1e-11 + 10 * ulp
            assert np.all(np.abs(getattr(b, name) - getattr(a, name)) <= allowed), name
        for key in METRIC_NAMES:            # (step times are the simulator's own)
            value = a.metrics[key]
            assert (value is None) == (b.metrics[key] is None)
            if value is not None:
                assert b.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_compiled_single_run_refuses_what_it_does_not_cover():
    d = cached_design("pendulum")
    with pytest.raises(fi.OptionError, match="engine='numba' needs"):
        fi.simulate(d, "0", [0.1, 0, 1.5], 1.0, controller="static", engine="numba")
    with pytest.raises(fi.OptionError, match="unknown engine"):
        fi.simulate(d, "0", [0.1, 0, 1.5], 1.0, engine="gpu")


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
def test_det_q_sign_check_kept_where_det_q_may_vanish():
    """The ball and beam's det Q changes sign on the domain: the kernel keeps the check,
    and its exits (det Q sign changes, see the simulate message) match the Python engine."""
    d = cached_design("ballbeam")
    options = dict(values={"A": [0.5, 1.0, 2.0], "w": [1.0, 2.0]}, t_final=5.0,
                   compensator="exact")
    compiled = sweep(d, "A*sin(w*t)", ["0", "A*w", "0", "0"], engine="numba", **options)
    _assert_tables_equal(compiled, sweep(d, "A*sin(w*t)", ["0", "A*w", "0", "0"],
                                         engine="python", **options))
    assert list(compiled["status"]).count("left_domain") >= 2
    single = fi.simulate(d, "1.0*sin(2.0*t)", [0, 2.0, 0, 0], 5.0, compensator="exact")
    assert "det Q changed sign" in single.message
    reference = parse_expression("A*sin(w*t)", {"t": sp.Symbol("t"), "A": sp.Symbol("A"),
                                                "w": sp.Symbol("w")})
    sources = {}
    for name in ("ballbeam", "pendulum"):
        design = cached_design(name)
        compensator = make_compensator("exact", numeric_model(design), 0.1)
        x0 = [sp.Integer(0)] * design.n
        sources[name] = codegen.kernel_source(design, compensator, reference, x0, ["A", "w"])
    assert "signum(pending_dq) == sign" in sources["ballbeam"]
    assert "signum(pending_dq) == sign" not in sources["pendulum"]   # proved nonzero there


@pytest.mark.parametrize("engine", ["numba", "python"])
def test_metric_selection(engine):
    """Fewer metric columns: the same values, the others absent; unknown names refused."""
    if engine == "numba" and not codegen.numba_available():
        pytest.skip("numba not installed")
    d = cached_design("pendulum")
    reference, x0, values = FAMILIES[0]
    # (the metric columns are the loop's, whatever the law: the continuous one compiles
    # in half the plan's time and runs the Python engine's grid 10x faster)
    options = dict(values=values, t_final=10.0, gains=[2, 6, 4], compensator="exact",
                   controller="feedback", engine=engine)
    full = sweep(d, reference, x0, **options)
    chosen = ["min_abs_det_q", "final_error"]
    lean = sweep(d, reference, x0, metrics=chosen, **options)
    timing = list(TIMING_METRICS) if engine == "python" else []   # its own step times
    assert list(lean) == ["scenario", "c", "y0", "status", "status_time", "final_error",
                          "min_abs_det_q", *timing]
    _assert_tables_equal(lean, {k: full[k] for k in lean}, rtol=0)
    assert len(set(lean["status"])) > 1          # successes and failures alike
    with pytest.raises(fi.OptionError, match="metrics.*unknown metric.*'rms'"):
        sweep(d, reference, x0, metrics=["rms"], **options)


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
@pytest.mark.parametrize("bound, when", [(1e6, 0.05), (float("inf"), 0.07)])
def test_divergence_is_caught_with_any_bound(bound, when):
    """A plant with finite escape time (a x2^2, unmodelled: nominal a = 0) ends 'diverged'
    at the same time on every engine: at |x| > bound, or at the first non-finite state."""
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "a*x2**2 + u"], parameters={"a": 0.0})
    d = fi.design(system)
    options = dict(values={"a": [0.0, 5.0], "v0": [5.0]}, poles=[-1, -1], compensator="exact",
                   divergence_bound=bound, t_final=5.0)
    tables = [sweep(d, "0", ["0", "v0"], engine=e, **options)
              for e in ("numba", "python")]
    for other in tables[1:]:
        _assert_tables_equal(tables[0], other)
    assert list(tables[0]["status"]) == ["ok", "diverged"]
    assert tables[0]["status_time"][1] == pytest.approx(when)


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
def test_an_equation_solved_by_newton_runs_on_the_compiled_kernel(tmp_path):
    """sin(u) is not polynomial: the step program's Newton solves it on every engine
    (it was the retired NumPy engine's alone)."""
    from flatinput.laws.spec import LoopSpec
    from flatinput.sweeps.preparation import choose_engine
    d = fi.design(fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + sin(u) + u"]))
    spec = LoopSpec.make(d, 5.0, compensator="exact")
    assert choose_engine({"compensator": "exact"}, [], d, spec) == "numba"
    kw = dict(t_final=8.0, compensator="exact", poles=[-1, -1])
    tables = {engine: sweep(d, "A*sin(0.7*t)", ["0", "0"], values={"A": [0.2, 0.5, 1.0]},
                            engine=engine, **kw) for engine in ("numba", "python")}
    assert list(tables["numba"]["status"]) == ["ok"] * 3
    assert list(tables["python"]["status"]) == list(tables["numba"]["status"])
    for name in ("max_error", "rms_error", "max_abs_u", "final_error"):
        np.testing.assert_allclose(tables["python"][name], tables["numba"][name],
                                   rtol=1e-9, atol=1e-13, err_msg=name)
    single = fi.simulate(d, "0.5*sin(0.7*t)", [0, 0], engine="numba", **kw)
    assert single.metrics["max_error"] == pytest.approx(tables["python"]["max_error"][1],
                                                        rel=1e-9)
    # (and in C: tests/test_export_c.py, the same equation's step against the simulator)


@pytest.mark.skipif(not codegen.numba_available(), reason="numba not installed")
def test_the_feedforward_law_runs_on_the_compiled_kernel():
    """The open-loop law (the state placed on the reference by the closed-form
    output_state_map, v = y*_n) is a piece of the step program: the kernel runs what
    the Python engine runs."""
    from flatinput.sweeps.preparation import choose_engine
    d = cached_design("pendulum")
    kw = dict(compensator="exact", controller="feedforward", t_final=10.0)
    assert choose_engine({"controller": "feedforward", "compensator": "exact"}, [], d) == \
        "numba"
    a = fi.simulate(d, "0.3*sin(0.5*t)", [0, 0.15, 1.5708], **kw)
    b = fi.simulate(d, "0.3*sin(0.5*t)", [0, 0.15, 1.5708], engine="numba", **kw)
    assert a.status == b.status == "ok"
    for name in ("x", "u", "u_f"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-9, atol=1e-12)
    tables = {engine: sweep(d, "0.3*sin(0.5*t) + c", ["c", "0.15", "pi/2"],
                            values={"c": [-0.2, 0.0, 0.2]}, engine=engine, **kw)
              for engine in ("numba", "python")}
    for name in ("max_error", "rms_error", "max_abs_u", "final_error"):
        np.testing.assert_allclose(tables["python"][name], tables["numba"][name], rtol=1e-9,
                                   err_msg=name)
    assert list(tables["numba"]["status"]) == list(tables["python"]["status"])


def test_feedforward_without_a_closed_form_state_map_runs_on_python():
    """Without x = X(y, u) in closed form (y' = x2 + sin(x2)/2) only the Python engine
    (Newton on the state) places the state: the others say why, and a sweep runs
    there, as simulate() does."""
    from flatinput.sweeps.preparation import choose_engine
    d = fi.design(fi.System(["x1", "x2"], "u", "x1", ["x2 + sin(x2)/2", "u"],
                            domain=["x2 > -1", "x2 < 1"]))
    assert d.output_state_map is None
    options = {"controller": "feedforward", "compensator": "exact"}
    assert choose_engine(options, [], d) == "python"
    with pytest.raises(fi.OptionError, match="closed form x = X"):
        choose_engine(dict(options, engine="numba"), [], d)
    kw = dict(controller="feedforward", compensator="exact", t_final=5.0)
    table = sweep(d, "c*sin(t)", ["0", "0.1"], values={"c": [0.1]}, **kw)
    single = fi.simulate(d, "0.1*sin(t)", [0, 0.1], **kw)
    assert table["status"][0] == single.status == "ok"
    assert table["max_error"][0] == pytest.approx(single.metrics["max_error"], rel=1e-9)
