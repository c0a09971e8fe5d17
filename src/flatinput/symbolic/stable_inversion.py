"""Stable inversion of the compensator equation along a reference (Devasia, Chen & Paden 1996).

Along a reference y*(t), the compensator p(y, u_0..u_m) = p_f(y) u_f with
p_f u_f = y_n - q(y) is an ODE of order m in the input:

    G(Y*(t), u, u', ..., u^(m)) = p(Y*, u_0..u_m) + q(Y*) - y*^(n) = 0,

affine in u^(m) (the highest input derivative enters through one last
differentiation).  Its linearisation at an equilibrium is the internal
dynamics.  Integrated forward through a non-minimum-phase branch it diverges;
its *bounded* solution is non-causal instead: the unstable modes are
integrated backward from the end, the stable ones forward from the start.
For a reference at rest before t0 and after t1 (a rest-to-rest transition),
the solution is a two-point boundary-value problem on [t0 - preview, t1 + post]
(:func:`scipy.integrate.solve_bvp`): at the left end the deviation from the
start equilibrium lies in the unstable subspace of the linearisation there,
at the right end in the stable subspace of the end equilibrium.  The input
moves before t0 (pre-actuation) by exp(lambda_u (t - t0)); the preview that
makes this part smaller than ``tolerance`` is ln(1 / tolerance) / min Re
lambda_u, and a shorter one is allowed and its cost measured
(:attr:`StableInversion.truncation`).  The state follows as
x* = X(Y*, u*, ..., u*^(m-1)), the design's output-state map.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import sympy as sp

from ..errors import DesignError, OptionError
from ..model.numeric import compile_numeric
from ..results.inversion import StableInversion, complex_text
from .internal import analyze

__all__ = ["StableInversion", "stable_inversion"]

#: Relative size of the pre-/post-actuation left out by the default windows.
TOLERANCE = 1e-10
#: The most collocation nodes solve_bvp may use (each costs reference evaluations).
MAX_NODES = 50_000


class _InputODE:
    """u^(m) = F(Y, u_0..u_{m-1}) from the compensator, vectorised, with its Jacobian."""

    def __init__(self, design):
        if design.m == 0:
            raise DesignError("m = 0: the compensator is static, there are no internal "
                              "dynamics to invert (the feedforward controller is exact)")
        if design.compensator is None:
            raise DesignError("stable inversion needs the compensator in closed form "
                              f"({design.io_original_reason or 'no flat I/O form'})")
        n, m = design.n, design.m
        ys, us = design.output_derivative_symbols, design.input_derivative_symbols
        G = design.io_original.p + design.io_flat.q - ys[n]
        top = us[m]
        a = sp.diff(G, top)
        if sp.diff(a, top) != 0 and sp.expand(sp.diff(a, top)) != 0:
            raise DesignError(f"the compensator equation is not affine in {top}; stable "
                              "inversion needs u^(m) in closed form")
        rhs = -G.xreplace({top: 0}) / a
        nominal = design.system.nominal
        self.n, self.m = n, m
        self.args = [*ys, *us[:m]]
        self.rhs = compile_numeric([rhs], self.args, nominal)
        self.gradient = compile_numeric([sp.diff(rhs, s) for s in us[:m]], self.args, nominal)
        self.coefficient = compile_numeric([a], self.args, nominal)
        held = {s: 0 for s in [*ys[1:], *us[1:]]}
        g0 = G.xreplace(held)
        self.held = compile_numeric([g0, sp.diff(g0, us[0])], [ys[0], us[0]], nominal)
        X = design.output_state_map
        self.state = (None if X is None else
                      compile_numeric(list(X), [*ys[:n], *us[:m]], nominal))

    def columns(self, Y: np.ndarray, Z: np.ndarray) -> np.ndarray:
        return np.column_stack([Y, Z.T])

    def equilibrium(self, y: float, guess: float) -> float:
        """The held input at output y, by Newton from ``guess``."""
        u = float(guess)
        for _ in range(50):
            g, dg = self.held(np.array([[y, u]]))[0]
            if not (math.isfinite(g) and math.isfinite(dg)):
                break
            if dg == 0:      # (a relative test would fire where g overflows, y* = 1e300)
                raise DesignError(f"the held output y* = {y:.6g} does not fix the input (the "
                                  "held compensator equation does not depend on u): the "
                                  "internal dynamics have an eigenvalue at 0, on the "
                                  "imaginary axis, and no stable inversion")
            step = g / dg
            u -= step
            if abs(step) <= 1e-13 * (1 + abs(u)):
                return u
        raise DesignError(f"no equilibrium input at y* = {y:.6g} near u = {guess:.6g} "
                          "(Newton on the held compensator equation did not converge)")

    def linearisation(self, y: float, u: float) -> np.ndarray:
        """The companion matrix of the input ODE at the equilibrium (y, u)."""
        m = self.m
        point = np.zeros((1, len(self.args)))
        point[0, 0], point[0, self.n + 1] = y, u
        A = np.zeros((m, m))
        A[:-1, 1:] = np.eye(m - 1)
        A[-1] = self.gradient(point)[0]
        return A


def _split(A: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues and real row bases annihilating the unstable / the stable subspace."""
    values, vectors = np.linalg.eig(A)
    scale = 1.0 + np.max(np.abs(values))
    marginal = np.abs(values.real) <= 1e-9 * scale
    if marginal.any():
        raise DesignError(f"the internal dynamics at the {where} equilibrium have an eigenvalue "
                          f"on the imaginary axis ({complex_text(values[marginal][0])}): no "
                          "split into stable and unstable parts, no stable inversion")
    left = np.linalg.inv(vectors)

    def rows(mask):   # real rows whose null space is the complement of the masked modes
        if not mask.any():
            return np.zeros((0, len(A)))
        projector = (vectors[:, mask] @ left[mask]).real
        basis, _, _ = np.linalg.svd(projector)
        return basis[:, : int(mask.sum())].T @ projector
    return values, rows(values.real < 0), rows(values.real > 0)


def _reference_table(reference, times: np.ndarray, order: int) -> np.ndarray:
    return np.array([reference.derivatives(float(t), order) for t in times])


def stable_inversion(design, reference, t_span: Sequence[float], preview: float | None = None,
                     post: float | None = None, near_input: float | None = None,
                     samples: int = 2001, tol: float = 1e-8) -> StableInversion:
    """The bounded solution u*(t) of the compensator ODE along ``reference``.

    Parameters
    ----------
    design : FlatInputDesign
        A design with m >= 1 and the compensator in closed form.
    reference : Reference
        y*(t) with its derivatives (``derivatives(t, n)``), best at rest at both
        ends of ``t_span`` (a :class:`~flatinput.engines.references.Transition`,
        a held value, ...); where it is not, a note says so.
    t_span : (float, float)
        Where the reference moves; the end conditions take it at rest at
        y*(t0 - preview) and y*(t1 + post).
    preview, post : float, optional
        How long before t0 the solution starts (the pre-actuation) and after t1
        it ends; default what leaves out less than :data:`TOLERANCE`.
    near_input : float, optional
        The start equilibrium is the one with the input nearest this value;
        default the branch whose state is nearest the model's ``initial_state``
        (or the lowest input).
    samples : int
        Points of the returned tables.
    tol : float
        Collocation tolerance of :func:`scipy.integrate.solve_bvp`.

    Returns
    -------
    StableInversion

    Raises
    ------
    DesignError
        m = 0, no closed-form compensator, an equilibrium on the imaginary axis
        (no hyperbolic split), or no convergence.
    OptionError
        A bad span or window.
    """
    if not callable(getattr(reference, "derivatives", None)):
        raise OptionError("the reference must be a Reference with its derivatives, e.g. "
                          "flatinput.Transition(1.0, 1.05, duration=0.2) or "
                          f"flatinput.ExpressionReference('tanh(t)'), not {reference!r}"[:300],
                          field="reference")
    ode = _InputODE(design)
    n, m = ode.n, ode.m
    t0, t1 = (float(v) for v in t_span)
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise OptionError(f"t_span must be two increasing finite times, got {t_span!r}",
                          field="t_span")
    notes: list[str] = []
    y_start, y_end = (float(v) for v in _reference_table(reference, np.array([t0, t1]), 0)[:, 0])
    u_start = ode.equilibrium(y_start, _start_guess(design, y_start, near_input, notes))
    u_end = _continued(ode, y_start, y_end, u_start)
    eig_start = _split(ode.linearisation(y_start, u_start), "start")[0]
    eig_end = _split(ode.linearisation(y_end, u_end), "end")[0]
    unstable = eig_start.real[eig_start.real > 0]
    stable = -eig_end.real[eig_end.real < 0]
    needed_pre = float(math.log(1 / TOLERANCE) / unstable.min()) if len(unstable) else 0.0
    needed_post = float(math.log(1 / TOLERANCE) / stable.min()) if len(stable) else 0.0
    preview = needed_pre if preview is None else float(preview)
    post = needed_post if post is None else float(post)
    for name, value in (("preview", preview), ("post", post)):
        if not (math.isfinite(value) and value >= 0):
            raise OptionError(f"{name} must be a finite time >= 0, got {value!r}", field=name)
    ta, tb = t0 - preview, t1 + post
    # The end conditions: at rest at the window's ends, on the branch continued there.
    ends = _reference_table(reference, np.array([ta, tb]), n)
    moving = np.abs(ends[:, 1:]) > 1e-9 * (1 + np.abs(ends[:, :1]))
    for where in sorted(set(np.nonzero(moving)[0])):
        k = int(np.argmax(moving[where]))
        notes.append(f"the reference is not at rest at t = {(ta, tb)[where]:g} (derivative "
                     f"{k + 1} is {ends[where, k + 1]:.3g}): the end condition takes it held "
                     "there, so u* is approximate within a few internal time constants of it")
    u_a = _continued(ode, y_start, float(ends[0, 0]), u_start)
    u_b = _continued(ode, y_end, float(ends[1, 0]), u_end)
    _, stable_rows, _ = _split(ode.linearisation(float(ends[0, 0]), u_a), "start")
    _, _, unstable_rows = _split(ode.linearisation(float(ends[1, 0]), u_b), "end")
    z_start, z_end = np.r_[u_a, np.zeros(m - 1)], np.r_[u_b, np.zeros(m - 1)]

    cache: dict = {}

    def Y(ts):
        key = ts.tobytes()
        if key not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[key] = _reference_table(reference, ts, n)
        return cache[key]

    def fun(ts, Z):
        top = ode.rhs(ode.columns(Y(ts), Z))[:, 0]
        return np.vstack([Z[1:], top[None]])

    def jac(ts, Z):
        J = np.zeros((m, m, len(ts)))
        J[np.arange(m - 1), np.arange(1, m)] = 1.0
        J[-1] = ode.gradient(ode.columns(Y(ts), Z)).T
        return J

    def bc(za, zb):
        return np.r_[stable_rows @ (za - z_start), unstable_rows @ (zb - z_end)]

    mesh = np.sort(np.r_[np.linspace(ta, tb, 400), np.linspace(t0, t1, 400)])
    mesh = mesh[np.r_[True, np.diff(mesh) > 1e-6 * (tb - ta) / len(mesh)]]  # no near twins
    guess = _quasi_static(ode, Y(mesh)[:, 0], u_start, mesh, m)
    from scipy.integrate import solve_bvp    # here, not at import: 0.4-0.6 s of every start-up
    with np.errstate(all="ignore"):
        solved = solve_bvp(fun, bc, mesh, guess, fun_jac=jac, tol=tol, max_nodes=MAX_NODES)
    if solved.status != 0 or not np.all(np.isfinite(solved.y)):
        raise DesignError(f"stable inversion did not converge: {solved.message}")
    t = np.linspace(ta, tb, int(samples))
    Z = solved.sol(t)
    Yt = Y(t)
    top = ode.rhs(ode.columns(Yt, Z))[:, 0]
    u = np.column_stack([Z.T, top])
    x = None if ode.state is None else ode.state(np.column_stack([Yt[:, :n], Z.T]))
    if x is None:
        notes.append("x* is not given: the design has no closed-form output-state map")
    if not np.all(np.isfinite(u)) or (x is not None and not np.all(np.isfinite(x))):
        raise DesignError("stable inversion: the solution leaves the expressions' domain "
                          "(a non-finite u* or x*)")
    coefficient = ode.coefficient(ode.columns(Yt, Z))[:, 0]
    if np.any(np.abs(coefficient) <= 1e-9 * (1 + np.abs(coefficient).max())):
        notes.append("the coefficient of u^(m) vanishes along the solution: the relative "
                      "degree is singular there")
    truncation = math.exp(-float(unstable.min()) * preview) if len(unstable) else 0.0
    return StableInversion(
        t, u, x, Yt, (t0, t1), preview, post, needed_pre, needed_post,
        {"y": y_start, "input": u_start, "eigenvalues": tuple(complex(e) for e in eig_start)},
        {"y": y_end, "input": u_end, "eigenvalues": tuple(complex(e) for e in eig_end)},
        truncation, float(np.max(solved.rms_residuals)), notes, solved.sol)


def _start_guess(design, y: float, near_input, notes: list[str]) -> float:
    if near_input is not None:
        return float(near_input)
    branches = [b for b in analyze(design, [y]).points[0].branches if b.stability != "singular"]
    if not branches:
        raise DesignError(f"no equilibrium at y* = {y:.6g} in the design domain to start "
                          "from (give near_input)")
    x0 = design.system.initial_state
    if x0 is not None and len(branches) > 1:
        chosen = min(branches, key=lambda b: float(np.linalg.norm(np.subtract(b.state, x0))))
        notes.append(f"start branch u = {chosen.input:.6g} ({chosen.stability}), the one "
                     f"nearest the model's initial state, of {len(branches)}")
    else:
        chosen = branches[0]
        if len(branches) > 1:
            notes.append(f"start branch u = {chosen.input:.6g} ({chosen.stability}), the "
                         f"lowest input of {len(branches)}; near_input chooses another")
    return chosen.input


def _continued(ode: _InputODE, y_from: float, y_to: float, u: float) -> float:
    """The equilibrium input at ``y_to`` on the branch through (``y_from``, ``u``)."""
    if y_to == y_from:
        return u
    for y in np.linspace(y_from, y_to, 41)[1:]:
        u = ode.equilibrium(float(y), u)
    return u


def _quasi_static(ode: _InputODE, ys: np.ndarray, u: float, mesh: np.ndarray,
                  m: int) -> np.ndarray:
    """The held input at each y*(t) (continued along the mesh) and its derivatives."""
    values = np.empty(len(ys))
    for i, y in enumerate(ys):
        try:
            u = ode.equilibrium(float(y), u)
        except DesignError:
            pass
        values[i] = u
    out = [values]
    for _ in range(m - 1):
        out.append(np.gradient(out[-1], mesh))
    return np.array(out)
