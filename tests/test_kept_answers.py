"""Answers of SymPy's slow steps kept on disk: read back as SymPy built them, never
run, and made again where a record is not an answer."""

import os

import pytest
import sympy as sp

import flatinput as fi
from flatinput.symbolic import calculus
from flatinput.symbolic import inversion, zerosets
from flatinput.symbolic.kept_answers import as_text, from_text, kept

x = sp.Symbol("x", positive=True)
y, t = sp.symbols("y t")
EXPRESSIONS = [
    sp.sin(x) / 3 + sp.Float(0.1) * y**-2 - sp.Rational(7, 5),
    sp.Piecewise((x, y > 0), (-sp.pi * sp.exp(y), True)),
    sp.Function("g")(t, y).diff(t) + sp.oo * sp.I - sp.E,
    sp.Abs(sp.atan2(y, x)) * sp.sign(y - 2) + sp.Integer(-3) * sp.Float("1e-300"),
    sp.factor(-4 * y - sp.Rational(7, 2) * x),     # -(8*y + 7*x)/2: a coefficient kept apart
    sp.sin(sp.Integer(0), evaluate=False) + sp.cos(x),
    sp.solveset(sp.sin(y), y, sp.S.Reals), sp.Interval.open(0, sp.pi) - sp.FiniteSet(1),
]


@pytest.mark.parametrize("expr", EXPRESSIONS, ids=range(len(EXPRESSIONS)))
def test_an_expression_is_read_back_as_the_same_tree(expr):
    again = from_text(as_text(expr))
    assert again == expr and str(again) == str(expr) and sp.srepr(again) == sp.srepr(expr)


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "sympify('x')", "Symbol.__class__", "print(1)",
    "Add(*[Integer(1)])", "Symbol('x', **{'real': True})", "Integer(1) + Integer(2)",
    "(lambda: 1)()", "lambdify([], Integer(1))", "Symbol('x').subs", "[Integer(1)]",
    "Integer(-x)", "Function('f')(_x)",
])
def test_anything_but_sympy_classes_and_literals_is_refused(text):
    with pytest.raises((ValueError, SyntaxError)):
        from_text(text)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    return tmp_path / "answers"


def _refused():
    raise AssertionError("tidied again although its record was there")


def test_an_answer_is_recorded_and_read_in_place_of_tidying(cache):
    expr = (x**2 - 1) / (x - 1)
    answer = kept("tidy", (expr, 120), lambda: calculus._simplest(expr, 120))
    assert answer == x + 1 and calculus._simplest(expr, 120) == (x + 1, True)
    [record] = cache.glob("*.txt")
    assert record.read_text() == as_text(x + 1)
    assert oct(os.stat(record).st_mode & 0o777) == "0o600"
    assert kept("tidy", (expr, 120), _refused) == x + 1
    assert kept("tidy", (expr, 60), lambda: (expr, True)) == expr   # (another budget: its own)
    assert len(list(cache.glob("*.txt"))) == 2


def test_an_expression_tidy_leaves_as_it_is_is_recorded_as_such(cache):
    expr = sp.sin(x) + y
    assert kept("tidy", (expr, 120), lambda: calculus._simplest(expr, 120)) is expr
    [record] = cache.glob("*.txt")
    assert record.read_text() == "="
    assert kept("tidy", (expr, 120), _refused) is expr


@pytest.mark.parametrize("planted", ["__import__('os').system('touch EXECUTED')",
                                     "Symbol('z')", "Symbol('x') + ", "Integer(1)" * 3, ""])
def test_a_record_that_is_no_answer_is_made_again(cache, planted, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    expr = (x**2 - 1) / (x - 1)
    kept("tidy", (expr, 120), lambda: (x + 1, True))
    [record] = cache.glob("*.txt")
    record.write_text(planted)             # code, a symbol the expression lacks, torn text
    made = []
    assert kept("tidy", (expr, 120), lambda: made.append(1) or (x + 1, True)) == x + 1
    assert made == [1] and record.read_text() == as_text(x + 1)
    assert not (tmp_path / "EXECUTED").exists()


def test_an_inversions_record_that_is_no_tuple_of_roots_is_solved_again(cache):
    equation = y**2 - x
    inversion._roots.cache_clear()
    assert set(inversion._roots(equation, y)) == {-sp.sqrt(x), sp.sqrt(x)}
    [record] = cache.glob("*.txt")
    for planted in (as_text(x + 1), "="):        # answers, but not of this kind
        record.write_text(planted)
        inversion._roots.cache_clear()
        assert set(inversion._roots(equation, y)) == {-sp.sqrt(x), sp.sqrt(x)}
    inversion._roots.cache_clear()


@pytest.mark.parametrize("kind, question", [
    ("interval", (x, x > 0)), ("solveset", (sp.sin(x), x, sp.S.Reals))])
def test_a_zero_sets_record_that_is_no_set_is_made_again(cache, kind, question):
    kept(kind, question, lambda: (sp.Interval(0, 1), True))
    [record] = cache.glob("*.txt")
    record.write_text(as_text(x + 1))            # an expression where a set belongs
    assert kept(kind, question, lambda: (sp.Interval(0, 1), True)) == sp.Interval(0, 1)
    assert record.read_text() == as_text(sp.Interval(0, 1))


def test_a_cache_others_may_write_is_neither_read_nor_written(cache):
    cache.parent.mkdir(exist_ok=True)
    os.chmod(cache.parent, 0o777)
    expr = (x**2 - 1) / (x - 1)
    assert kept("tidy", (expr, 120), lambda: (x + 1, True)) == x + 1
    assert not cache.exists()


@pytest.mark.parametrize("model", ["ballbeam", "pendulum"])
def test_a_design_from_records_reads_as_the_one_made(cache, monkeypatch, model):
    """The report of a model designed again, every tidy answer, zero set's interval
    and roots and inversion's roots read from its record (as in the command line's next
    run, without one simplification or solve), is the first report; and cache clear
    removes the records."""
    from flatinput.cli import main
    for memo in (calculus._tidied, inversion._roots):   # (this worker's: made again)
        memo.cache_clear()
    first = fi.design(fi.load_model(model)).to_latex()
    assert len(list(cache.glob("*.txt"))) > 10
    for memo in (calculus._tidied, inversion._roots):
        memo.cache_clear()
    with monkeypatch.context() as patched:
        for module, step in ((calculus, "_simplest"), (zerosets, "_roots"),
                             (zerosets, "_intersection"), (sp, "solve")):
            patched.setattr(module, step, lambda *args: _refused())
        assert fi.design(fi.load_model(model)).to_latex() == first
    assert main(["cache", "clear"]) == 0
    assert not list(cache.glob("*.txt"))


def test_an_answer_cut_short_is_not_recorded(cache, monkeypatch):
    """An answer that a time budget cut short (solveset undecided, simplify out of time)
    is the next process's to try again."""
    assert kept("solveset", (sp.sin(x) - x**5, x, sp.S.Reals), lambda: (None, False)) is None
    expr = (x**2 - 1) / (x - 1)
    monkeypatch.setattr(calculus, "within", lambda seconds, work, **_: (False, None))
    answer, final = calculus._simplest(expr, 120)            # (every step out of time)
    assert answer is expr and not final
    assert kept("tidy", (expr, 120), lambda: (answer, final)) is expr
    assert not list(cache.glob("*.txt"))


def test_a_record_that_is_a_folder_or_a_link_is_made_again_and_the_design_runs(cache):
    expr = (x**2 - 1) / (x - 1)
    kept("tidy", (expr, 120), lambda: (x + 1, True))
    [record] = cache.glob("*.txt")
    record.unlink()
    record.mkdir()                                   # (it cannot be written either)
    assert kept("tidy", (expr, 120), lambda: (x + 1, True)) == x + 1
    record.rmdir()
    (cache.parent / "elsewhere").write_text(sp.srepr(sp.Symbol("z")))
    record.symlink_to(cache.parent / "elsewhere")
    assert kept("tidy", (expr, 120), lambda: (x + 1, True)) == x + 1
    assert not record.is_symlink() and record.read_text() == as_text(x + 1)
