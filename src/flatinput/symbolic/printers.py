"""One layer that turns expressions into callables and code.

Every engine and export gets its numeric functions here, in one calling
convention (positional arguments in a given order, constants substituted):

* :func:`scalar_function` - Python floats (``math`` code; SymEngine for huge
  expressions), for the reference simulator;
* :func:`array_function` - NumPy arrays (many points at once: the internal-dynamics search);
* :func:`python_function` - the source of a scalar function that numba
  compiles, for the generated kernels;
* :func:`c_block` - C99 statements, for the C export;
* :func:`casadi_function` - CasADi expressions, for the optimisation-based baseline.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable, Mapping

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.conventions import split_super_sub
from sympy.printing.latex import greek_letters_set, modifier_dict
from sympy.printing.pycode import PythonCodePrinter

from .calculus import is_small
from ..model.numeric import lambdified
from ..program.printing import ProductPowers

__all__ = ["latex", "scalar_function", "array_function", "python_function", "c_block",
           "casadi_function"]


_LARGE = 20_000  # nodes; above this SymPy's code printer takes tens of seconds


def scalar_function(exprs, args, constants: Mapping, name: str | None = None,
                    labels: list[str] | None = None) -> Callable:
    """``f(*args) -> sequence`` of floats.

    Small expressions become ``math``-module code (raising ValueError or
    ZeroDivisionError off the domain; with ``name`` the error says which
    expression failed and where, the arguments called ``labels`` or by their
    names).  Large ones (the six-state model's
    derivatives) are compiled by SymEngine (LLVM where available), which
    builds in a fraction of a second and returns NaN off the domain; callers
    check finiteness either way.
    """
    if any(not isinstance(e, (sp.Basic, int, float)) for e in exprs):  # SymEngine objects
        return _symengine_function(exprs, args, constants)
    private = [sp.Symbol(f"_a{i}_") for i in range(len(args))]
    replace = {a: p for a, p in zip(args, private)}
    replace.update({k: sp.Float(v) for k, v in constants.items()})
    exprs = [sp.sympify(e).xreplace(replace) for e in exprs]
    if not is_small(sp.Tuple(*exprs), _LARGE):
        compiled = _symengine_function(exprs, private, {})
        if compiled is not None:
            return compiled
    function = lambdified(private, exprs, "math", cse=True)
    return function if name is None else _named(function, name,
                                                labels or [str(a) for a in args])


def _named(function: Callable, name: str, labels: list[str]) -> Callable:
    """``function``, whose numeric errors name the expression and the point."""
    def evaluate(*values):
        try:
            return function(*values)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            point = ", ".join(f"{a} = {v:.6g}" for a, v in zip(labels, values))
            raise type(exc)(f"{name} undefined at {point} ({exc})") from None

    return evaluate


def _symengine_function(exprs, args, constants):
    """SymEngine Lambdify with private argument names (its CSE temporaries are x0, x1, ...)."""
    try:
        import symengine as se
    except ImportError:
        return None
    private = [se.Symbol(f"_a{i}_") for i in range(len(args))]
    replace = {se.Symbol(str(a)): p for a, p in zip(args, private)}
    replace.update({se.Symbol(str(k)): se.Float(v) for k, v in constants.items()})
    values = [se.sympify(e).xreplace(replace) for e in exprs]
    function = _symengine_lambdify(tuple(private), tuple(values))
    if function is None:
        return None

    def evaluate(*arguments):
        return function(np.array(arguments, dtype=float))

    evaluate.vectorised = function   # type: ignore[attr-defined]  # accepts stacked arguments, shape (N, len(args))
    return evaluate


@lru_cache(maxsize=64)
def _symengine_lambdify(args: tuple, values: tuple):
    """SymEngine's Lambdify of ``values``, LLVM where it has it (about 0.5 s for each of
    the six-state cart's functions), made once per process for equal expressions, as
    :func:`~flatinput.model.numeric.lambdified` makes SymPy's; None where neither of its
    backends takes them."""
    import symengine as se
    for backend in ("llvm", "lambda"):
        try:
            return se.Lambdify(list(args), list(values), cse=True, backend=backend)
        except (RuntimeError, ValueError, TypeError):
            continue
    return None


def array_function(exprs, args, constants) -> Callable:
    """NumPy function ``f(*arrays) -> list of arrays`` (private argument names).

    SymEngine expressions (large models, see FlatInputDesign.numeric_expressions)
    are compiled by SymEngine and evaluated on the stacked arguments.
    """
    if any(not isinstance(e, (sp.Basic, int, float)) for e in exprs):
        return _symengine_array_function(exprs, args, constants)
    private = [sp.Symbol(f"_a{i}_") for i in range(len(args))]
    replace = {a: p for a, p in zip(args, private)}
    replace.update({k: sp.Float(v) for k, v in constants.items()})
    exprs = [sp.sympify(e).xreplace(replace) for e in exprs]
    function = lambdified(private, exprs, "numpy", cse=True)

    def evaluate(*arrays):
        shape = np.broadcast(*[np.asarray(a) for a in arrays]).shape if arrays else ()
        with np.errstate(all="ignore"):
            values = function(*arrays)
        return [np.broadcast_to(np.asarray(v, dtype=float), shape) for v in values]

    return evaluate


def _symengine_array_function(exprs, args, constants) -> Callable:

    function = _symengine_function(exprs, args, constants).vectorised

    def evaluate(*arrays):
        shape = np.broadcast(*[np.asarray(a) for a in arrays]).shape if arrays else ()
        stacked = np.column_stack([np.broadcast_to(np.asarray(a, float), shape).ravel()
                                   for a in arrays])
        values = np.asarray(function(stacked), dtype=float).reshape(len(stacked), len(exprs))
        return [values[:, i].reshape(shape) for i in range(len(exprs))]

    return evaluate


class _Printer(ProductPowers, PythonCodePrinter):
    """math-module code; no mpmath, no numpy; whole powers as products."""

    def _print_Float(self, expr):
        return repr(float(expr))


class _CPrinter(ProductPowers, C99CodePrinter):
    """C99 code with whole powers as products (as the Python printers)."""


def python_function(name: str, args: list[str], exprs, symbols: dict, scalar: bool = False) -> str:
    """Source of one CSE'd function of scalars returning a tuple (or one scalar)."""
    printer = _Printer({"fully_qualified_modules": True, "standard": "python3"})
    exprs = [sp.sympify(e).xreplace(symbols) for e in exprs]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_c"))
    lines = [f"def {name}({', '.join(args)}):"]
    lines += [f"    {printer.doprint(s)} = {printer.doprint(e)}" for s, e in replacements]
    # float() keeps every tuple homogeneous, so that numba may index it with a variable.
    values = [f"float({printer.doprint(e)})" for e in reduced]
    if scalar:
        lines.append(f"    return {values[0]}")
    else:
        lines.append(f"    return ({', '.join(values)},)")
    return "\n".join(lines)


def c_block(exprs, symbols: dict, targets: list[str]) -> list[str]:
    """C99 statements assigning ``exprs`` (CSE'd, ``const double`` temporaries) to ``targets``."""
    printer = _CPrinter({"math_macros": {}})    # strict C99 has no M_SQRT2, M_LN2, ...
    exprs = [sp.sympify(e).xreplace(symbols) for e in exprs]
    # nor M_PI: constants such as pi become correctly rounded numbers
    exprs = [e.xreplace({c: sp.Float(c, 20) for c in e.atoms(sp.NumberSymbol)}) for e in exprs]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t_"))
    lines = [f"    const double {printer.doprint(s)} = {printer.doprint(e)};"
             for s, e in replacements]
    lines += [f"    {t} = {printer.doprint(e)};" for t, e in zip(targets, reduced)]
    return lines


def casadi_function(exprs, args, constants: Mapping) -> Callable:
    """``f(*casadi_symbols) -> list`` of CasADi expressions (SX or MX).

    The expression language's functions map to CasADi's (``cot``, ``sec`` and
    ``csc`` through their reciprocals), so derivatives and code are CasADi's own.
    """
    import casadi as ca

    namespace = {name: getattr(ca, name) for name in
                 ("sin", "cos", "tan", "exp", "log", "sqrt", "asin", "acos", "atan", "atan2",
                  "sinh", "cosh", "tanh", "asinh", "acosh", "atanh")}
    namespace.update(cot=lambda a: 1 / ca.tan(a), sec=lambda a: 1 / ca.cos(a),
                     csc=lambda a: 1 / ca.sin(a), pi=np.pi, E=np.e)
    private = [sp.Symbol(f"_a{i}_") for i in range(len(args))]
    replace = {a: p for a, p in zip(args, private)}
    replace.update({k: sp.Float(v) for k, v in constants.items()})
    exprs = [sp.sympify(e).xreplace(replace) for e in exprs]
    function = sp.lambdify(private, exprs, modules=[namespace], cse=True)
    return lambda *values: list(function(*values))


def latex(expr) -> str:
    r"""``sympy.latex`` with a multi-letter name upright: ``\mathrm{th}_{1}`` for ``th1``
    (SymPy's ``th_{1}`` reads as t times h), Greek names and accents as SymPy prints them.

    Examples
    --------
    >>> print(latex(sp.Symbol("th1") * sp.Symbol("x2")), latex(sp.Symbol("omega1")))
    \mathrm{th}_{1} x_{2} \omega_{1}
    """
    names = {}
    for symbol in getattr(expr, "free_symbols", ()):
        if isinstance(symbol, sp.Symbol):
            upright = _upright(symbol.name)
            if upright:
                names[symbol] = upright
    return sp.latex(expr, symbol_names=names) if names else sp.latex(expr)


def _upright(name: str) -> str | None:
    """The upright LaTeX of a multi-letter name, or None where SymPy's is right."""
    base, superscripts, subscripts = split_super_sub(name)
    if len(base) <= 1 or not base.isalpha() or base.lower() in greek_letters_set \
            or any(base.lower().endswith(m) and base.lower() != m for m in modifier_dict):
        return None
    text = rf"\mathrm{{{base}}}"
    if subscripts:
        text += "_{" + " ".join(subscripts) + "}"
    if superscripts:
        text += "^{" + " ".join(superscripts) + "}"
    return text
