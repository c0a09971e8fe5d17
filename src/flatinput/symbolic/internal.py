"""Internal dynamics: does the method apply where the output is held?

The paper's method needs stable internal dynamics.  For a held output y* the
plant rests at equilibria (x_e, u_e) with f(x_e, u_e) = 0 and h(x_e) = y*;
there the m = n - r dimensional internal (zero) dynamics are linearised by
the transmission zeros of the Jacobian linearisation (A, B, C): the finite
eigenvalues of the Rosenbrock pencil [[A - sI, B], [C, 0]] (Isidori's normal
form: where the relative degree r is well defined at the point, these are
the eigenvalues of the zero dynamics' Jacobian; for linear systems, exactly
the transmission zeros).

The equilibria are found numerically from the design's own expressions
(:mod:`flatinput.symbolic.equilibria`).  A branch whose point lies where the
relative-degree coefficient b = dPhi_r/du_0 vanishes is ``singular`` (the
pendulum's holds, at u = 0).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .crossings import crossing_warnings
from .equilibria import branches, equilibrium_search
from ..results.inversion import complex_text

__all__ = ["InternalPoint", "InternalDynamics", "analyze", "too_fast", "reference_warnings",
           "reference_values"]

#: Largest |lambda| dt for which a compensator's backward differences follow an
#: internal mode: beyond it the mode is faster than the controller's sample rate.
FAST = 1.0


@dataclass(frozen=True)
class InternalPoint:
    """The branches at one held output value."""

    y: float
    branches: tuple

    @property
    def has_stable_branch(self) -> bool:
        return any(b.stability == "stable" for b in self.branches)


@dataclass(frozen=True)
class InternalDynamics:
    """The internal dynamics of a design over held output values.

    Attributes
    ----------
    order : int
        m = n - r, the dimension of the internal dynamics.
    points : tuple of InternalPoint
    searched : tuple of str
        Where the domain is open, the extent searched (``"x1 in [-98, 102]"``).
    """

    order: int
    points: tuple = field(default_factory=tuple)
    searched: tuple = ()

    def searched_text(self) -> list[str]:
        """The search region's line, where the domain leaves a state open."""
        where = ", ".join(self.searched)
        return [f"where the domain is open, equilibria were searched for {where}"] * bool(where)

    def stable_intervals(self) -> list[tuple[float, float]]:
        """Runs of consecutive output values (in the order given) with a stable branch."""
        runs: list[list[float]] = []       # [first, last] of each run
        open_run = False
        for point in self.points:
            if point.has_stable_branch and open_run:
                runs[-1][1] = point.y
            elif point.has_stable_branch:
                runs.append([point.y, point.y])
            open_run = point.has_stable_branch
        return [(first, last) for first, last in runs]

    def summary(self) -> list[str]:
        """The branches as lines of text, runs of held values alike in one line, and
        where the internal dynamics are stable (the design report's section 7)."""
        def branches(point):
            return "; ".join(
                f"u = {b.input + 0.0:.4g}, eigenvalues "
                f"{', '.join(complex_text(e) for e in b.eigenvalues) or 'none'}: {b.stability}"
                + (f" ({b.continuum_text()})" if b.continuum else "")
                for b in point.branches) or "no equilibrium in the domain"
        lines = [f"order m = {self.order}; at each held y*, the equilibria in the domain, their "
                 "input and the eigenvalues of the internal dynamics"]
        for text, run in itertools.groupby(self.points, key=branches):
            ys = [p.y for p in run]
            lines.append(f"y* = {ys[0]:.4g}: {text}" if len(ys) == 1 else
                         f"y* from {ys[0]:.4g} to {ys[-1]:.4g} ({len(ys)} values): {text}")
        lines += [*self.searched_text(), f"stable internal dynamics for y* in {self.stable_text()}"]
        if all(b.stability == "singular" for p in self.points for b in p.branches) and any(
                p.branches for p in self.points):
            lines.append("every branch is singular (the relative degree drops there): the "
                         "discrete compensators are built to pass it, as in the seed's pendulum")
        return lines

    def to_dict(self) -> dict:
        return {"order": self.order, "searched": list(self.searched),
                "points": [{"y": p.y, "branches": [b.to_dict() for b in p.branches]}
                           for p in self.points]}

    def table(self) -> str:
        """A readable table: y*, branch, state, input, eigenvalues, verdict."""
        lines = [f"internal dynamics of order m = {self.order}",
                 f"{'y*':>10}  {'#':>2}  {'state':<34} {'input':>11}  {'eigenvalues':<28} verdict"]
        for point in self.points:
            if not point.branches:
                lines.append(f"{point.y:>10.4g}   -  no equilibrium in the design domain")
            for i, b in enumerate(point.branches, 1):
                state = "(" + ", ".join(f"{v + 0.0:.4g}" for v in b.state) + ")"
                eig = ", ".join(complex_text(e) for e in b.eigenvalues) or "-"
                lines.append(f"{point.y:>10.4g}  {i:>2}  {state:<34} {b.input + 0.0:>11.4g}  "
                             f"{eig:<28} {b.stability}")
                lines += [f"{'':>16}{b.continuum_text()}"] * bool(b.continuum)
        lines += [*self.searched_text(), f"stable branches for y* in: {self.stable_text()}"]
        return "\n".join(lines)

    def stable_text(self) -> str:
        """:meth:`stable_intervals` as text: ``[a, b], ...`` or ``none of the values``."""
        intervals = self.stable_intervals()
        return (", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in intervals) if intervals
                else "none of the values")


def analyze(design, output_values: Sequence[float] | None = None) -> InternalDynamics:
    """The equilibrium branches and internal dynamics at held output values.

    Parameters
    ----------
    design : FlatInputDesign
    output_values : sequence of float, optional
        The y* to hold (default: eleven values over the output's range on the
        design domain's samples).

    Returns
    -------
    InternalDynamics
    """
    eq = equilibrium_search(design)
    if output_values is None:
        values = eq.residual(np.column_stack([eq.samples, np.zeros(len(eq.samples))]))[:, -1]
        values = values[np.isfinite(values)]
        low, high = (float(values.min()), float(values.max())) if len(values) else (-1.0, 1.0)
        output_values = list(np.linspace(low, high, 11))
    points = []
    for y in map(float, output_values):
        if y not in eq.points:       # each held output is solved once per design
            eq.points[y] = InternalPoint(y, tuple(branches(design, eq, y)))
        points.append(eq.points[y])
    return InternalDynamics(design.m, tuple(points), tuple(eq.opened))


def reference_warnings(design, reference, t_final: float, dt: float,
                       x0: Sequence[float] | None = None, predicts_hold: bool = False,
                       fast_modes: bool = True) -> list[str]:
    """What the internal dynamics say about tracking ``reference`` with period ``dt``.

    The values the reference holds (rests at over two of 41 samples; five
    quantiles of them) are the held outputs to analyse: a warning where no
    equilibrium there has stable internal dynamics (none at all, or only
    unstable or marginal ones; a moving reference, a ramp or a sine, holds
    none and gets no such warning), where ``x0``
    starts next to an unstable or marginal branch, and where an internal
    eigenvalue of a stable branch at a value the reference takes is faster than
    the sample rate (|lambda| dt > 1): a law held over the period tracks it
    coarsely, and a law that ``predicts_hold`` (the sampled law) is not warned
    about it (the Van de Vusse CSTR, |lambda| dt = 2.5: the continuous law 3.4e-2,
    the sampled law 1.9e-4 settled RMS; the rule misses that the continuous law there
    fails at smaller dt too, 0.48 at dt = 0.001 h: :mod:`flatinput.engines.holds` probes
    that).  That last warning explains a coarse run; without ``fast_modes`` it is left
    out (``simulate`` leaves it out where the run tracked: the boost converter's
    |lambda| dt = 1.7 tracks).  A branch where the relative degree is
    singular is no warning: the discrete compensators are built to pass it
    (the seed's pendulum holds); ``analyze`` and the design report show it.  Where
    the reference meets that singular set at an instant the compensator cannot pass
    with a real input, no law tracks it exactly there
    (:func:`~flatinput.symbolic.crossings.crossing_warnings`).
    """
    if design.m == 0 or design.flat_input_problem:     # (none: the method does not apply)
        return []
    eq = equilibrium_search(design)
    identity = _reference_key(reference)
    key = None if identity is None else (identity, float(t_final), float(dt),
                                         None if x0 is None else tuple(map(float, x0)),
                                         bool(predicts_hold), bool(fast_modes))
    if key is not None and key in eq.warnings:        # a repeated run costs nothing
        return list(eq.warnings[key])
    out = _reference_warnings(design, eq, reference, t_final, dt, x0,
                              predicts_hold or not fast_modes)
    if key is not None:
        eq.warnings[key] = out
    return list(out)


def _reference_key(reference):
    """What identifies a reference's values (None: not known, do not remember)."""
    expression = getattr(reference, "expression", None)
    if expression is not None:
        return ("expression", expression)
    value = getattr(reference, "value", None)
    return None if value is None else ("constant", float(value))


def _reference_warnings(design, eq, reference, t_final, dt, x0, predicts_hold) -> list[str]:
    out = []
    start = analyze(design, [round(float(reference.derivatives(0.0, 0)[0]), 9)]).points[0]
    if x0 is not None and start.has_stable_branch:   # else the warning below says it
        with np.errstate(over="ignore"):     # (an x0 of 1e300 is far from every branch)
            nearest = min(start.branches, key=lambda b: float(np.linalg.norm(
                (np.asarray(b.state) - np.asarray(x0, dtype=float)) / eq.extent)))
        if nearest.stability in ("unstable", "marginal"):
            out.append(f"x(0) starts next to the {nearest.stability} branch at y* = "
                       f"{start.y:.4g} (x = ({', '.join(f'{v:.4g}' for v in nearest.state)}), "
                       f"u = {nearest.input + 0.0:.4g}): its internal dynamics are not stable")
    values, held_values = reference_values(reference, t_final)
    analysis = analyze(design, values)
    bad = [p for p in analyze(design, held_values).points if not p.has_stable_branch and (
        not p.branches or any(b.stability != "singular" for b in p.branches))] \
        if held_values else []
    if bad:
        verdicts = sorted({b.stability for p in bad for b in p.branches} - {"singular"}) or [
            "no equilibrium"]
        where = (f"y* = {bad[0].y:.4g}" if len(bad) == 1 else
                 f"y* from {min(p.y for p in bad):.4g} to {max(p.y for p in bad):.4g}")
        details = ", ".join(v if v != "det Q = 0" else "det Q = 0: no flat input exists there"
                            for v in verdicts)
        out.append(f"held at {where}, no equilibrium in the domain has stable internal "
                   f"dynamics ({details}): the method needs them "
                   "(flatinput analyze shows the branches)")
    # (on the branches a run can track: an unstable one is warned about above)
    fast = [] if predicts_hold else [(p.y, e) for p in analysis.points
                                     for e in too_fast(p, dt, stable_only=True)]
    if fast:
        y, e = max(fast, key=lambda item: abs(item[1]))
        out.append(f"an internal eigenvalue {complex_text(e)} (at y* = {y:.4g}) is fast for "
                   f"dt = {dt:g}: |lambda| dt = {abs(e) * dt:.3g} > {FAST:g}; a law held "
                   "over the period tracks it coarsely (--controller sampled predicts over "
                   "the hold)")
    return out + crossing_warnings(design, reference, t_final)


def reference_values(reference, t_final: float) -> tuple[list[float], list[float]]:
    """The values of ``reference`` over [0, t_final] to analyse, and those it holds.

    Five quantiles of 41 samples; a value is held where the reference rests there
    over two samples (a fortieth of the run): a moving reference (a ramp, a sine)
    passes its values, it holds none.
    """
    rows = reference.samples(np.linspace(0, t_final, 41), 1)
    samples = rows[:, 0]
    rest = np.abs(rows[:, 1]) <= 1e-9 * (1 + np.abs(samples))
    held = samples[:-1][rest[:-1] & rest[1:]]
    return _quantiles(samples), _quantiles(held) if len(held) else []


def _quantiles(samples) -> list[float]:
    return sorted({round(float(v), 9) for v in np.quantile(samples, [0, 0.25, 0.5, 0.75, 1])})


def too_fast(point: InternalPoint, dt: float, stable_only: bool = False) -> list[complex]:
    """The internal eigenvalues of ``point``'s non-singular branches (or only its stable
    ones) with |lambda| dt > FAST."""
    return [e for b in point.branches if b.stability != "singular"
            and (b.stability == "stable" or not stable_only)
            for e in b.eigenvalues if abs(e) * dt > FAST]
