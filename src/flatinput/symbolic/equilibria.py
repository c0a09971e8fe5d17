"""Equilibria of a design: where the plant can rest with its output held, and the
linearisation there.

For a held output y* the plant rests at equilibria (x_e, u_e) with f(x_e, u_e) = 0
and h(x_e) = y*, found by a vectorised Newton iteration on (f(x, u), h(x) - y*) = 0
from the domain's samples, the initial state and points at every scale over the
search region (far beyond the samples where the domain is open:
:func:`~flatinput.model.numeric.search_region`), each start's input the
least-squares u of f(x, u) = 0, the solutions deduplicated.  At each, the internal
eigenvalues are the transmission zeros of the Jacobian linearisation (A, B, C)
(:func:`transmission_zeros`); :mod:`flatinput.symbolic.internal` reads them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import sympy as sp

from .forms import input_symbol
from .kernels import kernel_expressions
from ..model.numeric import (angle_states, compile_numeric, sample_domain, search_region,
                             turn_starts, wide_starts)
from .printers import array_function

__all__ = ["Branch", "EquilibriumSearch", "equilibrium_search", "branches",
           "transmission_zeros"]


@dataclass(frozen=True)
class Branch:
    """One equilibrium with output y*: its state, input, internal eigenvalues, verdict.

    ``stability`` is ``"stable"`` (every internal eigenvalue has Re < 0),
    ``"marginal"`` (none Re > 0, some on the axis), ``"unstable"`` (one Re > 0),
    ``"singular"`` (the point lies where the relative degree jumps: the
    compensator has no solution there) or ``"det Q = 0"`` (the point lies where
    the observability matrix is singular: the flat input is not defined there).
    """

    state: tuple
    input: float
    eigenvalues: tuple        # complex
    stability: str
    #: Where the equilibria form a continuum through ``state`` (the Jacobian of
    #: (f, h - y*) is singular): (state name, lowest, highest) of each coordinate
    #: that moves along it, over the solutions found; empty for an isolated one.
    continuum: tuple = ()

    def to_dict(self) -> dict:
        return {"state": list(self.state), "input": self.input,
                "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
                "stability": self.stability,
                "continuum": [{"state": name, "from": low, "to": high}
                              for name, low, high in self.continuum]}

    def continuum_text(self) -> str:
        """``"a continuum of equilibria, found with x3 from -3.1 to 3.1"``, or empty for
        an isolated equilibrium."""
        return ("a continuum of equilibria, found with " + ", ".join(
            f"{name} from {low + 0.0:.4g} to {high + 0.0:.4g}"
            for name, low, high in self.continuum) if self.continuum else "")


class EquilibriumSearch:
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
        # each state's range over the samples: the scale its deviations are judged by
        self.extent = np.ptp(self.samples, axis=0) + 1e-12
        # det Q: an equilibrium where it vanishes (next to its size over the domain's
        # samples) has no flat input
        self.det_q: Callable | None = None
        self.det_size = 1.0
        if design.observability_zero_set.on_domain != "nonzero":
            self.det_q = array_function([pieces["det_q"]], x, nominal)
            with np.errstate(all="ignore"):
                sizes = np.abs(np.ravel(self.det_q(*self.samples.T)[0]))
            sizes = sizes[np.isfinite(sizes)]
            self.det_size = float(np.median(sizes)) if len(sizes) else 1.0
        # what the internal-dynamics analysis has found (flatinput.symbolic.internal)
        self.points: dict = {}       # held output -> InternalPoint
        self.warnings: dict = {}     # (reference, t_final, dt, x0) -> warnings
        # an open domain is searched far beyond its samples (a boost converter's 30 V)
        used = [*f, h[0]]        # (an angle is told by how the states enter: no values)
        self.region, self.opened = search_region(x, system.domain, nominal, used,
                                                 system.initial_state, self.samples)
        anchor = np.zeros(n) if system.initial_state is None else np.asarray(
            system.initial_state, dtype=float)
        self.angles = angle_states(x, used)
        self.starts = np.concatenate([self.samples, turn_starts(self.angles, anchor),
                                      wide_starts(self.region, 64, rng)])

    def inside(self, X):
        inside = np.all((X >= self.region[:, 0]) & (X <= self.region[:, 1]), axis=1)
        if self.margins is None:
            return inside
        with np.errstate(invalid="ignore"):
            return inside & np.all(self.margins(X) > 0, axis=1)


def equilibrium_search(design) -> EquilibriumSearch:
    """The design's search (built once per design)."""
    return design.derived("internal_equations", None, lambda: EquilibriumSearch(design))


def branches(design, eq: EquilibriumSearch, y: float) -> list[Branch]:
    """The equilibria with output ``y``: Newton from every start, those in the domain and
    the search region, deduplicated, by input."""
    n = eq.n
    starts = eq.starts
    Z = np.column_stack([starts, _least_squares_inputs(eq, starts)])
    # Newton on the starts still moving: most have settled or left the numbers within ten
    # steps (the pinv of 130 Jacobians for 40 steps was most of an analysis)
    moving = np.arange(len(Z))
    with np.errstate(all="ignore"):
        for _ in range(40):
            if not len(moving):
                break
            Zm = Z[moving]
            F = eq.residual(Zm)
            F[:, -1] -= y
            J = eq.jacobian(Zm).reshape(-1, n + 1, n + 1)
            good = np.all(np.isfinite(F), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
            step = np.zeros_like(Zm)
            if good.any():   # least-squares steps (pinv is batched and copes with rank loss)
                step[good] = (np.linalg.pinv(J[good]) @ F[good][..., None])[..., 0]
            Z[moving] = np.where(good[:, None], Zm - step, np.nan)
            # (a start that no longer moves in floating point would stay where it is)
            moving = moving[good & np.any((Zm - step) != Zm, axis=1)]
        F = eq.residual(Z)
        F[:, -1] -= y
    scale = 1.0 + np.abs(Z).max(axis=1)
    converged = np.all(np.isfinite(F), axis=1) & (np.abs(F).max(axis=1) <= 1e-9 * scale)
    found = Z[converged]
    for i in eq.angles:          # an angle's solution, the same point in the region's turn
        low = eq.region[i, 0]
        found[:, i] = low + np.mod(found[:, i] - low, 2 * np.pi)
    found = found[eq.inside(found[:, :n])] if len(found) else found
    unique: list[np.ndarray] = []
    for z in found:
        if all(np.max(np.abs(z - w)) > 1e-6 * (1 + np.max(np.abs(w))) for w in unique):
            unique.append(z)
    unique.sort(key=lambda z: float(z[-1]))
    return _continua(design, eq, y, [_branch(design, eq, z) for z in unique])


def _continua(design, eq: EquilibriumSearch, y: float, found: list[Branch]) -> list[Branch]:
    """``found`` with each continuum of equilibria as one branch: solutions where the
    Jacobian of (f, h - y*) is singular, alike in verdict and in every coordinate
    that does not move along its null direction (the TORA at rest, any angle)."""
    names = [s.name for s in design.system.states]
    kept: list[Branch] = []
    groups: dict = {}
    for branch in found:
        z = np.array([*branch.state, branch.input])
        J = eq.jacobian(z[None]).reshape(eq.n + 1, eq.n + 1)
        _, singular, vt = np.linalg.svd(J)
        if not singular[-1] <= 1e-8 * max(singular[0], 1e-300):
            kept.append(branch)
            continue
        free = tuple(bool(v) for v in np.abs(vt[-1]) > 1e-3)
        fixed = tuple(np.round(z[[not f for f in free]], 6).tolist())
        groups.setdefault((branch.stability, free, fixed), []).append(branch)
    for (_, free, _), members in groups.items():
        states = np.array([m.state for m in members])
        moving = tuple((names[i], float(states[:, i].min()), float(states[:, i].max()))
                       for i in range(eq.n) if free[i])
        first = min(members, key=lambda m: float(np.linalg.norm(m.state)))
        kept.append(replace(first, continuum=moving))
    return sorted(kept, key=lambda b: b.input)


def _least_squares_inputs(eq: EquilibriumSearch, X) -> np.ndarray:
    """For each state, the u that makes f(x, u) smallest to first order from u = u_op;
    where that is not finite (f(x, u_op) only a limit, as qc (1 - exp(-k3/qc)) at
    qc = 0), the best such u from inputs of every scale around u_op."""
    def step(X, start):          # the least-squares input from ``start`` and |f| there
        Z = np.column_stack([X, np.full(len(X), start)])
        with np.errstate(all="ignore"):
            f0 = eq.residual(Z)[:, :-1]
            fu = eq.jacobian(Z).reshape(-1, eq.n + 1, eq.n + 1)[:, :-1, -1]
            u = start - np.sum(fu * f0, axis=1) / np.sum(fu * fu, axis=1)
            left = np.linalg.norm(eq.residual(np.column_stack([X, u]))[:, :-1], axis=1)
        return u, np.where(np.isfinite(u) & np.isfinite(left), left, np.inf)
    u, _ = step(X, eq.u_op)
    lost = ~np.isfinite(u)
    if lost.any():
        best, size = np.full(lost.sum(), np.nan), np.full(lost.sum(), np.inf)
        for start in (eq.u_op + s * 10.0 ** k for k in range(-2, 5) for s in (1, -1)):
            v, left = step(X[lost], start)
            best, size = np.where(left < size, v, best), np.minimum(left, size)
        u[lost] = best
    return np.where(np.isfinite(u), u, eq.u_op)


def _branch(design, eq: EquilibriumSearch, z: np.ndarray) -> Branch:
    n = eq.n
    J = eq.jacobian(z[None]).reshape(n + 1, n + 1)
    A, B, C = J[:n, :n], J[:n, n:], J[n:, :n]
    zeros = transmission_zeros(A, B, C)
    if eq.det_q is not None and _det_vanishes(eq, z[:n]):
        stability = "det Q = 0"
    elif _vanishes(eq.b(*z), z):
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


def _det_vanishes(eq: EquilibriumSearch, x) -> bool:
    """Whether det Q is zero at ``x`` (or undefined), next to its size on the domain."""
    value = float(np.asarray(eq.det_q(*x)[0]).ravel()[0]) if eq.det_q else 1.0
    return not np.isfinite(value) or abs(value) <= 1e-9 * eq.det_size


def _vanishes(values, point) -> bool:
    """Whether a function whose value and gradient at ``point`` are ``values`` is zero
    there, to the rounding its gradient allows (or undefined)."""
    value, *grad = (float(np.asarray(v).ravel()[0]) for v in values)
    norm = float(np.sqrt(np.sum(np.square(grad))))
    return not np.isfinite(value) or abs(value) <= 1e-9 * (
        1.0 + norm * (1.0 + np.max(np.abs(point))))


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
