"""A kernel's functions, each in a module of its own named after its text, so that
every kernel that prints the same function shares one compiled copy.

Of the functions of a generated kernel, only the loops call the scenario's
functions (the initial state and the reference).  The rest are the same in many
kernels: the actuator, ``signum`` and the plan's factorisation in every kernel of a
model's shape, the model's right-hand side and RK4 step in every kernel of a design,
whatever its law, compensator or reference; the law's step in every kernel of one law.
numba compiled each again in every kernel that printed it (in the test suite, two
thirds of its time on functions other than the loops).  :func:`share_functions`
moves each such function into a module of its own, which the cache stores and checks
as it does a kernel (named after its digest, so after its text and the modules of the
functions it calls); the kernel loads each through
:func:`flatinput.engines.kernel_cache.shared_module`.  Compiled once, and then
loaded from numba's cache, a function serves every kernel that prints it.
"""

from __future__ import annotations

import ast
import builtins
from typing import Callable

from .kernel_cache import kernel_name

__all__ = ["share_functions"]

#: How a module loads a shared function (then one line per function).
_LOADER = "from flatinput.engines.kernel_cache import shared_module as _shared_module\n"


def share_functions(source: str, unshared: set[str], finish: Callable[[str], bytes]
                    ) -> tuple[str, dict[str, bytes]]:
    """``source`` (a kernel's functions, undecorated) with each function that can be
    shared moved into a module of its own, loaded back by name.

    A function is shared when it is not in ``unshared`` and calls only shared
    functions.  Its module is ``finish(text)`` (the text with the kernel's header and
    decorators): the statements outside functions (imports, constants), the lines
    that load the shared functions it calls, and the function.

    Returns
    -------
    (str, dict)
        What stays, with the lines that load every shared function; and the shared
        modules' sources by name (:func:`~flatinput.engines.kernel_cache.kernel_name`),
        for the cache to store.
    """
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)

    def text(node) -> str:
        return "".join(lines[node.lineno - 1:node.end_lineno])
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    common = "".join(text(node) for node in tree.body if not isinstance(node, ast.FunctionDef))
    calls = {name: (_free_names(node) & functions.keys()) - {name}
             for name, node in functions.items()}
    modules: dict[str, str] = {}
    sources: dict[str, bytes] = {}
    pending = set(functions) - unshared
    while True:          # callees first: a module's text names its callees' modules
        ready = sorted(name for name in pending if calls[name] <= modules.keys())
        if not ready:    # (what is left calls an unshared function, or itself round)
            break
        for name in ready:
            loads = _loads({callee: modules[callee] for callee in calls[name]})
            finished = finish(common + "\n\n" + loads + "\n\n" + text(functions[name]))
            modules[name] = kernel_name(finished)
            sources[modules[name]] = finished
        pending -= set(ready)
    kept = "".join(text(node) + "\n\n" for node in tree.body
                   if getattr(node, "name", None) not in modules)
    return _loads(modules) + "\n\n" + kept, sources


def _loads(modules: dict[str, str]) -> str:
    """The lines that load each function of ``modules`` (function -> module name)."""
    if not modules:
        return ""
    return _LOADER + "".join(f"{function} = _shared_module({module!r}).{function}\n"
                             for function, module in sorted(modules.items()))


def _free_names(function: ast.FunctionDef) -> set[str]:
    """The global names ``function`` reads (not its arguments, locals or builtins)."""
    local = {a.arg for a in (*function.args.posonlyargs, *function.args.args,
                             *function.args.kwonlyargs)}
    read: set[str] = set()
    for node in ast.walk(function):
        if isinstance(node, ast.Name):
            (read if isinstance(node.ctx, ast.Load) else local).add(node.id)
    return read - local - set(dir(builtins))
