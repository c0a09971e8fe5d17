"""What the plant's sensors measure: the ``measured`` field of a model, or the option.

Each entry is an expression in the states and parameters (``x1``, ``l*sin(th)``),
or ``y`` for the model's output where no state or parameter is called ``y``.
None (the default) is the whole state, which is what a law without an observer
needs.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import sympy as sp

from ..errors import ModelError

__all__ = ["parse_measured"]


def parse_measured(system, entries, field: str = "measured"):
    """``((name, expression), ...)`` of the measured channels, or None for the whole
    state; a ModelError names the entry that is not a measurement.

    ``system`` is the :class:`~flatinput.model.system.System` whose states,
    parameters and output the entries may use.
    """
    if entries is None:
        return None
    if isinstance(entries, (str, sp.Basic)):
        entries = [entries]
    if isinstance(entries, (bytes, Mapping)) or not isinstance(entries, Iterable):
        raise ModelError("expected a list of expressions, like [x1] or [y, x3]",
                         system.source, field)
    scope = {s.name: s for s in (*system.states, *system.parameters)}
    channels = []
    for index, entry in enumerate(entries):
        name = str(entry).strip()
        if name == "y" and "y" not in scope:
            channels.append((name, system.output))
            continue
        expr = system._expression(f"{field}[{index}]", entry, {**scope, system.input.name:
                                                                system.input},
                                  "a measurement must not depend on the input")
        if not expr.free_symbols & set(system.states):
            raise ModelError("a measurement must depend on the state", system.source,
                             f"{field}[{index}]", name)
        channels.append((name, expr))
    if not channels:
        raise ModelError("at least one measured channel is needed (leave the field out to "
                         "measure the whole state)", system.source, field)
    names = [name for name, _ in channels]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ModelError(f"channel {repeated[0]!r} is measured twice", system.source, field)
    return tuple(channels)
