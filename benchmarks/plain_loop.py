"""The seed's single run as a plain-Python loop (same as the tests' independent loop)."""

import math


def plain_loop(y0, target, t_final=20.0, dt=0.1, h=0.01, lam=(2, 6, 4)):
    def f(x, u):
        return [x[1], -math.cos(x[2]) + x[0] * u * u, u]

    x, up = [y0, 0.0, math.pi / 2], 0.0
    for _ in range(round(t_final / dt)):
        y, yd, ydd = x[0], x[1], -math.cos(x[2]) + x[0] * up**2
        v = lam[0] * (target - y) + lam[1] * (0 - yd) + lam[2] * (0 - ydd)
        u = ((v + 2 * y * up**2 / dt)
             / (yd * up + 2 * y * up / dt + math.sqrt(1 - (ydd - y * up**2) ** 2)))
        for _ in range(round(dt / h)):
            k1 = f(x, u)
            k2 = f([a + h / 2 * b for a, b in zip(x, k1)], u)
            k3 = f([a + h / 2 * b for a, b in zip(x, k2)], u)
            k4 = f([a + h * b for a, b in zip(x, k3)], u)
            x = [a + h / 6 * (p + 2 * q + 2 * s + w) for a, p, q, s, w in zip(x, k1, k2, k3, k4)]
        up = u
    return x
