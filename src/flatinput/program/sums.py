"""The closed loop's running metric sums, as program statements.

One home of the metric accumulation: the loop of
:mod:`flatinput.program.closed_loop` (the compiled kernel and the Python engine)
adds each integrator row to these sums, and
:meth:`flatinput.results.metrics.MetricSums.columns` derives the metrics from them.
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment

from ..results.metrics import MetricSums
from .nodes import (INF, If, Results, Unpack, call, definition, isfinite, larger, negation,
                    scalars, smaller)

__all__ = ["RunningSums", "ERROR_METRICS"]

#: The metrics read from the output error's sums.
ERROR_METRICS = frozenset({"max_error", "rms_error", "max_error_settled", "rms_error_settled"})


class RunningSums:
    """The running sums of the metrics, kept only where ``metrics`` need them.

    Parameters
    ----------
    n : int
        States.
    metrics : frozenset of str
        The metrics to measure (names of :data:`~flatinput.results.metrics.METRIC_NAMES`).
    settle : sympy.Symbol
        The start of the settled window, in the program.
    """

    def __init__(self, n: int, metrics: frozenset, settle):
        self.n, self.settle = n, settle
        self.error = bool(metrics & ERROR_METRICS)
        self.u = "max_abs_u" in metrics
        self.reference = "reference_range" in metrics
        self.initial = "initial_error" in metrics
        self.distance = "min_singular_distance" in metrics
        self.det = "min_abs_det_q" in metrics
        (self.max_e, self.sum_e, self.count_e, self.max_s, self.sum_s, self.count_s, self.max_u,
         self.max_du, self.min_d, self.min_q, self.rmin, self.rmax, self.inside, self.degraded,
         self.e, self.r0, self.e0, self.at_limit) = sp.symbols(
            "max_e sum_e count_e max_s sum_s count_s max_u max_du min_d min_q rmin rmax "
            "inside_rows degraded_steps e r0 e0 at_limit")

    def start(self) -> list:
        zero, inf = sp.Float(0.0), INF
        return [Assignment(a, b) for a, b in (
            (self.max_e, zero), (self.sum_e, zero), (self.count_e, zero), (self.max_s, -inf),
            (self.sum_s, zero), (self.count_s, zero), (self.max_u, zero), (self.max_du, zero),
            (self.min_d, inf), (self.min_q, inf), (self.rmin, inf), (self.rmax, -inf),
            (self.inside, zero), (self.degraded, zero), (self.e, zero), (self.at_limit, zero))]

    def first(self, x, ps, vs) -> list:
        """The initial error |y*(0) - y(0)|, where it is measured."""
        if not self.initial:
            return []
        return [Assignment(self.e0, abs(call("reference_value", sp.Float(0.0), *vs)
                                        - call("output", *x, *ps)))]

    def carried(self) -> list:
        """The sums a row moves on (those the metrics keep): the arguments and results
        of :meth:`function`, in order."""
        return ([self.e, self.max_e, self.sum_e, self.count_e, self.max_s, self.sum_s,
                 self.count_s] if self.error else []) + (
            [self.rmin, self.rmax] if self.reference else []) + (
            [self.max_u] if self.u else []) + ([self.min_d] if self.distance else []) + (
            [self.min_q] if self.det else [])

    @property
    def name(self) -> str:
        """The row's function, named after the sums it keeps (a kernel's ``run_rows``
        and ``run_record`` may keep different ones)."""
        kept = zip("erudq", (self.error, self.reference, self.u, self.distance, self.det))
        return "metric_row_" + "".join(letter for letter, on in kept if on)

    def _inputs(self, x, ps, u, t, dq) -> list:
        return [*x, *ps, u, *([self.r0] if self.error or self.reference else []), t, dq,
                self.settle]

    def row(self, x, ps, vs, u, t, dq, final: bool = False) -> list:
        """The metrics of the row at time t (state x, input u, det Q dq): y*(t), then
        the call of :meth:`function`, which every kernel of the model and metrics
        shares (written in the loop, twice, numba compiled it again in every kernel);
        the final row always leaves e, the final error."""
        body = []
        if self.error or final or self.reference:
            body.append(Assignment(self.r0, call("reference_value", t, *vs)))
        carried = self.carried()
        if carried:
            body.append(Unpack(carried, call(self.name, *self._inputs(x, ps, u, t, dq),
                                             *carried)))
        if final and not self.error:
            body.append(self._error(x, ps))
        return body

    def _error(self, x, ps) -> Assignment:
        """e = |y*(t) - y|, y*(t) in r0: the sums' error, and the final row's."""
        return Assignment(self.e, abs(self.r0 - call("output", *x, *ps)))

    def function(self, n: int, parameters: int) -> list:
        """The definition of :meth:`row`'s function ``metric_row_..(x.., p.., u, [r0,]
        t, dq, settle, sums..) -> sums..``, or none where no sum is kept."""
        carried = self.carried()
        if not carried:
            return []
        x, ps = scalars("x", n), scalars("p", parameters)
        u, t, dq = sp.symbols("u t dq")
        return [definition(self.name, [*self._inputs(x, ps, u, t, dq), *carried],
                           [*self._sums(x, ps, u, t, dq), Results(carried)])]

    def _sums(self, x, ps, u, t, dq) -> list:
        """The row's sums, y*(t) in r0."""
        body = [self._error(x, ps)] if self.error else []
        if self.reference:
            body += [Assignment(self.rmin, smaller(self.rmin, self.r0)),
                     Assignment(self.rmax, larger(self.rmax, self.r0))]
        if self.error:
            e = self.e
            body += [Assignment(self.max_e, larger(self.max_e, e)),
                     Assignment(self.sum_e, self.sum_e + e * e),
                     Assignment(self.count_e, self.count_e + 1),
                     If(t >= self.settle - sp.Float(1e-12), [
                         Assignment(self.max_s, larger(self.max_s, e)),
                         Assignment(self.sum_s, self.sum_s + e * e),
                         Assignment(self.count_s, self.count_s + 1)])]
        if self.u:
            body.append(Assignment(self.max_u, larger(self.max_u, abs(u))))
        if self.distance:
            g = scalars("g", self.n + 2)
            norm, distance = sp.symbols("norm distance")
            body += [Unpack(g, call("rd", *x, u)),
                     Assignment(norm, sp.sqrt(sum(gi * gi for gi in g[1:]))),
                     If(negation(isfinite(g[0])), [Assignment(distance, 0.0)],
                        [If(sp.Eq(norm, 0), [If(sp.Ne(g[0], 0), [Assignment(distance, INF)],
                                                [Assignment(distance, 0.0)])],
                            [Assignment(distance, abs(g[0]) / norm)])]),
                     Assignment(self.min_d, smaller(self.min_d, distance))]
        if self.det:
            adq = sp.Symbol("adq")
            body += [Assignment(adq, abs(dq)),
                     If(negation(isfinite(adq)), [Assignment(adq, 0.0)]),
                     Assignment(self.min_q, smaller(self.min_q, adq))]
        return body

    def store(self, entry, duration) -> list:
        """The sums into the result row, ``entry(name)`` the place of the field ``name``
        of :class:`~flatinput.results.metrics.MetricSums` (NaN where not kept); ``duration``
        the time the run reached."""
        def kept(flag, value):
            return value if flag else sp.nan
        value = {"max_error": kept(self.error, self.max_e),
                 "sum_sq": kept(self.error, self.sum_e),
                 "count": kept(self.error, self.count_e),
                 "max_settled": kept(self.error, self.max_s),
                 "sum_sq_settled": kept(self.error, self.sum_s),
                 "count_settled": kept(self.error, self.count_s), "final_error": self.e,
                 "max_abs_u": kept(self.u, self.max_u), "max_du": self.max_du,
                 "min_distance": kept(self.distance, self.min_d),
                 "min_det": kept(self.det, self.min_q), "inside": self.inside,
                 "degraded": self.degraded, "duration": duration,
                 "ref_min": kept(self.reference, self.rmin),
                 "ref_max": kept(self.reference, self.rmax),
                 "initial_error": kept(self.initial, self.e0), "at_limit": self.at_limit}
        return [Assignment(entry(name), value[name]) for name in MetricSums.names()]
