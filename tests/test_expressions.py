"""The safe expression language: what it accepts and what it refuses."""

import math

import pytest
import sympy as sp

from flatinput.errors import ExpressionError
from flatinput.model.expressions import parse_expression, parse_inequalities, parse_number

x, y = sp.symbols("x y")
NAMES = {"x": x, "y": y}


@pytest.mark.parametrize("text, expected", [
    ("x**2 - cos(y)", x**2 - sp.cos(y)),
    ("-x + +y", y - x),
    ("sqrt(x)*exp(-y)/2", sp.sqrt(x) * sp.exp(-y) / 2),
    ("atan2(y, x) + pi*E", sp.atan2(y, x) + sp.pi * sp.E),
    ("1/2", sp.Rational(1, 2)),
    (3, sp.Integer(3)),
    (0.25, sp.Float(0.25)),
])
def test_accepted(text, expected):
    assert sp.simplify(parse_expression(text, NAMES) - expected) == 0


@pytest.mark.parametrize("text, part", [
    ("__import__('os').system('true')", "'__import__'"),
    ("().__class__.__bases__", "dunder"),
    ("x.real", "attribute access"),
    ("x[0]", "subscript"),
    ("lambda: 1", "lambda"),
    ("[i for i in x]", "comprehension"),
    ("x if y else 1", "conditional"),
    ("x^2", "'**'"),
    ("foo(x)", "unknown function 'foo'"),
    ("z + 1", "unknown name 'z'"),
    ("sin", "without calling"),
    ("sin(x, y)", "takes 1 argument"),
    ("sin(x=1)", "keyword"),
    ("'text'", "not a real number"),
    ("True", "not a real number"),
    ("1/0", "undefined"),
    ("10**10**10", "too large"),
    ("x +", "syntax error"),
    ("x < 1", "inequality is not allowed"),
    ("", "empty"),
    ("x % 2", "not allowed"),
])
def test_refused(text, part):
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, NAMES)
    message = str(info.value)
    assert part in message
    assert "\n" not in message


def test_inequalities_chain():
    relations = parse_inequalities("0 < x < pi", NAMES)
    assert relations == [sp.StrictLessThan(0, x), sp.StrictLessThan(x, sp.pi)]
    with pytest.raises(ExpressionError, match="only <, >"):
        parse_inequalities("x == 1", NAMES)
    with pytest.raises(ExpressionError, match="expected an inequality"):
        parse_inequalities("x + 1", NAMES)


def test_numbers():
    assert parse_number("pi/2") == pytest.approx(math.pi / 2)
    assert parse_number("2*a", {"a": 1.5}) == 3.0
    with pytest.raises(ExpressionError, match="not real"):
        parse_number("sqrt(-1)")
    with pytest.raises(ExpressionError, match="unknown name"):
        parse_number("b")


def test_nothing_is_executed(tmp_path):
    marker = tmp_path / "marker"
    attacks = [f"__import__('os').system('touch {marker}')",
               f"open('{marker}', 'w')",
               f"exec('open(\"{marker}\", \"w\")')",
               f"(lambda: open('{marker}', 'w'))()"]
    for attack in attacks:
        with pytest.raises(ExpressionError):
            parse_expression(attack, NAMES)
    assert not marker.exists()


@pytest.mark.parametrize("text, needle", [
    ("((10**999)**999)**999*x", "300 digits"),     # a tower of allowed exponents
    ("2**(x*10**10)", "in an exponent"),            # cancel() would build 2**(10**10)
    ("1e300*1e300*x", "300 digits"),
    ("sqrt(-1)*x", "not real"),
    ("log(-2) + x", "not real"),
    ("sin(" * 150 + "x" + ")" * 150, "levels deep"),       # SymPy would recurse past the stack
])
def test_constants_that_would_hang_sympy_are_refused(text, needle):
    with pytest.raises(ExpressionError, match=needle):
        parse_expression(text, {"x": sp.Symbol("x")})


def test_ordinary_constants_still_parse():
    x = sp.Symbol("x")
    assert parse_expression("1e-30*x + 10**20 + 2**-10", {"x": x}) == \
        sp.Float(1e-30) * x + 10**20 + sp.Rational(1, 1024)
