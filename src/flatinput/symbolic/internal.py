"""Internal dynamics: does the method apply where the output is held?

The paper's method needs stable internal dynamics.  For a held output y* the
plant rests at equilibria (x_e, u_e) with f(x_e, u_e) = 0 and h(x_e) = y*;
there the m = n - r dimensional internal (zero) dynamics are linearised by
the transmission zeros of the Jacobian linearisation (A, B, C): the finite
eigenvalues of the Rosenbrock pencil [[A - sI, B], [C, 0]] (Isidori's normal
form: where the relative degree r is well defined at the point, these are
the eigenvalues of the zero dynamics' Jacobian; for linear systems, exactly
the transmission zeros).

Equilibria are found numerically from the design's own expressions: a
vectorised Newton iteration on (f(x, u), h(x) - y*) = 0 from the domain's samples,
the initial state and points at every scale over the search region (far beyond the
samples where the domain is open: :func:`~flatinput.model.numeric.search_region`),
each start's input the least-squares u of f(x, u) = 0, the solutions deduplicated.  A branch
whose point lies where the relative-degree coefficient b = dPhi_r/du_0
vanishes is ``singular`` (the pendulum's holds, at u = 0).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import sympy as sp

from .forms import input_symbol
from .kernels import kernel_expressions
from ..model.numeric import compile_numeric, sample_domain, search_region, wide_starts
from ..results.inversion import complex_text
from .printers import array_function

__all__ = ["Branch", "InternalPoint", "InternalDynamics", "analyze", "too_fast",
           "reference_warnings", "transmission_zeros"]

#: Largest |lambda| dt for which a compensator's backward differences follow an
#: internal mode: beyond it the mode is faster than the controller's sample rate.
FAST = 1.0


@dataclass(frozen=True)
class Branch:
    """One equilibrium with output y*: its state, input, internal eigenvalues, verdict.

    ``stability`` is ``"stable"`` (every internal eigenvalue has Re < 0),
    ``"marginal"`` (none Re > 0, some on the axis), ``"unstable"`` (one Re > 0)
    or ``"singular"`` (the point lies where the relative degree jumps: the
    compensator has no solution there).
    """

    state: tuple
    input: float
    eigenvalues: tuple        # complex
    stability: str

    def to_dict(self) -> dict:
        return {"state": list(self.state), "input": self.input,
                "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
                "stability": self.stability}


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
        runs, start, last = [], None, None
        for point in self.points:
            if point.has_stable_branch:
                start = point.y if start is None else start
                last = point.y
            elif start is not None:
                runs.append((start, last))
                start = None
        if start is not None:
            runs.append((start, last))
        return runs

    def summary(self) -> list[str]:
        """The branches as lines of text, runs of held values alike in one line, and
        where the internal dynamics are stable (the design report's section 7)."""
        def branches(point):
            return "; ".join(
                f"u = {b.input + 0.0:.4g}, eigenvalues "
                f"{', '.join(complex_text(e) for e in b.eigenvalues) or 'none'}: {b.stability}"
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
        lines += [*self.searched_text(), f"stable branches for y* in: {self.stable_text()}"]
        return "\n".join(lines)

    def stable_text(self) -> str:
        """:meth:`stable_intervals` as text: ``[a, b], ...`` or ``none of the values``."""
        intervals = self.stable_intervals()
        return (", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in intervals) if intervals
                else "none of the values")


class _Equations:
    """Vectorised f, h, their Jacobians and the relative-degree coefficient of a design."""

    def __init__(self, design):
        system = design.system
        x, u = list(system.states), system.input
        n = len(x)
        f = sp.Matrix(system.dynamics)
        h = sp.Matrix([system.output])
        args = [*x, u]
        nominal = system.nominal
        self.n = n
        self.u_op = system.operating_value
        self.residual = compile_numeric([*f, h[0]], args, nominal)
        jac = sp.Matrix([*f, h[0]]).jacobian(args)
        self.jacobian = compile_numeric(list(jac), args, nominal)
        # b = dPhi_r/du_0 and its gradient in (x, u_0), engine-native for large models
        pieces = kernel_expressions(design)
        self.b = array_function([pieces["rd_coefficient"], *pieces["rd_gradient"]],
                                [*x, input_symbol(0)], nominal)
        margins = [rel.gts - rel.lts for rel in system.domain]
        self.margins = compile_numeric(margins, x, nominal) if margins else None
        rng = np.random.default_rng(0)
        self.samples = sample_domain(x, system.domain, nominal, 64, rng)
        self.points: dict = {}       # held output -> InternalPoint
        self.warnings: dict = {}     # (reference, t_final, dt, x0) -> warnings
        # an open domain is searched far beyond its samples (a boost converter's 30 V)
        self.region, self.opened = search_region(
            x, system.domain, nominal, [e.subs(nominal) for e in (*f, h[0])],
            system.initial_state, self.samples)
        anchor = [] if system.initial_state is None else [system.initial_state]
        self.starts = np.concatenate([self.samples, np.reshape(anchor, (-1, n)),
                                      wide_starts(self.region, 64, rng)])

    def inside(self, X):
        inside = np.all((X >= self.region[:, 0]) & (X <= self.region[:, 1]), axis=1)
        if self.margins is None:
            return inside
        with np.errstate(invalid="ignore"):
            return inside & np.all(self.margins(X) > 0, axis=1)


def _equations(design) -> _Equations:
    return design.derived("internal_equations", None, lambda: _Equations(design))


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
    eq = _equations(design)
    if output_values is None:
        values = eq.residual(np.column_stack([eq.samples, np.zeros(len(eq.samples))]))[:, -1]
        values = values[np.isfinite(values)]
        low, high = (float(values.min()), float(values.max())) if len(values) else (-1.0, 1.0)
        output_values = np.linspace(low, high, 11)
    points = []
    for y in map(float, output_values):
        if y not in eq.points:       # each held output is solved once per design
            eq.points[y] = InternalPoint(y, tuple(_branches(design, eq, y)))
        points.append(eq.points[y])
    return InternalDynamics(design.m, tuple(points), tuple(eq.opened))


def reference_warnings(design, reference, t_final: float, dt: float,
                       x0: Sequence[float] | None = None) -> list[str]:
    """What the internal dynamics say about tracking ``reference`` with period ``dt``.

    The values the reference holds (rests at over two of 41 samples; five
    quantiles of them) are the held outputs to analyse: a warning where no
    equilibrium there has stable internal dynamics (none at all, or only
    unstable or marginal ones; a moving reference, a ramp or a sine, holds
    none and gets no such warning), where ``x0``
    starts next to an unstable or marginal branch, and where an internal
    eigenvalue at a value the reference takes is faster than the sample rate
    (|lambda| dt > 1), which no
    discrete compensator here follows.  A branch where the relative degree is
    singular is no warning: the discrete compensators are built to pass it
    (the seed's pendulum holds); ``analyze`` and the design report show it.
    """
    if design.m == 0:
        return []
    eq = _equations(design)
    identity = _reference_key(reference)
    key = None if identity is None else (identity, float(t_final), float(dt),
                                         None if x0 is None else tuple(map(float, x0)))
    if key is not None and key in eq.warnings:        # a repeated run costs nothing
        return list(eq.warnings[key])
    out = _reference_warnings(design, eq, reference, t_final, dt, x0)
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


def _reference_warnings(design, eq, reference, t_final, dt, x0) -> list[str]:
    out = []
    start = analyze(design, [round(float(reference.derivatives(0.0, 0)[0]), 9)]).points[0]
    if x0 is not None and start.has_stable_branch:   # else the warning below says it
        spread = np.ptp(eq.samples, axis=0) + 1e-12
        nearest = min(start.branches, key=lambda b: float(np.linalg.norm(
            (np.asarray(b.state) - np.asarray(x0, dtype=float)) / spread)))
        if nearest.stability in ("unstable", "marginal"):
            out.append(f"x(0) starts next to the {nearest.stability} branch at y* = "
                       f"{start.y:.4g} (x = ({', '.join(f'{v:.4g}' for v in nearest.state)}), "
                       f"u = {nearest.input + 0.0:.4g}): its internal dynamics are not stable")
    rows = np.array([reference.derivatives(t, 1)[:2] for t in np.linspace(0, t_final, 41)],
                    dtype=float)
    samples = rows[:, 0]
    values = sorted({round(v, 9) for v in np.quantile(samples, [0, 0.25, 0.5, 0.75, 1])})
    analysis = analyze(design, values)
    # a value is held where the reference rests there over two samples (a fortieth of
    # the run): a moving reference (a ramp, a sine) passes its values, it holds none
    rest = np.abs(rows[:, 1]) <= 1e-9 * (1 + np.abs(samples))
    held = samples[:-1][rest[:-1] & rest[1:]]
    held_values = (sorted({round(v, 9) for v in np.quantile(held, [0, 0.25, 0.5, 0.75, 1])})
                   if len(held) else [])
    bad = [p for p in analyze(design, held_values).points if not p.has_stable_branch and (
        not p.branches or any(b.stability != "singular" for b in p.branches))] \
        if held_values else []
    if bad:
        verdicts = sorted({b.stability for p in bad for b in p.branches} - {"singular"}) or [
            "no equilibrium"]
        where = (f"y* = {bad[0].y:.4g}" if len(bad) == 1 else
                 f"y* from {min(p.y for p in bad):.4g} to {max(p.y for p in bad):.4g}")
        out.append(f"held at {where}, no equilibrium in the domain has stable internal "
                   f"dynamics ({', '.join(verdicts)}): the method needs them "
                   "(flatinput analyze shows the branches)")
    fast = [(p.y, e) for p in analysis.points for e in too_fast(p, dt)]
    if fast:
        y, e = max(fast, key=lambda item: abs(item[1]))
        out.append(f"an internal eigenvalue {complex_text(e)} (at y* = {y:.4g}) is fast for "
                   f"dt = {dt:g}: |lambda| dt = {abs(e) * dt:.3g} > {FAST:g}; the discrete "
                   "compensator cannot follow it")
    return out


def _branches(design, eq: _Equations, y: float) -> list[Branch]:
    n = eq.n
    starts = eq.starts
    Z = np.column_stack([starts, _least_squares_inputs(eq, starts)])
    with np.errstate(all="ignore"):
        for _ in range(40):
            F = eq.residual(Z)
            F[:, -1] -= y
            J = eq.jacobian(Z).reshape(-1, n + 1, n + 1)
            good = np.all(np.isfinite(F), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
            step = np.zeros_like(Z)
            if good.any():   # least-squares steps (pinv is batched and copes with rank loss)
                step[good] = (np.linalg.pinv(J[good]) @ F[good][..., None])[..., 0]
            Z = np.where(good[:, None], Z - step, np.nan)
        F = eq.residual(Z)
        F[:, -1] -= y
    scale = 1.0 + np.abs(Z).max(axis=1)
    converged = np.all(np.isfinite(F), axis=1) & (np.abs(F).max(axis=1) <= 1e-9 * scale)
    found = Z[converged]
    found = found[eq.inside(found[:, :n])] if len(found) else found
    unique: list[np.ndarray] = []
    for z in found:
        if all(np.max(np.abs(z - w)) > 1e-6 * (1 + np.max(np.abs(w))) for w in unique):
            unique.append(z)
    unique.sort(key=lambda z: float(z[-1]))
    return [_branch(design, eq, z) for z in unique]


def _least_squares_inputs(eq: _Equations, X) -> np.ndarray:
    """For each state, the u that makes f(x, u) smallest to first order from u = u_op."""
    Z = np.column_stack([X, np.full(len(X), eq.u_op)])
    with np.errstate(all="ignore"):
        f0 = eq.residual(Z)[:, :-1]
        fu = eq.jacobian(Z).reshape(-1, eq.n + 1, eq.n + 1)[:, :-1, -1]
        denominator = np.sum(fu * fu, axis=1)
        u = eq.u_op - np.sum(fu * f0, axis=1) / denominator
    return np.where(np.isfinite(u), u, eq.u_op)


def _branch(design, eq: _Equations, z: np.ndarray) -> Branch:
    n = eq.n
    J = eq.jacobian(z[None]).reshape(n + 1, n + 1)
    A, B, C = J[:n, :n], J[:n, n:], J[n:, :n]
    b, *grad = (float(np.asarray(v).ravel()[0]) for v in eq.b(*z))
    norm = float(np.sqrt(np.sum(np.square(grad))))
    singular = not np.isfinite(b) or abs(b) <= 1e-9 * (1.0 + norm * (1.0 + np.max(np.abs(z))))
    zeros = transmission_zeros(A, B, C)
    if singular:
        stability = "singular"
    else:
        tol = 1e-9 * (1.0 + max((abs(e) for e in zeros), default=0.0))
        if any(e.real > tol for e in zeros):
            stability = "unstable"
        elif any(abs(e.real) <= tol for e in zeros):
            stability = "marginal"
        else:
            stability = "stable"
    return Branch(tuple(float(v) for v in z[:n]), float(z[n]), tuple(zeros), stability)


def transmission_zeros(A, B, C, D=None) -> list[complex]:
    """Finite generalized eigenvalues of the Rosenbrock pencil of (A, B, C, D), sorted.

    Examples
    --------
    >>> A = [[0, 1], [-2, -3]]; B = [[0], [1]]; C = [[3, 1]]     # (s + 3) / (s^2 + 3 s + 2)
    >>> [round(z.real, 12) for z in transmission_zeros(A, B, C)]
    [-3.0]
    """
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    n = A.shape[0]
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(D)
    M = np.block([[A, B], [C, D]])
    N = np.block([[np.eye(n), np.zeros_like(B)], [np.zeros_like(C), np.zeros_like(D)]])
    import scipy.linalg        # here, not at import: it costs 0.17 s of every start-up
    alpha, beta = scipy.linalg.eig(M, N, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-12 * np.maximum(1.0, np.abs(alpha))
    values = alpha[finite] / beta[finite]
    return sorted((complex(v) for v in values), key=lambda v: (v.real, v.imag))


def too_fast(point: InternalPoint, dt: float) -> list[complex]:
    """The internal eigenvalues of ``point``'s non-singular branches with |lambda| dt > FAST."""
    return [e for b in point.branches if b.stability != "singular"
            for e in b.eigenvalues if abs(e) * dt > FAST]
