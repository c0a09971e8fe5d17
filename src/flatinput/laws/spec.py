"""One description of the sampled-data closed loop, shared by every engine.

A :class:`LoopSpec` holds what a run is made of (design, controller,
compensator, gains, periods, integrator, checks, metrics), validated once by
:meth:`LoopSpec.make`.  The reference simulator (:mod:`flatinput.engines.simulation`)
and the compiled kernel (:mod:`flatinput.engines.codegen`) both take it instead of long
parameter lists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Mapping, Sequence

from ..errors import DesignError, OptionError
from .registry import (CONTROLLERS, DEFAULT_COMPENSATOR, DEFAULT_CONTROLLER, check_law,
                       needs_flat_input, resolve_controller)
from .sensing import check_sensing, estimated_constant
from ..program.loop import metric_selection, number, positive, resolve_gains, steps_per_period
from ..results.metrics import METRIC_NAMES, Tolerance
from ..program.layout import MAX_STEPS

if TYPE_CHECKING:
    from ..symbolic.design import FlatInputDesign

__all__ = ["LoopSpec", "actuator_limits", "as_tolerance", "INTEGRATORS", "MAX_STEPS"]

#: Plant integrators: fixed-step RK4, or a :func:`scipy.integrate.solve_ivp` method.
INTEGRATORS = ("rk4", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")



@dataclass(frozen=True)
class LoopSpec:
    """What one sampled-data closed loop is made of, validated once.

    Build it with :meth:`LoopSpec.make`; engines take it instead of long
    parameter lists.  The initial state, the reference values and the plant
    parameters of a scenario are not part of it: they vary across a sweep.

    Attributes
    ----------
    design : FlatInputDesign
    t_final, dt, h : float
        End time, controller period (zero-order hold), integrator step.
    controller, compensator : str
        Names of the control law (``"auto"`` resolved: see
        :func:`~flatinput.laws.registry.default_controller`) and of the discrete
        compensator.
    gains : tuple of float
        lambda_0..lambda_{n-1} of the error dynamics.
    u_init : float
        u[-1] and earlier history of the compensator (default: the model's
        operating input, 0 unless it declares one).
    integrator : str
        ``"rk4"`` or a :func:`scipy.integrate.solve_ivp` method.
    stop_at_domain_exit : bool
    divergence_bound : float
    settle_time : float
        Start of the window of the settled-error metrics.
    tolerance : Tolerance
        What counts as tracking (see :class:`~flatinput.results.metrics.Tolerance`).
    metrics : tuple of str
        The metrics to measure, in :data:`~flatinput.results.metrics.METRIC_NAMES` order.
    baseline_poles : tuple or None
        Error-dynamics poles of a baseline controller.
    rtol, atol : float
        Tolerances of the SciPy integrators.
    controller_options : tuple of (str, value)
        The controller's own options with their defaults filled in (``nmpc``:
        :data:`~flatinput.laws.nmpc.NMPC_OPTIONS`); empty for the others.
    u_min, u_max, du_max : float
        The actuator's limits (infinite: none).
    measured : tuple of str or None
        The measured channels (:mod:`flatinput.laws.sensing`); None: the whole state.
    observer : str
        ``none`` (the law reads the measured state) or ``ekf``.
    observer_options : tuple of (str, value)
        The observer's options with their defaults filled in.
    """

    design: FlatInputDesign = field(repr=False, compare=False)
    t_final: float
    dt: float
    h: float
    controller: str
    compensator: str
    gains: tuple
    u_init: float
    integrator: str = "rk4"
    stop_at_domain_exit: bool = True
    divergence_bound: float = 1e6
    settle_time: float = 0.0
    metrics: tuple = METRIC_NAMES
    baseline_poles: tuple | None = None
    rtol: float = 1e-10
    atol: float = 1e-12
    tolerance: Tolerance = Tolerance()
    controller_options: tuple = ()
    u_min: float = -math.inf
    u_max: float = math.inf
    du_max: float = math.inf
    measured: tuple | None = None
    observer: str = "none"
    observer_options: tuple = ()

    @classmethod
    def make(cls, design, t_final: float = 20.0, dt: float = 0.1, h: float = 0.01,
             controller: str = DEFAULT_CONTROLLER, compensator: str = DEFAULT_COMPENSATOR,
             gains: Sequence[float] | None = None, poles: Sequence[complex] | None = None,
             u_init: float | None = None, integrator: str = "rk4",
             stop_at_domain_exit: bool = True,
             divergence_bound: float = 1e6, settle_time: float | None = None,
             metrics: Sequence[str] | None = None,
             baseline_poles: Sequence[complex] | None = None,
             rtol: float = 1e-10, atol: float = 1e-12,
             tolerance=None, controller_options: Mapping | None = None,
             u_min: float | None = None, u_max: float | None = None,
             du_max: float | None = None, measured: Sequence[str] | None = None,
             observer: str | None = None,
             observer_options: Mapping | None = None) -> "LoopSpec":
        """Check the options and build the specification.

        Raises
        ------
        OptionError
            Naming the option: non-positive or non-finite times, ``dt`` not a
            multiple of ``h``, ``t_final`` not a multiple of ``dt``, gains of
            the wrong length, an unknown controller, compensator or metric.
        """
        t_final, dt, h = positive(t_final, "t_final"), positive(dt, "dt"), positive(h, "h")
        steps = steps_per_period(dt, h)
        samples = round(t_final / dt)
        if samples < 1 or abs(samples * dt - t_final) > 1e-9 * t_final:
            raise OptionError(f"t_final = {t_final} is not a multiple of dt = {dt}",
                             field="t_final")
        if steps * samples > MAX_STEPS:
            raise OptionError(f"{steps * samples:.3g} integrator steps per run (t_final / h); "
                             f"at most {MAX_STEPS:.0e}: shorten t_final or enlarge h",
                             field="t_final")
        gains_chosen = resolve_gains(design.n, gains, poles)
        check_law(controller, compensator)
        problem = design.flat_input_problem
        if problem and needs_flat_input(controller):
            free = ", ".join(k for k, law in CONTROLLERS.items() if not law.needs_flat_input)
            law = ("default controller (auto: sampled, predictive or feedback)"
                   if controller == DEFAULT_CONTROLLER else f"{controller} controller")
            raise DesignError(f"{problem}. The {law} needs a flat input; these do not: {free}")
        if integrator not in INTEGRATORS:
            raise OptionError(f"unknown integrator {integrator!r} (choose from "
                             f"{', '.join(INTEGRATORS)})", field="integrator")
        # u[-1] defaults to the model's operating input (0 unless it declares one)
        u_init = (float(design.system.operating_value) if u_init is None else
                  number(u_init, "u_init"))
        bound = number(divergence_bound, "divergence_bound", finite=False)
        if not bound > 0:
            raise OptionError(f"divergence_bound must be positive, got {bound}",
                             field="divergence_bound")
        settle = t_final / 2 if settle_time is None else number(settle_time, "settle_time")
        if not 0 <= settle <= t_final:
            raise OptionError(f"settle_time must lie in [0, t_final = {t_final:g}], got "
                             f"{settle:g}", field="settle_time")
        try:        # a mapping, or (name, value) pairs as a frozen sweep holds them
            if isinstance(controller_options, (str, bytes)):
                raise TypeError
            given = dict(controller_options or {})
        except (TypeError, ValueError):
            raise OptionError(f"controller_options must be a mapping of option names to "
                             f"values, got {controller_options!r}"[:200],
                             field="controller_options") from None
        controller = resolve_controller(controller, design, gains_chosen, given)
        options = CONTROLLERS[controller].loop_options(given, dt, gains_chosen)
        limits = actuator_limits(design.system, u_min, u_max, du_max)
        sensing = check_sensing(design, measured, observer, observer_options,
                                CONTROLLERS[controller].uses_measurement)
        return cls(design, t_final, dt, h, controller, compensator, gains_chosen, u_init,
                   integrator,
                   bool(stop_at_domain_exit), bound, settle, metric_selection(metrics),
                   None if baseline_poles is None else tuple(baseline_poles),
                   float(rtol), float(atol), as_tolerance(tolerance),
                   tuple(sorted(options.items())), *limits, *sensing)

    @property
    def limited(self) -> bool:
        """Whether the actuator has a limit (a bound on u or on its rate)."""
        return math.isfinite(self.u_min) or math.isfinite(self.u_max) or \
            math.isfinite(self.du_max)

    @property
    def sensing(self) -> dict:
        """What the loop's law sees, for the step program: ``measured`` (names, or None
        for the state), ``observer`` (None, or the observer that estimates the state) and
        ``constant`` (None, or the constant of the model the filter estimates too,
        :func:`~flatinput.laws.sensing.estimated_constant`), and ``predicted``, that
        constant where the laws that predict the plant predict with it."""
        return {"measured": self.measured,
                "observer": None if self.observer == "none" else self.observer,
                "constant": estimated_constant(self.observer_options),
                "predicted": estimated_constant(self.observer_options, predicted=True)}

    @property
    def substeps(self) -> int:
        """Integrator steps per controller period."""
        return round(self.dt / self.h)

    @property
    def samples(self) -> int:
        """Controller samples in the run."""
        return round(self.t_final / self.dt)

    @property
    def law_gains(self) -> tuple:
        """The gains inside the compensator's equation: feedforward (which reads no
        measurement) has no feedback law, so an implicit compensator is then ``exact``."""
        feedback = CONTROLLERS[self.controller].uses_measurement
        return self.gains if feedback else (0.0,) * len(self.gains)

    def with_options(self, **changes) -> "LoopSpec":
        """A copy with some fields changed (not re-validated)."""
        return replace(self, **changes)

    def settings(self, x0, reference, plant_parameters: Mapping, noise_std: float) -> dict:
        """The JSON-ready record of the options a run used."""
        system = self.design.system
        return {"model": system.identifier, "reference": str(reference),
                "states": [s.name for s in system.states], "x0": list(x0),
                "t_final": self.t_final, "dt": self.dt, "h": self.h,
                "controller": self.controller, "compensator": self.compensator,
                "gains": list(self.gains), "u_init": self.u_init,
                "plant_parameters": dict(plant_parameters), "noise": noise_std,
                "integrator": self.integrator,
                **({"controller_options": dict(self.controller_options)}
                   if self.controller_options else {}),
                **({"u_min": self.u_min, "u_max": self.u_max, "du_max": self.du_max}
                   if self.limited else {}),
                **({"measured": list(self.measured)} if self.measured else {}),
                **({"observer": self.observer, "observer_options": dict(self.observer_options)}
                   if self.observer != "none" else {}),
                "tolerance": {"relative": self.tolerance.relative,
                              "floor": self.tolerance.floor}}

    def verdict(self, status: str, metrics: dict) -> bool:
        """Whether a run with this status and these metrics tracked."""
        return self.tolerance.verdict(status, metrics)


def actuator_limits(system, u_min=None, u_max=None, du_max=None) -> tuple:
    """(u_min, u_max, du_max): the options where given, else the model's (``u_min``,
    ``u_max``, ``du_max`` fields), else none (infinite); an OptionError names a bad one.

    ``du_max`` bounds the input's rate, |u[k] - u[k-1]| <= du_max dt.
    """
    chosen = {name: getattr(system, name, None) if value is None else value
              for name, value in (("u_min", u_min), ("u_max", u_max), ("du_max", du_max))}
    low = -math.inf if chosen["u_min"] is None else number(chosen["u_min"], "u_min",
                                                           finite=False)
    high = math.inf if chosen["u_max"] is None else number(chosen["u_max"], "u_max",
                                                           finite=False)
    rate = math.inf if chosen["du_max"] is None else number(chosen["du_max"], "du_max",
                                                            finite=False)
    if not low < high:
        raise OptionError(f"u_min = {low:g} must be below u_max = {high:g}", field="u_min")
    if not rate > 0:
        raise OptionError(f"du_max must be positive, got {rate:g}", field="du_max")
    if low == math.inf or high == -math.inf:
        raise OptionError("an input bound of the wrong infinity leaves no admissible input",
                          field="u_min" if low == math.inf else "u_max")
    return low, high, rate


def as_tolerance(value) -> Tolerance:
    """A :class:`Tolerance` from None (the default), a number (the relative part),
    a pair (relative, floor) or a Tolerance."""
    if value is None:
        return Tolerance()
    if isinstance(value, Tolerance):
        return value
    if isinstance(value, (int, float)):
        return Tolerance(float(value))
    try:
        relative, floor = (float(v) for v in value)
    except (TypeError, ValueError):
        raise OptionError(f"tolerance must be a number or (relative, floor), got {value!r}",
                         field="tolerance") from None
    return Tolerance(relative, floor)     # says which part is wrong
