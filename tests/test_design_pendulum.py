"""The variable-length pendulum reproduces the seed paper, equation by equation."""

import numpy as np
import sympy as sp

from flatinput.symbolic.design import U_F, input_symbol, output_symbol

y0, y1, y2, y3 = (output_symbol(k) for k in range(4))
u0, u1 = input_symbol(0), input_symbol(1)


def _same(a, b):
    return sp.simplify(a - b) == 0


def test_observability_and_flat_input(pendulum):
    x1, x2, x3 = pendulum.system.states
    assert pendulum.observability_matrix == sp.diag(1, 1, sp.sin(x3))
    assert pendulum.observability_det == sp.sin(x3)
    assert pendulum.observability_zero_set.on_domain == "nonzero"
    assert pendulum.alpha == sp.sin(x3) ** 2
    assert list(pendulum.flat_input_vector_field) == [0, 0, sp.sin(x3)]
    assert pendulum.flat_input_check < 1e-12
    assert pendulum.flat_input_system.dynamics == (x2, -sp.cos(x3), sp.sin(x3) * U_F)


def test_observer_canonical_form(pendulum):
    x1, x2, x3 = pendulum.system.states
    assert pendulum.ocf_map == (x1, x2, -sp.cos(x3))
    assert pendulum.ocf_inverse == (y0, y1, sp.acos(-y2))
    assert pendulum.io_flat.q == 0
    assert _same(pendulum.io_flat.p_f, 1 - y2**2)


def test_output_derivatives_and_relative_degree(pendulum):
    x1, x2, x3 = pendulum.system.states
    phi = pendulum.output_derivatives
    assert phi[:2] == (x1, x2)
    assert _same(phi[2], -sp.cos(x3) + x1 * u0**2)
    assert _same(phi[3], x2 * u0**2 + 2 * x1 * u0 * u1 + sp.sin(x3) * u0)
    assert (pendulum.relative_degree, pendulum.m) == (2, 1)
    assert _same(pendulum.relative_degree_coefficient, 2 * x1 * u0)
    assert set(pendulum.relative_degree_singular_set.factors) == {x1, u0}


def test_original_io_and_compensator(pendulum):
    seed_p = y1 * u0**2 + 2 * y0 * u0 * u1 + sp.sqrt(1 - (y2 - y0 * u0**2) ** 2) * u0
    assert pendulum.io_original.q == 0
    assert _same(pendulum.io_original.p, seed_p)
    # (bbcompensator): p = (1 - y_2^2) u_f
    equation = pendulum.compensator
    assert _same(equation.lhs - equation.rhs, seed_p - (1 - y2**2) * U_F)
    assert _same(pendulum.psi_uf, y3 / (1 - y2**2))
    assert pendulum.psi_x == (y0, y1, sp.acos(-y2))


def test_numeric_ocf_inverse_agrees(pendulum):
    x = np.array([0.3, -0.2, 1.1])
    xi = [0.3, -0.2, -np.cos(1.1)]
    np.testing.assert_allclose(pendulum.ocf_inverse_numeric(xi, guess=[0, 0, 1.5]), x,
                               atol=1e-10)
