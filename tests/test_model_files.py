"""Model files: the built-ins load, bad files give one-line errors and exit code 2."""


import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.cli import main

GOOD = """\
name: test pendulum
states: [x1, x2, x3]
input: u
output: x1
parameters: {k: 1.0}
dynamics:
  x1: x2
  x2: -k*cos(x3) + x1*u**2
  x3: u
domain: ["x3 > 0", "x3 < pi"]
initial_state: [0, 0, pi/2]
"""


def test_builtins_listed_and_loadable():
    names = fi.list_models()
    assert {"pendulum", "ballbeam", "linear3", "cart_double_pendulum"} <= set(names)
    for name in names:
        system = fi.load_model(name)
        assert system.identifier == name
        assert len(system.dynamics) == system.n


def test_pendulum_file_matches_seed():
    system = fi.load_model("pendulum")
    x1, x2, x3 = system.states
    u = system.input
    assert system.dynamics == (x2, -sp.cos(x3) + x1 * u**2, u)
    assert system.alpha == sp.sin(x3) ** 2
    assert system.initial_state == pytest.approx((0, 0, np.pi / 2))


def test_good_file(tmp_path):
    path = tmp_path / "my-model.yaml"
    path.write_text(GOOD)
    system = fi.load_model(path)
    assert system.identifier == "my_model"
    assert system.parameters == {sp.Symbol("k"): 1.0}
    assert len(system.domain) == 2


def test_python_construction_with_sympy_objects():
    a, b, u = sp.symbols("a b u", real=True)
    system = fi.System([a, b], u, a, [b, -sp.sin(a) + u])
    assert system.dynamics[1].has(system.input)
    with pytest.raises(fi.ModelError, match="unknown name"):
        fi.System([a, b], u, a, [b, sp.Symbol("c")])


def test_cart_double_pendulum_matches_lagrangian():
    """The written-out accelerations equal M(q)^-1 (forces) of the Lagrangian."""
    system = fi.load_model("cart_double_pendulum")
    values = {s.name: v for s, v in system.parameters.items()}
    M, m1, m2, l1, l2, g = (values[k] for k in ("M", "m1", "m2", "l1", "l2", "g"))
    rhs = sp.lambdify([*system.states, system.input],
                      [e.subs(system.nominal) for e in system.dynamics])
    rng = np.random.default_rng(3)
    for _ in range(10):
        p, a, b, v, w1, w2, u = rng.uniform(-2, 2, 7)
        mass = np.array([
            [M + m1 + m2, (m1 + m2) * l1 * np.cos(a), m2 * l2 * np.cos(b)],
            [(m1 + m2) * l1 * np.cos(a), (m1 + m2) * l1**2, m2 * l1 * l2 * np.cos(a - b)],
            [m2 * l2 * np.cos(b), m2 * l1 * l2 * np.cos(a - b), m2 * l2**2]])
        forces = np.array([
            u + (m1 + m2) * l1 * np.sin(a) * w1**2 + m2 * l2 * np.sin(b) * w2**2,
            -m2 * l1 * l2 * np.sin(a - b) * w2**2 - (m1 + m2) * g * l1 * np.sin(a),
            m2 * l1 * l2 * np.sin(a - b) * w1**2 - m2 * g * l2 * np.sin(b)])
        expected = np.linalg.solve(mass, forces)
        got = np.array(rhs(p, a, b, v, w1, w2, u), dtype=float)
        np.testing.assert_allclose(got[3:], expected, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(got[:3], [v, w1, w2])


def _replace(old, new):
    assert old in GOOD
    return GOOD.replace(old, new)


BAD = {
    "yaml_syntax": ("states: [x1, x2\ninput: u\n", "YAML syntax error at line"),
    "not_mapping": ("- just\n- a list\n", "must hold a mapping"),
    "missing_field": (_replace("output: x1\n", ""), "output: required field is missing"),
    "unknown_field": (GOOD + "colour: red\n", "unknown field 'colour'"),
    "missing_equation": (_replace("  x3: u\n", ""), "missing equation for state 'x3'"),
    "extra_equation": (_replace("  x3: u\n", "  x3: u\n  x4: 1\n"), "'x4', which is not a state"),
    "duplicate_state": (_replace("[x1, x2, x3]", "[x1, x2, x2]"), "duplicate name 'x2'"),
    "duplicate_key": (_replace("  x3: u\n", "  x3: u\n  x3: 2*u\n"), "duplicate key 'x3'"),
    "name_clash": (_replace("{k: 1.0}", "{x1: 1.0}"), "declared more than once"),
    "reserved_t": (_replace("[x1, x2, x3]", "[x1, x2, t]"), "'t' is a reserved name"),
    "reserved_uf": (_replace("input: u", "input: u_f"), "'u_f' is a reserved name"),
    "reserved_u0": (_replace("{k: 1.0}", "{u_0: 1.0}"), "'u_0' is a reserved name"),
    "reserved_y1": (_replace("[x1, x2, x3]", "[y_1, x2, x3]"), "'y_1' is a reserved name"),
    "unknown_symbol": (_replace("x2: -k*cos(x3)", "x2: -c*cos(x3)"), "unknown name 'c'"),
    "unknown_function": (_replace("cos(x3)", "cosine(x3)"), "unknown function 'cosine'"),
    "non_numeric_parameter": (_replace("{k: 1.0}", "{k: heavy}"), "parameters.k"),
    "list_parameter": (_replace("{k: 1.0}", "{k: [1, 2]}"), "parameters.k"),
    "output_uses_input": (_replace("output: x1", "output: x1 + u"), "must not depend on the input"),
    "import_call": (_replace("x1: x2", "x1: __import__('os').system('touch MARKER')"),
                    "dunder name '__import__'"),
    "class_walk": (_replace("x1: x2", "x1: ().__class__.__bases__"), "dunder name"),
    "lambda": (_replace("x1: x2", 'x1: "(lambda: 0)()"'), "dynamics.x1: '(lambda: 0)()': a lambda"),
    "python_tag": (GOOD + "alpha: !!python/object/apply:os.system ['touch MARKER']\n",
                   "YAML syntax error"),
    "bad_domain": (_replace('"x3 > 0"', '"x3 = 0"'), "domain[0]"),
    "bad_initial": (_replace("[0, 0, pi/2]", "[0, 0]"), "initial_state: 2 values for 3 states"),
    "bool_equation": (_replace("x3: u", "x3: yes"), "dynamics.x3"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_model_file(case, tmp_path, capsys, monkeypatch):
    text, part = BAD[case]
    monkeypatch.chdir(tmp_path)
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    code = main(["design", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1, err  # one line, no traceback
    assert str(path) in err
    assert part in err
    assert "Traceback" not in err
    assert not (tmp_path / "MARKER").exists()


def test_unknown_model_name(capsys):
    assert main(["design", "no_such_model"]) == 2
    err = capsys.readouterr().err
    assert "no_such_model" in err and "pendulum" in err


def test_bad_alpha_option(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["design", "pendulum", "--alpha", "__import__('os').system('touch MARKER')"]) == 2
    err = capsys.readouterr().err
    assert "alpha" in err and "dunder" in err
    assert not (tmp_path / "MARKER").exists()


def test_the_example_models_load_by_name_as_from_their_files(capsys):
    """examples/models ships in the package (the wheel holds it; in a clone the
    package's examples folder is a link to it): every file there loads by its name."""
    from pathlib import Path
    from flatinput.model.builtin import list_examples, list_models
    folder = Path(__file__).resolve().parent.parent / "examples" / "models"
    names = sorted(p.stem for p in folder.glob("*.yaml"))
    assert list_examples() == names and not set(names) & set(list_models())
    for name in names:
        by_name, by_file = fi.load_model(name), fi.load_model(folder / f"{name}.yaml")
        assert (by_name.dynamics, by_name.output, by_name.domain) == (
            by_file.dynamics, by_file.output, by_file.domain)
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "example models" in out and all(name in out for name in names)
    with pytest.raises(fi.ModelError, match="examples: bioreactor_haldane, boost"):
        fi.load_model("no_such_model")
