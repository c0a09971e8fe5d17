"""Hand-written numba kernel of the seed's pendulum loop: the speed baseline.

RK4 at h, controller at dt, feedback v = y*''' + sum lambda_i (y*_i - y_i) with
y* constant, the seed's discrete compensator (eq. discretecompensator), domain
check 0 < x3 < pi, final error.  Written by hand, independent of flatinput.
"""

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _rhs(x1, x2, x3, u):
    return x2, -math.cos(x3) + x1 * u * u, u


@numba.njit(cache=True, parallel=True)
def run(y0s, target, t_final, dt, h, l0, l1, l2):
    S = y0s.shape[0]
    out = np.zeros((S, 3))            # status (0 ok, 1 left domain, 2 singular), time, final error
    substeps = int(round(dt / h))
    samples = int(round(t_final / dt))
    for s in numba.prange(S):
        x1, x2, x3 = y0s[s], 0.0, math.pi / 2
        up = 0.0
        status, when = 0, 0.0
        for k in range(samples):
            ydd = -math.cos(x3) + x1 * up * up
            v = l0 * (target - x1) + l1 * (0.0 - x2) + l2 * (0.0 - ydd)
            den = x2 * up + 2 * x1 * up / dt + math.sqrt(max(0.0, 1 - (ydd - x1 * up * up) ** 2))
            u = (v + 2 * x1 * up * up / dt) / den
            if not math.isfinite(u):
                status, when = 2, k * dt
                break
            for j in range(substeps):
                a1, b1, c1 = _rhs(x1, x2, x3, u)
                a2, b2, c2 = _rhs(x1 + h / 2 * a1, x2 + h / 2 * b1, x3 + h / 2 * c1, u)
                a3, b3, c3 = _rhs(x1 + h / 2 * a2, x2 + h / 2 * b2, x3 + h / 2 * c2, u)
                a4, b4, c4 = _rhs(x1 + h * a3, x2 + h * b3, x3 + h * c3, u)
                x1 += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                x2 += h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                x3 += h / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
                if not (0.0 < x3 < math.pi):
                    status, when = 1, (k * substeps + j + 1) * h
                    break
            if status:
                break
            up = u
        out[s, 0], out[s, 1], out[s, 2] = status, when, abs(target - x1)
    return out


@numba.njit(cache=True, parallel=True)
def run_with_metrics(y0s, target, t_final, dt, h, l0, l1, l2, settle, bound):
    """The same loop measuring what a flatinput sweep reports, also written by hand.

    Rows are the initial state and the state after every RK4 step; each row
    carries the input applied from it on (the last row the last input).  Per
    scenario: status (0 ok, 1 left domain, 2 singular, 3 diverged), its time,
    final error, max error, rms error, max and rms error from ``settle`` on,
    max |u|, max |u[k] - u[k-1]| / dt, min |b| / |grad b| with b = 2 x1 u,
    min |det Q| = min |sin x3|, time inside the domain, duration.
    """
    S = y0s.shape[0]
    out = np.full((S, 14), np.nan)
    substeps = int(round(dt / h))
    samples = int(round(t_final / dt))
    for s in numba.prange(S):
        x1, x2, x3 = y0s[s], 0.0, math.pi / 2
        up = 0.0
        status, when = 0, np.nan
        t = 0.0
        max_e = sum_e = rows = 0.0
        max_s, sum_s, rows_s = -np.inf, 0.0, 0.0
        max_u = max_du = inside = 0.0
        min_d = min_q = np.inf
        last_u = 0.0
        k = 0
        while k < samples and status == 0:
            ydd = -math.cos(x3) + x1 * up * up
            v = l0 * (target - x1) + l1 * (0.0 - x2) + l2 * (0.0 - ydd)
            den = x2 * up + 2 * x1 * up / dt + math.sin(x3)   # the seed's root is |sin x3|
            u = (v + 2 * x1 * up * up / dt) / den
            if not math.isfinite(u):
                status, when = 2, k * dt
                break
            max_du = max(max_du, abs(u - up) / dt)
            for j in range(substeps):
                a1, b1, c1 = _rhs(x1, x2, x3, u)
                a2, b2, c2 = _rhs(x1 + h / 2 * a1, x2 + h / 2 * b1, x3 + h / 2 * c1, u)
                a3, b3, c3 = _rhs(x1 + h / 2 * a2, x2 + h / 2 * b2, x3 + h / 2 * c2, u)
                a4, b4, c4 = _rhs(x1 + h * a3, x2 + h * b3, x3 + h * c3, u)
                n1 = x1 + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                n2 = x2 + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                n3 = x3 + h / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
                if not (abs(n1) <= bound and abs(n2) <= bound and abs(n3) <= bound):
                    status, when = 3, (k * substeps + j + 1) * h
                    last_u = u if j > 0 else up
                    break
                # the row (x, u) that this step leaves
                e = abs(target - x1)
                max_e, sum_e, rows = max(max_e, e), sum_e + e * e, rows + 1
                if t >= settle - 1e-12:
                    max_s, sum_s, rows_s = max(max_s, e), sum_s + e * e, rows_s + 1
                max_u = max(max_u, abs(u))
                norm = math.sqrt(4 * u * u + 4 * x1 * x1)
                min_d = min(min_d, abs(2 * x1 * u) / norm if norm > 0 else 0.0)
                min_q = min(min_q, abs(math.sin(x3)))
                x1, x2, x3 = n1, n2, n3
                t = (k * substeps + j + 1) * h
                last_u = u
                if 0.0 < x3 < math.pi:
                    inside += 1
                else:
                    status, when = 1, t
                    break
            up = u
            k += 1
        # the last row
        e = abs(target - x1)
        max_e, sum_e, rows = max(max_e, e), sum_e + e * e, rows + 1
        if t >= settle - 1e-12:
            max_s, sum_s, rows_s = max(max_s, e), sum_s + e * e, rows_s + 1
        max_u = max(max_u, abs(last_u))
        norm = math.sqrt(4 * last_u * last_u + 4 * x1 * x1)
        min_d = min(min_d, abs(2 * x1 * last_u) / norm if norm > 0 else 0.0)
        min_q = min(min_q, abs(math.sin(x3)))
        row = out[s]
        row[0], row[1], row[2], row[3] = status, when, e, max_e
        row[4] = math.sqrt(sum_e / rows)
        if rows_s > 0:
            row[5], row[6] = max_s, math.sqrt(sum_s / rows_s)
        row[7], row[8], row[9], row[10] = max_u, max_du, min_d, min_q
        row[11], row[12] = inside * h, t
    return out


#: Column order of :func:`run_with_metrics` after status and time, as flatinput names them.
METRICS = ("final_error", "max_error", "rms_error", "max_error_settled", "rms_error_settled",
           "max_abs_u", "max_abs_du_dt", "min_singular_distance", "min_abs_det_q",
           "time_in_domain", "duration")
