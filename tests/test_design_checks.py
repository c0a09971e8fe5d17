"""Lie derivatives against finite differences, gamma's defining relations,
backends, degenerate systems and the built-in models."""

import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.cli import main
from flatinput.engines.simulation import default_run
from flatinput.symbolic.calculus import available_backends

from conftest import CART, cached_design

SMALL = ["pendulum", "ballbeam", "linear3"]
EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "models"


def _numeric(exprs, args, system):
    return sp.lambdify(args, [sp.sympify(e).subs(system.nominal) for e in exprs])


@pytest.mark.parametrize("name", SMALL + [CART])
def test_lie_derivatives_by_finite_differences(name):
    d = cached_design(name)
    system = d.system
    x = system.states
    L = d.engine.compile(d._lie, x, system.nominal)  # h, L_f0 h, ..., L_f0^n h
    f0 = _numeric(system.drift, x, system)
    eps = 1e-6
    for point in d._samples[:5]:
        direction = np.array(f0(*point), dtype=float)
        fd = (L(point + eps * direction) - L(point - eps * direction))[0] / (2 * eps)
        exact = L(point)[0, 1:]
        np.testing.assert_allclose(exact, fd[:-1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", SMALL)
def test_output_derivatives_by_finite_differences(name):
    """Phi_{k+1} is the derivative of Phi_k along (f(x, u_0), u_1, u_2, ...)."""
    d = cached_design(name)
    system = d.system
    u = [sp.Symbol(f"u_{j}") for j in range(d.n + 1)]
    args = [*system.states, *u]
    phi = _numeric(d.output_derivatives, args, system)
    f = _numeric([e.subs(system.input, u[0]) for e in system.dynamics], args, system)
    eps = 1e-6
    for point in d._samples_with_inputs[:5]:
        direction = np.concatenate([np.array(f(*point), dtype=float), point[d.n + 1:], [0.0]])
        fd = (np.array(phi(*(point + eps * direction))) - np.array(phi(*(point - eps * direction)))
              ) / (2 * eps)
        exact = np.array(phi(*point), dtype=float)[1:]
        np.testing.assert_allclose(exact, fd[:-1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", SMALL + [CART])
def test_gamma_defining_relations(name):
    d = cached_design(name)
    assert d.flat_input_check < 1e-9
    if name != "cart_double_pendulum":  # symbolic check where expressions are small
        relations = d.observability_matrix * d.flat_input_vector_field
        n = d.n
        for k in range(n - 1):
            assert sp.simplify(relations[k]) == 0
        assert sp.simplify(relations[n - 1] - d.alpha) == 0


@pytest.mark.skipif("symengine" not in available_backends(), reason="symengine not installed")
@pytest.mark.parametrize("name", SMALL)
def test_backends_agree(name):
    a = cached_design(name, "symengine")
    b = cached_design(name, "sympy")
    assert (a.relative_degree, a.m) == (b.relative_degree, b.m)
    pairs = [*zip(a.output_derivatives, b.output_derivatives),
             (a.observability_det, b.observability_det),
             *zip(a.flat_input_vector_field, b.flat_input_vector_field)]
    for left, right in pairs:
        assert sp.simplify(left - right) == 0


def test_unobservable_drift_is_refused():
    system = fi.System(["x1", "x2", "x3"], "u", "x1", ["x2", "u", "-x3"], source="toy.yaml")
    with pytest.raises(fi.UnobservableError, match="not observable.*rank 2 < n = 3"):
        fi.design(system)


def test_input_that_cannot_reach_output_is_refused():
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1"])
    with pytest.raises(fi.InputNotEffectiveError, match="does not appear"):
        fi.design(system)


def test_flat_output_gives_static_compensator():
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-sin(x1) + (2 + cos(x1))*u"])
    d = fi.design(system)
    assert (d.relative_degree, d.m) == (2, 0)
    assert any("already flat" in note for note in d.notes)
    u0 = sp.Symbol("u_0")
    assert d.compensator.lhs.free_symbols <= {sp.Symbol("y_0"), u0}


def test_zero_alpha_is_refused():
    with pytest.raises(fi.AlphaError, match="vanishes"):
        fi.design(fi.load_model("pendulum"), alpha="x3 - x3")


def test_custom_alpha():
    d = fi.design(fi.load_model("pendulum"), alpha="sin(x3)")
    x3 = d.system.states[2]
    assert list(d.flat_input_vector_field) == [0, 0, 1]
    assert sp.simplify(d.io_flat.p_f - sp.sqrt(1 - sp.Symbol("y_2") ** 2)) == 0
    assert d.alpha == sp.sin(x3)


@pytest.mark.parametrize("name", ["pendulum", "ballbeam", "linear3", CART])
def test_builtin_design_and_json(name, capsys):
    start = time.perf_counter()
    code = main(["design", name, "--format", "json"])
    elapsed = time.perf_counter() - start
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    keys = {"name", "states", "input", "output", "parameters", "n", "relative_degree", "m",
            "observability_map", "observability_matrix", "observability_det", "alpha",
            "flat_input_vector_field", "ocf_map", "io_flat", "output_derivatives",
            "io_original", "compensator", "psi_uf", "psi_x", "relative_degree_singular_set"}
    assert keys <= set(data)
    n = data["n"]
    assert len(data["output_derivatives"]) == n + 1
    assert len(data["observability_matrix"]) == n
    # Every expression parses back and uses only the model's names plus y_k, u_k, u_f.
    system = fi.load_model(name)
    allowed = {s.name for s in (*system.states, system.input, *system.parameters)}
    allowed |= {f"y_{k}" for k in range(n + 1)} | {f"u_{k}" for k in range(n + 1)} | {"u_f"}
    texts = [*data["observability_map"], data["observability_det"], data["alpha"],
             *data["flat_input_vector_field"], *data["output_derivatives"]]
    if data["io_original"]:
        texts += [data["io_original"]["p"], data["compensator"], data["psi_uf"]]
    functions = {"sin", "cos", "tan", "sqrt", "exp", "log", "acos", "asin", "atan", "atan2",
                 "sinh", "cosh", "tanh", "pi", "E", "Eq"}
    for text in texts:
        if len(text) < 20_000:
            names = {s.name for s in sp.sympify(text).free_symbols}
        else:  # parsing megabytes back is slow; the identifiers tell the same
            names = set(re.findall(r"[A-Za-z_]\w*", text)) - functions
        assert names <= allowed
    # The printed det Q and Phi_n are the design's: equal values at a sampled point
    # (large ones are printed from the engine's form, not from the SymPy one).
    import symengine
    d = cached_design(name)
    rng = np.random.default_rng(1)
    point = {**{s.name: float(v) for s, v in zip(system.states, d._samples[0])},
             **{p.name: v for p, v in system.parameters.items()},
             **{f"u_{k}": float(rng.uniform(-1, 1)) for k in range(n + 1)}}
    for text, expr in [(data["observability_det"], d.numeric_expressions()["det_q"]),
                       (data["output_derivatives"][-1],
                        d.numeric_expressions()["output_derivatives"][-1])]:
        values = [complex(symengine.sympify(e).subs({symengine.Symbol(k): v
                                                       for k, v in point.items()}))
                  for e in (text, expr)]
        assert values[0] == pytest.approx(values[1], rel=1e-10)
    print(f"design {name}: {elapsed:.2f} s")  # timing for the closing note, not asserted


def test_other_formats(capsys):
    for fmt, marker in [("text", "compensator ="), ("markdown", "$$"),
                        ("latex", r"\begin{align*}"), ("html", "<math")]:
        assert main(["design", "pendulum", "--format", fmt]) == 0
        assert marker in capsys.readouterr().out


def test_a_multi_letter_name_is_upright_in_latex(tmp_path):
    """th1 is \\mathrm{th}_{1}, not th_{1} (t times h); omega1 stays \\omega_{1}."""
    model = tmp_path / "angles.yaml"
    model.write_text("name: angles\nstates: [th1, omega1]\ninput: u\noutput: th1\n"
                     "dynamics:\n  th1: omega1\n  omega1: -sin(th1) + u\n")
    latex = fi.design(fi.load_model(model)).to_latex()
    assert r"\dot{\mathrm{th}}_{1} &= \omega_{1}" in latex
    assert r"\sin{\left(\mathrm{th}_{1} \right)}" in latex and "th_{1}" not in latex


def test_latex_fragment_follows_the_paper_and_html_is_self_contained(capsys):
    d = cached_design("pendulum")
    latex = d.to_latex()
    titles = ["Model", "1. Observability", "2. Flat input", "3. Observer canonical form",
              "4. Output derivatives", "5. Original I/O", "6. Differential", "7. Internal dynamics"]
    positions = [latex.index(t) for t in titles]
    assert positions == sorted(positions)
    assert r"\sin{\left(x_{3} \right)}" in latex
    # the accent over the name, the subscript outside (issue 25: \dot{x_{1}})
    assert r"\dot{x}_{1} &= x_{2}" in latex and r"\dot{x_{1}}" not in latex
    assert r"\bar{x}_{3}" in latex
    # sections of formulas in align*, sentences (7, the notes) in lists that wrap
    assert latex.count(r"\begin{align*}") == len(titles) - 1
    assert latex.count(r"\begin{itemize}") == 2
    assert "data:image/png;base64," not in d.to_html()          # no run given: no figure
    page = d.to_html(run=default_run(d))
    assert "data:image/png;base64," in page
    assert "<script" not in page and 'src="http' not in page and "<link" not in page
    assert "Status ok" in page
    assert fi.design(fi.load_model("pendulum"))._repr_latex_().startswith("$$")
    # a notebook's HTML view: the page's derivation, in one div, without the page
    fragment = d._repr_html_()
    assert fragment.startswith("<div><h1>Flat-input design: ") and fragment.endswith("</div>")
    assert "<html" not in fragment and "<style" not in fragment
    assert fragment.count("<h2>") == page.count("<h2>") - 1 and "<math" in fragment


def test_a_state_dependent_factor_is_not_called_constant():
    """Two tanks in series: det Q depends on h1 through its denominator only (its
    numerator is constant): never zero, but not a constant either."""
    system = fi.System(["h1", "h2"], "u", "h2",
                       {"h1": "-sqrt(h1) + u", "h2": "sqrt(h1) - sqrt(h2)"},
                       domain=["h1 > 0", "h2 > 0"])
    zero = fi.design(system).observability_zero_set
    assert zero.on_domain == "nonzero"
    assert "never zero (its numerator is a nonzero constant)" in str(zero.description)
    linear = fi.design(fi.load_model("linear3")).observability_zero_set
    assert "is a nonzero constant" in str(linear.description)


@pytest.mark.parametrize("name", [CART, str(EXAMPLES / "tora.yaml")])
def test_the_latex_design_fits_the_page(name, tmp_path):
    """Long sums are broken over rows, inside products and quotients too, a wide
    matrix goes by its entries and a long sentence wraps: the cart's document had 18
    overfull lines up to 1193 pt too wide, and rows of 2,000 characters."""
    text = cached_design(name).to_latex(standalone=True)
    rows = [line for line in text.splitlines() if "&" in line and r"\parbox" not in line]
    assert max(map(len, rows)) <= 330, max(rows, key=len)[:300]    # (3 x LINE of source)
    assert "<expression" not in text          # (OT1 sets a bare < as an inverted !)
    if shutil.which("pdflatex") is None:      # (the typesetting check, where TeX is)
        return
    (tmp_path / "d.tex").write_text(text)
    run = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "d.tex"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:]
    assert "Overfull \\hbox" not in (tmp_path / "d.log").read_text(errors="replace")
