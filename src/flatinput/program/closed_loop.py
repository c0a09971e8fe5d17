"""The sampled-data closed loop, written once: for every scenario, the plant's RK4
sub-steps under the zero-order hold, the feedback law and its compensator at each
sample, the status checks, and the running sums of the metrics.

:func:`run` builds ``run_rows(first, end, values, plant, gains, settings, out)``
(scenarios ``first`` to ``end - 1`` into the caller's rows ``out``, which threads
share out: :func:`flatinput.engines.kernel_runs.run_kernel`) and, with ``record``,
``run_record(values, plant, gains, settings, xs, us, ys, yr, ufs)`` (one scenario, its
trajectories written into the caller's arrays at every integrator step).  ``values``
holds a row of swept numbers per scenario (initial state and reference), ``plant``
the simulated plant's parameters, ``settings`` the numbers of :data:`SETTINGS`.  The
result is one row per scenario in the layout of :data:`ROW`.

The loop calls the step program's ``compensate`` (or, shaped, ``shaped_step``;
sampled, ``sampled_step``; predictive, ``plan_step``; noisy, ``measure``), ``rk4_plant``,
``signum``, ``actuator`` and its row's sums (:meth:`.sums.RunningSums.function`, printed
with the loop), and the model functions
``initial_state``, ``reference``, ``reference_value``, ``lower_derivatives``,
``phi_lower``, ``output``, ``margins``, ``det_q``, ``rd`` and ``flat_input``
(see :func:`flatinput.engines.codegen.kernel_source`).  With ``control="call"`` the
law is one function instead, ``control(t, x_0, ..) -> (u, flag, u_f)``: a
Python callable of the reference engine (any law, NMPC included), which then
runs this same loop in Python (:func:`flatinput.engines.simulation.run_python`).
"""

from __future__ import annotations

import sympy as sp
from sympy.codegen.ast import Assignment, For, Return, While, break_

from .layout import ROW, SETTINGS
from .loop import Status
from ..results.metrics import METRIC_NAMES
from .compensation import DEGRADED, LIMITS as _limits, NO_ROOT, work_arrays
from .observer import LoopSensing
from .nodes import (Allocate, If, Unpack, call, definition, integer, isfinite,
                    negation, rint, scalars)
from .predictive import plan_arrays
from .sampled import OLDER
from .sums import RunningSums

__all__ = ["run", "ROW", "SETTINGS"]


_S, _s, _k, _j, _i0, _row, _last, _jj, _first, _end = sp.symbols(
    "S s k j i0 row last jj first end", integer=True)
_substeps, _samples = sp.symbols("substeps samples", integer=True)
(_dt, _h, _u_init, _stop, _bound, _settle, _u, _held, _previous, _demand, _flag, _tk, _t_next,
 _status, _sign, _dq, _pending_u, _pending_t, _pending_dq, _exited, _active, _here, _lead,
 _uf, _beta) = sp.symbols("dt h u_init stop bound settle u held previous demand flag tk t_next "
                          "status sign dq pending_u pending_t pending_dq exited active here "
                          "lead uf beta")
# (a shape, which the printers do not use, keeps SymPy from asking an index's range)
_values, _plant, _gains, _settings, _noise, _out, _xs, _us, _ys, _yr, _ufs = (
    sp.IndexedBase(a, shape=(sp.Symbol(f"{a}_size", integer=True),) * rank) for a, rank in (
        ("values", 2), ("plant", 2), ("gains", 1), ("settings", 1), ("noise", 2), ("out", 2),
        ("xs", 2), ("us", 1), ("ys", 1), ("yr", 1), ("ufs", 1)))
# the actuator's limits, and the law's own answer before them
_u_min, _u_max, _du_max, _asked, _step_max = sp.symbols("u_min u_max du_max asked step_max")
_near = sp.Float(1e-9)     # an input this close (relative) to a limit is at it
# the sampled law's inputs older than the history: u[k-m-1], u[k-m-2], ...
_past = scalars("past", OLDER)


def _stop_with(status: Status, time) -> list:
    return [Assignment(_status, int(status)), Assignment(_out[_s, ROW["status_time"]], time)]


def _preview(n: int, options: dict):
    return sp.IndexedBase("preview", shape=((int(options["horizon"]) + 1) * (n + 1),))


def _window(n: int):
    return sp.IndexedBase("window", shape=(3 * (n + 1),))


def _controller(n: int, m: int, degree: int, vs, x, hs, shaped: dict | None,
                sampled: dict | None = None, constant=(), predictive: dict | None = None
                ) -> list:
    """u[k] and its flag from the demand: the compensator, the sampled-data step over
    the reference at t_k, t_k + dt/2 and t_{k+1}, or the shaped search (on the filter's
    model, with ``constant``) or the predictive plan over the reference previewed for
    its horizon."""
    found, ranked, coeff = work_arrays(degree)
    if shaped == "call":
        return [Unpack([_u, _flag, _uf], call("control", _tk, *x, *constant))]
    rp = scalars("rp", n + 1)
    if sampled:
        window = _window(n)
        return [For(_jj, sp.Range(0, 3), [
                    Unpack(rp, call("reference", _tk + _jj * sp.Float(0.5) * _dt, *vs)),
                    *(Assignment(window[_jj * (n + 1) + i], rp[i]) for i in range(n + 1))]),
                Unpack([_u, _flag, _beta], call("sampled_step", *x, *hs,
                                                *_past[:sampled["order"] - 1 if m else 0],
                                                _demand, _previous, _dt, window, _beta, found,
                                                ranked, coeff, _limits))]
    if not (shaped or predictive):
        return [Unpack([_u, _flag], call("compensate", *x, *hs, _demand, _previous, _dt,
                                         found, ranked, coeff, _limits))]
    options: dict = predictive or shaped or {}
    preview, cand = _preview(n, options), sp.IndexedBase("cand", shape=(max(degree, 1),))
    fill = [For(_jj, sp.Range(0, int(options["horizon"]) + 1), [
        Unpack(rp, call("reference", _tk + _jj * _dt, *vs)),
        *(Assignment(preview[_jj * (n + 1) + i], rp[i]) for i in range(n + 1))])]
    if predictive:
        return [*fill, Unpack([_u, _flag], call(
            "plan_step", *x, *hs, _demand, _previous, _dt, preview, _gains, found, ranked, coeff,
            _limits, *plan_arrays(predictive, n), sp.Eq(_k, 0)))]
    return [*fill, Unpack([_u, _flag, _lead], call("shaped_step", *x, *hs, _demand, _previous,
                                                   _dt, preview, _gains, _limits, _lead, found,
                                                   ranked, coeff, cand, *constant))]


def run(n: int, m: int, degree: int, margins: int, parameters: int, swept: int,
        metrics: frozenset, check_sign: bool, record: bool = False,
        shaped: dict | None = None, control: str = "printed", watch_det: bool = True,
        noisy: bool = False, feedforward: bool = False, sampled: dict | None = None,
        sensing: dict | None = None, predictive: dict | None = None):
    """The loop over scenarios as a list of ``FunctionDefinition``: ``run_record``, or
    ``run_rows``, the scenarios ``first`` to ``end - 1``.

    Parameters
    ----------
    n, m, degree : int
        States, compensator order, degree of the compensator equation in u[k].
    margins, parameters, swept : int
        Domain inequalities, model parameters, swept numbers per scenario.
    metrics : frozenset of str
        The metrics ``run`` must measure; the sums no name needs are not computed and stay NaN
        (``run_record`` measures all).
    check_sign : bool
        Whether det Q's sign is checked at every step (not where the design proved det Q != 0 on
        the domain, which the domain check then implies).
    record : bool
        ``run_record`` for one scenario, writing its trajectories.
    shaped : dict, optional
        The shaped controller's options: the demand is shaped by its search.
    sampled : dict, optional
        The sampled-data law's options (``substeps``, ``coefficients``): u[k] from
        :func:`flatinput.program.sampled.sampled_step`.
    predictive : dict, optional
        The predictive law's options: u[k] from :func:`flatinput.program.predictive.plan_step`.
    control : {"printed", "call"}
        The feedback law and its compensator printed in the loop, or a call of ``control(t,
        x..)`` (then ``m``, ``degree`` and ``shaped`` do not matter).
    watch_det : bool
        Whether the law needs det Q != 0 (the flat-input laws): x0 with det Q = 0 is outside,
        and with ``check_sign`` a step where its sign changes.
    noisy : bool
        The law sees the state through ``measure`` (:mod:`flatinput.program.noise`): ``run`` and
        ``run_record`` then take ``noise`` after ``settings``, a row per scenario of its
        channels' standard deviations and generator state.
    sensing : dict, optional
        What is measured and seen (:class:`~flatinput.program.observer.LoopSensing`):
        ``channels``, the number of the model's ``sensor`` channels (None: the state), and
        ``observer``, None or the observer whose estimate the law reads (``"ekf"``,
        ``"highgain"``; ``run`` then takes ``observer``, its settings, after ``noise``),
        ``constant``, None or the constant of the model the filter also estimates, and
        ``predicted``, that constant where the law predicts with it.
    feedforward : bool
        The open-loop law: the compensator answers v = y*_n from the state placed on the
        reference, ``state_map(y*, .., lw..)``, and measures nothing.
    """
    sensing = dict(sensing or {})
    sense = LoopSensing(n, parameters, sensing.get("channels"), noisy, sensing.get("observer"),
                        *(sensing.get(key) is not None for key in ("constant", "predicted")))
    loop = _Loop(n, m, degree, margins, parameters, swept, metrics, check_sign, record,
                 shaped, control, watch_det, sense, feedforward, sampled, predictive)
    inputs = [_values, _plant, _gains, _settings, *([_noise] if sense.active else []),
              *([sense.settings] if sense.observer else [])]
    row = loop.sums.function(n, parameters)       # (the metric sums of a row)
    if record:
        return [*row, definition("run_record", [*inputs, _xs, _us, _ys, _yr, _ufs], loop.body())]
    # a range of scenarios, run side by side by the caller's threads (no GIL), in one
    # function: numba optimises and compiles each function again with all it calls
    # linked in, which a scenario function apart cost every kernel twice (measured in
    # docs/benchmarks.md, with what it cost a design's first predictive kernel)
    return [*row, definition("run_rows", [_first, _end, *inputs, _out], [
        *_read_settings(), For(_s, sp.Range(_first, _end), loop.scenario()),
        Return(sp.Integer(0))])]


class _Loop:
    """The pieces of :func:`run`, from the inside out: a sub-step of the plant, a
    sample of the controller, a scenario, the function's body."""

    def __init__(self, n, m, degree, margins, parameters, swept, metrics, check_sign, record,
                 shaped, control, watch_det, sense, feedforward, sampled, predictive):
        self.called = control == "call"
        if self.called:
            m, degree, shaped, sampled, predictive = 0, 0, "call", None, None
        self.n, self.m, self.degree, self.shaped = n, m, degree, shaped
        self.sampled, self.predictive = sampled, predictive
        self.record, self.check_sign, self.watch_det = record, check_sign, watch_det
        self.x, self.xn, self.hs = scalars("x", n), scalars("xn", n), scalars("h", m)
        # what the law sees: the state, as measured, or as estimated
        self.sense, self.feedforward = sense, feedforward
        self.xm = scalars("xm", n) if feedforward else sense.seen
        self.ps, self.vs, self.y = scalars("p", parameters), scalars("v", swept), scalars("y", n)
        self.sums = RunningSums(n, frozenset(METRIC_NAMES) if record else metrics, _settle)
        self.det_now = (call("det_q", *self.x) if self.sums.det or check_sign
                        else sp.Float(1.0))
        g = scalars("g", margins)
        self.inside = ([Unpack(g, call("margins", *self.x, *self.ps)),
                        Assignment(_here, sp.And(*[a > 0 for a in g]))] if margins
                       else [Assignment(_here, sp.true)])
        # without the sign check det Q of a row is needed for its metric only: evaluated
        # before the k1 stage, which shares its arguments (LLVM may then pair sin and cos)
        self.row_det = ([Assignment(_pending_dq, call("det_q", *self.x))]
                        if self.sums.det and not check_sign else [])
        self.recording = self._recording() if record else {}

    def _recording(self) -> dict:
        """What ``run_record`` writes: at the start, per sample, per step, at the end."""
        x, ps, vs = self.x, self.ps, self.vs

        def rows(index, t):
            return [*(Assignment(_xs[index, i], x[i]) for i in range(self.n)),
                    Assignment(_ys[index], call("output", *x, *ps)),
                    Assignment(_yr[index], call("reference_value", t, *vs))]
        flat = [] if self.called else [Assignment(_uf, call("flat_input", *self.y, _demand))]
        return {
            "start": rows(0, sp.Float(0.0)),
            "input": [*flat, If(negation(isfinite(_uf)), [Assignment(_uf, 0.0)]),
                      For(_j, sp.Range(0, _substeps), [Assignment(_us[_i0 + _j], _u),
                                                       Assignment(_ufs[_i0 + _j], _uf)])],
            "step": rows(_row, _t_next),
            "end": [Assignment(_last, integer(rint(_pending_t / _h))),
                    Assignment(_us[_last], _pending_u),
                    If(_last > 0, [Assignment(_ufs[_last], _ufs[_last - 1])],
                       [Assignment(_ufs[_last], 0.0)])]}

    def sub_step(self) -> list:
        """One RK4 step of the plant under the held u, its checks and metrics."""
        x, xn, sums = self.x, self.xn, self.sums
        sign_ok = ([Assignment(_here, sp.And(_here, sp.Eq(call("signum", _pending_dq),
                                                         _sign)))] if self.check_sign else [])
        return [
            Assignment(_row, _i0 + _j + 1),
            Assignment(_t_next, _row * _h),
            *self.row_det,
            Unpack(xn, call("rk4_plant", *x, _u, _h, *self.ps)),
            If(negation(sp.And(*[abs(a) <= _bound for a in xn])), [   # False for NaN, and inf
                *_stop_with(Status.DIVERGED, _t_next),
                If(_j > 0, [Assignment(_pending_u, _u)], [Assignment(_pending_u, _held)]),
                Assignment(_active, sp.false), break_]),
            *sums.row(x, self.ps, self.vs, _u, _pending_t, _pending_dq),
            *(Assignment(a, b) for a, b in zip(x, xn)),
            *self.recording.get("step", []),
            Assignment(_pending_t, _t_next),
            Assignment(_pending_u, _u),
            *([Assignment(_pending_dq, self.det_now)] if self.check_sign else []),
            *self.inside, *sign_ok,
            Assignment(sums.inside, sums.inside + _here),
            If(sp.And(negation(_here), negation(_exited)), [
                *_stop_with(Status.LEFT_DOMAIN, _t_next), Assignment(_exited, sp.true),
                If(_stop, [Assignment(_active, sp.false), break_])])]

    def sample(self) -> list:
        """One controller sample: the demand, u[k] and its checks, then the sub-steps."""
        n, m, hs, y, sums = self.n, self.m, self.hs, self.y, self.sums
        x = self.xm                                  # the state the law sees
        r, lw = scalars("r", n + 1), scalars("lw", m)
        law = _controller(n, m, self.degree, self.vs, x, hs, self.shaped, self.sampled,
                          self.sense.constant, self.predictive)
        measured = self.sense.measured(self.ps, [*_stop_with(Status.DIVERGED, _tk), break_])
        demand = [Unpack(r, call("reference", _tk, *self.vs)),
                  *([Unpack(lw, call("lower_derivatives", *hs, _dt))] if m else [])]
        if self.feedforward:        # the state placed on the reference, v = y*_n
            demand += [Unpack(x, call("state_map", *r[:n], *lw)),
                       *(Assignment(y[i], r[i]) for i in range(n)),
                       Assignment(_demand, r[n])]
        else:
            demand += [Unpack(y, call("phi_lower", *x, *lw)),
                       Assignment(_demand, r[n] + sum(_gains[i] * (r[i] - y[i])
                                                      for i in range(n)))]
        demand.append(Assignment(_previous, _held))
        older = ([*(Assignment(_past[i], _past[i - 1]) for i in range(OLDER - 1, 0, -1)),
                  Assignment(_past[0], hs[m - 1])] if self.sampled and m else [])
        history = older + [Assignment(hs[i], hs[i - 1]) for i in range(m - 1, 0, -1)] + (
            [Assignment(hs[0], _u)] if m else [])
        return [
            Assignment(_i0, _k * _substeps),
            Assignment(_tk, _i0 * _h),
            Assignment(_out[_s, ROW["duration"]], _tk),        # how far a failed scenario got
            *measured,
            *([] if self.called else demand),
            Assignment(_u, sp.nan),
            Assignment(_flag, NO_ROOT),
            *(law if self.called else [If(isfinite(_demand), law)]),
            If(_flag >= NO_ROOT, [*_stop_with(Status.SINGULAR, _tk), break_]),
            If(sp.Eq(_flag, DEGRADED), [Assignment(sums.degraded, sums.degraded + 1)]),
            *self.limits(),
            *self.sense.predicted(_u, _dt),
            If(abs(_u - _held) / _dt > sums.max_du,
               [Assignment(sums.max_du, abs(_u - _held) / _dt)]),
            *history,
            *self.recording.get("input", []),
            Assignment(_pending_u, _held),
            For(_j, sp.Range(0, _substeps), self.sub_step()),
            If(negation(_active), [break_]),
            Assignment(_held, _u),
            Assignment(_k, _k + 1)]

    def limits(self) -> list:
        """The actuator: u[k] within du_max dt of u[k-1], then within [u_min, u_max]
        (infinite limits change nothing).  What follows, the history, the hold and
        the metrics, sees the applied input; a called law is told it (``applied``).
        ``time_at_limit`` counts the periods the applied input sits on a bound or
        moved by the largest step, whether the law or the limit put it there."""
        sums = self.sums
        return [
            Assignment(_asked, _u),
            Assignment(_step_max, _du_max * _dt),
            Assignment(_u, call("actuator", _u, _held, _u_min, _u_max, _du_max, _dt)),
            # at a limit: on a bound, or moved by the largest step (whoever put it there)
            If(sp.Or(_u >= _u_max - _near * (1 + abs(_u)), _u <= _u_min + _near * (1 + abs(_u)),
                     abs(_u - _held) >= _step_max * (1 - _near)),
               [Assignment(sums.at_limit, sums.at_limit + _substeps)]),
            *([If(sp.Ne(_u, _asked), [Assignment(_asked, call("applied", _u))])]
              if self.called else [])]

    def _work(self) -> list:
        """The work arrays of the printed law (none for a called one)."""
        if self.called:
            return []
        found, ranked, coeff = work_arrays(self.degree)
        places = max(self.degree, 1)
        work = [Allocate(coeff, (self.degree + 1,), empty=True), Allocate(found, (places,), True),
                Allocate(ranked, (places,), empty=True), Allocate(_limits, (3,), empty=True),
                *(Assignment(_limits[i], a) for i, a in enumerate((_u_min, _u_max, _du_max)))]
        if self.shaped:
            preview = _preview(self.n, self.shaped)
            work += [Allocate(sp.IndexedBase("cand"), (places,), empty=True),
                     Allocate(preview, preview.shape, empty=True), Assignment(_lead, 0.0)]
        if self.predictive:
            preview = _preview(self.n, self.predictive)
            work += [Allocate(a, a.shape, empty=True)
                     for a in (preview, *plan_arrays(self.predictive, self.n))]
        if self.sampled:
            window = _window(self.n)
            work += [Allocate(window, window.shape, empty=True), Assignment(_beta, 0.0),
                     *(Assignment(a, _u_init) for a in (_past if self.m else ()))]
        return work

    def scenario(self) -> list:
        """One scenario: its start and the check of x0, the samples, its result row."""
        x, ps, vs, sums = self.x, self.ps, self.vs, self.sums
        return [
            Assignment(_out[_s, ROW["status_time"]], sp.nan),
            Assignment(_status, int(Status.OK)),
            *sums.start(),
            *(Assignment(v, _values[_s, j]) for j, v in enumerate(vs)),
            *(Assignment(p, _plant[_s, j]) for j, p in enumerate(ps)),
            Unpack(x, call("initial_state", *vs)),
            *self.sense.start(_noise, _s),
            *sums.first(x, ps, vs),
            *(Assignment(a, _u_init) for a in self.hs),
            *self._work(),
            Assignment(_held, _u_init),
            Assignment(_dq, self.det_now),
            Assignment(_sign, call("signum", _dq) if self.watch_det else sp.Float(1.0)),
            Assignment(_exited, sp.false), Assignment(_active, sp.true),
            Assignment(_pending_u, _u_init), Assignment(_pending_t, 0.0),
            Assignment(_pending_dq, _dq),
            *self.recording.get("start", []),
            *self.inside,
            If(sp.Or(negation(_here), sp.Eq(_sign, 0)), [
                *_stop_with(Status.LEFT_DOMAIN, sp.Float(0.0)), Assignment(_exited, sp.true),
                If(_stop, [Assignment(_active, sp.false)])]),
            Assignment(_k, 0),
            While(sp.And(_active, _k < _samples), self.sample()),
            *self.row_det,
            *sums.row(x, ps, vs, _pending_u, _pending_t, _pending_dq, final=True),
            *sums.store(lambda name: _out[_s, ROW[name]], _pending_t),
            Assignment(_out[_s, ROW["status"]], _status),
            *self.recording.get("end", [])]

    def body(self) -> list:
        """``run_record``'s body: the settings and its one scenario."""
        return _rows([*_read_settings(), For(_s, sp.Range(0, 1), self.scenario())])


def _rows(loop: list) -> list:
    """The result rows, marked failed until their scenario ends, then ``loop``."""
    return [Assignment(_S, call("len", _values)), Allocate(_out, (_S, len(ROW))),
            For(_s, sp.Range(0, _S), [Assignment(_out[_s, ROW["status"]], int(Status.FAILED))]),
            *loop, Return(_out)]


def _read_settings() -> list:
    """The loop's numbers, read from the ``settings`` argument."""
    s = dict(zip(SETTINGS, (_settings[i] for i in range(len(SETTINGS)))))
    return [Assignment(_dt, s["dt"]), Assignment(_h, s["h"]), Assignment(_u_init, s["u_init"]),
            Assignment(_stop, s["stop_at_domain_exit"] > 0.5),
            Assignment(_bound, sp.Min(s["divergence_bound"], sp.Float(1.7976931348623157e308))),
            Assignment(_settle, s["settle_time"]), Assignment(_u_min, s["u_min"]),
            Assignment(_u_max, s["u_max"]), Assignment(_du_max, s["du_max"]),
            Assignment(_substeps, integer(rint(_dt / _h))),
            Assignment(_samples, integer(rint(s["t_final"] / _dt)))]
