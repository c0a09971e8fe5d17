"""What other modules derive from an object, kept with it.

A design's numeric model, its compiled single runs, the compensators of a
numeric model: each is built by a module above the object's own, costs more
than a run, and must live and die with the object.  :class:`Derived` gives the
object one public way to keep them, instead of modules writing private
attributes onto it.
"""

from __future__ import annotations

from typing import Callable, TypeVar

__all__ = ["Derived"]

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
