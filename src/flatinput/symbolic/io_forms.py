"""Sections 3-4 of the design (docs/method.md): the observer canonical form and its
inverse, the flat-input and the real system's input-output representations, the
relative degree and the dynamic compensator.

:class:`InputOutputForms` is a part of :class:`~flatinput.symbolic.design.FlatInputDesign`
(its base class), kept apart so that each file reads as one stage of the
derivation; it uses the state the design's constructor sets up (the engine's
Lie derivatives ``_lie``, output derivatives ``_phi_derivs``, samples, symbols).
"""

from __future__ import annotations

from functools import cached_property
from typing import Callable, Sequence

import numpy as np
import sympy as sp

from ..errors import DesignError
from ..model.numeric import compile_numeric, domain_box
from .calculus import tidy
from .flat_input import ObservabilityForms
from .forms import PHI_INVERSE, U_F, FlatIO, Note, OriginalIO, ZeroSet
from .inversion import Inversion, invert
from .zerosets import zero_set

__all__ = ["InputOutputForms"]


class InputOutputForms(ObservabilityForms):
    """The observer canonical form, both I/O representations and the compensator."""

    # -- section 3: observer canonical form and the flat I/O form -----------
    @property
    def ocf_map(self) -> tuple[sp.Expr, ...]:
        """phi(x) = L(x): xi_{k+1} = L_f0^k h, i.e. xi_{k+1} stands for y_k."""
        return self.observability_map

    @cached_property
    def _ocf_inversion(self) -> Inversion:
        self.require_flat_input("the observer canonical form")
        result = invert(self.observability_map, self._y[: self.n], self.system.states, [],
                        self._samples, self._constants)
        if result.solution is None:
            self.notes.append(Note(PHI_INVERSE, f" has no closed form ({result.reason}); a "
                                   "numeric inverse (Newton on phi) is used instead"))
        self.notes.extend(Note(PHI_INVERSE, ": ", b) for b in result.branches)
        return result

    @property
    def ocf_inverse(self) -> tuple[sp.Expr, ...] | None:
        """x = phi^{-1}(y_0, ..., y_{n-1}) in closed form, or None (see :attr:`ocf_inverse_reason`)."""
        solution = self._ocf_inversion.solution
        return None if solution is None else tuple(tidy(solution[s]) for s in self.system.states)

    @property
    def ocf_inverse_is_numeric(self) -> bool:
        """True when phi^{-1} is only available numerically (:meth:`ocf_inverse_numeric`)."""
        return self._ocf_inversion.solution is None

    @property
    def ocf_inverse_reason(self) -> str:
        """Why phi^{-1} has no closed form ("" if it has one)."""
        return self._ocf_inversion.reason

    def ocf_inverse_numeric(self, xi: Sequence[float], guess: Sequence[float] | None = None,
                            tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
        """Solve phi(x) = xi numerically by Newton's method with the Jacobian Q.

        Parameters
        ----------
        xi : sequence of float
            Target OCF coordinates (y, y', ..., y^(n-1)).
        guess : sequence of float, optional
            Start; default the centre of the domain's sampling box.

        Raises
        ------
        DesignError
            If Newton does not converge.
        """
        states = self.system.states
        phi = self._phi_numeric
        x = (np.mean(domain_box(states, self.system.domain, self._constants), axis=1)
             if guess is None else np.asarray(guess, dtype=float))
        target = np.asarray(xi, dtype=float)
        for _ in range(max_iter):
            residual = phi(x[None])[0] - target
            if np.linalg.norm(residual) <= tol * max(1.0, float(np.linalg.norm(target))):
                return x
            jac = self._Q_numeric(x[None]).reshape(self.n, self.n)
            x = x - np.linalg.lstsq(jac, residual, rcond=None)[0]
        raise DesignError(f"numeric phi^-1 did not converge at xi = {target.tolist()}")

    @cached_property
    def _phi_numeric(self) -> Callable:
        return compile_numeric(self.observability_map, self.system.states, self._constants)

    @cached_property
    def io_flat(self) -> FlatIO | None:
        """q and p_f of y_n = q(y) + p_f(y) u_f, or None without a closed-form phi^{-1}."""
        solution = self._ocf_inversion.solution
        if solution is None:
            return None
        q = tidy(self.engine.to_sympy(self._lie[self.n]).xreplace(solution))
        p_f = tidy(self.alpha.xreplace(solution))
        return FlatIO(q, p_f)

    # -- section 4: the real system's output derivatives --------------------
    @cached_property
    def output_derivatives(self) -> tuple[sp.Expr, ...]:
        """Phi_0, ..., Phi_n: y_k in states, parameters and u_0, ..., u_m."""
        return tuple(self._sympy(p) for p in self._phi_derivs)

    def numeric_expressions(self) -> dict:
        """Expressions for numeric kernels, in the engine's own form.

        With SymEngine these are SymEngine objects: the six-state model's
        derivatives never pass through SymPy (whose conversion, substitution
        and printing take tens of seconds on them).  Keys:
        ``output_derivatives``, ``rd_coefficient``, ``rd_gradient`` (over x and
        u_0), ``det_q``, ``lie_n`` (L_f0^n h), ``alpha``.
        """
        e = self.engine
        u0 = e.convert(self._u[0])
        variables = [e.convert(v) for v in (*self.system.states, self._u[0])]
        det = self._det_and_cofactors[0]
        return {"output_derivatives": list(self._phi_derivs), "rd_coefficient": self._b,
                "rd_gradient": [e.diff(self._b, v) for v in variables], "det_q": det,
                "lie_n": self._lie[self.n],
                "alpha": det if self._alpha_b is None else self._alpha_b, "u_0": u0}

    def is_large(self, budget: int = 40_000) -> bool:
        """Whether Phi_n is too large for symbolic polynomial manipulation in SymPy."""
        return len(str(self._phi_derivs[-1])) > budget

    @property
    def input_derivative_symbols(self) -> tuple[sp.Symbol, ...]:
        """u_0, ..., u_m."""
        return tuple(self._u[: self.m + 1])

    @property
    def output_derivative_symbols(self) -> tuple[sp.Symbol, ...]:
        """y_0, ..., y_n."""
        return tuple(self._y)

    @cached_property
    def _b(self):
        return self.engine.diff(self._phi_derivs[self.relative_degree],
                                self.engine.convert(self._u[0]))

    @cached_property
    def relative_degree_coefficient(self) -> sp.Expr:
        """b = dPhi_r/du_0 = dPhi_n/du_m; the relative degree exceeds r where b = 0."""
        return self._sympy(self._b)

    @cached_property
    def relative_degree_singular_set(self) -> ZeroSet:
        """Where the relative degree changes (b = 0)."""
        return zero_set(self, self.relative_degree_coefficient, self._b,
                        [*self.system.states, self._u[0]],
                        self._samples_with_inputs[:, : self.n + 1], "dPhi_r/du_0")

    @cached_property
    def _io_original(self) -> tuple[OriginalIO | None, str]:
        flat = self.io_flat
        if flat is None:
            return None, f"needs a closed-form phi^-1 ({self.ocf_inverse_reason})"
        n, m = self.n, self.m
        phis = self.output_derivatives
        known = list(self._u[:m])
        samples = self._samples_with_inputs[:, : n + m]
        result = invert(phis[:n], self._y[:n], self.system.states, known, samples,
                        self._constants)
        if result.solution is None:
            return None, f"x cannot be eliminated from y_0..y_{n - 1} in closed form ({result.reason})"
        self.notes.extend(Note("elimination: ", b) for b in result.branches)
        self._output_state_map = tuple(result.solution[x] for x in self.system.states)
        p = tidy(phis[n].xreplace(result.solution) - flat.q)
        return OriginalIO(flat.q, p), ""

    @property
    def output_state_map(self) -> tuple[sp.Expr, ...] | None:
        """x = X(y_0..y_{n-1}, u_0..u_{m-1}) from eliminating x, or None without closed form.

        Inverts y_k = Phi_k(x, u) for k < n; feedforward control uses it to
        place the state on the reference.
        """
        self._io_original  # noqa: B018 - computes the map as a side product
        return getattr(self, "_output_state_map", None)

    @property
    def io_original(self) -> OriginalIO | None:
        """q and p of y_n = q(y) + p(y, u_0..u_m), or None (see :attr:`io_original_reason`)."""
        return self._io_original[0]

    @property
    def io_original_reason(self) -> str:
        """Why the original I/O form is missing ("" if it is there)."""
        return self._io_original[1]

    @cached_property
    def compensator(self) -> sp.Eq | None:
        """The compensator equation p(y, u_0..u_m) = p_f(y) u_f (None without the I/O forms)."""
        original, flat = self.io_original, self.io_flat
        if original is None or flat is None:
            return None
        return sp.Eq(original.p, flat.p_f * U_F)

    @cached_property
    def psi_uf(self) -> sp.Expr | None:
        """u_f = Psi_uf(y_0, ..., y_n) = (y_n - q) / p_f."""
        flat = self.io_flat
        return None if flat is None else tidy((self._y[self.n] - flat.q) / flat.p_f)

    @property
    def psi_x(self) -> tuple[sp.Expr, ...] | None:
        """xbar = Psi_x(y_0, ..., y_{n-1}) = phi^{-1}(y)."""
        return self.ocf_inverse
