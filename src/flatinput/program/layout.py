"""The layout of the loop's arguments and result rows, shared by the program that
builds the loop (:mod:`~flatinput.program.closed_loop`) and the code that calls a
compiled one (which needs no SymPy)."""

from __future__ import annotations

from ..results.metrics import MetricSums

__all__ = ["ROW", "SETTINGS", "MAX_STEPS", "ENTRY_POINTS", "SCENARIO_FUNCTIONS"]

#: The most integrator steps one run may take (a simulate run records them all).
MAX_STEPS = 50_000_000

#: Columns of a result row: status code, status time, then the running sums of
#: :class:`~flatinput.results.metrics.MetricSums` in field order.
ROW = {name: i for i, name in enumerate(("status", "status_time", *MetricSums.names()))}

#: The entries of the ``settings`` argument, in order.
SETTINGS = ("t_final", "dt", "h", "u_init", "stop_at_domain_exit", "divergence_bound",
            "settle_time", "u_min", "u_max", "du_max")

#: The loop's functions that Python calls; the others are called only by each other.
ENTRY_POINTS = ("run_rows", "run_record")

#: The kernel's functions of one scenario family (its initial state and reference,
#: printed in the swept names); of the others, only the loops call them.
SCENARIO_FUNCTIONS = ("initial_state", "reference", "reference_value")
