"""The closed loop vectorised over scenarios: the sweep engine.

:func:`simulate_batch` runs many scenarios of one design in lockstep with
NumPy arrays of shape (scenarios, ...), so a sweep pays Python overhead per
integrator step once for all scenarios, not once per scenario.  It follows
:func:`flatinput.engines.simulation.simulate` step for step (same statuses, times
and metrics; tests hold the two together to 1e-9) but keeps no trajectories.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..symbolic.design import FlatInputDesign, input_symbol, output_symbol
from ..symbolic.kernels import kernel_expressions, numeric_model
from ..symbolic.printers import array_function
from ..program import rk4_function, rounded_function
from ..laws.registry import compensator_for
from ..program.loop import Status, backward_differences
from ..results.metrics import MetricSums
from ..program.roots import least_residual_point, nearest_real_root, real_roots_sorted
from ..laws.spec import LoopSpec

__all__ = ["simulate_batch"]


class _Kernels:
    """Vectorised numeric functions of a design for one compensator."""

    def __init__(self, design: FlatInputDesign, compensator, parameters: list):
        system = design.system
        nominal = system.nominal
        x, u = list(system.states), system.input
        n, m = design.n, design.m
        us = [input_symbol(j) for j in range(m + 1)]
        self.rhs = array_function(system.dynamics, [*x, u, *parameters], {})
        self.nominal_rhs = array_function(system.dynamics, [*x, u], nominal)
        self.output = array_function([system.output], [*x, *parameters], {})
        pieces = kernel_expressions(design)     # engine-native expressions for large models
        self.phi_lower = array_function(pieces["output_derivatives"][:n], [*x, *us[:m]],
                                        nominal)
        self.rd = array_function([pieces["rd_coefficient"], *pieces["rd_gradient"]],
                                 [*x, us[0]], nominal)
        self.det_q = array_function([pieces["det_q"]], x, nominal)
        margins = [rel.gts - rel.lts for rel in system.domain]
        self.domain = array_function(margins, [*x, *parameters], {}) if margins else None
        self.domain_nominal = array_function(margins, x, nominal) if margins else None
        state_map = design.output_state_map
        ys = [output_symbol(k) for k in range(n)]
        self.state_map = (array_function(state_map, [*ys, *us[:m]], nominal)
                          if state_map is not None else None)
        if compensator.solution == "rule":
            self.paper = array_function(compensator.rule_exprs, compensator.rule_args, nominal)
        elif compensator.solution == "polynomial":
            self.coefficients = array_function(compensator.coefficient_exprs,
                                               compensator.coefficient_args, nominal)
        else:
            self.residual = array_function(compensator.residual_exprs,
                                           compensator.residual_args, nominal)


def _stack(values) -> np.ndarray:
    return np.column_stack(values) if values else np.zeros((0, 0))


@np.errstate(all="ignore")   # extremes overflow: the statuses and checks say so
def simulate_batch(spec: LoopSpec, reference: Callable[[float], np.ndarray], x0: np.ndarray,
                   plant_parameters: np.ndarray | None = None) -> dict:
    """Simulate S scenarios of the loop ``spec`` at once.

    Parameters
    ----------
    spec : LoopSpec
        The loop (its ``metrics`` are all measured here; the cost is shared).
    reference : callable
        ``reference(t)`` returns the reference derivatives, shape ``(S, n + 1)``.
    x0 : numpy.ndarray
        Initial states, shape ``(S, n)``.
    plant_parameters : numpy.ndarray, optional
        Shape ``(S, p)``, columns in the order of ``design.system.parameters``
        (default: nominal for all).  (Measurement noise is drawn by the step program:
        noisy loops run on the numba and Python engines.)

    Returns
    -------
    dict
        ``status`` (array of names), ``status_time`` (NaN for ``ok``) and one
        array per metric of :data:`flatinput.results.metrics.METRIC_NAMES`.
    """
    design = spec.design
    system = design.system
    n, m = design.n, design.m
    x0 = np.array(x0, dtype=float).reshape(-1, n)
    S = len(x0)
    parameters = list(system.parameters)
    P = (np.tile([system.parameters[p] for p in parameters], (S, 1)) if plant_parameters is None
         else np.asarray(plant_parameters, dtype=float).reshape(S, len(parameters)))
    Pc = [P[:, j] for j in range(len(parameters))]
    comp = compensator_for(numeric_model(design), spec)
    kernels = _Kernels(design, comp, parameters)
    lam = np.asarray(spec.gains, dtype=float)
    controller, dt, h, u_init = spec.controller, spec.dt, spec.h, spec.u_init
    substeps, samples, settle = spec.substeps, spec.samples, spec.settle_time
    stop_at_domain_exit, divergence_bound = spec.stop_at_domain_exit, spec.divergence_bound

    X = x0.copy()
    history = np.full((S, m), float(u_init))
    held = np.full(S, float(u_init))           # input held before the current sample
    status = np.zeros(S, dtype=int)
    status_time = np.full(S, np.nan)
    active = np.ones(S, dtype=bool)
    exited = np.zeros(S, dtype=bool)
    acc = _Accumulator(S, settle)
    det_sign = np.sign(kernels.det_q(*X.T)[0])
    det_sign[~np.isfinite(det_sign)] = 0

    def inside(states, rows):
        ok = (np.sign(kernels.det_q(*states.T)[0]) == det_sign[rows])
        if kernels.domain is not None:
            margins = kernels.domain(*states.T, *[p[rows] for p in Pc])
            ok &= np.all(np.stack(margins) > 0, axis=0)
        return ok

    def errors(states, rows, t):
        y = kernels.output(*states.T, *[p[rows] for p in Pc])[0]
        r = reference(t)[rows, 0]
        return np.abs(r - y), r

    pending_x = X.copy()                     # last row of each run not yet accounted
    pending_t = np.zeros(S)
    pending_new_input = np.zeros(S, dtype=bool)   # pending row lies inside an interval

    start_inside = inside(X, np.arange(S))
    outside0 = ~start_inside
    status[outside0], status_time[outside0] = Status.LEFT_DOMAIN, 0.0
    exited |= outside0
    if stop_at_domain_exit:
        active &= ~outside0
    u_applied = np.full(S, float(u_init))
    for k in range(samples if active.any() else 0):
        rows = np.flatnonzero(active)
        if len(rows) == 0:
            break
        tk = k * substeps * h
        Xa, Ha = X[rows], history[rows]
        R = reference(tk)[rows]
        lower = (np.column_stack(backward_differences(list(Ha.T), m, dt)) if m
                 else np.zeros((len(rows), 0)))
        if controller == "feedback":
            measured = Xa
            Y = _stack(kernels.phi_lower(*measured.T, *lower.T))
            v = R[:, n] + (R[:, :n] - Y) @ lam
        else:
            measured = _stack(kernels.state_map(*R[:, :n].T, *lower.T))
            v = R[:, n].copy()
        U, ok, degraded = _compensate(comp, kernels, measured, Ha, v, dt, held[rows])
        ok &= np.isfinite(v) & np.all(np.isfinite(measured), axis=1)
        failed = rows[~ok]
        status[failed], status_time[failed] = Status.SINGULAR, tk
        acc.finish(failed, pending_x[failed], held[failed], pending_t[failed], kernels,
                   errors)
        active[failed] = False
        rows, U, degraded = rows[ok], U[ok], degraded[ok]
        acc.sums.degraded[rows] += degraded
        acc.note_input(rows, U, held[rows], dt)
        if m:
            history[rows] = np.column_stack([U, history[rows, :-1]])
        u_applied[rows] = U
        pending_new_input[rows] = False
        for j in range(substeps):
            if len(rows) == 0:
                break
            t_next = (k * substeps + j + 1) * h
            Xa = X[rows]
            Xn = _rk4(kernels.rhs, Xa, U, h, [p[rows] for p in Pc])
            bad = ~np.all(np.isfinite(Xn) & (np.abs(Xn) <= divergence_bound), axis=1)
            if bad.any():
                gone = rows[bad]
                status[gone], status_time[gone] = Status.DIVERGED, t_next
                last_input = np.where(pending_new_input[gone], U[bad], held[gone])
                acc.finish(gone, pending_x[gone], last_input, pending_t[gone], kernels,
                           errors)
                active[gone] = False
                rows, U, Xn = rows[~bad], U[~bad], Xn[~bad]
            # the pending rows are confirmed: they hold input U
            acc.row(rows, pending_x[rows], U, pending_t[rows], kernels, errors)
            X[rows] = Xn
            pending_x[rows], pending_t[rows] = Xn, t_next
            pending_new_input[rows] = True
            here = inside(Xn, rows)
            acc.sums.inside[rows] += here
            first = rows[~here & ~exited[rows]]
            status[first], status_time[first] = Status.LEFT_DOMAIN, t_next
            exited[first] = True
            if stop_at_domain_exit and len(first):
                acc.finish(first, pending_x[first], U[np.isin(rows, first)], pending_t[first],
                           kernels, errors)
                active[first] = False
                keep = ~np.isin(rows, first)
                rows, U = rows[keep], U[keep]
        held[rows] = U
    remaining = np.flatnonzero(~acc.done)
    last_input = np.where(pending_new_input[remaining], u_applied[remaining], held[remaining])
    acc.finish(remaining, pending_x[remaining], last_input, pending_t[remaining], kernels,
               errors)
    result = acc.sums.columns(h)
    result["status"] = Status.labels(status)
    result["status_time"] = np.where(status == Status.OK, np.nan, status_time)
    return result


def _rk4(f, X, U, h, params):
    """The step program's RK4 step on the rows of X."""
    def rhs(*Z):
        return f(*Z, *params)

    return _stack(rk4_function(X.shape[1])(rhs, *X.T, U, h))


def _compensate(comp, kernels, X, H, v, dt, previous):
    """Vectorised compensator step from u[k-1] = ``previous``: (u, ok, degraded)."""
    S = len(X)
    degraded = np.zeros(S, dtype=bool)
    if comp.solution == "rule":
        a0, a_tilde, b = kernels.paper(*X.T, previous)
        with np.errstate(all="ignore"):
            u = (v - a0 + b * previous / dt) / (a_tilde + b / dt)
        return u, np.isfinite(u), degraded
    if comp.solution == "newton":
        return _newton(kernels.residual, X, H, v, dt, previous)
    C = _stack(kernels.coefficients(*X.T, *H.T, np.full(S, dt)))
    C[:, -1] -= v
    finite = np.all(np.isfinite(C), axis=1)
    C = np.where(finite[:, None], C, 0.0)
    u, found = nearest_real_root(C, previous)
    found &= finite
    if comp.root_choice == "lookahead":
        ranked = real_roots_sorted(C, previous)
        several = finite & (np.sum(np.isfinite(ranked), axis=1) >= 2)
        if several.any():
            rows = np.flatnonzero(several)
            scores = np.full((len(rows), ranked.shape[1]), -np.inf)
            for j in range(ranked.shape[1]):
                candidate = ranked[rows, j]
                real = np.isfinite(candidate)
                margin = _predicted_margin(kernels, X[rows], np.where(real, candidate, 0.0), dt)
                scores[:, j] = np.where(real, rounded_function()(margin), -np.inf)
            u[rows] = ranked[rows, np.argmax(scores, axis=1)]
    if comp.without_root == "least_residual":
        missing = ~found & finite
        if missing.any() and C.shape[1] == 3:
            # a quadratic's least residual is its vertex, in closed form as the step
            # program takes it (squaring the coefficients would overflow first)
            rows = np.flatnonzero(missing & (np.abs(C[:, 0]) > 0))
            value = -C[rows, 1] / (2 * C[rows, 0])
            ok = np.isfinite(value)
            u[rows[ok]] = value[ok]
            found[rows[ok]] = True
            degraded[rows[ok]] = True
        elif missing.any():
            value, ok = least_residual_point(C[missing], previous[missing])
            rows = np.flatnonzero(missing)
            u[rows[ok]] = value[ok]
            found[rows[ok]] = True
            degraded[rows[ok]] = True
    return u, found, degraded


def _predicted_margin(kernels, X, U, dt, steps: int = 10):
    """Vectorised lookahead score before its rounding (nominal model, one held period)."""
    h = (1 / steps) * dt          # as the step program prints dt / steps
    sign = np.copysign(1.0, kernels.det_q(*X.T)[0])
    worst = np.full(len(X), np.inf)
    with np.errstate(all="ignore"):   # a candidate that blows up scores -inf, no warning
        for _ in range(steps):
            X = _rk4(kernels.nominal_rhs, X, U, h, [])
            margins = ([np.stack(kernels.domain_nominal(*X.T))] if kernels.domain_nominal
                       else [])
            margins.append((sign * kernels.det_q(*X.T)[0])[None])
            worst = np.minimum(worst, np.min(np.concatenate(margins), axis=0))
    return np.where(np.isfinite(worst), worst, -np.inf)


def _newton(residual, X, H, v, dt, previous):
    """Vectorised safeguarded Newton, the twin of the step program's
    (:func:`flatinput.program.compensation.candidates`) until this engine retires."""
    S = len(X)
    w = previous.copy()
    done = np.zeros(S, dtype=bool)
    alive = np.ones(S, dtype=bool)
    steps = np.full(S, dt)
    g, dg = residual(*X.T, w, *H.T, steps)
    g = g - v
    for _ in range(60):
        done |= alive & (np.abs(g) <= 1e-12 * (1 + np.abs(v)))
        alive &= ~done & (dg != 0) & np.isfinite(dg) & np.isfinite(g)
        if not alive.any():
            break
        step = np.where(alive, g / np.where(dg == 0, 1, dg), 0.0)
        accepted = np.zeros(S, dtype=bool)
        trial, g_new, dg_new = w.copy(), g.copy(), dg.copy()
        for _ in range(30):
            todo = alive & ~accepted
            if not todo.any():
                break
            candidate = w - step
            gc, dgc = residual(*X.T, candidate, *H.T, steps)
            gc = gc - v
            better = todo & (np.abs(gc) < np.abs(g))
            trial[better], g_new[better], dg_new[better] = candidate[better], gc[better], dgc[better]
            accepted |= better
            step = np.where(todo & ~better, step / 2, step)
        alive &= accepted
        w = np.where(accepted, trial, w)
        g, dg = np.where(accepted, g_new, g), np.where(accepted, dg_new, dg)
    return np.where(done, w, np.nan), done, np.zeros(S, dtype=bool)


class _Accumulator:
    """Online per-scenario metrics, with the row semantics of simulate()."""

    def __init__(self, S, settle):
        self.settle = settle
        self.sums = MetricSums.start(S)
        self.sums.degraded = np.zeros(S, dtype=int)
        self.done = np.zeros(S, dtype=bool)

    def note_input(self, rows, u, previous, dt):
        s = self.sums
        s.max_du[rows] = np.maximum(s.max_du[rows], np.abs(u - previous) / dt)

    def row(self, rows, X, u, t, kernels, errors) -> np.ndarray:
        """Account one row per run in ``rows`` (state X, input u, time t); returns |y* - y|."""
        if len(rows) == 0:
            return np.empty(0)
        s = self.sums
        e, r = _errors_at(errors, X, rows, t)
        s.ref_min[rows] = np.minimum(s.ref_min[rows], r)
        s.ref_max[rows] = np.maximum(s.ref_max[rows], r)
        s.max_error[rows] = np.maximum(s.max_error[rows], e)
        if np.any(t == 0):                  # the first row of some runs
            s.initial_error[rows] = np.where(t == 0, e, s.initial_error[rows])
        s.sum_sq[rows] += e**2
        s.count[rows] += 1
        settled = t >= self.settle - 1e-12
        r = rows[settled]
        s.max_settled[r] = np.maximum(s.max_settled[r], e[settled])
        s.sum_sq_settled[r] += e[settled] ** 2
        s.count_settled[r] += 1
        s.max_abs_u[rows] = np.maximum(s.max_abs_u[rows], np.abs(u))
        b, *grad = kernels.rd(*X.T, u)
        norm = np.sqrt(sum(g * g for g in grad))
        with np.errstate(all="ignore"):
            distance = np.where(norm == 0, np.where(b != 0, np.inf, 0.0), np.abs(b) / norm)
        distance = np.where(np.isfinite(b), distance, 0.0)
        s.min_distance[rows] = np.minimum(s.min_distance[rows], distance)
        det = np.abs(kernels.det_q(*X.T)[0])
        s.min_det[rows] = np.minimum(s.min_det[rows], np.where(np.isfinite(det), det, 0.0))
        return e

    def finish(self, rows, X, u, t, kernels, errors):
        """Account the final row of each run in ``rows`` (input ``u``) and close it."""
        if len(rows) == 0:
            return
        self.sums.final_error[rows] = self.row(rows, X, u, t, kernels, errors)
        self.sums.duration[rows] = t
        self.done[rows] = True


def _errors_at(errors, X, rows, t):
    """(|y* - y|, y*) for rows possibly at different times (grouped by time)."""
    out, ref = np.empty(len(rows)), np.empty(len(rows))
    for time in np.unique(t):
        sel = t == time
        out[sel], ref[sel] = errors(X[sel], rows[sel], time)
    return out, ref
