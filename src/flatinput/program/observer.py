"""The observers, written once: what the law sees when only some outputs of the plant
are measured (the extended Kalman filter, and the high-gain observer of y,
:func:`highgain_update`), and the closed loop's statements for them (:class:`LoopSensing`).

The filter holds the estimate ``e_0, .., e_{n-1}`` and the upper triangle of its
covariance P (:func:`covariance`).  At a sample, :func:`ekf_update` takes the
measured channels ``z_0, .., z_{p-1}`` one after another (their noises are
independent, so sequential scalar updates equal the joint one and need no
matrix inverse): with c_i the channel's model function and H_i its gradient at
the current estimate,

    S = H_i P H_i^T + r_i,   K = P H_i^T / S,   e += K (z_i - c_i(e)),
    P -= K (P H_i^T)^T       (symmetric by construction).

Between samples, :func:`ekf_predict` carries the estimate over the held period
on the nominal model (``rk4_nominal``, the lookahead's RK4) and the covariance
with it, P <- F P F^T + q^2 h I per sub-step, F = I + A h + (A h)^2 / 2 and A
the Jacobian of the nominal right-hand side at the sub-step's start.  The model
functions called are ``sensor_nominal(e..) -> (c_0..)``, ``sensor_jacobian(e..)
-> (dc_0/de_0, .., dc_{p-1}/de_{n-1})`` (row-major) and ``state_jacobian(e..,
u) -> (df_0/de_0, ..)`` (row-major), printed from the symbolic model.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.codegen.ast import Assignment, For

from .nodes import (If, Results, Unpack, call, copysign, definition, integer, isfinite, negation,
                    rint, scalars)
from .noise import STATE_SIZE, measure, uniform

__all__ = ["covariance", "ekf_update", "ekf_predict", "highgain_update", "highgain_gains",
           "solve_in_place", "LoopSensing", "VARIANCE_FLOOR"]

#: The smallest measurement standard deviation the filter assumes (a noiseless
#: channel still has a variance, which keeps the update well conditioned).
VARIANCE_FLOOR = 1e-6


def covariance(n: int, prefix: str = "P") -> list[sp.Symbol]:
    """The scalars of P's upper triangle, row by row: ``P_0_0, P_0_1, .., P_{n-1}_{n-1}``."""
    return [sp.Symbol(f"{prefix}_{a}_{b}") for a in range(n) for b in range(a, n)]


def _entry(n: int, symbols: list):
    """P[a, b] of the symmetric matrix whose upper triangle is ``symbols``."""
    index = {(a, b): i for i, (a, b) in enumerate((a, b) for a in range(n)
                                                   for b in range(a, n))}
    return lambda a, b: symbols[index[min(a, b), max(a, b)]]


def ekf_update(n: int, p: int, name: str = "ekf_update"):
    """``name(e.., P.., z_0.., r_0..) -> (e.., P..)``: the estimate and covariance after
    the measurements ``z`` of variances ``r`` (module docstring)."""
    e, z, r = scalars("e", n), scalars("z", p), scalars("r", p)
    tri = covariance(n)
    P = _entry(n, tri)
    c, H, PH = scalars("c", p), scalars("H", p * n), scalars("PH", n)
    S, gain = sp.symbols("S gain")
    body = []
    for i in range(p):
        row = H[i * n:(i + 1) * n]
        update = [Assignment(gain, (z[i] - c[i]) / S),
                  *(Assignment(e[a], e[a] + PH[a] * gain) for a in range(n)),
                  *(Assignment(P(a, b), P(a, b) - PH[a] * PH[b] / S)
                    for a in range(n) for b in range(a, n))]
        body += [Unpack(c, call("sensor_nominal", *e)),
                 Unpack(H, call("sensor_jacobian", *e)),
                 *(Assignment(PH[a], sum(P(a, b) * row[b] for b in range(n)))
                   for a in range(n)),
                 Assignment(S, sum(row[a] * PH[a] for a in range(n)) + r[i]),
                 If(S > 0, update)]      # (False for NaN: the estimate is left as it is)
    return definition(name, [*e, *tri, *z, *r], [*body, Results([*e, *tri])])


def ekf_predict(n: int, name: str = "ekf_predict"):
    """``name(e.., P.., u, dt, q, substeps) -> (e.., P..)``: the estimate and covariance
    carried over one held period (module docstring); ``q`` is the process noise's
    intensity per state (its standard deviation per square root of time)."""
    e, tri = scalars("e", n), covariance(n)
    P = _entry(n, tri)
    A, F, FP = scalars("A", n * n), scalars("F", n * n), scalars("FP", n * n)
    u, dt, q, hh = sp.symbols("u dt q hh")
    substeps, j = sp.symbols("substeps j", integer=True)
    a_ = [[A[a * n + b] * hh for b in range(n)] for a in range(n)]
    sub_step = [
        Unpack(A, call("state_jacobian", *e, u)),
        *(Assignment(F[a * n + b], int(a == b) + a_[a][b] + sp.Rational(1, 2) * sum(
            a_[a][c] * a_[c][b] for c in range(n))) for a in range(n) for b in range(n)),
        *(Assignment(FP[a * n + b], sum(F[a * n + c] * P(c, b) for c in range(n)))
          for a in range(n) for b in range(n)),
        *(Assignment(P(a, b), sum(FP[a * n + c] * F[b * n + c] for c in range(n))
                     + (q * q * hh if a == b else 0)) for a in range(n) for b in range(a, n)),
        Unpack(e, call("rk4_nominal", *e, u, hh))]
    return definition(name, [*e, *tri, u, dt, q, substeps], [
        Assignment(hh, dt / substeps),
        For(j, sp.Range(0, substeps), sub_step),
        Results([*e, *tri])])


def solve_in_place(n: int) -> list:
    """Statements solving ``A d = b`` for the scalars ``A_0 .. A_{n*n-1}`` (row-major) and
    ``b_0 ..``, unrolled, with partial pivoting (each lower row with a larger entry in
    the column is swapped up); ``b`` holds d after them (NaN where a pivot is 0)."""
    A, b, t, f = scalars("A", n * n), scalars("b", n), sp.Symbol("swap"), sp.Symbol("factor")

    def a(r, c):
        return A[r * n + c]
    out = []
    for k in range(n):
        for i in range(k + 1, n):
            swap = [s for c in range(k, n) for s in (Assignment(t, a(k, c)),
                                                   Assignment(a(k, c), a(i, c)),
                                                   Assignment(a(i, c), t))]
            out.append(If(abs(a(i, k)) > abs(a(k, k)),
                          [*swap, Assignment(t, b[k]), Assignment(b[k], b[i]),
                           Assignment(b[i], t)]))
        for i in range(k + 1, n):
            out += [Assignment(f, a(i, k) / a(k, k)),
                    *(Assignment(a(i, c), a(i, c) - f * a(k, c)) for c in range(k + 1, n)),
                    Assignment(b[i], b[i] - f * b[k])]
    for k in range(n - 1, -1, -1):
        out.append(Assignment(b[k], (b[k] - sum(a(k, c) * b[c] for c in range(k + 1, n)))
                              / a(k, k)))
    return out


def highgain_update(n: int, name: str = "highgain_update"):
    """``name(e.., z, l_0.., sign) -> (e..)``: the high-gain observer's correction at a
    sample.  The output error z - h(e) moves the estimate's output derivatives
    (y, y', .., y^(n-1)) by the gains ``l``, mapped to the state through the
    observability matrix Q(e) (Q dx = l (z - h(e)), solved by :func:`solve_in_place`);
    the correction is halved (up to 30 times) while it would leave the design domain
    or cross det Q = 0 (``sign``: det Q's sign at the estimate): the peaking of a
    high-gain observer is kept where the law is defined."""
    e, l, c = scalars("e", n), scalars("l", n), scalars("c", 1)
    A, b, trial = scalars("A", n * n), scalars("b", n), scalars("trial", n)
    z, sign, innovation = sp.symbols("z sign innovation")
    j = sp.Symbol("j", integer=True)
    body = [Unpack(c, call("sensor_nominal", *e)),
            Assignment(innovation, z - c[0]),
            Unpack(A, call("observability_matrix", *e)),
            *(Assignment(b[i], l[i] * innovation) for i in range(n)),
            *solve_in_place(n),
            If(negation(sp.And(*[isfinite(v) for v in b])), [Results(e)]),
            For(j, sp.Range(0, 30), [
                *(Assignment(t, a + d) for t, a, d in zip(trial, e, b)),
                If(call("worst", *trial, sign) > 0, [Results(trial)]),
                *(Assignment(d, sp.Float(0.5) * d) for d in b)]),
            Results(e)]
    return definition(name, [*e, z, *l, sign], body)


def highgain_gains(n: int, dt: float, bandwidth: float):
    """The gains l of :func:`highgain_update`: the sampled chain of n integrators
    (y, .., y^(n-1)) observed from y, with the correction applied at the sample and
    the prediction after it, has its error's eigenvalues all at exp(-bandwidth dt)
    (Ackermann's formula on the predictor form A_d (I - l C))."""
    Ad = np.array([[dt ** (c - r) / math.factorial(c - r) if c >= r else 0.0
                    for c in range(n)] for r in range(n)])
    C = np.eye(1, n)
    O = np.vstack([C @ np.linalg.matrix_power(Ad, k) for k in range(n)])
    p = math.exp(-bandwidth * dt)
    phi = np.linalg.matrix_power(Ad - p * np.eye(n), n)       # (A - p)^n
    predictor = phi @ np.linalg.solve(O, np.eye(n)[:, -1])     # L_p = A_d l
    return np.linalg.solve(Ad, predictor)


class LoopSensing:
    """The closed loop's statements for what the law sees (:mod:`~flatinput.program.closed_loop`).

    Without noise or observer the law reads the state ``x`` itself.  With noise,
    ``measure`` gives the measured channels (the state, or ``channels`` sensors) at
    each sample; with an observer (``"ekf"`` or ``"highgain"``) the law reads its
    estimate ``e``, corrected by the measurements before the law and carried over
    the period after it, under the applied input.  The loop's ``noise`` row of a
    scenario holds each channel's standard deviation then the generator's state;
    ``observer`` (an argument of the loop) the observer's settings
    (:func:`flatinput.laws.sensing.observer_row`).
    """

    def __init__(self, n: int, parameters: int, channels: int | None, noisy: bool,
                 observer: str | None):
        self.n, self.observer = n, observer
        self.ekf, self.highgain = observer == "ekf", observer == "highgain"
        self.active = noisy or bool(observer)
        self.count = n if channels is None else channels
        self.sensor, self.parameters = channels is not None, parameters
        self.x = scalars("x", n)
        self.q = scalars("q", STATE_SIZE) if self.active else []
        self.std = scalars("std", self.count) if self.active else []
        self.z = scalars("xm" if not observer else "z", self.count)
        self.e = scalars("e", n)
        self.tri = covariance(n) if self.ekf else []
        self.r = scalars("var", self.count)     # (r_.. are the reference's)
        self.gains = scalars("obs_gain", n)
        self.settings = sp.IndexedBase("observer", shape=(n + 4,))
        self.q_w, self.substeps = sp.Symbol("q_w"), sp.Symbol("obs_substeps", integer=True)

    @property
    def seen(self) -> list:
        """The scalars the law reads."""
        return self.e if self.observer else self.z if self.active else self.x

    def functions(self) -> list:
        """The program functions the statements call (model functions aside)."""
        if not self.active:
            return []
        parts = [uniform(), measure(self.n, self.count if self.sensor else None,
                                    self.parameters)]
        if self.ekf:
            parts += [ekf_update(self.n, self.count), ekf_predict(self.n)]
        if self.highgain:
            parts.append(highgain_update(self.n))
        return parts

    def start(self, noise, s) -> list:
        """A scenario's noise levels and generator; the observer at x0 (the filter with
        P = initial_std^2 I)."""
        if not self.active:
            return []
        c, o = self.count, self.settings
        out = [*(Assignment(a, noise[s, i]) for i, a in enumerate(self.std)),
               *(Assignment(a, noise[s, c + j]) for j, a in enumerate(self.q))]
        if self.highgain:        # settings: substeps, then the gains
            return out + [*(Assignment(a, b) for a, b in zip(self.e, self.x)),
                          Assignment(self.substeps, integer(rint(o[0]))),
                          *(Assignment(g, o[1 + i]) for i, g in enumerate(self.gains))]
        if not self.ekf:
            return out
        P = _entry(self.n, self.tri)
        floor = sp.Float(VARIANCE_FLOOR)
        return out + [
            *(Assignment(a, b) for a, b in zip(self.e, self.x)),
            *(Assignment(P(a, b), o[1] * o[1] if a == b else sp.Float(0.0))
              for a in range(self.n) for b in range(a, self.n)),
            Assignment(self.q_w, o[0]), Assignment(self.substeps, integer(rint(o[2]))),
            *(If(isfinite(o[3]), [Assignment(r, o[3] * o[3])],
                 [Assignment(r, sp.Max(std, floor) ** 2)]) for r, std in zip(self.r, self.std))]

    def measured(self, ps, failed: list) -> list:
        """At a sample: the measurement, and the observer's correction (``failed`` where
        the estimate is no longer finite)."""
        if not self.active:
            return []
        measure_args = [*self.x, *(ps if self.sensor else []), *self.q, *self.std]
        out = [Unpack([*self.z, *self.q], call("measure", *measure_args))]
        if self.ekf:
            out.append(Unpack([*self.e, *self.tri], call("ekf_update", *self.e, *self.tri,
                                                         *self.z, *self.r)))
        if self.highgain:
            out.append(Unpack(self.e, call("highgain_update", *self.e, self.z[0],
                                           *self.gains, copysign(1.0, call("det_q",
                                                                           *self.e)))))
        if self.observer:
            out.append(If(negation(sp.And(*[isfinite(a) for a in self.e])), failed))
        return out

    def predicted(self, u, dt) -> list:
        """After the law: the estimate carried over the period under the applied ``u``."""
        if self.ekf:
            return [Unpack([*self.e, *self.tri], call("ekf_predict", *self.e, *self.tri, u,
                                                      dt, self.q_w, self.substeps))]
        if self.highgain:
            j = sp.Symbol("obs_j", integer=True)
            return [For(j, sp.Range(0, self.substeps), [
                Unpack(self.e, call("rk4_nominal", *self.e, u, dt / self.substeps))])]
        return []
