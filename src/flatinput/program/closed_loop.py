"""The sampled-data closed loop, written once: for every scenario, the plant's RK4
sub-steps under the zero-order hold, the feedback law and its compensator at each
sample, the status checks, and the running sums of the metrics.

:func:`run` builds ``run(values, plant, gains, settings)`` (all scenarios, in
parallel) and, with ``record``, ``run_record(values, plant, gains, settings, xs,
us, ys, yr, ufs)`` (one scenario, its trajectories written into the caller's
arrays at every integrator step).  ``values`` holds a row of swept numbers per
scenario (initial state and reference), ``plant`` the simulated plant's
parameters, ``settings`` the numbers of :data:`SETTINGS`.  The result is one row
per scenario in the layout of :data:`ROW`.

The loop calls the step program's ``compensate`` (or, shaped, ``shaped_step``),
``rk4_plant`` and ``signum`` (:func:`signum`), and the model functions
``initial_state``, ``reference``, ``reference_value``, ``lower_derivatives``,
``phi_lower``, ``output``, ``margins``, ``det_q``, ``rd`` and ``flat_input``
(see :func:`flatinput.codegen.kernel_source`).  With ``control="call"`` the
law is one function instead, ``control(t, x_0, ..) -> (u, flag, u_f)``: a
Python callable of the reference engine (any law, NMPC included), which then
runs this same loop in Python (:func:`flatinput.simulation.run_python`).
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.codegen.ast import Assignment, For, Return, While, break_

from ..loop import Status
from ..metrics import METRIC_NAMES, MetricSums
from .compensation import DEGRADED, NO_ROOT, work_arrays
from .nodes import (INF, Allocate, If, ParallelFor, Unpack, call, definition, integer, isfinite,
                    negation, rint, scalars)

__all__ = ["run", "signum", "settings_of", "Record", "ROW", "SETTINGS"]

#: Columns of a result row: status code, status time, then the running sums of
#: :class:`~flatinput.metrics.MetricSums` in field order.
ROW = {name: i for i, name in enumerate(("status", "status_time", *MetricSums.names()))}

#: The entries of the ``settings`` argument, in order.
SETTINGS = ("t_final", "dt", "h", "u_init", "stop_at_domain_exit", "divergence_bound",
            "settle_time")

_ERROR_METRICS = frozenset({"max_error", "rms_error", "max_error_settled", "rms_error_settled"})

_S, _s, _k, _j, _i0, _row, _last, _jj = sp.symbols("S s k j i0 row last jj", integer=True)
_substeps, _samples = sp.symbols("substeps samples", integer=True)
(_dt, _h, _u_init, _stop, _bound, _settle, _u, _held, _previous, _demand, _flag, _tk, _t_next,
 _status, _sign, _dq, _pending_u, _pending_t, _pending_dq, _exited, _active, _here, _lead,
 _uf) = sp.symbols("dt h u_init stop bound settle u held previous demand flag tk t_next status "
                   "sign dq pending_u pending_t pending_dq exited active here lead uf")
# (a shape, which the printers do not use, keeps SymPy from asking an index's range)
_values, _plant, _gains, _settings, _out, _xs, _us, _ys, _yr, _ufs = (
    sp.IndexedBase(a, shape=(sp.Symbol(f"{a}_size", integer=True),) * rank) for a, rank in (
        ("values", 2), ("plant", 2), ("gains", 1), ("settings", 1), ("out", 2), ("xs", 2),
        ("us", 1), ("ys", 1), ("yr", 1), ("ufs", 1)))


def signum(name: str = "signum"):
    """``signum(value)``: the sign of a number, 0 where it is 0 or not finite."""
    value = sp.Symbol("value")
    return definition(name, [value], [
        If(sp.Or(sp.Eq(value, 0), negation(isfinite(value))), [Return(sp.Float(0.0))]),
        If(value > 0, [Return(sp.Float(1.0))]),
        Return(sp.Float(-1.0))])


class _Sums:
    """The running sums of the metrics, kept only where ``metrics`` need them."""

    def __init__(self, n: int, metrics: frozenset):
        self.n = n
        self.error = bool(metrics & _ERROR_METRICS)
        self.u = "max_abs_u" in metrics
        self.reference = "reference_range" in metrics
        self.initial = "initial_error" in metrics
        self.distance = "min_singular_distance" in metrics
        self.det = "min_abs_det_q" in metrics
        (self.max_e, self.sum_e, self.count_e, self.max_s, self.sum_s, self.count_s, self.max_u,
         self.max_du, self.min_d, self.min_q, self.rmin, self.rmax, self.inside, self.degraded,
         self.e, self.r0, self.e0) = sp.symbols("max_e sum_e count_e max_s sum_s count_s max_u "
                                                "max_du min_d min_q rmin rmax inside_rows "
                                                "degraded_steps e r0 e0")

    def start(self) -> list:
        zero, inf = sp.Float(0.0), INF
        return [Assignment(a, b) for a, b in (
            (self.max_e, zero), (self.sum_e, zero), (self.count_e, zero), (self.max_s, -inf),
            (self.sum_s, zero), (self.count_s, zero), (self.max_u, zero), (self.max_du, zero),
            (self.min_d, inf), (self.min_q, inf), (self.rmin, inf), (self.rmax, -inf),
            (self.inside, zero), (self.degraded, zero), (self.e, zero))]

    def first(self, x, ps, vs) -> list:
        """The initial error |y*(0) - y(0)|, where it is measured."""
        if not self.initial:
            return []
        return [Assignment(self.e0, abs(call("reference_value", sp.Float(0.0), *vs)
                                        - call("output", *x, *ps)))]

    def row(self, x, ps, vs, u, t, dq, final: bool = False) -> list:
        """The metrics of the row at time t (state x, input u, det Q dq); the final
        row always leaves e, the final error."""
        body = []
        if self.error or final or self.reference:
            body.append(Assignment(self.r0, call("reference_value", t, *vs)))
        if self.error or final:
            body.append(Assignment(self.e, abs(self.r0 - call("output", *x, *ps))))
        if self.reference:
            body += [If(self.r0 < self.rmin, [Assignment(self.rmin, self.r0)]),
                     If(self.r0 > self.rmax, [Assignment(self.rmax, self.r0)])]
        if self.error:
            e = self.e
            body += [If(e > self.max_e, [Assignment(self.max_e, e)]),
                     Assignment(self.sum_e, self.sum_e + e * e),
                     Assignment(self.count_e, self.count_e + 1),
                     If(t >= _settle - sp.Float(1e-12), [
                         If(e > self.max_s, [Assignment(self.max_s, e)]),
                         Assignment(self.sum_s, self.sum_s + e * e),
                         Assignment(self.count_s, self.count_s + 1)])]
        if self.u:
            body.append(If(abs(u) > self.max_u, [Assignment(self.max_u, abs(u))]))
        if self.distance:
            g = scalars("g", self.n + 2)
            norm, distance = sp.symbols("norm distance")
            body += [Unpack(g, call("rd", *x, u)),
                     Assignment(norm, sp.sqrt(sum(gi * gi for gi in g[1:]))),
                     If(negation(isfinite(g[0])), [Assignment(distance, 0.0)],
                        [If(sp.Eq(norm, 0), [If(sp.Ne(g[0], 0), [Assignment(distance, INF)],
                                                [Assignment(distance, 0.0)])],
                            [Assignment(distance, abs(g[0]) / norm)])]),
                     If(distance < self.min_d, [Assignment(self.min_d, distance)])]
        if self.det:
            adq = sp.Symbol("adq")
            body += [Assignment(adq, abs(dq)),
                     If(negation(isfinite(adq)), [Assignment(adq, 0.0)]),
                     If(adq < self.min_q, [Assignment(self.min_q, adq)])]
        return body

    def store(self, s) -> list:
        """The sums into the result row of scenario s (NaN where not kept)."""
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
                 "degraded": self.degraded, "duration": _pending_t,
                 "ref_min": kept(self.reference, self.rmin),
                 "ref_max": kept(self.reference, self.rmax),
                 "initial_error": kept(self.initial, self.e0)}
        return [Assignment(_out[s, ROW[name]], value[name]) for name in MetricSums.names()]


def _stop_with(status: Status, time) -> list:
    return [Assignment(_status, int(status)), Assignment(_out[_s, ROW["status_time"]], time)]


def _preview(n: int, shaped: dict):
    return sp.IndexedBase("preview", shape=((int(shaped["horizon"]) + 1) * (n + 1),))


def _controller(n: int, m: int, degree: int, vs, x, hs, shaped: dict | None) -> list:
    """u[k] and its flag from the demand: the compensator, or the shaped search over
    the reference previewed for its horizon."""
    found, ranked, coeff = work_arrays(degree)
    if shaped == "call":
        return [Unpack([_u, _flag, _uf], call("control", _tk, *x))]
    if not shaped:
        return [Unpack([_u, _flag], call("compensate", *x, *hs, _demand, _previous, _dt,
                                         found, ranked, coeff))]
    preview, cand = _preview(n, shaped), sp.IndexedBase("cand", shape=(max(degree, 1),))
    rp = scalars("rp", n + 1)
    return [For(_jj, sp.Range(0, int(shaped["horizon"]) + 1), [
                Unpack(rp, call("reference", _tk + _jj * _dt, *vs)),
                *(Assignment(preview[_jj * (n + 1) + i], rp[i]) for i in range(n + 1))]),
            Unpack([_u, _flag, _lead], call("shaped_step", *x, *hs, _demand, _previous, _dt,
                                            preview, _gains, _lead, found, ranked, coeff, cand))]


def run(n: int, m: int, degree: int, margins: int, parameters: int, swept: int,
        metrics: frozenset, check_sign: bool, record: bool = False,
        shaped: dict | None = None, control: str = "printed", watch_det: bool = True):
    """The loop over scenarios as a ``FunctionDefinition``.

    Parameters
    ----------
    n, m, degree : int
        States, compensator order, degree of the compensator equation in u[k].
    margins, parameters, swept : int
        Domain inequalities, model parameters, swept numbers per scenario.
    metrics : frozenset of str
        The metrics ``run`` must measure; the sums no name needs are not
        computed and stay NaN (``run_record`` measures all).
    check_sign : bool
        Whether det Q's sign is checked at every step (not where the design
        proved det Q != 0 on the domain, which the domain check then implies).
    record : bool
        ``run_record`` for one scenario, writing its trajectories.
    shaped : dict, optional
        The shaped controller's options: the demand is shaped by its search.
    control : {"printed", "call"}
        The feedback law and its compensator printed in the loop, or a call of
        ``control(t, x..)`` (then ``m``, ``degree`` and ``shaped`` do not matter).
    watch_det : bool
        Whether the law needs det Q != 0 (the flat-input laws): x0 with det Q = 0
        is outside, and with ``check_sign`` a step where its sign changes.
    """
    called = control == "call"
    if called:
        m, degree, shaped = 0, 0, "call"
    x, xn, hs = scalars("x", n), scalars("xn", n), scalars("h", m)
    ps, vs, r, y, lw = (scalars("p", parameters), scalars("v", swept), scalars("r", n + 1),
                        scalars("y", n), scalars("lw", m))
    sums = _Sums(n, frozenset(METRIC_NAMES) if record else metrics)
    found, ranked, coeff = work_arrays(degree)
    need_det = sums.det or check_sign
    det_now = call("det_q", *x) if need_det else sp.Float(1.0)
    g = scalars("g", margins)
    inside = [Unpack(g, call("margins", *x, *ps)), Assignment(_here, sp.And(*[a > 0 for a in g]))]
    if not margins:
        inside = [Assignment(_here, sp.true)]
    # without the sign check det Q of a row is needed for its metric only: evaluated
    # before the k1 stage, which shares its arguments (LLVM may then pair sin and cos)
    row_det = [Assignment(_pending_dq, call("det_q", *x))] if sums.det and not check_sign else []
    law = _controller(n, m, degree, vs, x, hs, shaped)
    flat = ([] if called else [Assignment(_uf, call("flat_input", *y, _demand))])
    recording = {}
    if record:
        def rows(index, t):
            return [*(Assignment(_xs[index, i], x[i]) for i in range(n)),
                    Assignment(_ys[index], call("output", *x, *ps)),
                    Assignment(_yr[index], call("reference_value", t, *vs))]
        recording = {
            "start": rows(0, sp.Float(0.0)),
            "input": [*flat, If(negation(isfinite(_uf)), [Assignment(_uf, 0.0)]),
                      For(_j, sp.Range(0, _substeps), [Assignment(_us[_i0 + _j], _u),
                                                       Assignment(_ufs[_i0 + _j], _uf)])],
            "step": rows(_row, _t_next),
            "end": [Assignment(_last, integer(rint(_pending_t / _h))),
                    Assignment(_us[_last], _pending_u),
                    If(_last > 0, [Assignment(_ufs[_last], _ufs[_last - 1])],
                       [Assignment(_ufs[_last], 0.0)])]}
    history = [Assignment(hs[i], hs[i - 1]) for i in range(m - 1, 0, -1)] + (
        [Assignment(hs[0], _u)] if m else [])
    lower = [Unpack(lw, call("lower_derivatives", *hs, _dt))] if m else []
    sign_ok = [Assignment(_here, sp.And(_here, sp.Eq(call("signum", _pending_dq), _sign)))] \
        if check_sign else []
    sub_step = [
        Assignment(_row, _i0 + _j + 1),
        Assignment(_t_next, _row * _h),
        *row_det,
        Unpack(xn, call("rk4_plant", *x, _u, _h, *ps)),
        If(negation(sp.And(*[abs(a) <= _bound for a in xn])), [   # False for NaN, and inf
            *_stop_with(Status.DIVERGED, _t_next),
            If(_j > 0, [Assignment(_pending_u, _u)], [Assignment(_pending_u, _held)]),
            Assignment(_active, sp.false), break_]),
        *sums.row(x, ps, vs, _u, _pending_t, _pending_dq),
        *(Assignment(a, b) for a, b in zip(x, xn)),
        *recording.get("step", []),
        Assignment(_pending_t, _t_next),
        Assignment(_pending_u, _u),
        *([Assignment(_pending_dq, det_now)] if check_sign else []),
        *inside, *sign_ok,
        Assignment(sums.inside, sums.inside + _here),
        If(sp.And(negation(_here), negation(_exited)), [
            *_stop_with(Status.LEFT_DOMAIN, _t_next), Assignment(_exited, sp.true),
            If(_stop, [Assignment(_active, sp.false), break_])])]
    sample = [
        Assignment(_i0, _k * _substeps),
        Assignment(_tk, _i0 * _h),
        Assignment(_out[_s, ROW["duration"]], _tk),        # how far a failed scenario got
        *([] if called else [
            Unpack(r, call("reference", _tk, *vs)),
            *lower,
            Unpack(y, call("phi_lower", *x, *lw)),
            Assignment(_demand, r[n] + sum(_gains[i] * (r[i] - y[i]) for i in range(n))),
            Assignment(_previous, _held)]),
        Assignment(_u, sp.nan),
        Assignment(_flag, NO_ROOT),
        *(law if called else [If(isfinite(_demand), law)]),
        If(_flag >= NO_ROOT, [*_stop_with(Status.SINGULAR, _tk), break_]),
        If(sp.Eq(_flag, DEGRADED), [Assignment(sums.degraded, sums.degraded + 1)]),
        If(abs(_u - _held) / _dt > sums.max_du, [Assignment(sums.max_du, abs(_u - _held) / _dt)]),
        *history,
        *recording.get("input", []),
        Assignment(_pending_u, _held),
        For(_j, sp.Range(0, _substeps), sub_step),
        If(negation(_active), [break_]),
        Assignment(_held, _u),
        Assignment(_k, _k + 1)]
    work = [] if called else [Allocate(coeff, (degree + 1,), empty=True),
                              Allocate(found, (max(degree, 1),), True),
                              Allocate(ranked, (max(degree, 1),), empty=True)]
    if shaped and not called:
        preview = _preview(n, shaped)
        work += [Allocate(sp.IndexedBase("cand"), (max(degree, 1),), empty=True),
                 Allocate(preview, preview.shape, empty=True),
                 Assignment(_lead, 0.0)]
    scenario = [
        Assignment(_out[_s, ROW["status_time"]], sp.nan),
        Assignment(_status, int(Status.OK)),
        *sums.start(),
        *(Assignment(v, _values[_s, j]) for j, v in enumerate(vs)),
        *(Assignment(p, _plant[_s, j]) for j, p in enumerate(ps)),
        Unpack(x, call("initial_state", *vs)),
        *sums.first(x, ps, vs),
        *(Assignment(a, _u_init) for a in hs),
        *work,
        Assignment(_held, _u_init),
        Assignment(_dq, det_now),
        Assignment(_sign, call("signum", _dq) if watch_det else sp.Float(1.0)),
        Assignment(_exited, sp.false), Assignment(_active, sp.true),
        Assignment(_pending_u, _u_init), Assignment(_pending_t, 0.0), Assignment(_pending_dq, _dq),
        *recording.get("start", []),
        *inside,
        If(sp.Or(negation(_here), sp.Eq(_sign, 0)), [
            *_stop_with(Status.LEFT_DOMAIN, sp.Float(0.0)), Assignment(_exited, sp.true),
            If(_stop, [Assignment(_active, sp.false)])]),
        Assignment(_k, 0),
        While(sp.And(_active, _k < _samples), sample),
        *row_det,
        *sums.row(x, ps, vs, _pending_u, _pending_t, _pending_dq, final=True),
        *sums.store(_s),
        Assignment(_out[_s, ROW["status"]], _status),
        *recording.get("end", [])]
    setting = dict(zip(SETTINGS, (_settings[i] for i in range(len(SETTINGS)))))
    body = [
        Assignment(_S, call("len", _values)),
        Assignment(_dt, setting["dt"]), Assignment(_h, setting["h"]),
        Assignment(_u_init, setting["u_init"]),
        Assignment(_stop, setting["stop_at_domain_exit"] > 0.5),
        Assignment(_bound, sp.Min(setting["divergence_bound"], sp.Float(1.7976931348623157e308))),
        Assignment(_settle, setting["settle_time"]),
        Assignment(_substeps, integer(rint(_dt / _h))),
        Assignment(_samples, integer(rint(setting["t_final"] / _dt))),
        Allocate(_out, (_S, len(ROW))),
        # a row reads 'failed' until its scenario ends: numba drops an exception raised
        # in a parallel loop, with the rest of that thread's rows (numba issue 6976)
        For(_s, sp.Range(0, _S), [Assignment(_out[_s, ROW["status"]], int(Status.FAILED))]),
        (For(_s, sp.Range(0, 1), scenario) if record else ParallelFor(_s, sp.Range(0, _S),
                                                                      scenario)),
        Return(_out)]
    if record:
        return definition("run_record", [_values, _plant, _gains, _settings, _xs, _us, _ys, _yr,
                                         _ufs], body)
    return definition("run", [_values, _plant, _gains, _settings], body)


def settings_of(spec) -> np.ndarray:
    """The ``settings`` argument of the loop from a :class:`~flatinput.spec.LoopSpec`."""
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
        result row: the metrics of :data:`~flatinput.metrics.METRIC_NAMES`, None
        where the loop measured none."""
        columns = MetricSums.from_rows(row[None, :], offset=ROW["status_time"] + 1).columns(h)
        metrics = {k: (None if math.isnan(float(columns[k][0])) else float(columns[k][0]))
                   for k in METRIC_NAMES}
        metrics["degraded_steps"] = int(metrics["degraded_steps"])
        status = Status(int(row[ROW["status"]]))
        when = None if status == Status.OK else float(row[ROW["status_time"]])
        return status.label, when, metrics, int(round(metrics["duration"] / h)) + 1
