"""The registry of control laws and compensators, and what runs them.

Every controller class (:mod:`flatinput.laws.controllers`, :mod:`flatinput.laws.baselines`)
and every compensator class (:mod:`flatinput.laws.compensators`) declares its
name, the engines that run it and the exports that cover it.  The engine
choice of sweeps, ``simulate(engine=...)``, the command line and the C export
ask here, so that a new law is registered in one place.
"""

from __future__ import annotations

import math
from typing import Callable

from .baselines import BASELINES
from .compensator_base import Compensator
from .compensators import COMPENSATORS, DEFAULT_COMPENSATOR, make_compensator
from .controllers import (ControlLaw, FeedbackController, FeedforwardController,
                          ShapedFeedbackController)
from ..support.budget import symbolic_deadline
from ..errors import OptionError
from .inversion import InversionController
from .nmpc import NonlinearMPC
from .predictive import PredictiveController
from .sampled import SampledFeedbackController
from ..program.sampled import sampled_coefficients

__all__ = ["CONTROLLERS", "COMPENSATORS", "DEFAULT_COMPENSATOR", "DEFAULT_CONTROLLER", "ENGINES",
           "AUTO_LAWS", "check_law", "default_controller", "resolve_controller",
           "needs_flat_input", "compensator_for", "make_law", "sees_noise", "unsupported"]

#: Controllers by name: the flat-input ones, then the baselines.
CONTROLLERS: dict[str, type[ControlLaw]] = {"feedback": FeedbackController,
                                            "feedforward": FeedforwardController,
                                            "shaped": ShapedFeedbackController,
                                            "sampled": SampledFeedbackController,
                                            "predictive": PredictiveController,
                                            "inversion": InversionController,
                                            **BASELINES, "nmpc": NonlinearMPC}

#: The law every command runs unless told otherwise: the design chooses
#: (:func:`default_controller`).
DEFAULT_CONTROLLER = "auto"

#: The laws ``auto`` may stand for.
AUTO_LAWS = ("sampled", "predictive", "feedback")

#: Simulation engines: the reference (the step program run as Python, any law as a
#: callable) and the compiled kernel (the same program jitted by numba).
ENGINES = ("python", "numba")


def default_controller(design, gains) -> str:
    """The law ``controller="auto"`` (the default) runs on ``design`` with ``gains``:
    the sampled law where it applies, else the predictive law, else the continuous law.

    The sampled-data law (``sampled``), which accounts for the zero-order hold: on the
    textbook plants of docs/controllers.md it settles 10^2 to 10^4 times closer than the
    continuous law, within 10x of NMPC in the same loop.  Where the design shows the
    relative degree singular somewhere on the domain (the seed's pendulum: there the
    sampled law stalls from some starts, the README's sensor start among them), or the
    gains' poles include no real one, which the sampled law needs, the predictive law
    (``predictive``: NMPC's cost and a terminal cost, planned by Gauss-Newton; NMPC's
    counts on the pendulum's grid, and every run of the README's hold map, where
    ``feedback`` misses 404 of 2,500).  The continuous feedback law (``feedback``)
    where det Q vanishes inside the domain as well: the plan keeps det Q's sign at its
    predicted samples only, and on the ball and beam it crosses det Q = 0 between them
    (14/16 holds, ``feedback`` 16/16).
    """
    if design.relative_degree_singular_set.on_domain != "vanishes":
        try:
            sampled_coefficients(gains, 1.0)
            return "sampled"
        except OptionError:
            pass
    if design.observability_zero_set.on_domain == "vanishes":
        return "feedback"
    return "predictive"


def resolve_controller(controller: str, design, gains, options=None) -> str:
    """``controller``, or for ``"auto"`` the law :func:`default_controller` chooses on
    ``design`` with ``gains`` (an OptionError where ``options`` are given: they are
    one law's, so that law must be named)."""
    if controller != DEFAULT_CONTROLLER:
        return controller
    if options:
        raise OptionError("controller options belong to one law: name it with the "
                          "controller (the default, auto, lets the design choose)",
                          field="controller_options")
    return default_controller(design, gains)


def needs_flat_input(controller: str) -> bool:
    """Whether the controller called ``controller`` needs a flat input (an unknown name
    does, so that the design refuses a model without one before the name is refused)."""
    return getattr(CONTROLLERS.get(controller), "needs_flat_input", True)


def check_law(controller: str, compensator: str) -> None:
    """Raise an OptionError naming the option when a name is unknown."""
    if controller not in CONTROLLERS and controller != DEFAULT_CONTROLLER:
        raise OptionError(f"unknown controller {controller!r} (choose from "
                         f"{DEFAULT_CONTROLLER}, {', '.join(CONTROLLERS)})", field="controller")
    if compensator not in COMPENSATORS:
        raise OptionError(f"unknown compensator {compensator!r} (choose from "
                         f"{', '.join(COMPENSATORS)})", field="compensator")


def unsupported(target: str, controller: str, compensator: str,
                integrator: str = "rk4") -> str | None:
    """Why ``target`` (an engine of :data:`ENGINES` or ``"c"``) cannot run this loop,
    or None where it can.

    The classes decide; what a design rules out (a polynomial of degree > 2 in C)
    the compensator built for it says, :meth:`Compensator.unsupported`.
    """
    if controller == DEFAULT_CONTROLLER:        # where it runs, each law it may be can
        return next(filter(None, (unsupported(target, law, compensator, integrator)
                                  for law in AUTO_LAWS)), None)
    law = CONTROLLERS[controller]
    if target == "c":
        if "c" not in law.exports:
            covered = ", ".join(k for k, cls in CONTROLLERS.items() if "c" in cls.exports)
            return f"the C export covers the {covered} controllers, not {controller!r}"
    elif target not in law.engines:
        engines = sorted(law.engines)
        return (f"the {controller!r} controller runs on the {' and '.join(engines)} "
                f"engine{'s' if len(engines) > 1 else ''} only")
    if target == "numba" and integrator != "rk4":
        return "the compiled kernel integrates by RK4"
    if not law.uses_compensator:
        return None
    return COMPENSATORS[compensator].declared_reason(target)


def sees_noise(controller: str, noise) -> bool:
    """Whether a loop of ``controller`` draws measurement noise: some is asked for (a
    level, or a swept column) and the law measures the state (feedforward does not)."""
    laws = AUTO_LAWS if controller == DEFAULT_CONTROLLER else (controller,)
    return bool(noise) and any(CONTROLLERS[law].uses_measurement for law in laws)


def compensator_for(model, spec) -> Compensator:
    """The compensator of ``spec`` for the numeric model, built once per (name, dt, gains).

    Compensators are stateless (the history lives in the controller); the
    feedforward law passes zero gains (no feedback law: implicit is exact).
    """
    def make():
        # Its equation is symbolic work a model can make explode: bounded like a design.
        with symbolic_deadline(f"building the {spec.compensator} compensator"):
            return make_compensator(spec.compensator, model, spec.dt, spec.law_gains)
    return model.derived("compensator", (spec.compensator, spec.dt, spec.law_gains), make)


def make_law(spec, model, x0) -> ControlLaw:
    """The control law of ``spec`` for one run from ``x0``."""
    law = CONTROLLERS[spec.controller]
    make: Callable[..., ControlLaw] = law   # the two kinds take different arguments
    if law.uses_compensator:
        limits: dict = ({"limits": (spec.u_min, spec.u_max, spec.du_max)}
                        if getattr(law, "takes_limits", False) else {})
        if getattr(law, "predicts_on_filter", False) and spec.sensing["predicted"]:
            from .sensing import python_sensing     # (the filter's model for its rollouts)
            limits["filter_model"] = python_sensing(spec, model)
        return make(model, compensator_for(model, spec), spec.gains, spec.u_init, x0=x0,
                    **limits, **dict(spec.controller_options))
    span = {"t_final": spec.t_final} if getattr(law, "needs_t_final", False) else {}
    options = dict(spec.controller_options)
    if law is NonlinearMPC:       # the same actuator as every law, where its own is not set
        for name in ("u_min", "u_max", "du_max"):
            value = getattr(spec, name)
            if options.get(name) is None and math.isfinite(value):
                options[name] = value
        if spec.sensing["predicted"]:     # (its prediction on the filter's model)
            options["filter_constant"] = spec.sensing["predicted"]
    return make(model, spec.dt, spec.u_init, x0, spec.baseline_poles, **span, **options)
