"""The sampled-data closed loop: continuous plant, zero-order hold, discrete controller.

:func:`simulate` integrates the plant with classical RK4 at step h (or a SciPy
integrator restarted at each sample) between controller samples of period dt,
and reports numerical trouble in the result's ``status`` with the time it
happened, in the manner of :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from .codegen import numba_available, simulate_compiled
from .design import as_design
from .errors import DesignError, ModelError
from .internal import reference_warnings
from .kernels import numeric_model, rk4_step
from .laws import CONTROLLERS, DEFAULT_COMPENSATOR, make_law, unsupported
from .loop import STATUSES, Status, gains_from_poles, noise_level, numbers_list
from .metrics import compute_metrics, timing_metrics
from .references import Transition, as_reference
from .results import SimulationResult
from .spec import LoopSpec

if TYPE_CHECKING:
    from .design import FlatInputDesign
    from .system import System

__all__ = ["simulate", "run_python", "default_run", "SimulationResult", "gains_from_poles",
           "STATUSES", "CONTROLLERS"]

_NUMERIC_ERRORS = (ValueError, ZeroDivisionError, OverflowError)


def simulate(design: "FlatInputDesign | System | str", reference, x0: Sequence[float], t_final: float,
             dt: float = 0.1, h: float = 0.01, controller: str = "feedback",
             compensator: str = DEFAULT_COMPENSATOR, gains: Sequence[float] | None = None,
             poles: Sequence[complex] | None = None, u_init: float | None = None,
             plant_parameters: Mapping[str, float] | None = None, noise=None,
             integrator: str = "rk4", stop_at_domain_exit: bool = True,
             divergence_bound: float = 1e6, settle_time: float | None = None,
             rtol: float = 1e-10, atol: float = 1e-12,
             baseline_poles: Sequence[complex] | None = None,
             engine: str = "python", tolerance=None,
             controller_options: Mapping | None = None) -> SimulationResult:
    """Simulate the sampled-data closed loop of a flat-input design.

    Parameters
    ----------
    design : FlatInputDesign, System or str
        The design (the controller uses its nominal parameters), or a model (a
        System, a built-in model's name, a model file) to design with its defaults.
    reference : Reference, str or float
        y*(t); an expression in ``t`` is differentiated symbolically.
    x0 : sequence of float
        Initial plant state.
    t_final : float
        End time.
    dt : float
        Controller period (zero-order hold on u).
    h : float
        Integrator step; ``dt / h`` must be an integer.  Samples are returned
        at every step.
    controller : str
        ``"feedback"`` (feedback linearisation with full state feedback) or
        ``"feedforward"`` (open loop, u_f* = Psi_uf(y*) through the prefilter)
        for the flat-input design; or a baseline of :mod:`flatinput.baselines`
        (``"static"``, ``"switched"``, ``"approximate"``, ``"linear"``), which
        ignore ``compensator`` and record u_f = 0.
    compensator : str
        Discrete compensator rule, a key of
        :data:`~flatinput.compensators.COMPENSATORS`: ``"paper"``, ``"exact"``,
        ``"strict"``, ``"secant"``, ``"lookahead"``, ``"implicit"`` or
        ``"implicit_lookahead"`` (the default, see
        :data:`~flatinput.compensators.DEFAULT_COMPENSATOR`).
    gains : sequence of float, optional
        lambda_0..lambda_{n-1} of v = y*_n + sum lambda_i (y*_i - y_i).
    poles : sequence of complex, optional
        Desired error-dynamics poles instead of ``gains`` (default: all at -1).
    u_init : float, optional
        u[-1] (and earlier history) of the compensator; default the model's
        ``operating_input`` (0 unless it declares one).
    plant_parameters : mapping, optional
        Parameter values of the simulated plant (model mismatch).
    noise : float or dict, optional
        Measurement noise on the state: a standard deviation, or
        ``{"std": s, "seed": k}`` (default seed 0).
    integrator : str
        ``"rk4"`` (fixed step) or a :func:`scipy.integrate.solve_ivp` method
        name (``"RK45"``, ``"DOP853"``, ``"LSODA"``, ...), restarted each sample.
    stop_at_domain_exit : bool
        Stop when the state leaves the design domain (default); if False,
        continue and report the first exit.
    divergence_bound : float
        A state component beyond this magnitude counts as divergence.
    settle_time : float, optional
        Start of the window for the settled error metrics (default t_final / 2).
    rtol, atol : float
        Tolerances of the SciPy integrators.
    baseline_poles : sequence of complex, optional
        Error-dynamics poles of a baseline controller (default all at -1).
    tolerance : float, (float, float) or Tolerance, optional
        What counts as tracking: the relative part, or (relative, floor); see
        :class:`~flatinput.metrics.Tolerance` (default 5 % of the reference's
        range, at least 1e-3).  Sets ``result.tracked``.
    controller_options : mapping, optional
        The controller's own options (``nmpc``: horizon, weights, margins, input
        bounds; see :data:`flatinput.nmpc.NMPC_OPTIONS`).
    engine : {"python", "numba"}
        ``"python"``: this function's loop, the reference simulator.
        ``"numba"``: the compiled kernel of :mod:`flatinput.codegen` (feedback
        with a compensator whose equation is polynomial in u[k], RK4, no noise,
        a reference given as an expression or a constant, a closed-form flat
        I/O form); the first call per reference shape compiles (seconds, then
        cached on disk; the reference's numbers are arguments), later calls
        take well under a millisecond.  Same results to about 1e-9.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ModelError
        On invalid options (x0 of wrong length, dt not a multiple of h, ...).
    DesignError
        If the compensator does not apply (e.g. ``paper`` with m != 1).

    Examples
    --------
    >>> from flatinput import design, load_model
    >>> d = design(load_model("pendulum"))
    >>> r = simulate(d, "0.3", [0.2, 0, 1.5707963], 20.0, gains=[2, 6, 4],
    ...              compensator="exact")
    >>> r.status, round(r.metrics["final_error"], 4)
    ('ok', 0.0)
    """
    design = as_design(design)
    if plant_parameters is not None and not isinstance(plant_parameters, Mapping):
        raise ModelError(f"plant_parameters must map parameter names to values, got "
                         f"{plant_parameters!r}"[:200], field="plant_parameters")
    spec = LoopSpec.make(design, t_final, dt, h, controller, compensator, gains, poles,
                         u_init, integrator, stop_at_domain_exit, divergence_bound,
                         settle_time, baseline_poles=baseline_poles, rtol=rtol, atol=atol,
                         tolerance=tolerance, controller_options=controller_options)
    x0 = numbers_list(x0, "x0")
    if len(x0) != design.n:
        raise ModelError(f"x0 has {len(x0)} values for {design.n} states", field="x0")
    reference = as_reference(reference).require(design.n)
    noise_std, rng = _noise(noise)
    if engine == "numba":
        reason = (unsupported("numba", controller, compensator, noise_std > 0, integrator)
                  or (None if design.io_flat is not None else
                      "the compiled single run records u_f from a closed-form flat I/O form")
                  or (None if numba_available() else
                      "numba, which is not installed here (it comes with flatinput: pip install "
                      "numba); engine='python' runs without it"))
        if reason:
            raise ModelError(f"engine='numba' needs what the compiled kernel covers: {reason}",
                             field="engine")
        result = simulate_compiled(spec, reference, x0, plant_parameters)
    elif engine == "python":
        result = run_python(spec, reference, x0, plant_parameters, noise_std, rng)
    else:
        raise ModelError(f"unknown engine {engine!r} (python or numba)", field="engine")
    result.warnings.extend(reference_warnings(design, reference, spec.t_final, spec.dt, x0))
    return result


def run_python(spec: LoopSpec, reference, x0: Sequence[float],
               plant_parameters: Mapping[str, float] | None = None, noise_std: float = 0.0,
               rng=None) -> SimulationResult:
    """The reference simulator: the loop of ``spec`` from ``x0``, one Python step at a time.

    ``reference`` is a :class:`~flatinput.references.Reference`; ``rng`` draws the
    measurement noise of standard deviation ``noise_std``.
    """
    design = spec.design
    n = design.n
    model = numeric_model(design, plant_parameters)
    step_plant = _rk4_interval if spec.integrator == "rk4" else _scipy_interval
    samples, substeps, h, dt = spec.samples, spec.substeps, spec.h, spec.dt
    bound, rtol, atol, integrator = spec.divergence_bound, spec.rtol, spec.atol, spec.integrator
    law = make_law(spec, model, x0)
    if law.previews_reference:
        law.preview(reference)
    step_times: list[float] = []
    rows = samples * substeps + 1
    t = np.arange(rows) * h
    xs = np.empty((rows, n))
    us = np.empty(rows)
    ufs = np.empty(rows)
    xs[0] = x0
    status, status_time, message = Status.OK, None, ""
    # The flat input needs det Q != 0: laws that use it stop where its sign changes.
    # The baselines (NMPC included) act on the plant alone, bounded by the model's domain.
    watch_det = law.uses_compensator
    det_sign = (_sign(model.det_q(*x0)[0]) if _finite_call(model.det_q, x0) else 0) \
        if watch_det else None
    inside_steps = 0
    degraded = 0
    sample_inputs = [spec.u_init]
    undefined_flat = []          # sample times where u_f could not be recorded
    last = 0
    first_exit = None
    if not model.in_domain(x0) or det_sign == 0:
        status, status_time, message = Status.LEFT_DOMAIN, 0.0, "x0 is outside the design domain"
        first_exit = 0.0
        if spec.stop_at_domain_exit:
            samples = 0
    for k in range(samples):
        i0 = k * substeps
        tk = t[i0]
        x = xs[i0].tolist()
        ref = reference.derivatives(tk, n)
        if law.uses_measurement and noise_std > 0:
            x = list(x + rng.normal(0, noise_std, n))
        started = time.perf_counter()
        try:
            step, u_f = law.step(tk, x, ref)
        except (*_NUMERIC_ERRORS, DesignError) as exc:
            status, status_time, message = Status.SINGULAR, tk, f"controller undefined: {exc}"
            break
        finally:
            step_times.append(time.perf_counter() - started)
        if not step.ok:
            status, status_time, message = Status.SINGULAR, tk, step.message
            break
        degraded += step.degraded
        u = step.u
        sample_inputs.append(u)
        us[i0:i0 + substeps] = u
        ufs[i0:i0 + substeps] = u_f if math.isfinite(u_f) else 0.0
        if not math.isfinite(u_f):
            undefined_flat.append(float(tk))
        trouble = step_plant(model, xs, i0, substeps, h, u, bound, rtol, atol, integrator)
        end = i0 + substeps if trouble is None else trouble[0]
        stop_index = None
        for i in range(i0 + 1, end + 1):
            here = xs[i].tolist()
            inside = model.in_domain(here) and (not watch_det or _det_ok(model, here, det_sign))
            inside_steps += inside
            if not inside and first_exit is None:
                first_exit = float(t[i])
                status, status_time = Status.LEFT_DOMAIN, first_exit
                message = _exit_message(model, here, det_sign, t[i])
                if spec.stop_at_domain_exit:
                    stop_index = i
                    break
        last = end if stop_index is None else stop_index
        if stop_index is not None:
            break
        if trouble is not None:
            status, status_time, message = Status.DIVERGED, float(t[trouble[0] + 1]), trouble[1]
            break
    # The last row holds no new input: repeat the one held before it.
    us[last] = us[last - 1] if last else spec.u_init
    ufs[last] = ufs[last - 1] if last else 0.0
    t, xs, us, ufs = t[: last + 1], xs[: last + 1], us[: last + 1], ufs[: last + 1]
    y = np.array([model.plant_output(*row)[0] for row in xs])
    y_ref = np.array([reference.derivatives(tt, 0)[0] for tt in t])
    result = SimulationResult(t, xs, us, ufs, y, y_ref, y_ref - y, status.label,
                              None if status == Status.OK else status_time,
                              message or "the run completed")
    result.settings = spec.settings(x0, reference, model.plant_parameters, noise_std)
    result.metrics = compute_metrics(result, model, sample_inputs, dt, spec.settle_time,
                                     inside_steps * h, degraded)
    result.metrics.update(timing_metrics(step_times, dt, law.failures))
    result.tracked = spec.verdict(result.status, result.metrics)
    if undefined_flat:
        result.warnings.append(
            f"the flat input u_f is undefined (p_f = 0 or no numeric phi^-1) at "
            f"{len(undefined_flat)} of {len(sample_inputs) - 1} samples, first at "
            f"t = {undefined_flat[0]:.6g}; it is recorded as 0 there")
    return result


def default_run(d) -> SimulationResult:
    """A representative closed-loop run for reports.

    From the model's initial state (zeros if it has none), a smooth
    rest-to-rest transition of the output by 0.2 over t = 1..6 s, feedback
    with the ``exact`` compensator, poles at -1, dt = 0.1, h = 0.01, 20 s.
    """
    system = d.system
    x0 = list(system.initial_state or [0.0] * d.n)
    y0 = float(numeric_model(d).plant_output(*x0)[0])
    reference = Transition(y0, y0 + 0.2, t0=1.0, duration=5.0, smoothness=d.n)
    return simulate(d, reference, x0, 20.0, compensator="exact")


def _rk4_interval(model, xs, i0, substeps, h, u, bound, rtol, atol, integrator):
    """Fill xs[i0+1 : i0+substeps+1] by RK4; return (index, message) on divergence."""
    f = model.plant_rhs
    x = xs[i0].tolist()
    for i in range(i0, i0 + substeps):
        try:
            x = rk4_step(f, x, u, h)
        except _NUMERIC_ERRORS as exc:
            return i, f"plant right-hand side undefined ({exc})"
        if not all(math.isfinite(v) and abs(v) <= bound for v in x):
            return i, f"state left |x| <= {bound:g} or became non-finite"
        xs[i + 1] = x
    return None


def _scipy_interval(model, xs, i0, substeps, h, u, bound, rtol, atol, integrator):
    """Same as _rk4_interval with solve_ivp, restarted at each sample."""
    from scipy.integrate import solve_ivp

    def rhs(_, x):
        return model.plant_rhs(*x, u)

    times = np.arange(1, substeps + 1) * h
    try:
        solution = solve_ivp(rhs, (0.0, substeps * h), xs[i0], method=integrator,
                             t_eval=times, rtol=rtol, atol=atol)
    except _NUMERIC_ERRORS as exc:
        return i0, f"plant right-hand side undefined ({exc})"
    except ValueError as exc:  # pragma: no cover - unknown method name
        raise ModelError(str(exc), field="integrator") from None
    values = solution.y.T
    for j, row in enumerate(values):
        if not np.all(np.isfinite(row)) or np.max(np.abs(row)) > bound:
            return i0 + j, f"state left |x| <= {bound:g} or became non-finite"
        xs[i0 + 1 + j] = row
    if len(values) < substeps:
        return i0 + len(values), f"integrator failed: {solution.message}"
    return None


def _noise(noise):
    if noise is None or noise == 0:
        return 0.0, None
    if isinstance(noise, Mapping):
        std, seed = noise_level(noise.get("std", 0.0)), int(noise.get("seed", 0))
    else:
        std, seed = noise_level(noise), 0
    return std, np.random.default_rng(seed)


def _sign(value: float) -> int:
    return 0 if value == 0 or not math.isfinite(value) else (1 if value > 0 else -1)


def _finite_call(function, x) -> bool:
    try:
        return all(math.isfinite(v) for v in function(*x))
    except _NUMERIC_ERRORS:
        return False


def _det_ok(model, x, sign) -> bool:
    try:
        return _sign(model.det_q(*x)[0]) == sign
    except _NUMERIC_ERRORS:
        return False


def _exit_message(model, x, sign, time) -> str:
    if not model.in_domain(x):
        return f"the state left the design domain at t = {time:.6g}"
    return f"det Q changed sign (observability lost) at t = {time:.6g}"
