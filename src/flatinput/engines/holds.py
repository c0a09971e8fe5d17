"""Does the sampled loop hold the reference's equilibria?  Asked of the loop itself.

The internal dynamics (:mod:`flatinput.symbolic.internal`) say whether the
*continuous* loop can hold y*.  The sampled loop is another map: the law's step
(compensator, root choice, prediction) and the plant's integration over the
hold.  It can fail to hold an equilibrium whose internal dynamics are stable: the
Van de Vusse CSTR under the continuous law at dt = 0.001 h, where the compensator
equation's input recursion at the held state, 1/(1 - 500 dt), is 2, amplifies an
offset 1.16 times per sample; Khalil's magnetic suspension under the continuous
law (poles -1, -1, -1) leaves the domain from 1e-6 off its equilibrium at dt =
0.01, 0.005 and 0.0025 s.  So the loop is run, on the reference
engine: held at y*, from an offset of :data:`OFFSET` of each state's range off the
stable equilibrium, with the compensator's history at the equilibrium's input, for
:data:`SETTLING` times the slowest time constant of the designed error dynamics
and of the internal dynamics there (:data:`SAMPLES` bound it).  A loop that stops,
or whose error is still growing at the end (the last quarter's largest over the
third's, more than :data:`RATE`) after amplifying the offset more than
:data:`GROWTH` times, does not hold y* there.  The length matters: the magnetic
suspension's loop (poles -1, -1, -1) amplifies the offset 5 times in 100 samples of
0.0025 s and grows on (1.5e5 at 6 s), while at dt = 0.001 s it peaks at 178 times
at 4 s and then decays.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .references import Constant
from ..laws.registry import CONTROLLERS
from ..laws.spec import LoopSpec
from ..program.loop import error_poles, steps_per_period
from ..symbolic.crossings import crossing_warnings
from ..symbolic.equilibria import equilibrium_search
from ..symbolic.internal import analyze, reference_values, reference_warnings
from ..symbolic.kernels import numeric_model

__all__ = ["HoldProbe", "probe_hold", "hold_warnings", "loop_warnings", "rest_warnings",
           "constant_warnings",
           "probes_apply",
           "degraded_warnings", "SETTLING", "SAMPLES", "GROWTH", "RATE", "OFFSET", "REST",
           "DEGRADED_SHARE"]

#: A probe's length in time constants; and the fewest and most samples it runs.
SETTLING, SAMPLES = 10.0, (100, 5000)
#: Largest amplification of the offset over the probe for which the loop holds
#: whatever its trend; and the growth of the error from the probe's third quarter
#: to its last above which it is still growing.
GROWTH, RATE = 10.0, 1.1
#: The probe's initial offset, relative to each state's range on the design domain.
OFFSET = 1e-6
#: The share of samples without a real root above which a tracked run is told.
DEGRADED_SHARE = 0.05
#: The largest |f(x0, u)| (relative to each state's range, per unit time) of a state
#: that rests (:func:`rest_warnings`).
REST = 1e-5


@dataclass(frozen=True)
class HoldProbe:
    """What the sampled loop did next to one equilibrium (x_e, u_e) of y*.

    Attributes
    ----------
    y, state, input : float, tuple, float
        The held output and the equilibrium.
    samples : int
        How long the probe ran.
    growth : float
        The largest scaled error over the probe's last quarter, over the initial
        offset (inf where the loop stopped).
    rate : float
        That error over the largest of the third quarter.
    status : str
        The probe run's status; ``status_time`` when it stopped.
    """

    y: float
    state: tuple
    input: float
    samples: int
    growth: float
    rate: float
    status: str
    status_time: float | None

    @property
    def holds(self) -> bool:
        """Whether the loop held y*; a probe that stopped at once (an equilibrium on
        the domain's boundary: its offset starts outside) says nothing against it."""
        if self.status != "ok":
            return self.status_time == 0
        return self.growth <= GROWTH or self.rate <= RATE

    def text(self, dt: float) -> str:
        """The warning where the loop does not hold y*."""
        size = max(map(abs, self.state), default=0.0)
        state = ", ".join(f"{(v if abs(v) > 1e-12 * size else 0.0) + 0.0:.4g}"
                          for v in self.state)
        what = (f"grew {self.growth:.3g} times in {self.samples} samples, and grows"
                if self.status == "ok" else
                f"the probe stopped ({self.status}) at t = {self.status_time:.4g}")
        return (f"the sampled loop does not hold y* = {self.y:.4g} at dt = {dt:g}: from "
                f"{OFFSET:g} of the domain's extent off its stable equilibrium (x = ({state}), "
                f"u = {self.input + 0.0:.4g}), {what} (the law's step with this dt, not the "
                "internal dynamics: another dt, gains or controller may hold it)")


def probe_hold(spec: LoopSpec, y: float, state, u: float, run_python,
               eigenvalues=()) -> HoldProbe:
    """Run ``spec``'s loop held at ``y`` from next to the equilibrium (``state``, ``u``),
    whose internal dynamics have ``eigenvalues``, with ``run_python``
    (:func:`flatinput.engines.simulation.run_python`, which calls this module: it
    passes itself)."""
    design = spec.design
    rest = np.asarray(state, dtype=float)
    scale = equilibrium_search(design).extent
    start = rest + OFFSET * scale * np.where(np.arange(design.n) % 2, -1.0, 1.0)
    rates = [abs(complex(e).real) for e in (*error_poles(spec.gains), *eigenvalues)]
    slowest = min([r for r in rates if r > 0] or [1.0 / spec.dt])
    samples = int(np.clip(round(SETTLING / (slowest * spec.dt)), *SAMPLES))
    probe = dataclasses.replace(spec, t_final=samples * spec.dt, u_init=float(u),
                                settle_time=0.0)

    def run() -> HoldProbe:
        result = run_python(probe, Constant(float(y)), list(start))
        errors = np.abs((np.asarray(result.x)[::steps_per_period(spec.dt, spec.h)] - rest)
                        / scale).max(axis=1)
        quarter = len(errors) // 4
        last, third = errors[-quarter:].max(), errors[-2 * quarter:-quarter].max()
        ok = result.status == "ok"
        return HoldProbe(float(y), tuple(map(float, state)), float(u), samples,
                         float(last / OFFSET) if ok else float("inf"),
                         float(last / third) if ok else float("inf"), result.status,
                         result.status_time)
    return design.derived("hold_probe", (repr(probe), float(y), tuple(state)), run)


def hold_warnings(spec: LoopSpec, values, run_python) -> list[str]:
    """The warning of :func:`probe_hold` at the stable equilibria of the output
    ``values`` (at most three: the least, the median and the largest), in one line."""
    values = sorted(set(map(float, values)))
    chosen = sorted({values[0], values[len(values) // 2], values[-1]}) if values else []
    probes = [probe_hold(spec, point.y, b.state, b.input, run_python, b.eigenvalues)
              for point in analyze(spec.design, chosen).points
              for b in point.branches if b.stability == "stable"]
    failed = [p for p in probes if not p.holds]
    also = sorted({p.y for p in failed[1:]} - {failed[0].y}) if failed else []
    return [failed[0].text(spec.dt) + (f"; nor y* = {', '.join(f'{y:.4g}' for y in also)}"
                                       if also else "")] if failed else []


def probes_apply(spec: LoopSpec) -> bool:
    """Whether the hold probes run for ``spec``'s law: a flat-input law that runs the
    internal dynamics forward, on a design with a flat input."""
    law = CONTROLLERS[spec.controller]
    return (law.needs_flat_input and law.integrates_internal_dynamics
            and not spec.design.flat_input_problem)


def loop_warnings(spec: LoopSpec, reference, x0, result, run_python) -> list[str]:
    """A run's warnings: the internal dynamics at the reference's values and, where
    the run did not track, for a flat-input law, whether its sampled loop holds them
    and whether x(0) rests at another input than the compensator starts from.

    The probes explain a failure, so a ``result`` that tracked costs none, and neither
    does it get the fast-internal-mode explanation of a coarse run
    (:func:`~flatinput.symbolic.internal.reference_warnings`).  They run the flat-input
    laws only: NMPC's online optimisation would cost a run's worth, and the
    baselines are compared, not tuned.  Steps without a real root of the law's
    equation are said where the run did not track or they are over
    :data:`DEGRADED_SHARE` of its samples (:func:`degraded_warnings`).  Every law, NMPC
    too, is told where the reference has no exact trajectory
    (:func:`~flatinput.symbolic.crossings.crossing_warnings`).
    """
    tracked = result.tracked
    law = CONTROLLERS[spec.controller]
    if not law.integrates_internal_dynamics:       # (a reference no law tracks exactly)
        return crossing_warnings(spec.design, reference, spec.t_final)
    samples = int(round(float(result.t[-1]) / spec.dt)) if len(result.t) else 0
    out = degraded_warnings(result.metrics.get("degraded_steps"), samples, tracked)
    out += reference_warnings(spec.design, reference, spec.t_final, spec.dt, x0,
                              law.predicts_over_hold, fast_modes=not tracked)
    if not tracked and probes_apply(spec):
        out += hold_warnings(spec, reference_values(reference, spec.t_final)[0], run_python)
    if not tracked and law.uses_compensator and x0 is not None:
        out += rest_warnings(spec, x0)
    if not tracked and x0 is not None:
        out += constant_warnings(spec, x0)
    return out


def constant_warnings(spec: LoopSpec, x0) -> list[str]:
    """Where the filter estimates a model constant that, at x0 resting under u_init
    (:data:`REST`), the measured channels cannot tell from a state: the linearisation
    of the model with the constant (its derivative 0) is unobservable there in a
    direction that moves a state, so that state's estimate can drift while the plant
    stays near x0.  (A disturbance on
    the pendulum's x2 at rest moves x2' exactly as x3 does: 10 of 16 holds, against 16
    with the parameter g, which is unobservable there alone and harmless.)"""
    import sympy as sp
    from ..laws.sensing import (channels, constant_start, estimated_dynamics,
                                observability_matrix)
    constant = spec.sensing["constant"]
    if constant is None:
        return []
    system, n = spec.design.system, spec.design.n
    if not _unrest(spec, x0)(spec.u_init) <= REST:   # (observability at rest: x0 must rest)
        return []
    c = sp.Symbol("_c_")
    x = sp.Matrix([*system.states, c])
    f = sp.Matrix([*estimated_dynamics(system, constant, c), 0])
    h = sp.Matrix([e for _, e in channels(system, spec.measured)])
    point = {**{s: float(v) for s, v in zip(system.states, x0)}, system.input: spec.u_init,
             c: constant_start(system, spec.observer_options), **system.nominal}
    try:
        A = np.array(f.jacobian(x).xreplace(point).evalf(), dtype=float)
        C = np.array(h.jacobian(x).xreplace(point).evalf(), dtype=float)
    except (TypeError, ValueError):        # (not a number there)
        return []
    O = observability_matrix(A, C, n + 1)
    _, values, rows = np.linalg.svd(O)
    null = rows[int(np.sum(values > 1e-9 * max(values.max(), 1.0))):]
    moved = [system.states[i].name for i in range(n)
             if null.size and np.max(np.abs(null[:, i])) > 1e-6]
    if not moved:
        return []
    kind, name = constant
    what = f"the parameter {name}" if kind == "parameter" else f"a disturbance on {name}"
    return [f"at x(0) with u = {spec.u_init:g} the measured channels cannot tell {what} "
            f"from {', '.join(moved)}: the estimate of {', '.join(moved)} can drift while "
            "the plant stays there (estimate a constant that acts elsewhere, or measure "
            "more)"]


def degraded_warnings(degraded, samples: int, tracked) -> list[str]:
    """The warning where the law's equation for u[k] had no real root at ``degraded``
    of ``samples`` samples (a fallback input was taken there), if the run did not
    track or they are over :data:`DEGRADED_SHARE` of them.  (The seed's sine at dt =
    0.025: 362 of 800, settled RMS 1.4e-2 against 1.9e-4 at dt = 0.05, where none.)"""
    if not degraded or not samples or (tracked and degraded < DEGRADED_SHARE * samples):
        return []
    return [f"at {int(degraded)} of {samples} samples the law's equation for u[k] had no "
            "real root, and a fallback input was taken (degraded_steps): the designed error "
            "dynamics did not hold there"]


def _unrest(spec: LoopSpec, x0):
    """``size(u)``: the largest |f_i(x0, u)| relative to state i's range on the design
    domain (per unit time; inf where undefined), which :data:`REST` bounds at rest."""
    rhs = numeric_model(spec.design).nominal_rhs
    scale = equilibrium_search(spec.design).extent
    x = [float(v) for v in x0]

    def size(u: float) -> float:
        with np.errstate(all="ignore"):
            value = np.max(np.abs(np.asarray(rhs(*x, u), dtype=float)) / scale)
        return float(value) if np.isfinite(value) else float("inf")
    return size


def rest_warnings(spec: LoopSpec, x0) -> list[str]:
    """Where ``x0`` rests, f(x0, u*) = 0, but the compensator's history starts at
    another input, u_init: the hint to start it at rest.  (The DC motor of
    ``examples/models/dcmotor_field.yaml`` held at its initial state rests with
    u* = 2.254; over 20 s from the default u_init = 0 it settles to 1.1e-2, from u* to
    3.1e-8.)
    x0 rests where the largest |f_i(x0, u*)| is below :data:`REST` of state i's
    range on the design domain per unit time."""
    from scipy.optimize import minimize_scalar     # (only to explain a failure)
    size = _unrest(spec, x0)
    try:
        best = minimize_scalar(size, bracket=(spec.u_init, spec.u_init + 1.0))
    except (ArithmeticError, ValueError, RuntimeError):
        return []
    u = float(best.x)
    if not (size(u) <= REST and abs(u - spec.u_init) > 1e-3 * (1 + abs(u))):
        return []
    return [f"x(0) rests with u = {u:.6g}, but the compensator's history starts at u_init = "
            f"{spec.u_init:.6g}: --u-init {u:.6g} (u_init={u:.6g}) starts the loop at rest"]
