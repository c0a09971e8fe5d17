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
u) -> (df_0/de_0, ..)`` (row-major), printed from the symbolic model.  The filter
may estimate one constant of the model as well, a parameter or a disturbance on
one equation (``augmented``, :func:`ekf_predict`): the estimate then has n + 1
entries, and the law reads the first n.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.codegen.ast import Assignment, For

from .nodes import (If, Results, Unpack, call, copysign, definition, integer, isfinite, negation,
                    rint, scalars)
from .noise import STATE_SIZE, measure, uniform
from .prediction import rk4

__all__ = ["covariance", "ekf_update", "ekf_predict", "ekf_functions", "highgain_update",
           "highgain_gains", "solve_in_place", "LoopSensing", "VARIANCE_FLOOR"]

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


def ekf_update(n: int, p: int, size: int | None = None, name: str = "ekf_update"):
    """``name(e.., P.., z_0.., r_0..) -> (e.., P..)``: the estimate and covariance after
    the measurements ``z`` of variances ``r`` (module docstring).  The estimate has
    ``size`` entries (default n): those after the n states are constants of the model
    (:func:`ekf_predict`), which the sensors do not see."""
    size = n if size is None else size
    e, z, r = scalars("e", size), scalars("z", p), scalars("r", p)
    tri = covariance(size)
    P = _entry(size, tri)
    c, H, PH = scalars("c", p), scalars("H", p * n), scalars("PH", size)
    S, gain = sp.symbols("S gain")
    body = []
    for i in range(p):
        row = H[i * n:(i + 1) * n]
        update = [Assignment(gain, (z[i] - c[i]) / S),
                  *(Assignment(e[a], e[a] + PH[a] * gain) for a in range(size)),
                  *(Assignment(P(a, b), P(a, b) - PH[a] * PH[b] / S)
                    for a in range(size) for b in range(a, size))]
        body += [Unpack(c, call("sensor_nominal", *e[:n])),
                 Unpack(H, call("sensor_jacobian", *e[:n])),
                 *(Assignment(PH[a], sum(P(a, b) * row[b] for b in range(n)))
                   for a in range(size)),
                 Assignment(S, sum(row[a] * PH[a] for a in range(n)) + r[i]),
                 If(S > 0, update)]      # (False for NaN: the estimate is left as it is)
    return definition(name, [*e, *tri, *z, *r], [*body, Results([*e, *tri])])


def ekf_predict(n: int, augmented: bool = False, name: str = "ekf_predict"):
    """``name(e.., P.., u, dt, q, [q_c,] substeps) -> (e.., P..)``: the estimate and
    covariance carried over one held period (module docstring); ``q`` is the process
    noise's intensity per state (its standard deviation per square root of time).

    ``augmented``: the estimate has one more entry, a constant c of the model (a
    parameter, or a disturbance added to one equation), which the filter estimates
    as a random walk of intensity ``q_c``: it takes up what the nominal model gets
    wrong there, so that the state's estimate is not biased.  The model functions
    are then ``rhs_estimated(e.., u, c)`` (through ``rk4_estimated``) and
    ``jacobian_estimated(e.., u, c) -> (df_0/de_0, .., df_0/dc, ..)`` (n rows of n + 1).
    """
    size = n + augmented
    e, tri = scalars("e", size), covariance(size)
    P = _entry(size, tri)
    A, F = scalars("A", n * size), scalars("F", size * size)
    FP = scalars("FP", size * size)
    u, dt, q, q_c, hh = sp.symbols("u dt q q_c hh")
    substeps, j = sp.symbols("substeps j", integer=True)

    def a_(r, c):                      # the Jacobian, times hh (the constant's row is 0)
        return A[r * size + c] * hh if r < n else sp.Integer(0)
    noise = [q * q * hh] * n + [q_c * q_c * hh] * augmented
    jacobian, carried = ((call("jacobian_estimated", *e[:n], u, e[n]),
                          call("rk4_estimated", *e[:n], u, hh, e[n]))
                         if augmented else (call("state_jacobian", *e, u),
                                            call("rk4_nominal", *e, u, hh)))
    sub_step = [
        Unpack(A, jacobian),
        *(Assignment(F[a * size + b], int(a == b) + a_(a, b) + sp.Rational(1, 2) * sum(
            a_(a, c) * a_(c, b) for c in range(size)))
          for a in range(size) for b in range(size)),
        *(Assignment(FP[a * size + b], sum(F[a * size + c] * P(c, b) for c in range(size)))
          for a in range(size) for b in range(size)),
        *(Assignment(P(a, b), sum(FP[a * size + c] * F[b * size + c] for c in range(size))
                     + (noise[a] if a == b else 0))
          for a in range(size) for b in range(a, size)),
        Unpack(e[:n], carried)]
    return definition(name, [*e, *tri, u, dt, q, *([q_c] if augmented else []), substeps], [
        Assignment(hh, dt / substeps),
        For(j, sp.Range(0, substeps), sub_step),
        Results([*e, *tri])])


def ekf_functions(n: int, p: int, augmented: bool) -> list:
    """The filter's program functions for ``p`` measured channels (with ``augmented``,
    RK4 on the model with the estimated constant first: the prediction calls it)."""
    estimated = [rk4(n, "rk4_estimated", "rhs_estimated", [sp.Symbol("c")])]
    return [*(estimated if augmented else []), ekf_update(n, p, n + augmented),
            ekf_predict(n, augmented)]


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
    the period after it, under the applied input; ``augmented``: the filter also
    estimates a constant of the model (:func:`ekf_predict`), which the law does not
    read but, with ``predicted``, predicts with.  The loop's ``noise`` row of a
    scenario holds each channel's standard deviation then the generator's state;
    ``observer`` (an argument of the loop) the observer's settings
    (:func:`flatinput.laws.sensing.observer_row`).
    """

    def __init__(self, n: int, parameters: int, channels: int | None, noisy: bool,
                 observer: str | None, augmented: bool = False, predicted: bool = False):
        self.n, self.observer = n, observer
        self.ekf, self.highgain = observer == "ekf", observer == "highgain"
        self.augmented = bool(augmented and self.ekf)
        self.law_predicts = self.augmented and predicted      # (with the constant)
        self.size = n + self.augmented
        self.active = noisy or bool(observer)
        self.count = n if channels is None else channels
        self.sensor, self.parameters = channels is not None, parameters
        self.x = scalars("x", n)
        self.q = scalars("q", STATE_SIZE) if self.active else []
        self.std = scalars("std", self.count) if self.active else []
        self.z = scalars("xm" if not observer else "z", self.count)
        self.e = scalars("e", self.size)
        self.tri = covariance(self.size) if self.ekf else []
        self.r = scalars("var", self.count)     # (r_.. are the reference's)
        self.gains = scalars("obs_gain", n)
        self.settings = sp.IndexedBase("observer", shape=(max(n + 1, 7),))
        self.q_w, self.substeps = sp.Symbol("q_w"), sp.Symbol("obs_substeps", integer=True)
        self.q_c = [sp.Symbol("q_c")] if self.augmented else []

    @property
    def constant(self) -> list:
        """The filter's estimate of a model constant where the law predicts with it
        (``predicted``: a list of one), or no scalar."""
        return self.e[self.n:] if self.law_predicts else []

    @property
    def seen(self) -> list:
        """The scalars the law reads."""
        return self.e[:self.n] if self.observer else self.z if self.active else self.x

    def functions(self) -> list:
        """The program functions the statements call (model functions aside)."""
        if not self.active:
            return []
        parts = [uniform(), measure(self.n, self.count if self.sensor else None,
                                    self.parameters)]
        if self.ekf:
            parts += ekf_functions(self.n, self.count, self.augmented)
        if self.highgain:
            parts.append(highgain_update(self.n))
        return parts

    def start(self, noise, s) -> list:
        """A scenario's noise levels and generator; the observer at x0 (the filter with
        P = initial_std^2 I; the estimated constant at its nominal value, with variance
        constant_initial_std^2)."""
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
        P, size = _entry(self.size, self.tri), self.size
        spread = [o[1]] * self.n + [o[5]] * (size - self.n)     # initial standard deviations
        floor = sp.Float(VARIANCE_FLOOR)
        return out + [
            *(Assignment(a, b) for a, b in zip(self.e, self.x)),
            *(Assignment(c, o[6]) for c in self.e[self.n:]),
            *(Assignment(P(a, b), spread[a] * spread[a] if a == b else sp.Float(0.0))
              for a in range(size) for b in range(a, size)),
            Assignment(self.q_w, o[0]), Assignment(self.substeps, integer(rint(o[2]))),
            *(Assignment(q, o[4]) for q in self.q_c),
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
                                                      dt, self.q_w, *self.q_c,
                                                      self.substeps))]
        if self.highgain:
            j = sp.Symbol("obs_j", integer=True)
            return [For(j, sp.Range(0, self.substeps), [
                Unpack(self.e, call("rk4_nominal", *self.e, u, dt / self.substeps))])]
        return []
