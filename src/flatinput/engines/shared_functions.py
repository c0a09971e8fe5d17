"""A kernel's functions that other kernels print too, moved into modules they share.

Of the functions of a generated kernel, some call no function of the model: the
actuator, ``signum``, the predictive plan's factorisation and search direction,
the eigenvalue roots.  Their text is the same for every model of the same shape,
yet numba compiled them again in every kernel: about 1.5 s of the 6.7 s that a
predictive kernel of the pendulum takes.  Of the rest, only the loops call the
scenario's functions (the initial state and the reference): the model's functions,
the law's step and the compensator are the same in every kernel of one design and
law, and were compiled again for each new reference or family of initial states.
:func:`split_shared` moves such functions into a module of their own, which the
cache stores and checks as it does a kernel (named after its digest); the kernel
loads it through :func:`flatinput.engines.kernel_cache.shared_module`.  Compiled
once, and then loaded from numba's cache, it serves every kernel that prints the
same functions.  A kernel has two: ``SHARED`` (the model-free functions) and
``DESIGN`` (the design's and law's, which load ``SHARED`` in turn).
"""

from __future__ import annotations

import ast
import builtins

__all__ = ["split_shared", "shared_import"]


def split_shared(source: str, model: set[str], keep=()) -> tuple[str, str]:
    """``source`` (a kernel's functions, undecorated) as (what stays, what is shared).

    A function is shared when it is not in ``model`` (the functions printed from the
    model's expressions) nor in ``keep``, and calls only shared functions; the
    statements outside functions (imports, constants) go to both.  Returns the
    source without the shared functions, and the shared functions' source with
    those statements ('' when nothing is shared).
    """
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    preamble = [node for node in tree.body if not isinstance(node, ast.FunctionDef)]
    calls = {name: _free_names(node) & functions.keys() for name, node in functions.items()}
    shared = set(functions) - set(model) - set(keep)
    while True:                  # a function that calls one that is not shared is not
        unshared = {name for name in shared if not calls[name] <= shared}
        if not unshared:
            break
        shared -= unshared
    if not shared:
        return source, ""

    def text(nodes) -> str:
        return "".join("".join(lines[node.lineno - 1:node.end_lineno]) + "\n\n"
                       for node in nodes)
    common = "".join("".join(lines[node.lineno - 1:node.end_lineno]) for node in preamble)
    return (text(node for node in tree.body if getattr(node, "name", None) not in shared),
            common + "\n\n" + text(functions[name] for name in functions if name in shared))


def shared_import(name: str, source: str, variable: str = "SHARED") -> str:
    """The lines that give a kernel the functions of the shared module ``name``
    (whose source is ``source``): loaded through the cache, which checks its digest,
    as the kernel's ``variable``."""
    names = sorted(node.name for node in ast.parse(source).body
                   if isinstance(node, ast.FunctionDef))
    return ("from flatinput.engines.kernel_cache import shared_module as _shared_module\n"
            f"{variable} = _shared_module({name!r})\n"
            + "".join(f"{function} = {variable}.{function}\n" for function in names))


def _free_names(function: ast.FunctionDef) -> set[str]:
    """The global names ``function`` reads (not its arguments, locals or builtins)."""
    local = {a.arg for a in (*function.args.posonlyargs, *function.args.args,
                             *function.args.kwonlyargs)}
    read: set[str] = set()
    for node in ast.walk(function):
        if isinstance(node, ast.Name):
            (read if isinstance(node.ctx, ast.Load) else local).add(node.id)
    return read - local - set(dir(builtins))
