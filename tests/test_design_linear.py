"""Linear SISO systems: the I/O forms equal the transfer function (python-control)."""

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.symbolic.design import input_symbol, output_symbol

control = pytest.importorskip("control")


def random_linear_system(n, r, seed):
    """Observable SISO system with relative degree r, in dense coordinates.

    Built from a transfer function with integer coefficients (controllable
    canonical form), then a random unimodular change of coordinates.
    """
    rng = np.random.default_rng(seed)
    m = n - r
    while True:
        den = np.concatenate([[1], rng.integers(-4, 5, n)])            # s^n + ...
        num = np.concatenate([rng.choice([-2, -1, 1, 2], 1), rng.integers(-3, 4, m)])
        if np.polydiv(np.polymul(den, 1), num)[1].size and _coprime(num, den):
            break
    A = np.zeros((n, n), dtype=int)
    A[:-1, 1:] = np.eye(n - 1, dtype=int)
    A[-1] = -den[1:][::-1]
    B = np.zeros(n, dtype=int)
    B[-1] = 1
    C = np.zeros(n, dtype=int)
    C[: m + 1] = num[::-1]
    T = np.eye(n, dtype=int) + np.triu(rng.integers(-1, 2, (n, n)), 1)   # det T = 1
    T_inv = np.array(sp.Matrix(T).inv(), dtype=int)
    A, B, C = T @ A @ T_inv, T @ B, C @ T_inv
    states = [f"z{i}" for i in range(n)]
    dynamics = [" + ".join(f"({A[i, j]})*{states[j]}" for j in range(n)) + f" + ({B[i]})*u"
                for i in range(n)]
    output = " + ".join(f"({C[j]})*{states[j]}" for j in range(n))
    system = fi.System(states, "u", output, dynamics, name=f"linear n={n} r={r}")
    return system, (A, B, C)


def _coprime(num, den):
    s = sp.Symbol("s")
    return sp.degree(sp.gcd(sp.Poly(list(num), s), sp.Poly(list(den), s)), s) == 0


CASES = [(n, r, seed) for n in (1, 2, 3, 4) for r in range(1, n + 1) for seed in (0, 1)]


@pytest.mark.parametrize("n, r, seed", CASES)
def test_io_forms_match_transfer_function(n, r, seed):
    system, (A, B, C) = random_linear_system(n, r, seed)
    d = fi.design(system)
    assert (d.relative_degree, d.m) == (r, n - r)
    tf = control.ss2tf(A.astype(float), B.reshape(-1, 1).astype(float),
                       C.reshape(1, -1).astype(float), np.zeros((1, 1)))
    num = np.atleast_1d(np.squeeze(tf.num[0][0]))
    den = np.atleast_1d(np.squeeze(tf.den[0][0]))
    num = np.trim_zeros(np.where(np.abs(num) < 1e-9, 0, num), "f") / den[0]
    den = den / den[0]
    q_coeffs = [float(sp.expand(d.io_flat.q).coeff(output_symbol(k))) for k in range(n)]
    np.testing.assert_allclose(q_coeffs, -den[1:][::-1], atol=1e-9)
    assert d.io_original.q == d.io_flat.q
    p = sp.expand(d.io_original.p)
    p_coeffs = [float(p.coeff(input_symbol(j))) for j in range(n - r + 1)]
    np.testing.assert_allclose(p_coeffs, num[::-1], atol=1e-9)
    assert sp.Poly(p, *[input_symbol(j) for j in range(n - r + 1)]).is_linear
    # p_f = alpha = det Q, a constant for a linear system
    assert d.io_flat.p_f.is_number
    assert sp.simplify(d.io_flat.p_f - d.alpha) == 0
    assert sp.simplify(d.alpha - d.observability_det) == 0
    if r == n:
        assert any("already flat" in note for note in d.notes)
