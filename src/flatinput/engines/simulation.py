"""The sampled-data closed loop: continuous plant, zero-order hold, discrete controller.

:func:`simulate` integrates the plant with classical RK4 at step h (or a SciPy integrator
restarted at each sample) between controller samples of period dt, and reports numerical
trouble in the result's ``status`` with the time it happened, as :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from typing import Mapping, Sequence

import numpy as np

from .codegen import numba_available, simulate_compiled
from .holds import loop_warnings
from ..symbolic.design import FlatInputDesign, as_design
from ..errors import DesignError, OptionError
from ..symbolic.kernels import numeric_model
from ..laws.registry import (CONTROLLERS, DEFAULT_COMPENSATOR, DEFAULT_CONTROLLER, make_law,
                              needs_flat_input, unsupported)
from ..laws.sensing import loop_inputs, parse_noise, python_sensing
from ..program.loop import STATUSES, gains_from_poles, numbers_list
from ..results.metrics import METRIC_NAMES, timing_metrics
from ..program import python_functions, rk4_function
from ..program.actuator import actuator
from ..program.prediction import signum
from ..program.closed_loop import run
from ..program.records import Record, settings_of
from ..program.compensation import DEGRADED, NO_ROOT, OK
from ..program.observer import LoopSensing
from .references import Transition, as_reference
from ..results.run import SimulationResult
from ..laws.spec import LoopSpec
from ..model.system import System

__all__ = ["simulate", "run_python", "default_run", "SimulationResult", "gains_from_poles",
           "STATUSES", "CONTROLLERS"]

_NUMERIC_ERRORS = (ValueError, ZeroDivisionError, OverflowError)


def simulate(design: "FlatInputDesign | System | str", reference, x0: Sequence[float], t_final: float,
             dt: float = 0.1, h: float = 0.01, controller: str = DEFAULT_CONTROLLER,
             compensator: str = DEFAULT_COMPENSATOR, gains: Sequence[float] | None = None,
             poles: Sequence[complex] | None = None, u_init: float | None = None,
             plant_parameters: Mapping[str, float] | None = None, noise=None,
             integrator: str = "rk4", stop_at_domain_exit: bool = True,
             divergence_bound: float = 1e6, settle_time: float | None = None,
             rtol: float = 1e-10, atol: float = 1e-12,
             baseline_poles: Sequence[complex] | None = None,
             engine: str = "python", tolerance=None,
             controller_options: Mapping | None = None, u_min: float | None = None,
             u_max: float | None = None, du_max: float | None = None,
             measured: Sequence[str] | None = None, observer: str | None = None,
             observer_options: Mapping | None = None) -> SimulationResult:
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
        A key of :data:`~flatinput.laws.registry.CONTROLLERS`: ``"sampled"`` (u[k] by
        what holding it does), ``"predictive"``, ``"feedback"`` (the demand at t_k),
        ``"shaped"``, ``"feedforward"``, a baseline (these record u_f = 0), ``"nmpc"``,
        ...; or ``"auto"``, the default, which the design chooses
        (:func:`~flatinput.laws.registry.default_controller`; the run's
        ``settings["controller"]`` says which ran).
    compensator : str
        Discrete compensator rule, a key of
        :data:`~flatinput.laws.compensators.COMPENSATORS`: ``"paper"``, ``"exact"``,
        ``"strict"``, ``"secant"``, ``"lookahead"``, ``"implicit"`` or
        ``"implicit_lookahead"`` (the default, see
        :data:`~flatinput.laws.compensators.DEFAULT_COMPENSATOR`).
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
        Measurement noise on what the controller measures: a standard deviation,
        or ``{"std": s, "seed": k}`` (default seed 0), ``s`` a number or a mapping
        from measured channels to numbers (``{"y": 1e-3}``); each channel gets its
        own N(0, s^2) error at every sample, drawn by the step program
        (:mod:`flatinput.program.noise`): the same draws on both engines.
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
        :class:`~flatinput.results.metrics.Tolerance` (default 5 % of the reference's
        range, at least 1e-3).  Sets ``result.tracked``.
    controller_options : mapping, optional
        The controller's own options (``nmpc``: horizon, weights, margins, input
        bounds; see :data:`flatinput.laws.nmpc.NMPC_OPTIONS`).
    u_min, u_max, du_max : float, optional
        The actuator's limits (default the model's ``u_min``, ``u_max``, ``du_max``,
        else none): every law's u[k] is taken within du_max dt of u[k-1], then
        within [u_min, u_max], and the law keeps the applied input (its compensator
        history too: no wind-up); ``metrics["time_at_limit"]`` says how long a
        limit held the input.
    measured : sequence of str, optional
        What is measured (expressions in states and parameters, ``y`` for the
        output; default the model's ``measured`` field, else the whole state).
    observer : {"none", "ekf", "highgain"}, optional
        The law reads an extended Kalman filter's estimate of the state from the
        measured channels and applied inputs, or a high-gain observer's from y alone
        (:mod:`flatinput.program.observer`); needed where not all the state is measured.
    observer_options : mapping, optional
        Its options (:data:`flatinput.laws.sensing.OBSERVER_OPTIONS`).
    engine : {"python", "numba"}
        ``"python"``: this function's loop, the reference simulator.
        ``"numba"``: the compiled kernel of :mod:`flatinput.engines.codegen` (the
        flat-input laws with any compensator, RK4, a reference as an expression or
        a constant, a closed-form flat I/O form); the first call per reference compiles
        (seconds, then cached on disk), later calls take well under a millisecond.
        Same results to about 1e-9.

    Returns
    -------
    SimulationResult

    Raises
    ------
    OptionError
        On invalid options (x0 of wrong length, dt not a multiple of h, ...).
    DesignError
        If the compensator does not apply (e.g. ``paper`` with m != 1).

    Examples
    --------
    >>> from flatinput import design, load_model
    >>> d = design(load_model("pendulum"))
    >>> r = simulate(d, "0.3", [0.2, 0, 1.5707963], 20.0, gains=[2, 6, 4])
    >>> r.settings["controller"], r.status, round(r.metrics["final_error"], 4)
    ('predictive', 'ok', 0.0)
    """
    design = as_design(design, needs_flat_input(controller))
    if plant_parameters is not None and not isinstance(plant_parameters, Mapping):
        raise OptionError(f"plant_parameters must map parameter names to values, got "
                         f"{plant_parameters!r}"[:200], field="plant_parameters")
    spec = LoopSpec.make(design, t_final, dt, h, controller, compensator, gains, poles,
                         u_init, integrator, stop_at_domain_exit, divergence_bound,
                         settle_time, baseline_poles=baseline_poles, rtol=rtol, atol=atol,
                         tolerance=tolerance, controller_options=controller_options,
                         u_min=u_min, u_max=u_max, du_max=du_max, measured=measured,
                         observer=observer, observer_options=observer_options)
    x0 = numbers_list(x0, "x0")
    if len(x0) != design.n:
        raise OptionError(f"x0 has {len(x0)} values for {design.n} states", field="x0")
    reference = as_reference(reference).require(design.n)
    noise_std, noise_seed = parse_noise(noise)
    if engine == "numba":
        reason = (unsupported("numba", spec.controller, compensator, integrator)
                  or CONTROLLERS[spec.controller].design_reason(design, "numba")
                  or (None if design.io_flat is not None else
                      "the compiled single run records u_f from a closed-form flat I/O form")
                  or (None if numba_available() else "numba, which is not installed here (it "
                      "comes with flatinput: pip install numba); engine='python' runs without it"))
        if reason:
            raise OptionError(f"engine='numba' needs what the compiled kernel covers: {reason}",
                             field="engine")
        result = simulate_compiled(spec, reference, x0, plant_parameters, noise_std, noise_seed)
    elif engine == "python":
        result = run_python(spec, reference, x0, plant_parameters, noise_std, noise_seed)
    else:
        raise OptionError(f"unknown engine {engine!r} (python or numba)", field="engine")
    result.warnings += loop_warnings(spec, reference, x0, result, run_python)
    return result


def run_python(spec: LoopSpec, reference, x0: Sequence[float],
               plant_parameters: Mapping[str, float] | None = None, noise_std: float = 0.0,
               noise_seed: int = 0) -> SimulationResult:
    """The reference simulator: the loop of ``spec`` from ``x0``, in Python.

    It runs the step program's closed loop (:mod:`flatinput.program.closed_loop`),
    the loop the compiled kernel runs, with the law's own step as its controller:
    any law, NMPC included, and any integrator.  ``reference`` is a
    :class:`~flatinput.engines.references.Reference`; the measurement noise of standard
    deviation ``noise_std`` is the step program's (:mod:`flatinput.program.noise`),
    drawn from ``noise_seed``, so the compiled kernel draws the same.
    """
    design = spec.design
    model = numeric_model(design, plant_parameters)
    law = make_law(spec, model, x0)
    if law.previews_reference:
        law.preview(reference)
    controller = _Controller(law, reference, design.n)
    plant = (_RK4Plant(model) if spec.integrator == "rk4" else
             _ScipyPlant(model, spec.substeps, spec.rtol, spec.atol, spec.integrator))
    namespace = _model_functions(model, reference, x0)
    namespace.update(control=controller, rk4_plant=plant, applied=law.applied)
    inputs = loop_inputs(spec, noise_std, [noise_seed])
    if inputs:
        namespace.update(python_sensing(spec, model))
    loop = python_functions(_reference_loop(design.n, len(design.system.domain),
                                            law.uses_compensator, bool(inputs),
                                            spec.measured and len(spec.measured),
                                            *(spec.sensing[key] for key in (
                                                "observer", "constant", "predicted"))),
                            namespace)["run_record"]
    record = Record(spec.samples * spec.substeps + 1, design.n)
    with np.errstate(all="ignore"):     # an overflow is inf, which the checks report
        raw = loop(np.zeros((1, 0)), np.zeros((1, 0)), np.zeros(0), settings_of(spec),
                   *inputs, *record.arrays())[0]
    status, when, metrics, rows = Record.outcome(raw, spec.h)
    message = {"ok": "the run completed", "singular": controller.message,
               "diverged": plant.message or f"state left |x| <= {spec.divergence_bound:g} "
                                            "or became non-finite"}.get(status, status)
    if status == "left_domain" and when is not None:
        message = _exit_message(model, record.xs[int(round(when / spec.h))],
                                law.uses_compensator, when)
    t = np.arange(rows) * spec.h
    xs, us, ufs, y, y_ref = (a[:rows] for a in (record.xs, record.us, record.ufs, record.ys,
                                                record.yr))
    result = SimulationResult(t, xs, us, ufs, y, y_ref, y_ref - y, status, when, message)
    result.settings = spec.settings(x0, reference, model.plant_parameters, noise_std)
    result.metrics = {**metrics, **timing_metrics(controller.times, spec.dt, law.failures)}
    result.tracked = spec.verdict(result.status, result.metrics)
    if controller.undefined_flat:
        result.warnings.append(
            f"the flat input u_f is undefined (p_f = 0 or no numeric phi^-1) at "
            f"{len(controller.undefined_flat)} of {len(controller.times)} samples, first at "
            f"t = {controller.undefined_flat[0]:.6g}; it is recorded as 0 there")
    return result


@lru_cache(maxsize=None)
def _reference_loop(n: int, margins: int, watch_det: bool, noisy: bool, channels: int | None,
                    observer: str | None, constant, predicted) -> tuple:
    """The closed loop with a called controller (its tree, built once per shape)."""
    sensing = dict(channels=channels or None, observer=observer, constant=constant,
                   predicted=predicted)
    loop = run(n, 0, 0, margins, 0, 0, frozenset(METRIC_NAMES), watch_det, record=True,
               control="call", watch_det=watch_det, noisy=noisy, sensing=sensing)
    sense = LoopSensing(n, 0, channels or None, noisy, observer, constant is not None)
    return (*loop, signum(), actuator(), *sense.functions())


def _model_functions(model, reference, x0) -> dict:
    """The model functions the loop calls, NaN where a model expression is undefined
    (as in the compiled kernel, whose checks then report it)."""
    return {"initial_state": lambda: tuple(float(v) for v in x0),
            "reference_value": reference,
            "output": _nan_on_error(lambda *x: model.plant_output(*x)[0], math.nan),
            "margins": _nan_on_error(model.domain_margins, (math.nan,) * len(
                model.design.system.domain)),
            "det_q": _nan_on_error(lambda *x: model.det_q(*x)[0], math.nan),
            "rd": _nan_on_error(model.rd_coefficient, (math.nan,) * (model.n + 2))}


def _nan_on_error(function, undefined):
    def guarded(*args):
        try:
            return function(*args)
        except _NUMERIC_ERRORS:
            return undefined
    return guarded


class _Controller:
    """``control(t, x..) -> (u, flag, u_f)``: the law's step for the loop (``x`` as the
    loop measured it), with the step times and what went wrong kept."""

    def __init__(self, law, reference, n: int):
        self.law, self.reference, self.n = law, reference, n
        self.times: list[float] = []
        self.undefined_flat: list[float] = []      # sample times where u_f is not recorded
        self.message = ""

    def __call__(self, t, *seen):
        ref = self.reference.derivatives(t, self.n)
        x, constant = seen[:self.n], seen[self.n:]     # (the filter's model constant)
        self.law.model_constant = constant[0] if constant else None
        started = time.perf_counter()
        try:
            step, u_f = self.law.step(t, list(x), ref)
        except (*_NUMERIC_ERRORS, DesignError) as exc:
            self.message = f"controller undefined: {exc}"
            return math.nan, NO_ROOT, math.nan
        finally:
            self.times.append(time.perf_counter() - started)
        if not step.ok:
            self.message = step.message
            return math.nan, NO_ROOT, math.nan
        if not math.isfinite(u_f):
            self.undefined_flat.append(float(t))
        return step.u, DEGRADED if step.degraded else OK, u_f


class _RK4Plant:
    """``rk4_plant(x.., u, h)``: the step program's RK4 step of the plant; NaN (which
    the loop reports as divergence) where the right-hand side is undefined."""

    def __init__(self, model):
        self.rhs, self.step, self.n = model.plant_rhs, rk4_function(model.n), model.n
        self.message = ""

    def __call__(self, *args):
        try:
            return self.step(self.rhs, *args)
        except _NUMERIC_ERRORS as exc:
            self.message = f"plant right-hand side undefined ({exc})"
            return (math.nan,) * self.n


class _ScipyPlant:
    """``rk4_plant(x.., u, h)`` by :func:`scipy.integrate.solve_ivp`, restarted at each
    sample: the first step of a period integrates the whole period (the rows at
    every h), the others read it."""

    def __init__(self, model, substeps: int, rtol: float, atol: float, method: str):
        self.model, self.substeps, self.rtol, self.atol = model, substeps, rtol, atol
        self.rows: list[tuple] = []          # the period's states at every h, still to read
        self.next: tuple | None = None          # (the row, u) the next call continues from
        self.method, self.message = method, ""

    def __call__(self, *args):
        *x, u, h = args
        if self.next is not None and self.rows and (tuple(x), u) == self.next:
            row = self.rows.pop(0)
        else:
            self.rows = self._period(x, u, h)
            row = self.rows.pop(0) if self.rows else (math.nan,) * len(x)
        self.next = (row, u)
        return row

    def _period(self, x, u, h) -> list:
        from scipy.integrate import solve_ivp
        try:
            solution = solve_ivp(lambda _, z: self.model.plant_rhs(*z, u),
                                 (0.0, self.substeps * h), x, method=self.method,
                                 t_eval=np.arange(1, self.substeps + 1) * h, rtol=self.rtol,
                                 atol=self.atol)
        except _NUMERIC_ERRORS as exc:
            self.message = f"plant right-hand side undefined ({exc})"
            return []
        except ValueError as exc:  # pragma: no cover - unknown method name
            raise OptionError(str(exc), field="integrator") from None
        rows = [tuple(float(v) for v in row) for row in solution.y.T]
        if len(rows) < self.substeps:
            self.message = f"integrator failed: {solution.message}"
            rows.append((math.nan,) * len(x))
        return rows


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


def _exit_message(model, x, watch_det: bool, time) -> str:
    """Why the loop stopped at ``x``: outside the domain, or on det Q = 0 (or its sign)."""
    if not model.in_domain(x):
        return ("x0 is outside the design domain" if time == 0 else
                f"the state left the design domain at t = {time:.6g}")
    if time == 0:
        return "x0 lies on det Q = 0, where the drift is not observable (the law needs det Q != 0)"
    return f"det Q changed sign (observability lost) at t = {time:.6g}"
