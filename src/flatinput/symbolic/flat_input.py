"""Sections 1-2 of the design (docs/method.md): the observability map and matrix of the
drift, det Q and where it vanishes, alpha, the flat input vector field gamma and the
flat-input system.

:class:`ObservabilityForms` is a part of :class:`~flatinput.symbolic.design.FlatInputDesign`
(its base class), kept apart so that each file reads as one stage of the
derivation; it uses the state the design's constructor sets up (the engine's
Lie derivatives ``_lie``, the Jacobian ``_Q``, alpha, the samples).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import sympy as sp

from ..errors import DesignError
from .calculus import determinant_and_last_cofactors, tidy
from .forms import U_F, DesignState, FlatInputSystem, ZeroSet
from .zerosets import zero_set

__all__ = ["ObservabilityForms"]


class ObservabilityForms(DesignState):
    """Observability of the drift, alpha, gamma and the flat-input system."""

    @cached_property
    def observability_map(self) -> tuple[sp.Expr, ...]:
        """L(x) = (h, L_f0 h, ..., L_f0^{n-1} h)."""
        return tuple(self._sympy(l) for l in self._lie[: self.n])

    @cached_property
    def drift_lie_derivative(self) -> sp.Expr:
        """L_f0^n h, the n-th Lie derivative of the output along the drift."""
        return self.engine.to_sympy(self._lie[self.n])

    @cached_property
    def observability_matrix(self) -> sp.Matrix:
        """Q(x) = dL/dx."""
        return sp.Matrix([[self._sympy(q) for q in row] for row in self._Q])

    @cached_property
    def _det_and_cofactors(self):
        det, cofactors = determinant_and_last_cofactors(self._Q)
        return self.engine.convert(det), [self.engine.convert(c) for c in cofactors]

    @cached_property
    def _gamma(self) -> list:
        self.require_flat_input("gamma")
        det, cofactors = self._det_and_cofactors
        if self._alpha_b is None:  # alpha = det Q: gamma is the cofactor column
            return cofactors
        return [self._alpha_b * c / det for c in cofactors]

    @cached_property
    def observability_det(self) -> sp.Expr:
        """det Q(x)."""
        return self._sympy(self._det_and_cofactors[0])

    @cached_property
    def observability_zero_set(self) -> ZeroSet:
        """Where det Q vanishes, checked against the design domain."""
        return zero_set(self, self.observability_det, self._det_and_cofactors[0],
                        self.system.states, self._samples, "det Q")

    @cached_property
    def alpha(self) -> sp.Expr:
        """The free factor alpha(x) of gamma (default det Q)."""
        if self._alpha_b is None:
            return self.observability_det
        return self._sympy(self._alpha_b)

    @property
    def alpha_is_default(self) -> bool:
        """Whether alpha is det Q (no alpha given)."""
        return self._alpha_b is None

    @cached_property
    def flat_input_vector_field(self) -> sp.Matrix:
        """gamma(x) = alpha Q^{-1} e_n, as a column."""
        return sp.Matrix([self._sympy(g) for g in self._gamma])

    @cached_property
    def flat_input_check(self) -> float:
        """Largest residual of L_gamma L_f0^k h = 0 (k < n-1), = alpha (k = n-1).

        Evaluated at the sampled domain points, relative to the size of alpha.

        Raises
        ------
        DesignError
            If the defining relations fail (a defect, reported rather than hidden).
        """
        n, gamma = self.n, self._gamma
        alpha = self._det_and_cofactors[0] if self._alpha_b is None else self._alpha_b
        relations = [sum((q * g for q, g in zip(row, gamma)), self.engine.zero())
                     for row in self._Q]
        relations[-1] = relations[-1] - alpha
        values = self.engine.compile([*relations, alpha], self.system.states,
                                     self._constants)(self._samples)
        scale = np.maximum(np.abs(values[:, n]), 1.0)
        residual = float(np.nanmax(np.abs(values[:, :n]) / scale[:, None]))
        if not residual < 1e-8:
            raise DesignError(f"gamma fails its defining relations (residual {residual:.3g})")
        return residual

    @cached_property
    def flat_input_system(self) -> FlatInputSystem:
        """xdot = f(x, 0) + gamma(x) u_f with the same output."""
        gamma = self.flat_input_vector_field
        dynamics = tuple(tidy(f0 + g * U_F) for f0, g in zip(self.system.drift, gamma))
        return FlatInputSystem(self.system.states, U_F, dynamics, self.system.output)
