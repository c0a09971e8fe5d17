"""Performance measures of a closed-loop run.

:class:`MetricSums` is the one record of per-run running sums that every
engine accumulates step by step (the step program's closed loop,
:mod:`flatinput.program.closed_loop`, printed for each), and
:meth:`MetricSums.columns` the one derivation of the metrics from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..errors import OptionError

__all__ = ["METRIC_NAMES", "MetricSums", "Tolerance", "tracked", "COUNT_METRICS",
           "TRACKING_METRICS", "TIMING_METRICS", "timing_metrics"]

#: Keys of the metrics dictionary, in report order.
METRIC_NAMES = ("final_error", "max_error", "rms_error", "max_error_settled",
                "rms_error_settled", "max_abs_u", "max_abs_du_dt", "min_singular_distance",
                "min_abs_det_q", "time_in_domain", "degraded_steps", "duration",
                "reference_range", "initial_error", "time_at_limit")

#: What the reference simulator measures of the controller's own computation: wall time
#: of one controller step (median, mean, max, seconds), steps whose online solver failed,
#: and steps that took longer than the sampling period.
TIMING_METRICS = ("step_time_median", "step_time_mean", "step_time_max", "solver_failures",
                  "step_overruns")

#: The metrics that count steps: whole numbers, written as integers (a null where an
#: engine could not run the scenario), held as floats in memory (NaN there).
COUNT_METRICS = ("degraded_steps", "solver_failures", "step_overruns")

#: The metrics that the ``tracked`` verdict reads.
TRACKING_METRICS = ("rms_error_settled", "reference_range", "initial_error")


@dataclass(frozen=True)
class Tolerance:
    """What "tracked" means: the settled RMS error within ``relative`` times what
    the run had to do, the larger of the reference's range (max y* - min y* over
    the run) and the initial error |y*(0) - y(0)| (a settling band), and never
    less than ``floor`` (in the output's units).

    The default, 5 % and 1e-3, suits outputs of order one; set the floor for an
    output of another scale.  A hold from y(0) = 0 to y* = 0.5 may settle to
    0.025; one that starts on its reference, to the floor.

    Examples
    --------
    >>> Tolerance().bound(0.5), Tolerance().bound(0.0, 0.5), Tolerance(0.05, 1e-3).bound(0.0)
    (0.025, 0.025, 0.001)
    """

    relative: float = 0.05
    floor: float = 1e-3

    def __post_init__(self):
        for name in ("relative", "floor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise OptionError(f"the tracking tolerance's {name} must be a number >= 0, got "
                                 f"{value!r}", field="tolerance")
        if self.relative == 0 and self.floor == 0:
            raise OptionError("the tracking tolerance is zero: give a relative part or a floor",
                             field="tolerance")

    def bound(self, reference_range, initial_error=0.0):
        """The largest settled RMS error that counts as tracking (float or array)."""
        scale = np.fmax(np.asarray(reference_range, dtype=float),     # NaN where both are
                        np.asarray(initial_error, dtype=float))
        value = np.maximum(self.floor, self.relative * scale)
        return float(value) if value.ndim == 0 else value

    @classmethod
    def of_run(cls, settings: dict) -> "Tolerance":
        """The tolerance a run's ``settings`` record (``SimulationResult.settings``)."""
        return cls(settings["tolerance"]["relative"], settings["tolerance"]["floor"])

    def verdict(self, status: str, metrics: dict) -> bool:
        """Whether one run with this status and these metrics (``rms_error_settled``,
        ``reference_range``, ``initial_error``; None where not measured) tracked."""
        rms = metrics.get("rms_error_settled")
        return bool(tracked([status], [math.nan if rms is None else rms],
                            [metrics["reference_range"]], self,
                            [metrics["initial_error"]])[0])

    def describe(self) -> str:
        return (f"settled RMS error <= max({self.floor:g}, {self.relative:g} x max(range of y*, "
                "|y*(0) - y(0)|))")


def tracked(status, rms_error_settled, reference_range, tolerance: Tolerance,
            initial_error=0.0) -> np.ndarray:
    """The verdict of each run: status ``ok`` and the settled RMS error within the
    tolerance (a run without a settled window did not track)."""
    status = np.asarray(status, dtype=object)
    rms = np.asarray(rms_error_settled, dtype=float)
    with np.errstate(invalid="ignore"):
        return ((status == "ok") & np.isfinite(rms)
                & (rms <= tolerance.bound(reference_range, initial_error)))


@dataclass
class MetricSums:
    """Running sums of every metric, one array entry per run.

    The field order is also the row layout of the compiled kernel's result
    (after the status code and the status time), see :meth:`from_rows`.
    """

    max_error: np.ndarray
    sum_sq: np.ndarray
    count: np.ndarray
    max_settled: np.ndarray
    sum_sq_settled: np.ndarray
    count_settled: np.ndarray
    final_error: np.ndarray
    max_abs_u: np.ndarray
    max_du: np.ndarray
    min_distance: np.ndarray
    min_det: np.ndarray
    inside: np.ndarray        # integrator rows inside the domain
    degraded: np.ndarray
    duration: np.ndarray
    ref_min: np.ndarray       # smallest and largest y* over the rows
    ref_max: np.ndarray
    initial_error: np.ndarray  # |y* - y| at t = 0
    at_limit: np.ndarray       # integrator rows whose held input an actuator limit set

    @classmethod
    def names(cls) -> tuple:
        """Field names in row order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_rows(cls, rows: np.ndarray, offset: int = 0) -> "MetricSums":
        """Sums from an array whose columns ``offset ...`` hold the fields in order."""
        return cls(**{name: rows[:, offset + i] for i, name in enumerate(cls.names())})

    def columns(self, h: float) -> dict:
        """The metric columns (:data:`METRIC_NAMES`); ``h`` is the integrator step.

        ``final_error`` |y* - y| at the last row; ``max_error``, ``rms_error`` over
        the rows; ``*_settled`` the same from the settle time on (NaN when the run
        ended earlier); ``max_abs_u``; ``max_abs_du_dt`` max |u[k] - u[k-1]| / dt
        over the samples, u[-1] included; ``min_singular_distance`` the
        first-order distance |b| / |grad b| of (x, u) to the set where the
        relative degree jumps; ``min_abs_det_q``; ``time_in_domain`` (seconds);
        ``degraded_steps`` (steps without a real root); ``duration`` (simulated
        seconds); ``reference_range`` max y* - min y* over the rows (what the
        ``tracked`` verdict scales its tolerance by, with ``initial_error``
        |y*(0) - y(0)|); ``time_at_limit`` (seconds the held input was the one an
        actuator limit set instead of the law's).
        """
        settled = self.count_settled > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            out = {
                "final_error": self.final_error,
                "max_error": self.max_error,
                "rms_error": np.sqrt(self.sum_sq / self.count),
                "max_error_settled": np.where(settled, self.max_settled, np.nan),
                "rms_error_settled": np.where(
                    settled, np.sqrt(self.sum_sq_settled / np.maximum(self.count_settled, 1)),
                    np.nan),
                "max_abs_u": self.max_abs_u,
                "max_abs_du_dt": self.max_du,
                "min_singular_distance": self.min_distance,
                "min_abs_det_q": self.min_det,
                "time_in_domain": self.inside * h,
                "degraded_steps": self.degraded,
                "duration": self.duration,
                "reference_range": self.ref_max - self.ref_min,
                "initial_error": self.initial_error,
                "time_at_limit": self.at_limit * h,
            }
        return {name: out[name] for name in METRIC_NAMES}


def timing_metrics(step_times, dt: float, failures: int = 0) -> dict:
    """The :data:`TIMING_METRICS` of a run whose controller steps took ``step_times``."""
    times = np.asarray(step_times, dtype=float)
    return {"step_time_median": float(np.median(times)) if len(times) else None,
            "step_time_mean": float(np.mean(times)) if len(times) else None,
            "step_time_max": float(np.max(times)) if len(times) else None,
            "solver_failures": int(failures),
            "step_overruns": int(np.sum(times > dt))}
