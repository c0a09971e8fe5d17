"""Performance measures of a closed-loop run."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["compute_metrics", "METRIC_NAMES"]

#: Keys of the metrics dictionary, in report order.
METRIC_NAMES = ("final_error", "max_error", "rms_error", "max_error_settled",
                "rms_error_settled", "max_abs_u", "max_abs_du_dt", "min_singular_distance",
                "min_abs_det_q", "time_in_domain", "degraded_steps", "duration")


def compute_metrics(result, model, sample_inputs, dt: float, settle_time: float,
                    time_in_domain: float, degraded_steps: int) -> dict:
    """Tracking and effort measures of ``result``.

    Returns
    -------
    dict
        ``final_error`` |y* - y| at the last time; ``max_error``, ``rms_error``
        over the run; ``*_settled`` the same from ``settle_time`` on (NaN-free:
        None when the run ended earlier); ``max_abs_u``; ``max_abs_du_dt``
        max |u[k] - u[k-1]| / dt over the samples, u[-1] included;
        ``min_singular_distance`` the first-order distance |b| / |grad b| of
        (x, u) to the set where the relative degree jumps, minimised over the
        steps; ``min_abs_det_q``; ``time_in_domain`` (seconds);
        ``degraded_steps`` (``exact`` steps without a real root);
        ``duration`` (simulated seconds).
    """
    error = np.abs(result.error)
    settled = error[result.t >= settle_time - 1e-12]
    inputs = np.asarray(sample_inputs)
    distances = [model.singular_distance(x, u) for x, u in zip(result.x, result.u)]
    dets = []
    for x in result.x:
        try:
            dets.append(abs(model.det_q(*x)[0]))
        except (ValueError, ZeroDivisionError, OverflowError):
            dets.append(0.0)
    return {
        "final_error": float(error[-1]),
        "max_error": float(error.max()),
        "rms_error": float(math.sqrt(np.mean(error**2))),
        "max_error_settled": float(settled.max()) if len(settled) else None,
        "rms_error_settled": float(math.sqrt(np.mean(settled**2))) if len(settled) else None,
        "max_abs_u": float(np.max(np.abs(result.u))),
        "max_abs_du_dt": float(np.max(np.abs(np.diff(inputs))) / dt) if len(inputs) > 1 else 0.0,
        "min_singular_distance": float(min(distances)),
        "min_abs_det_q": float(min(dets)),
        "time_in_domain": float(time_in_domain),
        "degraded_steps": int(degraded_steps),
        "duration": float(result.t[-1]),
    }
