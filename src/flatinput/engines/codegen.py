"""Closed-loop kernels generated from the symbolic design, compiled with numba.

:func:`compiled_sweep_kernel` writes one Python module per (design,
reference, x0, compensator) - common-subexpression-eliminated scalar
functions of the model plus the whole sampled-data loop (RK4 sub-steps, ZOH,
feedback law, compensator, status checks, metrics) - into a cache folder keyed
by a hash of its source, and imports it.  With numba installed every function is
``njit(cache=True, nogil=True)``, and threads run ranges of scenarios
(:func:`~flatinput.engines.kernel_runs.run_kernel`); without it the same code
runs as plain Python (slow; sweeps then choose the Python engine).
The controller's part is printed from :func:`flatinput.laws.stepgen.controller_step`,
the description the C export prints too.  Supported: the feedback, shaped and
feedforward laws (feedforward where the state map x = X(y, u) has a closed
form), every compensator (a rule, a polynomial in u[k], or Newton on any other equation; the
classes declare it, :func:`flatinput.laws.registry.unsupported` answers), with or
without measurement noise (drawn by the step program, as on the Python engine);
anything else (baselines, NMPC, integrators other than RK4) runs on the Python engine.
"""

from __future__ import annotations

import hashlib
import sys
import time

import numpy as np
import sympy as sp

from ..symbolic.design import input_symbol, output_symbol
from ..errors import OptionError
from ..symbolic.kernels import kernel_expressions, numeric_model
from ..laws.registry import compensator_for, sees_noise
from .kernel_cache import (ENTRY_DECORATOR, JIT_DECORATOR, cache_dir, cache_info,
                           cache_max_bytes, clear_cache, identity_line, kernel_name,
                           store_kernel)
from .shared_functions import share_functions
from .kernel_runs import (kernel_threads, load_kernel, metrics_from_kernel,
                          numba_available, run_kernel)
from ..program import python_source
from ..program.actuator import actuator
from ..program.closed_loop import ROW, run
from ..program.layout import ENTRY_POINTS, SCENARIO_FUNCTIONS
from ..program.records import settings_of
from ..program.eigen_roots import HELPERS
from ..program.compensation import compensator_functions
from ..program.prediction import advance, rk4, rounded, score, signum, worst
from ..program.predictive import plan_options, predictive_functions
from ..program.observer import LoopSensing
from ..program.sampled import sampled_coefficients, sampled_functions, sampled_prediction
from ..laws.sampled import sampled_order
from ..laws.sensing import loop_inputs, observer_functions, sensing_functions
from ..program.shaped import shaped_functions
from ..symbolic.printers import python_function as _function
from ..laws.stepgen import controller_step, names as _names
from ..results.metrics import METRIC_NAMES
from .compiled_run import CompiledRun
from .references import Constant, ExpressionReference, time_derivatives
from ..results.run import SimulationResult

__all__ = ["numba_available", "kernel_threads", "compiled_sweep_kernel", "cache_dir", "cache_info",
           "clear_cache", "cache_max_bytes", "load_kernel", "simulate_compiled",
           "metrics_from_kernel", "run_kernel", "shaped_options", "sampled_options",
           "predictive_options", "ROW"]



def _symbols(prefix: str, symbols) -> dict:
    """Model symbols -> scalar argument names (``x_0``, ``p_1``, ...), collision-free."""
    return {s: sp.Symbol(f"{prefix}_{i}") for i, s in enumerate(symbols)}


def kernel_source(design, compensator, reference, x0, swept: list[str],
                  metrics=METRIC_NAMES, shaped: dict | None = None, noisy: bool = False,
                  feedforward: bool = False, sampled: dict | None = None,
                  sensing: dict | None = None, predictive: dict | None = None) -> str:
    """Python source of the closed-loop module for one design and scenario family.

    ``reference`` is y*(t) as an expression in ``t`` and the ``swept`` names, or
    the list y*, y*', ..., y*^(n) of its derivatives; ``x0`` the initial state in
    the swept names.

    Every model function takes and returns scalars (tuples), so that numba keeps
    the state in registers; the loop is unrolled over the n states.  Only the
    per-step work that ``metrics`` need is generated (the others are left
    NaN), and the det Q sign check is left out where the design proved
    det Q != 0 on the domain, since the domain check then implies it.  With
    ``shaped`` (the shaped controller's options) the demand is shaped by its
    search (:mod:`flatinput.program.shaped`).  With ``noisy`` the law sees the state
    through the step program's measurement noise (:mod:`flatinput.program.noise`);
    with ``feedforward`` the law is the open-loop one, on the state the design's
    closed-form ``output_state_map`` places on the reference.  With ``sampled`` (the
    sampled-data law's options and coefficients) u[k] solves the sampled equation
    (:mod:`flatinput.program.sampled`).  With ``sensing`` (``measured``: the measured
    channels' names, None for the state; ``observer``: None, or the observer that
    estimates the state, ``"ekf"`` or ``"highgain"``, :mod:`flatinput.program.observer`)
    the law sees what the sensors and the filter give it.  With ``predictive`` (the predictive law's
    options) u[k] is the first input of its plan (:mod:`flatinput.program.predictive`).
    """
    system = design.system
    measured, observer = (sensing or {}).get("measured"), (sensing or {}).get("observer")
    constant, predicted = ((sensing or {}).get(key) for key in ("constant", "predicted"))
    n, m = design.n, design.m
    sense = LoopSensing(n, len(system.parameters), None if measured is None else len(measured),
                        noisy, observer, constant is not None, predicted is not None)
    x = list(system.states)
    params = list(system.parameters)
    us = [input_symbol(j) for j in range(m + 1)]
    X, P = _symbols("x", x), _symbols("p", params)
    xs, ps, vs = _names("x", n), _names("p", len(params)), _names("v", len(swept))
    nominal = {k: sp.Float(v) for k, v in system.nominal.items()}
    U = {system.input: sp.Symbol("u")}
    V = _symbols("v", [sp.Symbol(s) for s in swept])
    t = sp.Symbol("t")
    U0 = {us[0]: sp.Symbol("u0")}
    margins = [rel.gts - rel.lts for rel in system.domain]
    pieces = kernel_expressions(design)
    # the controller's part, shared with C
    step = controller_step(design, compensator,
                           predicts=bool(shaped or sampled or observer or predictive),
                           tangent=bool(predictive))
    parts = [
        "import math", "import numpy as np",
        _function("rhs", [*xs, "u", *ps], system.dynamics, {**X, **U, **P}),
        _function("output", [*xs, *ps], [system.output], {**X, **P}, scalar=True),
        _function("rd", [*xs, "u0"], [e.xreplace(nominal) for e in
                                        (pieces["rd_coefficient"], *pieces["rd_gradient"])],
                  {**X, **U0}),
        _function("margins", [*xs, *ps], margins or [sp.Integer(1)], {**X, **P}),
    ]
    functions = dict(step.functions)
    wanted = ({"sensor"} if sense.sensor else set()) | (
        observer_functions(observer, constant) if observer else set())
    functions.update(sensing_functions(design, measured, wanted=wanted, constant=constant))
    for name, (args, exprs, scalar) in functions.items():
        if exprs:     # m = 0: no lower derivatives
            parts.append(_function(name, args, exprs, {}, scalar=scalar))
    lookahead = step.root_choice == "lookahead"
    # the step program's pieces: the plant's RK4 and the predictions on the nominal model
    program = [rk4(n, "rk4_plant", "rhs", extra=[sp.Symbol(p) for p in ps]), signum(),
               actuator()]
    if lookahead or shaped or sampled or predictive or observer:
        program += [rk4(n), rounded(), worst(n, len(margins) if step.has_margins else 0)]
    if lookahead:
        program.append(score(n))
    if shaped:
        program.append(advance(n, shaped["substeps"]))
        if predicted is not None:      # the rollouts predict on the filter's model
            program.append(advance(n, shaped["substeps"], "advance_estimated", True))
    if sampled:                # (over the quadrature's sub-intervals)
        program.append(sampled_prediction(n, sampled["substeps"]))
    if predictive:
        program.append(advance(n, predictive["substeps"], "advance_plan"))
    program += sense.functions()
    parts.append(python_source(program))
    degree = step.degree
    parts.append(python_source(compensator_functions(n, m, degree, step.solution,
                                                     step.root_choice, step.without_root)))
    derivatives = (list(reference) if isinstance(reference, (list, tuple))  # y*, ..., given
                   else time_derivatives(reference, n))
    parts.append(_function("reference", ["t", *vs], derivatives, {**V, t: sp.Symbol("t")}))
    parts.append(_function("reference_value", ["t", *vs], derivatives[:1],
                             {**V, t: sp.Symbol("t")}, scalar=True))
    parts.append(_function("initial_state", vs, x0, V))
    ys = [output_symbol(i) for i in range(n)]
    flat = design.io_flat
    uf = ((sp.Symbol("v") - flat.q) / flat.p_f).xreplace(nominal) if flat else sp.Integer(0)
    parts.append(_function("flat_input", [*_names("y", n), "v"], [uf],
                             {**_symbols("y", ys), sp.Symbol("v"): sp.Symbol("v")}, scalar=True))
    if feedforward:
        lws = [input_symbol(j) for j in range(m)]
        parts.append(_function("state_map", [*_names("y", n), *_names("lw", m)],
                                 [e.xreplace(nominal) for e in design.output_state_map],
                                 {**_symbols("y", ys), **_symbols("lw", lws)}))
    parts.append(HELPERS)
    if shaped:
        parts.append(python_source(shaped_functions(n, m, degree, shaped, lookahead,
                                                    predicted is not None)))
    if sampled:
        parts.append(python_source(sampled_functions(n, m, degree, sampled["coefficients"],
                                                     sampled["order"], sampled["substeps"])))
    if predictive:
        parts.append(python_source(predictive_functions(
            n, m, degree, predictive, len(margins) if step.has_margins else 0, lookahead,
            step.tangent_constants)))
    check_sign = design.observability_zero_set.on_domain != "nonzero"
    loops = [function for record in (False, True) for function in run(
        n, m, degree, len(margins), len(params), len(swept), frozenset(metrics), check_sign,
        record=record, shaped=shaped, noisy=noisy, feedforward=feedforward, sampled=sampled,
        predictive=predictive,
        sensing={"channels": sense.count if sense.sensor else None, "observer": observer,
                 "constant": constant, "predicted": predicted})]
    # (both loops keep every metric by default: their row function once)
    parts.append(python_source(list({f.name: f for f in loops}.values())))
    return "\n\n\n".join(parts) + "\n"


# NumPy's error model: a division by zero gives inf or NaN, which the loop's checks
# report (diverged, singular) as the other engines do, instead of an exception; without
# the GIL, so that threads run ranges of scenarios side by side.  Only the entry points
# get the wrappers that let Python call them: building those for every function of the
# kernel took about 40 % of its compile time.
_KERNEL_HEADER = {
    True: ("import numba\n"
           "_entry = numba.njit(cache=True, nogil=True, fastmath=False, error_model='numpy')\n"
           "_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model='numpy',\n"
           "                  no_cpython_wrapper=True, no_cfunc_wrapper=True)\n"),
    False: "def _jit(f):\n    return f\n_entry = _jit\nimport numpy as _np\n"}


def _decorated(source: str) -> str:
    """``source`` with numba's decorator on every function, the entry points' own on
    those Python calls."""
    source = source.replace("\ndef ", f"\n{JIT_DECORATOR}\ndef ")
    for name in ENTRY_POINTS:
        source = source.replace(f"{JIT_DECORATOR}\ndef {name}(", f"{ENTRY_DECORATOR}\ndef {name}(")
    return source


def compiled_sweep_kernel(design, compensator, reference, x0, swept, metrics=METRIC_NAMES,
                          shaped: dict | None = None, identity: str | None = None,
                          noisy: bool = False, feedforward: bool = False,
                          sampled: dict | None = None, sensing: dict | None = None,
                          predictive: dict | None = None):
    """Import (generating and compiling if needed) the kernel module.

    ``metrics`` (names of :data:`~flatinput.results.metrics.METRIC_NAMES`) are those
    that ``run_rows`` must measure; ``run_record`` always measures all.

    Returns
    -------
    (module, float)
        The module, whose ``run_rows(first, end, values, plant, gains, settings,
        out)`` (``noisy``: and ``noise`` before ``out``, see
        :func:`flatinput.program.noise.noise_rows`) simulates scenarios ``first`` to
        ``end - 1`` (:func:`~flatinput.engines.kernel_runs.run_kernel` runs them all),
        and the seconds spent importing/compiling on this call.
    """
    source = kernel_source(design, compensator, reference, x0, swept, metrics, shaped, noisy,
                           feedforward, sampled, sensing, predictive)
    use_numba = numba_available()
    # each function but the loops and the scenario's compiled once for every kernel
    # that prints it (the model's in every law, the law's for every reference)
    source, shared = share_functions(
        source, set(SCENARIO_FUNCTIONS) | set(ENTRY_POINTS),
        lambda text: (_KERNEL_HEADER[use_numba] + _decorated(text)).encode())
    source = _KERNEL_HEADER[use_numba] + _decorated(source)
    if identity is not None:         # what a plan's record of this kernel is checked against
        source = identity_line(identity) + source
    encoded = source.encode()
    name = kernel_name(encoded)
    if name in sys.modules:
        return sys.modules[name], 0.0
    for module_source in shared.values():
        store_kernel(module_source, prune=False)
    store_kernel(encoded)         # (then the bound is kept: what it loads was just used)
    start = time.perf_counter()
    module = load_kernel(name)
    return module, time.perf_counter() - start


def simulate_compiled(spec, reference, x0, plant_parameters=None, noise_std: float = 0.0,
                      noise_seed: int = 0) -> SimulationResult:
    """One run of ``spec`` through the compiled kernel (``simulate(..., engine="numba")``).

    The kernel is keyed by the design, the shape of the reference expression
    (its numbers are arguments), the compensator and the gains; the initial
    state is an argument too, so new initial states and reference values
    reuse it.  Measurement noise of standard deviation ``noise_std`` is drawn by the
    step program from ``noise_seed``: the draws of the Python engine.
    """
    if isinstance(reference, Constant):
        expression = sp.Float(reference.value)
    elif isinstance(reference, ExpressionReference):
        expression = reference.expression
    else:
        raise OptionError("engine='numba' needs the reference as an expression or a constant",
                         field="reference")
    design, gains = spec.design, spec.gains
    n = design.n
    family, numbers, (derivatives, lifted) = _reference_family(design, expression)
    shaped, sampled, predictive = shaped_options(spec), sampled_options(spec), \
        predictive_options(spec)
    noisy = sees_noise(spec.controller, noise_std)
    inputs = loop_inputs(spec, noise_std, [noise_seed])

    def compile_run():
        names = [f"_x0_{i}" for i in range(n)]
        comp = compensator_for(numeric_model(design), spec)
        return compiled_sweep_kernel(design, comp, derivatives, [sp.Symbol(v) for v in names],
                                     [*names, *map(str, lifted)], shaped=shaped,
                                     noisy=noisy, feedforward=feedforward,
                                     sampled=sampled, sensing=spec.sensing,
                                     predictive=predictive, identity=identity)[0]
    feedforward = spec.controller == "feedforward"
    key = (family, spec.controller, spec.compensator, tuple(gains), spec.dt,
           tuple(sorted((shaped or sampled or predictive or {}).items())), noisy, spec.measured,
           spec.observer, spec.sensing["constant"], spec.sensing["predicted"])
    # (what a record of this run is checked against where it loads the kernel)
    identity = hashlib.sha256(repr((design.recipe.fingerprint(), key)).encode()
                              ).hexdigest()[:24]
    module = design.derived("compiled_run", key, compile_run)
    model = numeric_model(design, plant_parameters)
    plant = [model.plant_parameters[p.name] for p in design.system.parameters]
    return CompiledRun(module.__name__, module.KERNEL_OF, (*map(float, x0), *numbers),
                       tuple(plant), tuple(map(float, gains)), tuple(settings_of(spec)),
                       tuple(np.asarray(rows, dtype=float).tolist() for rows in inputs),
                       spec.settings(x0, reference, model.plant_parameters, noise_std)
                       ).run(module)


def shaped_options(spec) -> dict | None:
    """The shaped controller's options of ``spec`` for the kernel (checked, defaults
    filled in by :meth:`LoopSpec.make`), or None for the plain feedback law."""
    return dict(spec.controller_options) if spec.controller == "shaped" else None


def predictive_options(spec) -> dict | None:
    """The predictive law's options of ``spec`` for the kernel, with its count of
    terminal terms (:func:`~flatinput.program.predictive.plan_options`), or None for
    another law."""
    if spec.controller != "predictive":
        return None
    return plan_options(dict(spec.controller_options), spec.design.relative_degree)


def sampled_options(spec) -> dict | None:
    """The sampled-data law's options of ``spec`` for the kernel, with its coefficients
    (:func:`~flatinput.program.sampled.sampled_coefficients`: the kernel holds them
    as numbers), or None for another law."""
    if spec.controller != "sampled":
        return None
    options = dict(spec.controller_options)
    return {**options, "order": sampled_order(spec.design, options),
            "coefficients": sampled_coefficients(spec.gains, spec.dt)}


def _reference_family(design, expression) -> tuple[str, list, tuple]:
    """(shape key, numbers, (derivatives, symbols)) of a reference: the numbers of its
    derivatives (folded as the reference simulator folds them) become kernel
    arguments, the symbols in the derivatives where they stood, so that 0.3 sin(0.7 t)
    and 0.8 sin(1.5 t) share one compiled kernel.  Kept per expression with the
    design, since differentiating costs more than a run."""
    def lift():
        derivatives = time_derivatives(expression, design.n)
        numbers = list(dict.fromkeys(a for a in sp.preorder_traversal(sp.Tuple(*derivatives))
                                     if isinstance(a, sp.Float)))
        lifted = [sp.Symbol(f"_r{i}_") for i in range(len(numbers))]
        family = tuple(e.xreplace(dict(zip(numbers, lifted))) for e in derivatives)
        return sp.srepr(sp.Tuple(*family)), [float(v) for v in numbers], (family, lifted)
    return design.derived("reference_family", expression, lift)

