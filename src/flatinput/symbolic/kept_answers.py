"""Answers of SymPy's slow steps kept on disk, so that a model designed again in
another process (the command line's every run, a test worker, a notebook's kernel)
skips them: :func:`~flatinput.symbolic.calculus.tidy`'s simplification, the
zero sets' ``solve_univariate_inequality`` and ``solveset``, and the inversions'
``solve`` (:mod:`~flatinput.symbolic.inversion`).

A record is named after the digest of the kind of question, SymPy's version, the code
that asks (``calculus.py``, ``zerosets.py``, ``inversion.py``, this module) and the
question's :func:`as_text`; it holds the answer's, or ``=`` where the answer is the
question's first part itself (four tidy answers in five).  Records live in ``answers/`` in the
cache folder (:mod:`flatinput.support.cache_folder`), at most :data:`MAX_ANSWERS`.

A record is read back by :func:`from_text`, which builds only SymPy's own classes
and literals from the text and runs none of it; an answer that cannot be read, or
names a symbol the question does not have, is made again.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path
from typing import Callable

import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import FileError
from ..support.cache_folder import cache_root, private_folder, read_record, write_record

__all__ = ["kept", "as_text", "from_text", "clear_answers", "MAX_ANSWERS", "ANSWER_CLASSES"]

#: Records kept in ``answers/`` at most (about 1 kB each).
MAX_ANSWERS = 5000

_SAME = "="


#: The class each kind's answer is (a record that holds another is made again).
ANSWER_CLASSES: dict[str, type] = {"tidy": sp.Basic, "interval": sp.Set, "solveset": sp.Set,
                                   "roots": sp.Tuple}


def kept(kind: str, question: tuple, make: Callable[[], tuple]) -> sp.Basic | None:
    """The answer to ``question`` (SymPy objects and numbers) of ``kind`` (a key of
    :data:`ANSWER_CLASSES`): read from its record when another process made it, else
    ``make()``'s ``(answer, final)``, recorded where ``final`` (where the cache can be
    written).  An answer that a time budget cut short is not final: the next process
    tries again, perhaps on a faster machine."""
    folder = _folder()
    if folder is None:
        return make()[0]
    name = _record_name(kind, question)
    try:
        answer = _answer(read_record(folder / name), question, ANSWER_CLASSES[kind])
    except OSError:
        answer = None
    if answer is not None:
        return answer
    answer, final = make()
    if final and answer is not None:
        text = _SAME if answer == question[0] else as_text(answer)
        write_record(folder, name, text, MAX_ANSWERS)
    return answer


def clear_answers() -> int:
    """Remove every record; returns how many there were."""
    folder = _folder()
    records = list(folder.glob("*.txt")) if folder is not None else []
    for path in records:
        path.unlink(missing_ok=True)
    return len(records)


def _folder() -> Path | None:
    """``answers/`` in the cache folder, None where that is not a private folder of the
    user's (the steps then run without records)."""
    try:
        return private_folder(private_folder(cache_root()) / "answers")
    except FileError:
        return None


def _record_name(kind: str, question: tuple) -> str:
    parts = [as_text(q) if isinstance(q, sp.Basic) else repr(q) for q in question]
    text = "\0".join([kind, _code(), *parts])
    return hashlib.sha256(text.encode()).hexdigest()[:32] + ".txt"


@functools.lru_cache(maxsize=1)
def _code() -> str:
    """SymPy's version and the code that asks (a change of either orphans the records)."""
    here = Path(__file__).parent
    sources = b"".join((here / name).read_bytes()
                       for name in ("calculus.py", "zerosets.py", "inversion.py",
                                    "kept_answers.py"))
    return sp.__version__ + hashlib.sha256(sources).hexdigest()


def _answer(text: str, question: tuple, answer_class: type) -> sp.Basic | None:
    """The answer a record holds for ``question``, an ``answer_class``; None where it is
    not one."""
    if text == _SAME:
        answer = question[0]
    else:
        try:
            answer = from_text(text)
        except (ValueError, TypeError, SyntaxError, RecursionError, AttributeError):
            return None
    asked = set().union(*(q.free_symbols for q in question if isinstance(q, sp.Basic)))
    if not isinstance(answer, sp.Basic) or not answer.free_symbols <= asked:
        return None
    return answer if isinstance(answer, answer_class) else None


def as_text(expr: sp.Basic) -> str:
    """``expr`` as the calls that build it node by node: ``srepr``'s text for its atoms,
    its class and arguments as they are for the rest.  (``srepr`` itself is not that:
    it prints a coefficient -2 as the factors -1 and 2, and factor's -(7*x + 8*y)/2 comes
    back from it as -7*x/2 - 4*y.)"""
    if not expr.args:
        return sp.srepr(expr)
    head = sp.srepr(expr.func) if isinstance(expr, AppliedUndef) else type(expr).__name__
    return f"{head}({', '.join(as_text(arg) for arg in expr.args)})"


def from_text(text: str) -> sp.Basic:
    """The SymPy object ``text`` (:func:`as_text`, or an ``srepr``) stands for, built
    from SymPy's own classes and singletons and from literals only (no name but SymPy's,
    no attribute, no operator but a literal's sign), unevaluated so that it has the
    structure printed; a ValueError for anything else.

    Examples
    --------
    >>> x = sp.Symbol("x", positive=True)
    >>> expr = sp.factor(sp.sin(x) / 3 + sp.Float(0.1) * x)
    >>> sp.srepr(from_text(as_text(expr))) == sp.srepr(expr)
    True
    >>> from_text("__import__('os')")
    Traceback (most recent call last):
    ...
    ValueError: not a SymPy name: '__import__'
    """
    tree = ast.parse(text, mode="eval").body
    with sp.evaluate(False):
        return _built(tree)


def _built(node: ast.AST):
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool)):
        return node.value
    if (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub)
            and isinstance(node.operand, ast.Constant)
            and isinstance(node.operand.value, (int, float))):
        return -node.operand.value
    if isinstance(node, ast.Tuple):
        return tuple(_built(item) for item in node.elts)
    if isinstance(node, ast.Name):
        return _sympy_name(node.id)
    if isinstance(node, ast.Call):
        function = _built(node.func)
        if not (isinstance(function, type) and issubclass(function, sp.Basic)):
            raise ValueError(f"not a SymPy class: {function!r}")
        if any(keyword.arg is None for keyword in node.keywords):
            raise ValueError("no ** arguments")
        return function(*(_built(a) for a in node.args),
                        **{k.arg: _built(k.value) for k in node.keywords if k.arg})
    raise ValueError(f"not an srepr: {type(node).__name__}")


#: The classes an srepr names that SymPy's namespace does not hold.
_MORE_CLASSES = {"ExprCondPair": sp.functions.elementary.piecewise.ExprCondPair}


def _sympy_name(name: str):
    """SymPy's class or singleton ``name`` (``Add``, ``Symbol``, ``pi``, ``true``, ...)."""
    value = (None if name.startswith("_") else
             _MORE_CLASSES.get(name) or getattr(sp, name, None))
    if isinstance(value, sp.Basic) or (isinstance(value, type) and issubclass(value, sp.Basic)):
        return value
    raise ValueError(f"not a SymPy name: {name!r}")
