"""The safe expression language of model files and command-line options.

Expressions are parsed with Python's :mod:`ast` and translated node by node
into SymPy objects.  Text is never handed to ``eval``, ``sympify`` or
``parse_expr``: only numbers, declared names, ``pi``, ``E``, arithmetic,
powers and calls of a whitelist of smooth functions get through.  Everything
else (attribute access, subscripts, lambdas, comprehensions, dunder names,
unknown names or functions) is refused with an :class:`ExpressionError`.
"""

from __future__ import annotations

import ast
import math
import unicodedata
from typing import Callable, Mapping

import sympy as sp

from ..errors import ExpressionError, capped

__all__ = ["FUNCTIONS", "CONSTANTS", "one_line", "parse_expression", "parse_inequalities",
           "parse_number"]

#: Smooth functions an expression may call, with their number of arguments.
FUNCTIONS: dict[str, tuple[Callable, int]] = {
    "sqrt": (sp.sqrt, 1), "exp": (sp.exp, 1), "log": (sp.log, 1),
    "sin": (sp.sin, 1), "cos": (sp.cos, 1), "tan": (sp.tan, 1),
    "cot": (sp.cot, 1), "sec": (sp.sec, 1), "csc": (sp.csc, 1),
    "asin": (sp.asin, 1), "acos": (sp.acos, 1), "atan": (sp.atan, 1),
    "atan2": (sp.atan2, 2),
    "sinh": (sp.sinh, 1), "cosh": (sp.cosh, 1), "tanh": (sp.tanh, 1),
    "asinh": (sp.asinh, 1), "acosh": (sp.acosh, 1), "atanh": (sp.atanh, 1),
}

#: Named constants every expression may use.
CONSTANTS: dict[str, sp.Basic] = {"pi": sp.pi, "E": sp.E}

_MAX_LENGTH = 100_000
#: Syntax nodes and nesting depth an expression may have (a 400-term sum is 800 deep).
_MAX_NODES = 20_000
_MAX_DEPTH = 1_000
_MAX_EXPONENT = 1000
_MAX_LITERAL_DIGITS = 60
#: Nesting of the SymPy expression (sums and products count once, however long):
#: SymPy recurses a few frames per level, so deeper trees exhaust the interpreter's stack.
_MAX_SYMPY_DEPTH = 100
#: Decimal digits a constant may reach (SymPy computes 10**999**999 exactly otherwise).
_MAX_CONSTANT_DIGITS = 300

_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
}
_COMPARE = {
    ast.Lt: sp.StrictLessThan, ast.Gt: sp.StrictGreaterThan,
    ast.LtE: sp.LessThan, ast.GtE: sp.GreaterThan,
}
_FRIENDLY = {
    "Attribute": "attribute access", "Subscript": "a subscript",
    "Lambda": "a lambda", "ListComp": "a comprehension",
    "SetComp": "a comprehension", "DictComp": "a comprehension",
    "GeneratorExp": "a comprehension", "Tuple": "a tuple", "List": "a list",
    "Dict": "a dict", "Set": "a set", "Starred": "a starred argument",
    "NamedExpr": "an assignment expression", "IfExp": "a conditional expression",
    "BoolOp": "'and'/'or'", "JoinedStr": "an f-string", "Await": "await",
    "Yield": "yield", "YieldFrom": "yield", "Slice": "a slice",
}


def _refuse(problem: str, text: str) -> ExpressionError:
    return ExpressionError(problem, expression=text)


def _to_text(value: object) -> str:
    """Accept the scalar types YAML produces; refuse the rest."""
    if isinstance(value, bool) or value is None:
        raise _refuse(f"expected an expression, got {value!r}", str(value))
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        if not value.strip():
            raise _refuse("empty expression", value)
        return value
    raise _refuse(f"expected an expression, got a {type(value).__name__}", str(value))


def _digits(number: sp.Number) -> float:
    """Decimal digits of ``|number|`` (or of its reciprocal, if smaller than 1)."""
    if number.is_zero:
        return 0.0
    if isinstance(number, sp.Rational):
        p, q = abs(int(number.p)), int(number.q)
        return abs(p.bit_length() - q.bit_length()) * math.log10(2) + 1
    return abs(float(sp.log(abs(number), 10).evalf(5)))


def _depth(root, children=ast.iter_child_nodes) -> int:
    """Nesting depth of a tree (syntax, or SymPy with ``children=lambda e: e.args``),
    without recursion."""
    deepest, stack = 0, [(root, 1)]
    while stack:
        node, level = stack.pop()
        deepest = max(deepest, level)
        stack.extend((child, level + 1) for child in children(node))
    return deepest


def _parse_tree(text: str) -> ast.expr:
    if len(text) > _MAX_LENGTH:
        raise _refuse(f"expression longer than {_MAX_LENGTH} characters", text[:40] + "...")
    try:
        tree = ast.parse(text.strip(), mode="eval").body
        nodes = list(ast.walk(tree))
    except SyntaxError as exc:
        raise _refuse(f"syntax error at column {exc.offset}: {exc.msg}", text) from None
    except (RecursionError, MemoryError, ValueError):
        raise _refuse("expression too deeply nested", text) from None
    # Bounds on the tree itself, before any SymPy work that a huge or deep tree
    # would drive past the interpreter's recursion limit or the memory.
    if len(nodes) > _MAX_NODES:
        raise _refuse(f"expression of {len(nodes)} syntax nodes; at most {_MAX_NODES}", text)
    depth = _depth(tree)
    if depth > _MAX_DEPTH:
        raise _refuse(f"expression nested {depth} levels deep; at most {_MAX_DEPTH}", text)
    # Name the most telling offence first: dunder names are how escapes start.
    for node in nodes:
        name = node.id if isinstance(node, ast.Name) else getattr(node, "attr", None)
        if isinstance(name, str) and name.startswith("__"):
            raise _refuse(f"dunder name '{name}' is refused", text)
    return tree


class _Translator:
    """Translate an ``ast`` tree into SymPy, refusing anything unsafe."""

    def __init__(self, text: str, names: Mapping[str, sp.Basic]):
        self.text = text
        self.names = names

    def refuse(self, problem: str) -> ExpressionError:
        return _refuse(problem, self.text)

    def __call__(self, node: ast.AST) -> sp.Basic:
        method = getattr(self, "visit_" + type(node).__name__, None)
        if method is None:
            kind = _FRIENDLY.get(type(node).__name__, f"'{type(node).__name__}'")
            raise self.refuse(f"{kind} is not allowed in expressions")
        result = method(node)
        if isinstance(result, sp.Number) and _digits(result) > _MAX_CONSTANT_DIGITS:
            raise self.refuse(f"a constant of more than {_MAX_CONSTANT_DIGITS} digits")
        return result

    def visit_Constant(self, node: ast.Constant) -> sp.Basic:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.refuse(f"literal {value!r} is not a real number")
        if isinstance(value, int):
            if len(str(abs(value))) > _MAX_LITERAL_DIGITS:
                raise self.refuse("integer literal too long")
            return sp.Integer(value)
        if not math.isfinite(value):
            raise self.refuse(f"literal {value!r} is not finite")
        return sp.Float(value)

    def visit_Name(self, node: ast.Name) -> sp.Basic:
        name = node.id
        if name.startswith("__"):
            raise self.refuse(f"dunder name '{name}' is refused")
        if name in self.names:
            return self.names[name]
        if name in CONSTANTS:
            return CONSTANTS[name]
        if name in FUNCTIONS:
            raise self.refuse(f"function '{name}' used without calling it")
        known = ", ".join(sorted(self.names)) or "none"
        raise self.refuse(f"unknown name '{capped(name, 40)}' "
                          f"(declared names: {capped(known, 120)})")

    def visit_UnaryOp(self, node: ast.UnaryOp) -> sp.Basic:
        operand = self(node.operand)
        if isinstance(node.op, ast.USub):
            return -operand
        if isinstance(node.op, ast.UAdd):
            return operand
        raise self.refuse(f"operator '{type(node.op).__name__}' is not allowed")

    def visit_BinOp(self, node: ast.BinOp) -> sp.Basic:
        if isinstance(node.op, ast.BitXor):
            raise self.refuse("'^' is not a power here; write '**'")
        if isinstance(node.op, ast.Pow):
            base, exponent = self(node.left), self(node.right)
            if exponent.is_number and abs(complex(exponent)) > _MAX_EXPONENT:
                raise self.refuse(f"exponent {exponent} is too large")
            # 2**(x*10**10) makes cancel() build 2**(10**10): bound the exponent's numbers too.
            large = [n for n in exponent.atoms(sp.Number) if abs(n) > _MAX_EXPONENT]
            if large:
                raise self.refuse(f"number {large[0]} in an exponent is too large")
            if isinstance(base, sp.Number) and isinstance(exponent, sp.Number):
                if _digits(base) * abs(float(exponent)) > _MAX_CONSTANT_DIGITS:
                    raise self.refuse(f"a constant of more than {_MAX_CONSTANT_DIGITS} digits")
            return base ** exponent
        operation = _BINARY.get(type(node.op))
        if operation is None:
            raise self.refuse(f"operator '{type(node.op).__name__}' is not allowed")
        return operation(self(node.left), self(node.right))

    def visit_Call(self, node: ast.Call) -> sp.Basic:
        if not isinstance(node.func, ast.Name):
            if isinstance(node.func, ast.Attribute):
                raise self.refuse("attribute access is not allowed in expressions")
            self(node.func)  # names the offence (a lambda, a subscript, ...)
            raise self.refuse("only named functions may be called")
        name = node.func.id
        if name.startswith("__"):
            raise self.refuse(f"dunder name '{name}' is refused")
        if name not in FUNCTIONS:
            allowed = ", ".join(sorted(FUNCTIONS))
            raise self.refuse(f"unknown function '{name}' (allowed: {allowed})")
        if node.keywords:
            raise self.refuse(f"keyword arguments are not allowed in '{name}(...)'")
        function, arity = FUNCTIONS[name]
        if len(node.args) != arity:
            raise self.refuse(f"'{name}' takes {arity} argument(s), got {len(node.args)}")
        return function(*(self(arg) for arg in node.args))

    def visit_Compare(self, node: ast.Compare) -> list[sp.Basic]:
        terms = [node.left, *node.comparators]
        relations = []
        for left, op, right in zip(terms, node.ops, terms[1:]):
            relation = _COMPARE.get(type(op))
            if relation is None:
                raise self.refuse("only <, >, <= and >= are allowed in inequalities")
            relations.append(relation(self(left), self(right), evaluate=False))
        return relations


def parse_expression(value: object, names: Mapping[str, sp.Basic]) -> sp.Expr:
    """Parse one expression safely.

    Parameters
    ----------
    value : str or int or float
        Expression text, or a number as YAML delivers it.
    names : mapping of str to sympy.Basic
        The names the expression may use (states, input, parameters, ...).

    Returns
    -------
    sympy.Expr
        The expression, built from SymPy objects.

    Raises
    ------
    ExpressionError
        If the text is not in the expression language.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x")
    >>> parse_expression("-cos(x) + 2*x**2", {"x": x})
    2*x**2 - cos(x)
    """
    text = _to_text(value)
    tree = _parse_tree(text)
    if isinstance(tree, ast.Compare):
        raise _refuse("an inequality is not allowed here", text)
    try:
        result = _Translator(text, names)(tree)
    except RecursionError:
        raise _refuse("expression too deeply nested for SymPy", text) from None
    depth = _depth(result, lambda e: e.args)
    if depth > _MAX_SYMPY_DEPTH:
        raise _refuse(f"expression nested {depth} levels deep (functions and powers); "
                      f"at most {_MAX_SYMPY_DEPTH}", text)
    if result.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise _refuse("expression is undefined (division by zero?)", text)
    if result.has(sp.I):
        raise _refuse("expression is not real (the square root or log of a negative "
                      "number?)", text)
    return result


def parse_inequalities(value: object, names: Mapping[str, sp.Basic]) -> list[sp.Rel]:
    """Parse an inequality such as ``"x3 > 0"`` or ``"0 < x3 < pi"``.

    Returns
    -------
    list of sympy.Rel
        One relation per comparison of the (possibly chained) inequality.
    """
    text = _to_text(value)
    tree = _parse_tree(text)
    if not isinstance(tree, ast.Compare):
        raise _refuse("expected an inequality such as 'x3 > 0'", text)
    return _Translator(text, names)(tree)


def parse_number(value: object, names: Mapping[str, float] | None = None) -> float:
    """Parse a constant expression (``pi/2``, ``0.5``) to a finite float.

    Parameters
    ----------
    value : str or int or float
        The constant expression.
    names : mapping of str to float, optional
        Named values it may use (e.g. nominal parameter values).
    """
    values = dict(names or {})
    symbols = {name: sp.Symbol(name) for name in values}
    expr = parse_expression(value, symbols)
    number = expr.xreplace({symbols[k]: sp.Float(v) for k, v in values.items()})
    text = _to_text(value)
    if not number.is_number:
        raise _refuse("expected a constant", text)
    result = complex(number.evalf())
    if abs(result.imag) > 1e-12 * max(1.0, abs(result.real)) or not math.isfinite(result.real):
        raise _refuse("value is not a finite real number", text)
    return float(result.real)


def one_line(text: object, limit: int = 200) -> str:
    """``text`` as one line of printable characters, at most ``limit`` long.

    Names and descriptions end up in comments and headings of generated C,
    LaTeX, Markdown and HTML; a newline or a control character there could
    start live code, so they are spaces from the start.
    """
    text = "".join(c if unicodedata.category(c)[0] != "C" else " " for c in str(text))
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
