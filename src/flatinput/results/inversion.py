"""The result of a stable inversion (:mod:`flatinput.symbolic.stable_inversion`): the
bounded input u*(t), the state x*(t) along it, and what it took."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["StableInversion", "complex_text"]


def complex_text(e: complex) -> str:
    """An eigenvalue as text: its real part, and the imaginary part where there is one."""
    return f"{e.real:.4g}" if abs(e.imag) < 1e-12 else f"{e.real:.4g}{e.imag:+.4g}j"


@dataclass
class StableInversion:
    """The bounded input u*(t) that makes the nominal model's output follow y*(t).

    Attributes
    ----------
    t : numpy.ndarray
        Sample times over ``[t0 - preview, t1 + post]``.
    u : numpy.ndarray
        ``(len(t), m + 1)``: u*, u*', ..., u*^(m).
    x : numpy.ndarray or None
        ``(len(t), n)``: the state x* along the solution (None without a
        closed-form output-state map).
    y : numpy.ndarray
        ``(len(t), n + 1)``: the reference and its derivatives.
    t_span : (float, float)
        Where the reference moves (at rest before and after, or taken so at the ends).
    preview, post : float
        How long before t0 and after t1 the solution starts and ends.
    preview_needed, post_needed : float
        The windows that leave out less than :data:`TOLERANCE` of the
        pre- and post-actuation.
    start, end : dict
        The equilibria at both ends: held output, input, internal eigenvalues.
    truncation : float
        ``exp(-min Re lambda_u * preview)``: the size, relative to the
        pre-actuation's peak, of what a preview shorter than needed leaves out
        (the state x*(t0 - preview) is then not the start equilibrium).
    residual : float
        Largest RMS residual of the collocation (solve_bvp), relative.
    """

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray | None
    y: np.ndarray
    t_span: tuple[float, float]
    preview: float
    post: float
    preview_needed: float
    post_needed: float
    start: dict
    end: dict
    truncation: float
    residual: float
    notes: list[str] = field(default_factory=list)
    _solution: Callable | None = field(default=None, repr=False)

    def input(self, t) -> np.ndarray:
        """u*(t) (held at the end values outside the solved interval)."""
        t = np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1])
        return self._values(t)[0]

    def _values(self, t) -> np.ndarray:
        assert self._solution is not None, "an inversion is built with its solution"
        z = np.atleast_2d(self._solution(np.atleast_1d(t)))
        return z if np.ndim(t) else z[:, 0]

    def state_at(self, t: float) -> np.ndarray | None:
        """x*(t), interpolated on :attr:`t` (None without an output-state map)."""
        if self.x is None:
            return None
        t = min(max(float(t), self.t[0]), self.t[-1])
        return np.array([np.interp(t, self.t, column) for column in self.x.T])

    def average(self, t: float, dt: float) -> float:
        """The mean of u* over ``[t, t + dt]``: the held value with the same area
        (the sampled-data feedforward; second order in dt where u*(t) is first)."""
        nodes, weights = np.polynomial.legendre.leggauss(8)
        times = t + 0.5 * dt * (nodes + 1.0)
        return float(0.5 * np.sum(weights * self.input(times)))

    def to_columns(self) -> dict[str, np.ndarray]:
        """Columns for a table: t, y*, u* and its derivatives, x*."""
        out = {"t": self.t, "y_ref": self.y[:, 0]}
        out.update({("u" if k == 0 else f"u_{k}"): self.u[:, k] for k in range(self.u.shape[1])})
        if self.x is not None:
            out.update({f"x{i + 1}": self.x[:, i] for i in range(self.x.shape[1])})
        return out

    def to_dict(self) -> dict:
        """The inversion's facts, JSON-ready (eigenvalues as [re, im])."""
        def equilibrium(e):
            return {"y": e["y"], "input": e["input"],
                    "eigenvalues": [[float(v.real), float(v.imag)] for v in e["eigenvalues"]]}
        return {"t_span": list(self.t_span), "preview": self.preview, "post": self.post,
                "preview_needed": self.preview_needed, "post_needed": self.post_needed,
                "start": equilibrium(self.start), "end": equilibrium(self.end),
                "truncation": self.truncation, "residual": self.residual,
                "notes": list(self.notes)}

    def summary(self) -> list[str]:
        """What the inversion did, a line each."""
        def equilibrium(e):
            eig = ", ".join(complex_text(v) for v in e["eigenvalues"])
            return f"y* = {e['y']:.6g}, u = {e['input']:.6g} (internal eigenvalues {eig})"
        t0, t1 = self.t_span
        lines = [f"reference moves over t in [{t0:g}, {t1:g}]",
                 f"start: {equilibrium(self.start)}", f"end:   {equilibrium(self.end)}",
                 f"pre-actuation from t = {t0 - self.preview:.6g} (preview {self.preview:.4g}, "
                 f"needed {self.preview_needed:.4g})",
                 f"post-actuation to t = {t1 + self.post:.6g} (post {self.post:.4g}, "
                 f"needed {self.post_needed:.4g})",
                 f"u* in [{self.u[:, 0].min():.6g}, {self.u[:, 0].max():.6g}]; "
                 f"collocation residual {self.residual:.2g}"]
        if self.preview < self.preview_needed:
            lines.append(f"the preview is shorter than needed: the start state is off the "
                         f"start equilibrium by {self.truncation:.3g} of the pre-actuation")
        return lines + self.notes
