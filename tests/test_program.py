"""The step program: one tree, printed as Python and as C99, computing the same
numbers, checked against closed forms; and each of its algorithms defined once."""

import ctypes
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from flatinput.program.actuator import actuator
from flatinput.program import c_source, python_functions, python_source, rk4_function
from flatinput.program.expressions import expression_function
from flatinput.program.nodes import larger, smaller
from flatinput.program.prediction import (SCORE_STEPS, TIE_DECIMALS, advance, rk4, rounded,
                                          score, worst)

SOURCE = Path(__file__).parents[1] / "src" / "flatinput"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal", "-Wdouble-promotion",
          "-Werror"]

x0, x1, u = sp.symbols("x_0 x_1 u")
#: A toy model: a damped oscillator driven by u, domain x_0 > -1 and pi/2 - x_1 > 0,
#: det Q = 1 + x_0^2 (never zero).
MODEL = [expression_function("rhs_nominal", [x0, x1, u], [x1, -x0 - sp.Float(0.5) * x1 + u]),
         expression_function("det_q", [x0, x1], [1 + x0 ** 2], scalar=True),
         expression_function("margins_nominal", [x0, x1], [x0 + 1, sp.pi / 2 - x1])]
#: The running extremes of the loop's metrics (a NaN offered keeps the value).
EXTREMES = [expression_function("larger_of", [x0, x1], [larger(x0, x1)], scalar=True),
            expression_function("smaller_of", [x0, x1], [smaller(x0, x1)], scalar=True)]
PROGRAM = [*MODEL, rk4(2), rounded(), worst(2, 2), score(2), advance(2, 3), *EXTREMES]


@pytest.fixture(scope="module")
def python():
    return python_functions(PROGRAM)


@pytest.fixture(scope="module")
def c_library(tmp_path_factory):
    """The same program printed as C, with exported wrappers, loaded by ctypes."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    folder = tmp_path_factory.mktemp("program")
    wrappers = """
double c_rk4(double a, double b, double u, double h, int i)
{ double out[2]; rk4_nominal(a, b, u, h, out); return out[i]; }
double c_advance(double a, double b, double u, double dt, int i)
{ double out[2]; advance(a, b, u, dt, out); return out[i]; }
double c_worst(double a, double b, double sign) { return worst(a, b, sign); }
double c_score(double a, double b, double u, double dt) { return lookahead_score(a, b, u, dt); }
double c_rounded(double v) { return rounded(v); }
double c_larger(double a, double b) { return larger_of(a, b); }
double c_smaller(double a, double b) { return smaller_of(a, b); }
"""
    path = folder / "program.c"
    path.write_text("#include <math.h>\n" + c_source(PROGRAM) + wrappers)
    library = folder / "libprogram.so"
    subprocess.run(["gcc", *STRICT, "-Wno-missing-prototypes", "-O2", "-shared", "-fPIC",
                    str(path), "-o", str(library), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    for name in ("c_rk4", "c_advance", "c_worst", "c_score", "c_rounded", "c_larger",
                 "c_smaller"):
        getattr(lib, name).restype = ctypes.c_double
    lib.c_rk4.argtypes = lib.c_advance.argtypes = [ctypes.c_double] * 4 + [ctypes.c_int]
    lib.c_worst.argtypes = [ctypes.c_double] * 3
    lib.c_score.argtypes = [ctypes.c_double] * 4
    lib.c_rounded.argtypes = [ctypes.c_double]
    lib.c_larger.argtypes = lib.c_smaller.argtypes = [ctypes.c_double] * 2
    return lib


def test_rk4_is_the_classical_step(python):
    """On xdot = lambda x the step multiplies by 1 + z + z^2/2 + z^3/6 + z^4/24 (z = lambda h)."""
    step = rk4_function(1)
    lam, h = -2.0, 0.1
    z = lam * h
    (value,) = step(lambda a, u: (lam * a,), 1.0, 0.0, h)
    assert value == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, rel=1e-15)
    # on arrays it is the same step, row by row
    (rows,) = step(lambda a, u: (lam * a,), np.array([1.0, 2.0]), 0.0, h)
    np.testing.assert_allclose(rows, [value, 2 * value], rtol=1e-15)


def test_python_and_c_print_the_same_numbers(python, c_library):
    lib = c_library
    for a, b, w, dt in [(0.1, 0.2, 0.3, 0.05), (-0.5, 1.0, -2.0, 0.2), (2.0, -1.0, 0.0, 1.0)]:
        assert [lib.c_rk4(a, b, w, dt, i) for i in range(2)] == list(
            python["rk4_nominal"](a, b, w, dt))
        assert [lib.c_advance(a, b, w, dt, i) for i in range(2)] == list(
            python["advance"](a, b, w, dt))
        assert lib.c_score(a, b, w, dt) == python["lookahead_score"](a, b, w, dt)
        assert lib.c_worst(a, b, 1.0) == python["worst"](a, b, 1.0)


#: (kept, offered) pairs and what a running maximum and minimum keep: the offered value
#: where it is larger (smaller), else the kept one, so that a NaN offered changes nothing
#: (C's fmax would take the number where the kept value is NaN).
OFFERS = [(1.0, 2.0, 2.0, 1.0), (2.0, 1.0, 2.0, 1.0), (1.0, math.nan, 1.0, 1.0),
          (math.nan, 1.0, math.nan, math.nan), (-math.inf, 0.0, 0.0, -math.inf),
          (0.0, -0.0, 0.0, 0.0)]


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) ==
                                                 math.copysign(1, b))


def test_a_running_extreme_ignores_nan_alike_in_every_printer(python, c_library):
    for kept, offered, high, low in OFFERS:
        for larger_of, smaller_of in ((python["larger_of"], python["smaller_of"]),
                                      (c_library.c_larger, c_library.c_smaller)):
            assert _same(larger_of(kept, offered), high), (kept, offered)
            assert _same(smaller_of(kept, offered), low), (kept, offered)


def test_worst_is_the_least_margin_and_minus_inf_off_the_numbers(python, c_library):
    worst_of = python["worst"]
    # margins x_0 + 1 = 0.5 and pi/2 - x_1 = pi/2 - 0.2, signed det Q = 1.25 (or -1.25)
    assert worst_of(-0.5, 0.2, 1.0) == pytest.approx(0.5)
    assert worst_of(0.5, 0.2, -1.0) == pytest.approx(-1.25)
    for bad in (math.nan, math.inf):
        assert worst_of(bad, 0.2, 1.0) == -math.inf
        assert c_library.c_worst(bad, 0.2, 1.0) == -math.inf


def test_score_is_the_least_margin_along_the_held_period(python):
    """Against the steps taken one by one (advance with SCORE_STEPS substeps ends
    where the score's prediction ends)."""
    state, held, dt = (0.0, 1.4), 3.0, 0.2
    walk, least = state, math.inf
    for _ in range(SCORE_STEPS):
        walk = python["rk4_nominal"](*walk, held, dt / SCORE_STEPS)
        least = min(least, python["worst"](*walk, 1.0))
    assert python["lookahead_score"](*state, held, dt) == pytest.approx(least, abs=1e-12)
    ends = python_functions([*MODEL, rk4(2), advance(2, SCORE_STEPS)])["advance"]
    np.testing.assert_allclose(ends(*state, held, dt), walk, rtol=1e-15)
    # leaving the domain (x_1 beyond pi/2) within the period scores below zero
    assert least < 0


def test_the_tie_rule_equates_rounding_noise_only(python, c_library):
    r = python["rounded"]
    assert r(0.3) == r(0.3 + 1e-15) == c_library.c_rounded(0.3 + 1e-15)
    assert r(0.3) < r(0.3 + 10.0 ** -(TIE_DECIMALS - 1))
    assert r(-math.inf) == -math.inf


def test_c_print_declares_locals_and_needs_only_c99():
    text = c_source(PROGRAM)
    assert "M_PI" not in text and "INFINITY" not in text and "HUGE_VAL" in text
    assert "double k1_0, k1_1" in text           # locals declared once, at the top
    assert "(void)x_1;" in text                  # det_q does not read x_1: said, for -Wextra
    assert re.search(r"static void advance\(double x_0, double x_1, double u, double dt, "
                     r"double \*out\)", text)


def test_numba_compiles_the_printed_python():
    numba = pytest.importorskip("numba")
    scope = {"math": math, "np": np, "_jit": numba.njit(error_model="numpy")}
    exec(compile(python_source(PROGRAM, decorator="_jit"), "<test>", "exec"), scope)
    plain = python_functions(PROGRAM)
    assert scope["lookahead_score"](0.1, 0.2, 0.3, 0.05) == plain["lookahead_score"](
        0.1, 0.2, 0.3, 0.05)
    for kept, offered, high, low in OFFERS:         # numba's max/min: a select, alike
        assert _same(scope["larger_of"](kept, offered), high), (kept, offered)
        assert _same(scope["smaller_of"](kept, offered), low), (kept, offered)


def test_each_prediction_algorithm_has_one_home():
    """The tie rule and the RK4 stages are written in program/ only (the engines
    print or call them); the patterns find the hand-written forms they replaced."""
    patterns = {"tie rule": r"1e12|1e-12\s*\*\s*np\.rint|round\([^)]*,\s*12\)",
                "RK4 combination": r"2\s*\*\s*k2|2\.0\s*\*\s*k2"}
    written_by_hand = {"tie rule": ["np.rint(margin * 1e12) / 1e12", "round(there, 12)",
                                    "np.round(margin, 12)"],
                       "RK4 combination": ["h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)"]}
    for label, pattern in patterns.items():
        assert all(re.search(pattern, text) for text in written_by_hand[label])
        homes = [p.relative_to(SOURCE).as_posix() for p in SOURCE.rglob("*.py")
                 if "program" not in p.relative_to(SOURCE).parts     # (their home, printed)
                 and any(re.search(pattern, line) for line in p.read_text().splitlines()
                         if not line.lstrip().startswith(">>>"))]    # doctests round too
        assert homes == [], (label, homes)


# The compensator's step: a polynomial of degree d in u[k] whose coefficients the test
# sets directly (the model piece ``coefficients`` returns them), one state, m = 0.
def _compensator(degree, root_choice="nearest", without_root="least_residual", score=None):
    from flatinput.program.compensation import compensator_functions
    from flatinput.program.roots import least_residual, real_roots_into
    given = {}
    functions = python_functions(
        compensator_functions(1, 0, degree, "polynomial", root_choice, without_root),
        {"coefficients": lambda x, dt: given["c"], "_real_roots": real_roots_into,
         "_least_residual": least_residual,
         "lookahead_score": score or (lambda x, u, dt: 0.0),
         "actuator": python_functions([actuator()])["actuator"]})
    arrays = (np.empty(degree), np.empty(degree), np.empty(degree + 1))

    def run(name, coefficients, previous=0.0, limits=(-math.inf, math.inf, math.inf)):
        given["c"] = tuple(float(c) for c in coefficients)
        extra = (np.array(limits),) if name == "compensate" else ()
        return functions[name](0.0, 0.0, previous, 0.1, *arrays, *extra), arrays[1]
    return run


def test_candidates_are_the_real_roots_nearest_first():
    """Against numpy.roots on random quadratics and cubics (demand 0)."""
    rng = np.random.default_rng(3)
    for degree in (2, 3):
        run = _compensator(degree)
        for _ in range(200):
            c = rng.normal(size=degree + 1)
            previous = rng.normal()
            count, ranked = run("candidates", c, previous)
            expected = [r.real for r in np.roots(c) if abs(r.imag) <= 1e-9 * (1 + abs(r.real))]
            expected.sort(key=lambda r: abs(r - previous))
            np.testing.assert_allclose(ranked[:count], expected, rtol=1e-9, atol=1e-12)


def test_compensate_answers_without_a_root_by_its_strategy():
    from flatinput.program.compensation import DEGRADED, NO_ROOT, NOT_FINITE, OK
    exact, strict = _compensator(2), _compensator(2, without_root="singular")
    # (u - 1)^2 + 1: no real root; the least residual is the vertex u = 1
    assert exact("compensate", [1.0, -2.0, 2.0], previous=5.0)[0] == (1.0, DEGRADED)
    assert strict("compensate", [1.0, -2.0, 2.0], previous=5.0)[0] == (5.0, NO_ROOT)
    assert exact("compensate", [1.0, math.nan, 2.0])[0][1] == NOT_FINITE
    # a double root that rounding split into a complex pair is still a root
    (u, flag), _ = strict("compensate", [1.0, -2.0, 1.0 + 1e-17], previous=0.0)
    assert flag == OK and u == pytest.approx(1.0)
    # roots 1 and 3: the nearest to u[k-1] = 2.5
    assert strict("compensate", [1.0, -4.0, 3.0], previous=2.5)[0] == (pytest.approx(3.0), OK)


def test_the_lookahead_choice_ranks_by_score_and_keeps_the_nearest_on_ties():
    from flatinput.program.compensation import OK
    far_is_safer = _compensator(2, "lookahead", score=lambda x, u, dt: -abs(u - 1.0))
    assert far_is_safer("compensate", [1.0, -4.0, 3.0], previous=2.5)[0] == (
        pytest.approx(1.0), OK)
    tied = _compensator(2, "lookahead", score=lambda x, u, dt: 0.0)
    assert tied("compensate", [1.0, -4.0, 3.0], previous=2.5)[0] == (pytest.approx(3.0), OK)


def test_the_lookahead_choice_scores_each_root_as_the_actuator_applies_it():
    """Roots 1 and 3, a score that favours inputs near 1.9: unlimited, 1 is nearer
    (0.9 against 1.1); with u_max = 2 the root 3 is applied as 2, 0.1 away, and wins."""
    from flatinput.program.compensation import OK
    near = _compensator(2, "lookahead", score=lambda x, u, dt: -abs(u - 1.9))
    assert near("compensate", [1.0, -4.0, 3.0], previous=2.5)[0] == (pytest.approx(1.0), OK)
    assert near("compensate", [1.0, -4.0, 3.0], previous=2.5,
                limits=(-math.inf, 2.0, math.inf))[0] == (pytest.approx(3.0), OK)


def test_the_compensator_step_prints_the_same_numbers_in_c(tmp_path):
    """candidates and compensate, Python and C, on quadratics of every kind."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    from flatinput.program.compensation import compensator_functions
    program = [expression_function("coefficients", [x0, sp.Symbol("dt")],
                                   [sp.Integer(1), -2 * x0, x0 ** 2 - 1]),
               *compensator_functions(1, 0, 2, "polynomial", "nearest", "least_residual")]
    wrapper = """
double c_compensate(double x, double demand, double previous, int i)
{ double found[2], ranked[2], coeff[3], out[2];
  const double limits[3] = {-HUGE_VAL, HUGE_VAL, HUGE_VAL};
  compensate(x, demand, previous, 0.1, found, ranked, coeff, limits, out); return out[i]; }
"""
    path = tmp_path / "step.c"
    path.write_text("#include <math.h>\n" + c_source(program, read_only={"limits"}) + wrapper)
    subprocess.run(["gcc", *STRICT, "-Wno-missing-prototypes", "-O2", "-shared", "-fPIC",
                    str(path), "-o", str(tmp_path / "libstep.so"), "-lm"], check=True,
                   capture_output=True)
    lib = ctypes.CDLL(str(tmp_path / "libstep.so"))
    lib.c_compensate.restype = ctypes.c_double
    lib.c_compensate.argtypes = [ctypes.c_double] * 3 + [ctypes.c_int]
    python = python_functions(program)["compensate"]
    arrays = (np.empty(2), np.empty(2), np.empty(3))
    # u^2 - 2 x u + x^2 - 1 - demand: roots x +- sqrt(1 + demand); none below demand -1
    for x, demand, previous in [(0.5, 0.0, 2.0), (0.5, -1.0, 0.0), (0.5, -2.0, 0.0),
                                (-3.0, 3.0, -10.0), (0.0, math.nan, 0.0)]:
        expected = python(x, demand, previous, 0.1, *arrays, np.array([-1, 1, 1]) * math.inf)
        got = (lib.c_compensate(x, demand, previous, 0), lib.c_compensate(x, demand, previous, 1))
        assert got[1] == expected[1]
        assert got[0] == expected[0]


def test_whole_powers_print_as_products_alike_in_every_printer():
    """x**k (k <= 16, no function call in x) is a product in Python and in C, for the
    step programs and the model functions alike; a product divides as one factor."""
    from flatinput.program.printing import CProgramPrinter, PRODUCT_POWERS, PythonProgramPrinter
    from flatinput.symbolic.printers import c_block, python_function
    y = sp.Symbol("y")
    python, c = PythonProgramPrinter(), CProgramPrinter()
    assert python.doprint(x0 ** 3) == c.doprint(x0 ** 3) == "(x_0*x_0*x_0)"
    assert python.doprint(y / x0 ** 2) == c.doprint(y / x0 ** 2) == "y/(x_0*x_0)"
    assert eval(python.doprint(y / x0 ** 2), {"x_0": 2.0, "y": 3.0}) == 0.75
    assert "pow" not in c.doprint(x0 ** PRODUCT_POWERS)
    assert c.doprint(x0 ** (PRODUCT_POWERS + 1)) == f"pow(x_0, {PRODUCT_POWERS + 1})"
    assert c.doprint(sp.sin(x0) ** 3) == "pow(sin(x_0), 3)"      # (one call, not three)
    # the model functions' printers: no pow, no ** in u**3 + x**10, and the same value
    expr = 0.15 * u ** 3 + x0 ** 10 / (1 + x1 ** 2)
    source = python_function("f", ["x_0", "x_1", "u"], [expr], {}, scalar=True)
    assert "**" not in source
    namespace: dict = {}
    exec(source, {"math": math}, namespace)
    assert namespace["f"](1.1, 0.3, -2.0) == pytest.approx(
        0.15 * (-2.0) ** 3 + 1.1 ** 10 / (1 + 0.3 ** 2), rel=1e-15)
    assert not any("pow" in line for line in c_block([expr], {}, ["out[0]"]))


def test_a_discarded_result_is_not_assigned():
    """An Unpack target DISCARD: ``_`` in Python, nothing in C (no variable set and
    never read, which -Wall refuses)."""
    from flatinput.program.nodes import DISCARD, Results, Unpack, call, definition
    from sympy.codegen.ast import Return
    pair = definition("pair", [x0], [Results([x0, 2 * x0])])
    second = definition("second", [x0], [Unpack([DISCARD, x1], call("pair", x0)), Return(x1)])
    assert python_functions([pair, second])["second"](3.0) == 6.0
    text = c_source([pair, second])
    assert " _ " not in text and "_ =" not in text and "x_1 = r_[1];" in text


def _names_of_one_symbol(function) -> dict:
    """The names in ``function`` that two different symbols share (they would print as
    one variable)."""
    symbols: dict = {}
    for symbol in function.atoms(sp.Symbol):
        symbols.setdefault(symbol.name, set()).add(symbol)
    return {name: found for name, found in symbols.items() if len(found) > 1}


@pytest.mark.parametrize("options", [{}, {"record": True}, {"noisy": True},
                                     {"feedforward": True, "check_sign": False}])
def test_no_two_variables_of_the_loop_print_alike(options):
    """A range's end named ``stop`` beside the setting ``stop`` (stop at the domain's exit)
    ran one scenario per call and left the others 'failed'."""
    from flatinput.program.closed_loop import run
    from flatinput.results.metrics import METRIC_NAMES
    options = {"check_sign": True, **options}
    functions = run(3, 1, 2, 2, 1, 2, frozenset(METRIC_NAMES), options.pop("check_sign"),
                    **options)
    assert functions
    for function in functions:
        assert _names_of_one_symbol(function) == {}, function.name


def test_a_program_built_once_is_the_same_trees_in_a_new_list():
    """The reference engine asks for the plan's trees for every run: built once per set of
    arguments (a dict of options in any order), each caller gets its own list."""
    from flatinput.program.predictive import predictive_functions
    from flatinput.support.memo import built_once
    options = {"horizon": 3, "input_rate_weight": 0.1, "terminal_weight": 0.0,
               "domain_margin": 0.0, "first_iterations": 2, "iterations": 1, "substeps": 2,
               "terminal": 0}
    first = predictive_functions(3, 1, 2, options, 2, False, (None,) * 12)
    first.clear()                                           # the caller's own list
    again = predictive_functions(3, 1, 2, dict(reversed(options.items())), 2, False,
                                 [None] * 12)
    assert str(again[-1].name) == "plan_step"
    assert all(a is b for a, b in zip(again, predictive_functions(3, 1, 2, options, 2, False,
                                                                   (None,) * 12)))
    longer = predictive_functions(3, 1, 2, {**options, "horizon": 4}, 2, False, (None,) * 12)
    assert longer[-1] != again[-1]
    calls = []
    counted = built_once(lambda *a, **k: calls.append((a, k)) or [len(calls)])
    assert counted({"b": [1, 2], "a": 1}, key=[3]) == counted({"a": 1, "b": (1, 2)}, key=(3,))
    assert calls == [(({"a": 1, "b": (1, 2)},), {"key": (3,)})]
