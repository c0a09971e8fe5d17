"""What a law sees of the plant: the measured channels, their noise, the observer.

By default every state is measured (``measured`` None) and the law reads it,
noisy where noise is asked for.  Where only some outputs are measured (the
model's ``measured`` field or the option), an observer reconstructs the state
from them and from the applied inputs: ``ekf``, the extended Kalman filter, or
``highgain``, the high-gain observer of y (:mod:`flatinput.program.observer`),
printed into the Python and numba engines and the C step.
:func:`sensing_functions` gives the model functions it calls, :func:`observer_row`
its settings, :func:`channel_noise` the noise of each channel.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import sympy as sp

from ..errors import ModelError, OptionError
from ..model.measured import parse_measured
from ..program.loop import noise_level, noise_seed, number
from ..program.observer import highgain_gains

__all__ = ["OBSERVERS", "EKF_OPTIONS", "HIGHGAIN_OPTIONS", "OBSERVER_OPTIONS",
           "OBSERVER_FUNCTIONS", "bandwidth", "channels", "check_sensing", "constant_start",
           "estimated_constant", "estimated_dynamics", "observer_functions", "sensing_functions",
           "observer_row", "channel_noise", "parse_noise", "loop_inputs", "python_sensing",
           "observability_matrix"]

#: Observers: ``none`` (the law reads the measured state), the extended Kalman filter,
#: and the high-gain observer of y.
OBSERVERS = ("none", "ekf", "highgain")

#: The filter's options and defaults: the process noise's intensity per state
#: (standard deviation per square root of time), the initial estimate's standard
#: deviation (the estimate starts at the scenario's x0), the measurement's standard
#: deviation (None: the channel's noise), RK4 sub-steps of the prediction per period.
#: A constant of the model the filter also estimates (at most one): ``parameter``, a
#: parameter's name (starting at its nominal value), or ``disturbance``, a state's
#: name (a constant added to that state's equation, starting at 0); with standard
#: deviation ``constant_initial_std`` at the start, and process noise of intensity
#: ``constant_std`` (its random walk), both in the constant's units; with
#: ``certainty_equivalence`` 1, the laws that predict the plant (shaped, nmpc) predict
#: with the estimate.
EKF_OPTIONS: dict[str, float | str | None] = {
    "process_std": 1e-3, "initial_std": 1e-2, "measurement_std": None, "substeps": 4,
    "parameter": None, "disturbance": None, "constant_std": 0.01,
    "constant_initial_std": 0.1, "certainty_equivalence": 0}

#: The high-gain observer's options: the bandwidth (rad per time unit; None:
#: :func:`bandwidth`) puts its error's eigenvalues at exp(-bandwidth dt) per sample;
#: RK4 sub-steps of the prediction per period.
HIGHGAIN_OPTIONS: dict[str, float | None] = {"bandwidth": None, "substeps": 4}

#: Each observer's options.
OBSERVER_OPTIONS: dict[str, dict] = {"ekf": EKF_OPTIONS, "highgain": HIGHGAIN_OPTIONS}

#: The model functions (:func:`sensing_functions`) each observer calls.
OBSERVER_FUNCTIONS = {"ekf": {"sensor_nominal", "sensor_jacobian", "state_jacobian"},
                      "highgain": {"sensor_nominal", "observability_matrix"}}


def observer_functions(observer: str, constant: tuple | None) -> set:
    """The model functions the observer calls, with the filter's estimated constant."""
    if constant is None or observer != "ekf":
        return OBSERVER_FUNCTIONS[observer]
    return {"sensor_nominal", "sensor_jacobian", "rhs_estimated", "jacobian_estimated"}



def channels(system, measured=None) -> tuple:
    """``((name, expression), ...)`` of the measured channels: ``measured`` (a list of
    expressions) where given, else the model's ``measured`` field, else the states."""
    if measured is not None:
        try:
            chosen = parse_measured(system, measured)
        except ModelError as exc:           # an option, not the model file, is wrong
            raise OptionError(exc.problem, field=exc.field or "measured",
                              expression=exc.expression) from None
    else:
        chosen = system.measured
    return chosen if chosen is not None else tuple((s.name, s) for s in system.states)


def _full_state(system, chosen) -> bool:
    return [e for _, e in chosen] == list(system.states)


def check_sensing(design, measured, observer, options, uses_measurement: bool = True):
    """(measured names or None, observer, options as sorted items), checked: an
    unknown observer or option, a law that needs the state with only part of it
    measured, and measurements that do not make the state observable are refused
    in one line naming why."""
    system = design.system
    observer = "none" if observer is None else observer
    if observer not in OBSERVERS:
        raise OptionError(f"unknown observer {observer!r} (choose from "
                          f"{', '.join(OBSERVERS)})", field="observer")
    chosen = channels(system, measured)
    names = None if _full_state(system, chosen) else tuple(n for n, _ in chosen)
    given = dict(options or {})
    if observer == "none":
        if given:
            raise OptionError("observer options need an observer (observer='ekf' or "
                              "'highgain')", field="observer_options")
        if names is not None and uses_measurement:
            raise OptionError(f"the law needs the whole state, and only {', '.join(names)} "
                              "is measured: choose an observer (observer='ekf')",
                              field="observer")
        return names, observer, ()
    defaults = OBSERVER_OPTIONS[observer]
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise OptionError(f"unknown {observer} option {unknown[0]!r} (options: "
                          f"{', '.join(defaults)})", field="observer_options")
    values = {**defaults, **given}
    _check_constant(system, values)
    for key in ("process_std", "initial_std", "constant_std", "constant_initial_std"):
        if key in values:
            values[key] = number(values[key], key)
            if values[key] < 0:
                raise OptionError(f"{key} must not be negative, got {values[key]:g}",
                                  field=key)
    for key in ("measurement_std", "bandwidth"):
        if values.get(key) is not None:
            values[key] = number(values[key], key)
            if not values[key] > 0:
                raise OptionError(f"{key} must be positive", field=key)
    if observer == "highgain" and [e for _, e in chosen] != [system.output]:
        raise OptionError("the high-gain observer reads y alone: measure it "
                          "(measured=['y'])", field="measured")
    substeps = values["substeps"]
    if isinstance(substeps, float) and substeps.is_integer():     # as the CLI reads it
        substeps = values["substeps"] = int(substeps)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
            or not 1 <= substeps <= 1000:
        raise OptionError(f"substeps must be a whole number from 1 to 1000, got "
                          f"{substeps!r}", field="substeps")
    _check_observable(design, chosen)
    return names, observer, tuple(sorted(values.items()))


def _check_constant(system, values: dict) -> None:
    """Refuse a ``parameter`` or ``disturbance`` that names no parameter or state, and
    both at once."""
    names = {"parameter": [p.name for p in system.parameters],
             "disturbance": [s.name for s in system.states]}
    given = [key for key in names if values.get(key) is not None]
    if len(given) > 1:
        raise OptionError("the filter estimates one constant: give parameter or "
                          "disturbance, not both", field="observer_options")
    for key in given:
        values[key] = str(values[key])
        if values[key] not in names[key]:
            what = "a parameter of the model" if key == "parameter" else (
                "the state whose equation the disturbance enters")
            choices = (f"({', '.join(names[key])})" if names[key] else
                       "(it declares none: give it 'parameters:', or estimate a disturbance)")
            raise OptionError(f"{key} must name {what} {choices}, got {values[key]!r}",
                              field=key)
    certainty = values.get("certainty_equivalence", 0)
    if certainty not in (0, 1):
        raise OptionError(f"certainty_equivalence is 0 or 1, got {certainty!r}",
                          field="certainty_equivalence")
    if certainty and not given:
        raise OptionError("certainty_equivalence needs a constant to estimate (parameter or "
                          "disturbance)", field="certainty_equivalence")
    values["certainty_equivalence"] = int(certainty)


def estimated_dynamics(system, constant: tuple, value) -> list:
    """The model's right-hand side with the filter's ``constant``
    (:func:`estimated_constant`) at ``value``: the parameter replaced by it, or it added
    to the state's equation."""
    kind, name = constant
    if kind == "parameter":
        chosen = {p: value for p in system.parameters if p.name == name}
        return [sp.sympify(e).xreplace(chosen) for e in system.dynamics]
    return [e + value if s.name == name else e for e, s in zip(system.dynamics, system.states)]


def estimated_constant(options, predicted: bool = False) -> tuple | None:
    """``("parameter", name)`` or ``("disturbance", state)``: the constant the filter
    estimates besides the state (:data:`EKF_OPTIONS`), or None; with ``predicted``,
    only where the laws predict with it (``certainty_equivalence``)."""
    values = dict(options)
    if predicted and not values.get("certainty_equivalence"):
        return None
    for key in ("parameter", "disturbance"):
        if values.get(key) is not None:
            return key, values[key]
    return None


def _check_observable(design, chosen) -> None:
    """Refuse measurements whose linearisation is unobservable at every point tried
    (the model's initial state and four points around it, u at its operating value)."""
    best = design.derived("observability_rank", tuple(name for name, _ in chosen),
                          lambda: _observability_rank(design, chosen))
    if best < design.n:
        raise OptionError(f"the state is not observable from "
                          f"{', '.join(n for n, _ in chosen)}: the linearisation's "
                          f"observability rank is {best} of {design.n} at every point tried",
                          field="measured")


def observability_matrix(a: np.ndarray, c: np.ndarray, blocks: int) -> np.ndarray:
    """[C; CA; ...; CA^(blocks-1)] of the linearisation's ``a`` and ``c``."""
    return np.vstack([c @ np.linalg.matrix_power(a, k) for k in range(blocks)])


def _observability_rank(design, chosen) -> int:
    """The largest rank of [C; CA; ..; CA^(n-1)] at the points :func:`_check_observable` tries."""
    system = design.system
    x = sp.Matrix(system.states)
    nominal = {k: float(v) for k, v in system.nominal.items()}
    f = sp.Matrix(system.dynamics).xreplace({system.input: system.operating_value})
    c = sp.Matrix([e for _, e in chosen])
    A = sp.lambdify(list(x), f.jacobian(x).xreplace(nominal), "numpy")
    C = sp.lambdify(list(x), c.jacobian(x).xreplace(nominal), "numpy")
    start = np.array(system.initial_state or [0.0] * design.n, dtype=float)
    rng = np.random.default_rng(0)
    best = 0
    for point in [start] + [start + 0.1 * (1 + abs(start)) * rng.standard_normal(design.n)
                            for _ in range(4)]:
        with np.errstate(all="ignore"):
            a, cm = np.array(A(*point), dtype=float), np.array(C(*point), dtype=float)
        if not (np.isfinite(a).all() and np.isfinite(cm).all()):
            continue
        best = max(best, int(np.linalg.matrix_rank(observability_matrix(a, cm, design.n))))
        if best == design.n:
            break
    return best


def sensing_functions(design, measured, parameters: bool = False, wanted=None,
                      constant: tuple | None = None) -> dict:
    """The model functions of the sensors and the observers, ``name: (args, exprs,
    scalar)`` as :func:`flatinput.laws.stepgen.controller_step` gives them: ``sensor``
    (the plant's, its parameters ``p_..`` as arguments), ``sensor_nominal``,
    ``sensor_jacobian``, ``state_jacobian`` and ``observability_matrix`` (nominal
    parameters, or arguments with ``parameters``); with ``constant``
    (:func:`estimated_constant`), ``rhs_estimated`` and ``jacobian_estimated``, the
    model with that constant as the argument ``c``; only those ``wanted`` (default
    all) are derived."""
    from .stepgen import names
    system = design.system
    n = design.n
    chosen = channels(system, measured)
    xs, es = names("x", n), names("e", n)
    ps = names("p", len(system.parameters))
    P = {p: sp.Symbol(name) for p, name in zip(system.parameters, ps)}
    nominal = P if parameters else {k: sp.Float(v) for k, v in system.nominal.items()}
    X = {s: sp.Symbol(v) for s, v in zip(system.states, xs)}
    E = {s: sp.Symbol(v) for s, v in zip(system.states, es)}
    c = sp.Matrix([e for _, e in chosen])
    f = sp.Matrix(system.dynamics)
    x = sp.Matrix(system.states)

    def at(exprs, states, values):
        return [sp.sympify(e).xreplace(values).xreplace(states) for e in exprs]
    u = {system.input: sp.Symbol("u")}
    makers = {"sensor": lambda: ([*xs, *ps], at(c, X, P)),
              "sensor_nominal": lambda: (es, at(c, E, nominal)),
              "sensor_jacobian": lambda: (es, at(c.jacobian(x), E, nominal)),
              "state_jacobian": lambda: ([*es, "u"], at(f.jacobian(x).xreplace(u), E,
                                                        nominal)),
              "observability_matrix": lambda: (es, at(design.observability_matrix, E,
                                                      nominal))}
    if constant is not None:
        value = sp.Symbol("c")
        estimated = sp.Matrix(estimated_dynamics(system, constant, value)).xreplace(u)
        with_c = sp.Matrix([*x, value])
        makers["rhs_estimated"] = lambda: ([*es, "u", "c"], at(estimated, E, nominal))
        makers["jacobian_estimated"] = lambda: ([*es, "u", "c"], at(
            estimated.jacobian(with_c), E, nominal))
    return {name: (*make(), False) for name, make in makers.items()
            if wanted is None or name in wanted}


def bandwidth(options: dict, dt: float) -> float:
    """The high-gain observer's bandwidth: the option, else 0.1 / dt.  The prediction
    on the model carries the estimate between samples, so the correction need not be
    fast, and noise on y reaches the estimate's derivatives through gains ~ bandwidth^i:
    on the pendulum's grid with noise 1e-3 on y, 1/dt tracked 3 of 16 holds (shaped),
    0.1/dt all 16."""
    return float(options["bandwidth"] or 0.1 / dt)


def observer_row(spec) -> np.ndarray:
    """The observer's settings for the loop: the filter's process_std, initial_std,
    substeps, measurement_std (NaN: each channel's noise, at least
    :data:`~flatinput.program.observer.VARIANCE_FLOOR`), constant_std,
    constant_initial_std and the estimated constant's start (its nominal value, or 0
    for a disturbance); the high-gain observer's substeps and gains
    (:func:`~flatinput.program.observer.highgain_gains`)."""
    values = dict(spec.observer_options)
    if spec.observer == "highgain":
        return np.array([values["substeps"], *highgain_gains(
            spec.design.n, spec.dt, bandwidth(values, spec.dt))], dtype=float)
    given = values["measurement_std"]
    return np.array([values["process_std"], values["initial_std"], values["substeps"],
                     math.nan if given is None else given, values["constant_std"],
                     values["constant_initial_std"],
                     constant_start(spec.design.system, values)], dtype=float)


def constant_start(system, options) -> float:
    """Where the filter's estimated constant starts: the parameter's nominal value, or 0."""
    constant = estimated_constant(options)
    if constant is None or constant[0] == "disturbance":
        return 0.0
    return float({p.name: v for p, v in system.nominal.items()}[constant[1]])


def channel_noise(spec, noise) -> np.ndarray:
    """The noise's standard deviation on each measured channel: one number for all, or
    a mapping from channel names to numbers (channels not named: none)."""
    chosen = channels(spec.design.system, spec.measured)
    names = [name for name, _ in chosen]
    if not isinstance(noise, Mapping):
        return np.full(len(names), float(noise))
    unknown = sorted(set(map(str, noise)) - set(names))
    if unknown:
        raise OptionError(f"noise on {unknown[0]!r}, which is not measured (measured: "
                          f"{', '.join(names)})", field="noise")
    return np.array([float(noise.get(name, 0.0)) for name in names])


def loop_inputs(spec, noise, seeds, noisy: bool | None = None) -> list:
    """The loop's arguments after ``settings``, a row per seed: the noise rows (each
    channel's standard deviation and the generator's state) and, with a filter, its
    settings; none where the loop does not measure.

    ``noise`` is a run's (a number, or a mapping from channels to numbers,
    :func:`channel_noise`) or a sweep's column (a number per scenario, on every
    channel); ``noisy`` says whether the law measures with noise (default: some
    noise is asked for and the law measures).
    """
    from .registry import sees_noise
    from ..program.noise_seeds import noise_arguments
    column = not isinstance(noise, Mapping) and np.ndim(noise) == 1
    if noisy is None:
        noisy = sees_noise(spec.controller, bool(np.any(noise)) if column else noise)
    if not noisy and spec.observer == "none":
        return []
    count = len(channels(spec.design.system, spec.measured))
    levels = None if not noisy else np.asarray(noise, dtype=float) if column else np.tile(
        channel_noise(spec, noise), (len(np.atleast_1d(seeds)), 1))
    return noise_arguments(levels, seeds, count,
                           observer_row(spec) if spec.observer != "none" else None)


def python_sensing(spec, model) -> dict:
    """The sensors' and the filter's model functions as Python callables, for the loop of
    the reference engine (the plant's parameters of ``model`` in ``sensor``)."""
    from ..program import python_functions
    from ..program.prediction import rk4
    from ..symbolic.printers import python_function

    constant = spec.sensing["constant"]

    def printed() -> dict:         # (once per design and measured set: a sweep runs many)
        functions: dict = {}
        for name, (args, exprs, scalar) in sensing_functions(spec.design, spec.measured,
                                                             constant=constant).items():
            exec(python_function(name, args, exprs, {}, scalar), {"math": math, "np": np},
                 functions)
        return functions
    n = spec.design.n
    namespace = {**spec.design.derived("python_sensing", (spec.measured, constant), printed),
                 "rhs_nominal": model.nominal_rhs, "det_q": lambda *x: model.det_q(*x)[0],
                 "worst": lambda *a: model.worst_margin(a[:n], a[n])}
    plant = [model.plant_parameters[p.name] for p in spec.design.system.parameters]
    sensor = namespace.pop("sensor")
    namespace["sensor"] = lambda *x: sensor(*x, *plant)
    namespace.update(python_functions([rk4(spec.design.n)], namespace))
    return namespace


def parse_noise(noise) -> tuple:
    """(standard deviation, seed) of a run's ``noise`` option: a number, or ``{"std": s,
    "seed": k}`` with ``s`` a number or a mapping from channel names to numbers."""
    if noise is None or noise == 0:
        return 0.0, 0
    if isinstance(noise, Mapping):
        unknown = sorted(map(str, set(noise) - {"std", "seed"}))
        if unknown:
            raise OptionError(f"noise takes 'std' and 'seed', not {', '.join(unknown)}"[:200],
                              field="noise")
        std = noise.get("std", 0.0)
        levels = ({str(k): noise_level(v) for k, v in std.items()} if isinstance(std, Mapping)
                  else noise_level(std))
        return levels, noise_seed(noise.get("seed", 0), "noise.seed")
    return noise_level(noise), 0
