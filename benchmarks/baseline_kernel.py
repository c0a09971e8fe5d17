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
