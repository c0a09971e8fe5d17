"""What other modules derive from an object, kept with it.

A design's numeric model, its compiled single runs, the compensators of a
numeric model: each is built by a module above the object's own, costs more
than a run, and must live and die with the object.  :class:`Derived` gives the
object one public way to keep them, instead of modules writing private
attributes onto it.  :func:`built_once` keeps what a pure function of numbers
builds (the step program's trees) for the process.
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

__all__ = ["Derived", "built_once"]

T = TypeVar("T")


class Derived:
    """A mixin: :meth:`derived` makes a product once per (kind, key) and keeps it."""

    def derived(self, kind: str, key, make: Callable[[], T]) -> T:
        """``make()`` the first time ``(kind, key)`` is asked, the same object after.

        Parameters
        ----------
        kind : str
            What is kept (``"numeric_model"``, ``"compiled_run"``, ...): one name
            per module's product, so that two modules never share an entry.
        key : hashable
            Which one of that kind (plant parameters, options, ...).
        make : callable
            Builds it; called at most once per (kind, key).
        """
        store = self.__dict__.setdefault("_derived", {})
        if (kind, key) not in store:
            store[(kind, key)] = make()
        return store[(kind, key)]


def built_once(builder: Callable[..., list]) -> Callable[..., list]:
    """``builder``, a pure function of numbers (and of tuples, lists and dicts of them)
    returning SymPy program trees, called once per set of arguments in a process: the
    trees cost tens of milliseconds to build, and the reference engine asks for them
    again for every run.  Each call returns a new list of the same trees."""
    @functools.lru_cache(maxsize=64)
    def kept(args: tuple, keywords: tuple) -> tuple:
        return tuple(builder(*map(_thawed, args), **{k: _thawed(v) for k, v in keywords}))

    @functools.wraps(builder)
    def build(*args, **keywords) -> list:
        return list(kept(tuple(map(_frozen, args)),
                         tuple(sorted((k, _frozen(v)) for k, v in keywords.items()))))
    return build


class _Mapping(tuple):
    """A dict's (key, value) pairs in key order, as a hashable argument."""


def _frozen(value):
    if isinstance(value, dict):
        return _Mapping(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _thawed(value):
    if isinstance(value, _Mapping):
        return {k: _thawed(v) for k, v in value}
    if isinstance(value, tuple):
        return tuple(_thawed(v) for v in value)
    return value
