"""What a run of the closed loop (:mod:`flatinput.program.closed_loop`) takes and gives
back: its ``settings`` argument, and the arrays ``run_record`` fills with what its result
row says."""

from __future__ import annotations

import math

from typing import Any

import numpy as np

from ..results.metrics import METRIC_NAMES, MetricSums
from .layout import ROW, SETTINGS
from .loop import Status

__all__ = ["settings_of", "Record"]


def settings_of(spec) -> np.ndarray:
    """The ``settings`` argument of the loop from a :class:`~flatinput.laws.spec.LoopSpec`."""
    return np.array([float(getattr(spec, name)) for name in SETTINGS])


class Record:
    """The arrays ``run_record`` fills for one run of ``rows`` integrator rows, and
    what its result row says.

    Attributes
    ----------
    xs, us, ys, yr, ufs : numpy.ndarray
        States, held input, output, reference and flat input at every row.
    """

    def __init__(self, rows: int, n: int):
        self.xs = np.zeros((rows, n))
        self.us, self.ys, self.yr, self.ufs = (np.zeros(rows) for _ in range(4))

    def arrays(self) -> tuple:
        """``(xs, us, ys, yr, ufs)``, in the order ``run_record`` takes them."""
        return self.xs, self.us, self.ys, self.yr, self.ufs

    @staticmethod
    def outcome(row: np.ndarray, h: float) -> tuple[str, float | None, dict, int]:
        """(status label, status time or None, metrics, rows the run reached) from the
        result row: the metrics of :data:`~flatinput.results.metrics.METRIC_NAMES`, None
        where the loop measured none."""
        columns = MetricSums.from_rows(row[None, :], offset=ROW["status_time"] + 1).columns(h)
        metrics: dict[str, Any] = {k: (None if math.isnan(float(columns[k][0])) else float(columns[k][0]))
                   for k in METRIC_NAMES}
        metrics["degraded_steps"] = int(metrics["degraded_steps"])
        status = Status(int(row[ROW["status"]]))
        when = None if status == Status.OK else float(row[ROW["status_time"]])
        return status.label, when, metrics, int(round(metrics["duration"] / h)) + 1
