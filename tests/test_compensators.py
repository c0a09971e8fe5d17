"""Discrete compensators: the seed's formula, an independent loop, the exact rules."""

import math

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.laws.compensators import (ExactCompensator, StrictCompensator,
                                         backward_differences, make_compensator, paper_parts)
from flatinput.symbolic.kernels import NumericModel


def test_backward_differences():
    # u = t^2 sampled at dt: second backward difference is exact, first is O(dt)
    dt = 0.1
    values = [(1.0 - i * dt) ** 2 for i in range(3)]
    u0, u1, u2 = backward_differences(values, 3, dt)
    assert u0 == values[0]
    assert u1 == pytest.approx(2 * 1.0 - dt)
    assert u2 == pytest.approx(2.0)


def test_paper_rule_is_the_seed_formula(pendulum):
    """DESIGN.md's paper rule equals eq. (discretecompensator) of the seed."""
    x1, x2, x3 = pendulum.system.states
    v, up, dt, uf = sp.symbols("v u_prev dt u_f")
    a0, a_tilde, b = (e.subs(sp.Symbol("u_0"), up) for e in paper_parts(pendulum))
    ours = (v - a0 + b * up / dt) / (a_tilde + b / dt)
    y, yd, ydd = x1, x2, -sp.cos(x3) + x1 * up**2           # full state feedback
    seed = (((1 - ydd**2) * uf + 2 * y * up**2 / dt)
            / (yd * up + 2 * y * up / dt + sp.sqrt(1 - (ydd - y * up**2) ** 2)))
    seed = seed.subs(uf, v / (1 - ydd**2))                   # u_f = v / (1 - ydd^2)
    # On the domain 0 < x3 < pi, sqrt(1 - cos(x3)^2) = sin(x3).
    on_domain = seed.subs(sp.sqrt(1 - sp.cos(x3) ** 2), sp.sin(x3))
    assert sp.simplify(ours - on_domain) == 0
    check = sp.lambdify([x1, x2, x3, v, up, dt], ours - seed)
    rng = np.random.default_rng(0)
    for _ in range(20):
        point = [*rng.uniform(-1, 1, 2), rng.uniform(0.1, 3.0), *rng.uniform(-2, 2, 2), 0.1]
        assert abs(check(*point)) < 1e-12


def independent_seed_loop(reference, x0, t_final=20.0, dt=0.1, h=0.01, lam=(2, 6, 4)):
    """The seed's loop written out by hand: RK4, eq. (discretecompensator), eq. (linctrl)."""
    def f(x, u):
        return [x[1], -math.cos(x[2]) + x[0] * u * u, u]

    x, up = list(x0), 0.0
    states = [list(x)]
    for k in range(round(t_final / dt)):
        r = reference(k * dt)
        y, yd, ydd = x[0], x[1], -math.cos(x[2]) + x[0] * up**2
        v = r[3] + lam[0] * (r[0] - y) + lam[1] * (r[1] - yd) + lam[2] * (r[2] - ydd)
        uf = v / (1 - ydd**2)
        u = (((1 - ydd**2) * uf + 2 * y * up**2 / dt)
             / (yd * up + 2 * y * up / dt + math.sqrt(1 - (ydd - y * up**2) ** 2)))
        for _ in range(round(dt / h)):
            k1 = f(x, u)
            k2 = f([a + h / 2 * b for a, b in zip(x, k1)], u)
            k3 = f([a + h / 2 * b for a, b in zip(x, k2)], u)
            k4 = f([a + h * b for a, b in zip(x, k3)], u)
            x = [a + h / 6 * (p + 2 * q + 2 * s + w) for a, p, q, s, w in zip(x, k1, k2, k3, k4)]
            states.append(list(x))
        up = u
        if not 0 < x[2] < math.pi:
            break
    return np.array(states)


def _sine(a, w):
    return lambda t: [a * math.sin(w * t), a * w * math.cos(w * t),
                      -a * w * w * math.sin(w * t), -a * w**3 * math.cos(w * t)]


@pytest.mark.parametrize("reference, text, x0", [
    (lambda t: [0.25, 0, 0, 0], "0.25", (0.2, 0.0, math.pi / 2)),
    (lambda t: [0.75, 0, 0, 0], "0.75", (0.6, 0.0, math.pi / 2)),
    (lambda t: [-0.25, 0, 0, 0], "-0.25", (-0.3, 0.0, math.pi / 2)),
    (_sine(0.2, 0.3), "0.2*sin(0.3*t)", (0.0, 0.06, math.pi / 2)),
    (_sine(0.4, 0.7), "0.4*sin(0.7*t)", (0.0, 0.28, math.pi / 2)),
    (_sine(0.8, 1.5), "0.8*sin(1.5*t)", (0.0, 1.2, math.pi / 2)),   # leaves the domain
])
def test_closed_loop_matches_independent_loop(pendulum, reference, text, x0):
    result = fi.simulate(pendulum, text, x0, 20.0, gains=[2, 6, 4], compensator="paper",
                         controller="feedback")
    expected = independent_seed_loop(reference, x0)
    # Our run stops at the first step outside the domain; the loop above at the sample.
    rows = min(len(result.x), len(expected))
    np.testing.assert_allclose(result.x[:rows], expected[:rows], rtol=1e-9, atol=1e-9)
    if result.status == "left_domain":
        outside = np.flatnonzero((expected[:, 2] <= 0) | (expected[:, 2] >= math.pi))
        assert result.status_time == pytest.approx(outside[0] * 0.01)
    else:
        assert len(result.x) == len(expected)


def test_exact_polynomial_and_newton_agree(pendulum):
    model = NumericModel(pendulum)
    roots = StrictCompensator(model, 0.1)
    newton = StrictCompensator(model, 0.1, solver="newton")
    assert roots.degree == 2 and newton.degree is None
    rng = np.random.default_rng(2)
    agreed = both = 0
    for _ in range(50):
        x = [*rng.uniform(-1, 1, 2), rng.uniform(0.3, 2.8)]
        history, v = [rng.uniform(-0.5, 0.5)], rng.uniform(-1, 1)
        a, b = roots.step(x, history, v), newton.step(x, history, v)
        if a.ok and b.ok:
            both += 1
            for step in (a, b):  # both solve the backward-difference equation
                residual = pendulum.output_derivatives[-1].subs(
                    {**dict(zip(pendulum.system.states, x)), sp.Symbol("u_0"): step.u,
                     sp.Symbol("u_1"): (step.u - history[0]) / 0.1})
                assert float(residual) == pytest.approx(v, abs=1e-8)
            if abs(b.u - a.u) < 1e-9:
                agreed += 1
            else:  # Newton may land on the other root; the polynomial path takes the nearest
                assert abs(a.u - history[0]) <= abs(b.u - history[0])
        else:
            assert not a.ok  # Newton never finds a root the polynomial lacks
    assert both >= 25 and agreed >= 0.6 * both


def test_exact_falls_back_and_counts(pendulum):
    """Starting at rest the quadratic has no real root: strict stops, exact continues."""
    strict = fi.simulate(pendulum, "0.25", [-0.3, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                         compensator="strict", controller="feedback")
    assert strict.status == "singular" and strict.status_time == 0.0
    assert "no real root" in strict.message
    exact = fi.simulate(pendulum, "0.25", [-0.3, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                        compensator="exact", controller="feedback")
    assert exact.status == "ok"
    assert exact.metrics["degraded_steps"] >= 1


def test_paper_rule_needs_m_equal_one():
    d = fi.design(fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + u"]))
    with pytest.raises(fi.DesignError, match="m = 1"):
        make_compensator("paper", NumericModel(d), 0.1)
    with pytest.raises(fi.DesignError, match="unknown compensator"):
        make_compensator("magic", NumericModel(d), 0.1)
    assert isinstance(make_compensator("exact", NumericModel(d), 0.1), ExactCompensator)


def test_implicit_equation_moves_the_feedback_after_the_sample(pendulum):
    """Pendulum: Phi_3(x, w, (w - p)/dt) + lambda_2 (Phi_2(x, w) - Phi_2(x, p)), a quadratic."""
    x1, x2, x3 = pendulum.system.states
    w, p, dt = sp.symbols("_w_ _p1_ _dt_")
    comp = make_compensator("implicit", NumericModel(pendulum), 0.1, [2, 6, 4])
    u0, u1 = sp.Symbol("u_0"), sp.Symbol("u_1")
    phi2, phi3 = pendulum.output_derivatives[2], pendulum.output_derivatives[3]
    expected = (phi3.subs({u1: (w - p) / dt}).subs(u0, w)
                + 4 * (phi2.subs(u0, w) - phi2.subs(u0, p)))
    assert sp.expand(phi2.subs(u0, w) - phi2.subs(u0, p)) == sp.expand(x1 * (w**2 - p**2))
    ours = sum(c * w ** (comp.degree - i) for i, c in enumerate(comp.coefficient_exprs))
    assert comp.degree == 2
    assert sp.simplify(sp.expand(ours - expected)) == 0
    with pytest.raises(fi.DesignError, match="needs the n = 3 feedback gains"):
        make_compensator("implicit", NumericModel(pendulum), 0.1)


def _independent_m2_loop(dt, post_sample, t_final=30.0):
    """A hand-written loop for 45 (s+1)(s+2) / ((s+1.5)(s+3)(s+4)(s+5)) (n = 4, r = 2,
    m = 2), y* = 0.5 sin(0.5 t), poles at -2: the exact compensator, or with the
    feedback's Phi_2, Phi_3 at the new input (``post_sample``).  Returns the settled
    max error over the RK4 steps."""
    den = np.poly([-1.5, -3, -4, -5])
    A = np.diag([1.0, 1.0, 1.0], 1)
    A[3] = -den[1:][::-1]
    B, C = np.array([0, 0, 0, 1.0]), np.array([90, 135, 45, 0.0])
    lam = np.poly([-2] * 4)[::-1][:4]
    powers = [np.linalg.matrix_power(A, k) for k in range(5)]

    def phis(x, us):       # Phi_k = C A^k x + sum_j C A^(k-1-j) B u_j
        return [C @ powers[k] @ x + sum(C @ powers[k - 1 - j] @ B * us[j] for j in range(k))
                for k in range(5)]

    h, x, hist, worst = dt / 5, np.zeros(4), [0.0, 0.0], 0.0
    for k in range(round(t_final / dt)):
        t = k * dt
        ref = [0.5 * 0.5**i * math.sin(0.5 * t + i * math.pi / 2) for i in range(5)]

        def residual(u):
            now = phis(x, [u, (u - hist[0]) / dt, (u - 2 * hist[0] + hist[1]) / dt**2, 0])
            low = now if post_sample else phis(x, [hist[0], (hist[0] - hist[1]) / dt, 0, 0])
            return now[4] - ref[4] - sum(lam[i] * (ref[i] - low[i]) for i in range(4))

        u = -residual(0.0) / (residual(1.0) - residual(0.0))        # linear in u[k]
        hist = [u, hist[0]]
        for j in range(5):
            k1 = A @ x + B * u
            k2 = A @ (x + h / 2 * k1) + B * u
            k3 = A @ (x + h / 2 * k2) + B * u
            k4 = A @ (x + h * k3) + B * u
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if t + (j + 1) * h >= t_final / 2 - 1e-12:
                worst = max(worst, abs(C @ x - 0.5 * math.sin(0.5 * (t + (j + 1) * h))))
    return worst


def test_implicit_converges_at_first_order_where_exact_lags():
    """m = 2: exact's error order creeps up (0.3, 0.5, 0.6); implicit is first order with an
    error 2.4-5.6x smaller, and both equal an independent hand-written loop."""
    den = np.poly([-1.5, -3, -4, -5])
    system = fi.System(["x1", "x2", "x3", "x4"], "u", "90*x1 + 135*x2 + 45*x3",
                       {"x1": "x2", "x2": "x3", "x3": "x4",
                        "x4": f"-({den[4]})*x1 - ({den[3]})*x2 - ({den[2]})*x3 - ({den[1]})*x4 + u"})
    d = fi.design(system)
    errors = {}
    for name in ("exact", "implicit"):
        errors[name] = []
        for dt in (0.04, 0.02, 0.01, 0.005):
            r = fi.simulate(d, "0.5*sin(0.5*t)", [0] * 4, 30.0, dt=dt, h=dt / 5,
                            compensator=name, poles=[-2] * 4, controller="feedback")
            assert r.status == "ok"
            errors[name].append(r.metrics["max_error_settled"])
        assert errors[name][-1] == pytest.approx(
            _independent_m2_loop(0.005, name == "implicit"), rel=1e-8)
    orders = {k: [math.log2(a / b) for a, b in zip(v, v[1:])] for k, v in errors.items()}
    assert all(0.75 < p < 1.1 for p in orders["implicit"]), orders
    assert orders["exact"][0] < 0.5, orders     # far from first order at these dt
    assert all(e > 2 * i for e, i in zip(errors["exact"], errors["implicit"]))


def test_implicit_is_exact_without_feedback(pendulum):
    options = dict(controller="feedforward", gains=[2, 6, 4])
    ff = [fi.simulate(pendulum, "0.25", [0.2, 0, math.pi / 2], 10.0, compensator=c, **options)
          for c in ("implicit", "exact")]
    np.testing.assert_array_equal(ff[0].u, ff[1].u)


@pytest.mark.parametrize("name", ["exact", "implicit"])
@pytest.mark.parametrize("model", ["pendulum", "ballbeam"])
def test_engine_equation_equals_the_sympy_equation(name, model):
    """Large models build the compensator equation in SymEngine: the same equation."""
    d = fi.design(fi.load_model(model), backend="symengine")
    comp = make_compensator(name, NumericModel(d), 0.1, [1.5, 2.5, 3.5, 4.5][:d.n])
    window = [sp.Symbol("_w_"), *[sp.Symbol(f"_p{i}_") for i in range(1, d.m + 1)]]
    step = sp.Symbol("_dt_")
    native = d.engine.to_sympy(comp.engine_equation(d, window, step))
    rng = np.random.default_rng(3)
    names = [*d.system.states, *window, step]
    for _ in range(5):
        point = dict(zip(names, rng.uniform(0.2, 1.2, len(names))))
        point.update(d.system.nominal)
        assert float(native.subs(point)) == pytest.approx(
            float(comp.equation(d, window, step).subs(point)), rel=1e-12)
