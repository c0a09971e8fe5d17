"""A step program printed as Python (run as is, or compiled by numba) and as C99.

Both printers take the same tree (:mod:`flatinput.program.nodes`) and differ
only in spelling: the statements and the numeric functions.  Expressions are
printed by SymPy's own code printers, so that an expression evaluates in the
same order, to the same bits, in every target.
"""

from __future__ import annotations

import functools
from typing import Callable

import sympy as sp
from sympy.codegen.ast import (AugmentedAssignment, Assignment, CodeBlock, For, FunctionDefinition,
                               Return, While)
from sympy.printing.c import C99CodePrinter
from sympy.printing.codeprinter import CodePrinter
from sympy.printing.precedence import precedence
from sympy.printing.pycode import PythonCodePrinter

from .nodes import DISCARD, Allocate, If, Results, Unpack

__all__ = ["python_source", "c_source", "PythonProgramPrinter", "CProgramPrinter",
           "ProductPowers", "PRODUCT_POWERS"]

_TAB = "    "

#: Whole powers x**2 .. x**PRODUCT_POWERS are printed as products.
PRODUCT_POWERS = 16


class ProductPowers(CodePrinter):
    """A code printer mixin: x**k for whole k in [2, :data:`PRODUCT_POWERS`] printed as
    the product ``(x*x*...*x)``, in every language alike, so that every engine rounds
    it alike.  C's ``pow`` was 45 % of the non-affine example's step (u**3), and
    Python's float power raises OverflowError where a product (and numba's power, and
    C's pow) gives inf, which the loop's checks report.  The parentheses are always
    printed: a product in a denominator (y / x**2) must stay one factor.  A base that
    calls a function (sin(x)**3) keeps its power: the call is not repeated."""

    def _print_Pow(self, expr, *args, **kwargs):
        if expr.exp.is_Integer and 2 <= int(expr.exp) <= PRODUCT_POWERS \
                and not expr.base.atoms(sp.Function):
            base = self.parenthesize(expr.base, precedence(expr), strict=False)
            return "(" + "*".join([base] * int(expr.exp)) + ")"
        return super()._print_Pow(expr, *args, **kwargs)


class _Statements:
    """Statement printing common to both languages: one method per node, each
    returning the node's lines at depth 0 (blocks are indented by the caller)."""

    _print: Callable[[object], str]     # the language's expression printer (the other base)

    def statements(self, node) -> list[str]:
        if isinstance(node, (list, tuple)):
            return [line for s in node for line in self.statements(s)]
        method = getattr(self, f"_lines_{type(node).__name__}", None)
        if method is None:
            for base in type(node).__mro__:     # AddAugmentedAssignment -> AugmentedAssignment
                method = getattr(self, f"_lines_{base.__name__}", None)
                if method is not None:
                    break
        if method is None:
            raise TypeError(f"no statement printer for {type(node).__name__}")
        return method(node)

    def _lines_CodeBlock(self, node: CodeBlock) -> list[str]:
        return [line for s in node.args for line in self.statements(s)]

    def _body(self, node) -> list[str]:
        return [_TAB + line for line in self.statements(node)]

    def expression(self, expr) -> str:
        return self._print(expr)


class PythonProgramPrinter(_Statements, ProductPowers, PythonCodePrinter):
    """Python for the ``math`` and NumPy modules (``np``); numba compiles it as it is.

    Parameters
    ----------
    decorator : str, optional
        A decorator printed above every function (``"_jit"`` for numba).
    """

    def __init__(self, decorator: str | None = None):
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})
        self.decorator = decorator

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_NegativeInfinity(self, expr):
        return "-math.inf"       # numba cannot read float('-inf')

    def _print_isfinite(self, expr):
        return f"math.isfinite({self._print(expr.args[0])})"

    def _print_rint(self, expr):
        return f"np.rint({self._print(expr.args[0])})"

    def _print_copysign(self, expr):
        return f"math.copysign({self._print(expr.args[0])}, {self._print(expr.args[1])})"

    def _print_integer(self, expr):
        return f"int({self._print(expr.args[0])})"

    def _print_larger(self, expr):
        return f"max({self._print(expr.args[0])}, {self._print(expr.args[1])})"

    def _print_smaller(self, expr):
        return f"min({self._print(expr.args[0])}, {self._print(expr.args[1])})"

    def _print_FunctionCall(self, expr):
        return f"{expr.name}({', '.join(self._print(a) for a in expr.function_args)})"

    def _lines_Assignment(self, node):
        return [f"{self._print(node.lhs)} = {self._print(node.rhs)}"]

    def _lines_Allocate(self, node: Allocate):
        shape = ", ".join(self._print(s) for s in node.shape)
        make = "np.empty" if node.empty else "np.zeros"
        return [f"{self._print(node.target)} = {make}(({shape},))"]

    def _lines_AugmentedAssignment(self, node):
        return [f"{self._print(node.lhs)} {node.op} {self._print(node.rhs)}"]

    def _lines_For(self, node: For):
        start, stop, step = node.iterable.args
        span = f"{start}, {stop}" if step == 1 else f"{start}, {stop}, {step}"
        return [f"for {self._print(node.target)} in range({span}):", *self._body(node.body)]

    def _lines_While(self, node: While):
        return [f"while {self._print(node.condition)}:", *self._body(node.body)]

    def _lines_If(self, node: If):
        lines = [f"if {self._print(node.condition)}:", *(self._body(node.body) or [_TAB + "pass"])]
        if node.orelse.args:
            lines += ["else:", *self._body(node.orelse)]
        return lines

    def _lines_BreakToken(self, node):
        return ["break"]

    def _lines_ContinueToken(self, node):
        return ["continue"]

    def _lines_Return(self, node: Return):
        return [f"return {self._print(node.args[0])}"]

    def _lines_Results(self, node: Results):
        return [f"return ({', '.join(self._print(v) for v in node.values)},)"]

    def _lines_Unpack(self, node: Unpack):
        targets = ", ".join(self._print(t) for t in node.targets)
        return [f"{targets}, = {self._print(node.call)}"]

    def _lines_FunctionCall(self, node):
        return [self._print(node)]

    def _lines_Comment(self, node):
        return [f"# {node.text}"]

    def _lines_FunctionDefinition(self, node: FunctionDefinition):
        params = ", ".join(str(p.symbol) for p in node.parameters)
        head = [f"@{self.decorator}"] if self.decorator else []
        return [*head, f"def {node.name}({params}):", *(self._body(node.body) or [_TAB + "pass"])]


class CProgramPrinter(_Statements, ProductPowers, C99CodePrinter):
    """C99 with ``math.h`` only.

    Parameters
    ----------
    prefix : str, optional
        Program and model functions are named ``<prefix>_<name>`` (default: ``name``).
    context : (str, str), optional
        A parameter every function takes last and every call passes on, as its
        declaration and its name (``("const struct m_parameters *p", "p")``).
    read_only : set of str, optional
        Arrays that no function writes, declared ``const``.
    """

    def __init__(self, prefix: str = "", context: tuple[str, str] | None = None,
                 read_only=frozenset()):
        super().__init__({"math_macros": {}})      # strict C99 has no M_PI, M_PI_2, ...
        self.prefix = prefix
        self.context = context
        self.read_only = frozenset(read_only)

    def _print_math_macro(self, expr):
        return self._print(sp.Float(expr, 20))

    _print_Pi = _print_Exp1 = _print_NumberSymbol = _print_math_macro

    def _print_Infinity(self, expr):
        return "HUGE_VAL"        # a double (INFINITY is a float: -Wdouble-promotion)

    def _print_NegativeInfinity(self, expr):
        return "-HUGE_VAL"

    def _print_isfinite(self, expr):
        return f"isfinite({self._print(expr.args[0])})"

    def _print_rint(self, expr):
        return f"rint({self._print(expr.args[0])})"

    def _print_copysign(self, expr):
        return f"copysign({self._print(expr.args[0])}, {self._print(expr.args[1])})"

    def _print_integer(self, expr):
        return f"(int)({self._print(expr.args[0])})"

    def _print_larger(self, expr):
        a, b = (self._print(arg) for arg in expr.args)
        return f"(({b} > {a}) ? {b} : {a})"

    def _print_smaller(self, expr):
        a, b = (self._print(arg) for arg in expr.args)
        return f"(({b} < {a}) ? {b} : {a})"

    def _print_NaN(self, expr):
        return 'nan("")'      # a double (NAN is a float)

    def named(self, name) -> str:
        """The C name of the program or model function ``name``."""
        return f"{self.prefix}_{name}" if self.prefix else str(name)

    def _call(self, name, args, *extra) -> str:
        args = [self._print(a) for a in args]
        if self.context:
            args.append(self.context[1])
        return f"{self.named(name)}({', '.join([*args, *extra])})"

    def _print_FunctionCall(self, expr):
        return self._call(expr.name, expr.function_args)

    def _print_IndexedBase(self, expr):
        return str(expr.label)           # an array passed on

    def _print_Indexed(self, expr):      # one index: the program's arrays are flat
        if len(expr.indices) != 1:
            raise ValueError(f"C arrays of the program are flat: {expr} has two indices")
        return f"{expr.base.label}[{self._print(expr.indices[0])}]"

    def _lines_Allocate(self, node: Allocate):
        if len(node.shape) != 1 or not node.shape[0].is_Integer:
            raise ValueError(f"a C work array has one constant size: {node}")
        name, size = self._print(node.target), int(node.shape[0])
        zeros = [] if node.empty else [f"for (int i_ = 0; i_ < {size}; i_ += 1) {name}[i_] = 0.0;"]
        return [f"double {name}[{size}];", *zeros]

    def _lines_Assignment(self, node):
        return [f"{self._print(node.lhs)} = {self._print(node.rhs)};"]

    def _lines_AugmentedAssignment(self, node):
        return [f"{self._print(node.lhs)} {node.op} {self._print(node.rhs)};"]

    def _lines_For(self, node: For):
        start, stop, step = node.iterable.args
        i = self._print(node.target)
        test = f"{i} < {stop}" if step > 0 else f"{i} > {stop}"
        return [f"for (int {i} = {start}; {test}; {i} += {step}) {{", *self._body(node.body), "}"]

    def _lines_While(self, node: While):
        return [f"while ({self._print(node.condition)}) {{", *self._body(node.body), "}"]

    def _lines_If(self, node: If):
        lines = [f"if ({self._print(node.condition)}) {{", *self._body(node.body)]
        if node.orelse.args:
            lines += ["} else {", *self._body(node.orelse)]
        return lines + ["}"]

    def _lines_BreakToken(self, node):
        return ["break;"]

    def _lines_ContinueToken(self, node):
        return ["continue;"]

    def _lines_Return(self, node: Return):
        return [f"return {self._print(node.args[0])};"]

    def _lines_Results(self, node: Results):
        return [*(f"out[{i}] = {self._print(v)};" for i, v in enumerate(node.values)), "return;"]

    def _lines_Unpack(self, node: Unpack):
        count = len(node.targets)
        call = self._call(node.call.name, node.call.function_args, "r_")
        return ["{", f"{_TAB}double r_[{count}];", f"{_TAB}{call};",
                *(f"{_TAB}{self._print(t)} = r_[{i}];" for i, t in enumerate(node.targets)
                  if t != DISCARD), "}"]

    def _lines_FunctionCall(self, node):
        return [self._print(node) + ";"]

    def _lines_Comment(self, node):
        return [f"/* {node.text} */"]

    def _lines_FunctionDefinition(self, node: FunctionDefinition):
        params = [("const " if str(p.symbol) in self.read_only else "") + _declaration(p.symbol)
                  for p in node.parameters]
        if self.context:
            params.append(self.context[0])
        results = _result_count(node.body)
        if results:
            params.append("double *out")
        kind = "void" if results else "double"
        known = {p.symbol for p in node.parameters}
        local = sorted(_assigned(node.body) - known, key=str)
        lines = [f"static {kind} {self.named(node.name)}({', '.join(params)})", "{"]
        for integer in (True, False):
            group = [str(s) for s in local if bool(s.is_integer) == integer]
            if group:
                lines.append(f"{_TAB}{'int' if integer else 'double'} {', '.join(group)};")
        used = {sub for sub in sp.preorder_traversal(node.body)
                if isinstance(sub, (sp.Symbol, sp.IndexedBase))}
        unused = [str(p.symbol) for p in node.parameters if p.symbol not in used]
        if self.context:
            unused.append(self.context[1])
        if unused:        # -Wunused-parameter: a margin that depends on one state only
            lines.append(_TAB + " ".join(f"(void){name};" for name in unused))
        return lines + self._body(node.body) + ["}"]


def _declaration(symbol) -> str:
    if isinstance(symbol, sp.IndexedBase):
        return f"double *{symbol}"
    return f"{'int' if symbol.is_integer else 'double'} {symbol}"


def _assigned(node) -> set:
    """The scalar names a function body assigns (For targets are declared by their loop)."""
    found = set()
    for sub in sp.preorder_traversal(node):
        if isinstance(sub, (Assignment, AugmentedAssignment)) and isinstance(sub.lhs, sp.Symbol):
            found.add(sub.lhs)
        elif isinstance(sub, Unpack):
            found.update(sub.targets)
    return found - {DISCARD}


def _result_count(node) -> int:
    """How many values a function body's :class:`Results` give (0: a scalar function)."""
    return next((len(sub.values) for sub in sp.preorder_traversal(node)
                 if isinstance(sub, Results)), 0)


def python_source(definitions, decorator: str | None = None) -> str:
    """The Python source of a list of FunctionDefinitions."""
    printer = PythonProgramPrinter(decorator)
    return "\n\n\n".join("\n".join(printer.statements(d)) for d in definitions) + "\n"


def c_source(definitions, prefix: str = "", context: tuple[str, str] | None = None,
             read_only=frozenset()) -> str:
    """The C99 source of a list of FunctionDefinitions (``static`` functions), with the
    settings of :class:`CProgramPrinter`."""
    read_only = frozenset(read_only)
    return "\n".join(_c_function(d, prefix, context, read_only) for d in definitions) + "\n"


@functools.lru_cache(maxsize=1024)
def _c_function(definition, prefix: str, context, read_only: frozenset) -> str:
    """One function in C, kept for the process: the exports of one design print the same
    model, prediction and plan functions for every compensator and law (half of an
    export's time was this printing)."""
    return "\n".join(CProgramPrinter(prefix, context, read_only).statements(definition))
