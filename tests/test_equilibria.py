"""Equilibria of a user's own model: searched over the domain's real extent and, where
the domain is open, far beyond its samples, with the search region stated."""

import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import flatinput as fi
from flatinput.cli import main
from flatinput.model.numeric import OPEN_SPAN, search_region
from flatinput.symbolic.equilibria import _least_squares_inputs, branches, equilibrium_search
from flatinput.symbolic.internal import analyze

from conftest import cached_design, on_the_cart_worker

BOOST = Path(__file__).resolve().parents[1] / "examples" / "models" / "boost.yaml"


def _boost_current(tmp_path, domain: str) -> Path:
    """The boost converter with y = iL (minimum phase) and ``domain`` (a YAML line)."""
    text = BOOST.read_text().replace("output: x2", "output: x1")
    lines = [domain if line.startswith("domain:") else line for line in text.splitlines()]
    path = tmp_path / "boost_current.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("domain", ['domain: ["x1 > 0", "x2 > 0"]', ""])
def test_an_open_domain_is_searched_beyond_its_samples(tmp_path, domain):
    """iL = 2 A held: vC^2 = Vin iL R, so vC = 30 V and u = 1 - Vin/vC = 0.5, and the
    internal dynamics vC' = (Vin iL / vC - vC / R) / C have the eigenvalue
    -(Vin iL / vC^2 + 1 / R) / C = -3333.3 (worked by hand from the model's equations)."""
    d = fi.design(fi.load_model(_boost_current(tmp_path, domain)))
    result = analyze(d, [2.0])
    [branch] = [b for b in result.points[0].branches if b.state[1] > 0]   # (vC > 0)
    Vin, R, C = 15.0, 30.0, 2e-5
    vC = math.sqrt(Vin * 2.0 * R)
    np.testing.assert_allclose(branch.state, [2.0, vC], rtol=1e-9)
    assert branch.input == pytest.approx(1 - Vin / vC, rel=1e-9)
    [eigenvalue] = branch.eigenvalues
    assert eigenvalue.real == pytest.approx(-(Vin * 2.0 / vC**2 + 1 / R) / C, rel=1e-6)
    assert branch.stability == "stable"
    assert "equilibria were searched for" in result.table() and "x2 in [" in result.table()
    if domain:                           # vC > 0 is the domain's: one branch
        assert len(result.points[0].branches) == 1


def test_analyze_on_the_command_line_finds_the_operating_point(tmp_path, capsys):
    path = _boost_current(tmp_path, 'domain: ["x1 > 0", "x2 > 0"]')
    assert main(["analyze", str(path), "--output-values", "2"]) == 0
    out = capsys.readouterr().out
    assert "(2, 30)" in out and "stable" in out and "no equilibrium" not in out
    assert "stable branches for y* in: [2, 2]" in out
    # and simulate no longer warns that the method does not apply (it tracks)
    assert main(["simulate", str(path), "--reference", "2.2", "--x0", "2,30", "--t-final",
                 "0.05", "--dt", "0.0005", "--h", "0.00005", "--poles=-500,-500"]) == 0
    captured = capsys.readouterr()
    assert "tracked: yes" in captured.out and "the method needs them" not in captured.err


def test_the_search_region_spans_one_turn_of_an_angle():
    x, th = sp.symbols("x th")
    samples = np.array([[0.0, 0.0], [2.0, 1.0]])
    region, opened = search_region([x, th], [], {}, [x + sp.sin(2 * th), x * sp.cos(th)],
                                   (0.5, 1.0), samples)
    np.testing.assert_allclose(region[1], [1.0 - math.pi, 1.0 + math.pi])
    np.testing.assert_allclose(region[0], [0.5 - OPEN_SPAN * 2.0, 0.5 + OPEN_SPAN * 2.0])
    assert opened == ["x in [-199.5, 200.5]", "th in [-2.142, 4.142]"]
    # th outside a sine, or half of it inside one: no period of 2 pi, the wide search
    for uses in ([th * sp.sin(th)], [sp.sin(th / 2)]):
        region, _ = search_region([x, th], [], {}, uses, None, samples)
        np.testing.assert_allclose(region[1], [-OPEN_SPAN, OPEN_SPAN])
    # what the domain bounds on both sides is its own: not stated as searched
    region, opened = search_region([x, th], [sp.StrictGreaterThan(th, 0),
                                             sp.StrictLessThan(th, 3)], {}, [th], None,
                                   samples)
    np.testing.assert_allclose(region[1], [0.0, 3.0])
    assert opened == ["x in [-200, 200]"]


def test_an_input_whose_drift_is_only_a_limit_still_finds_its_equilibrium():
    """The coolant CSTR's qc (1 - exp(-k3/qc)) has no value at qc = 0, the default
    operating input: the starts' inputs come from other scales.  Checked against the
    equilibrium solved by hand: Ca' = 0 gives T, then T' = 0 gives qc (brentq)."""
    from scipy.optimize import brentq
    d = fi.design(fi.load_model(BOOST.parent / "cstr_coolant.yaml"))
    assert d.system.operating_value == 0.0
    [branch] = analyze(d, [0.1]).points[0].branches
    p = dict(q=100, V=100, Ca0=1, T0=350, Tc0=350, k0=7.2e10, ER=1.0e4, k1=1.44e13,
             k2=0.01, k3=700)
    Ca = 0.1
    T = -p["ER"] / math.log(p["q"] / p["V"] * (p["Ca0"] - Ca) / (p["k0"] * Ca))
    heat = p["q"] / p["V"] * (p["T0"] - T) + p["k1"] * Ca * math.exp(-p["ER"] / T)
    qc = brentq(lambda qc: heat + p["k2"] * qc * (1 - math.exp(-p["k3"] / qc))
                * (p["Tc0"] - T), 1.0, 1000.0, xtol=1e-12)
    np.testing.assert_allclose(branch.state, [Ca, T], rtol=1e-9)
    assert branch.input == pytest.approx(qc, rel=1e-8) and abs(qc - 103.41) < 0.01


def test_an_equilibrium_on_det_q_zero_is_no_branch_to_hold(capsys):
    """The Haldane chemostat with y = X: det Q = mu'(S) X vanishes at S = sqrt(Ks Ki) = 2,
    the equilibrium holding X = Y (S_in - 2) = 4 (D = mu(2) = 0.25). Its internal
    dynamics are stable (-mu(S)), but no flat input exists there: analyze says so,
    and simulate warns before the run, not only when it stops."""
    path = BOOST.parent / "bioreactor_haldane.yaml"
    d = fi.design(fi.load_model(path))
    result = analyze(d, [3.0, 4.0])
    [held], [on_zero] = (p.branches for p in result.points)
    mu = lambda S: 0.5 * S / (1.0 + S + S * S / 4.0)        # noqa: E731
    np.testing.assert_allclose(held.state, [3.0, 4.0], rtol=1e-9)
    assert held.input == pytest.approx(mu(4.0), rel=1e-9) and held.stability == "stable"
    assert held.eigenvalues[0].real == pytest.approx(-mu(4.0), rel=1e-6)
    np.testing.assert_allclose(on_zero.state, [4.0, 2.0], rtol=1e-9)
    assert on_zero.input == pytest.approx(mu(2.0), rel=1e-9)
    assert on_zero.stability == "det Q = 0" and not result.points[1].has_stable_branch
    run = ["simulate", str(path), "--x0", "3,4", "--t-final", "40", "--poles=-0.5,-0.5",
           "--dt", "0.1", "--reference"]
    main([*run, "4"])
    assert "det Q = 0: no flat input exists there" in capsys.readouterr().err
    assert main([*run, "3.2"]) == 0
    captured = capsys.readouterr()
    assert "tracked: yes" in captured.out and "det Q" not in captured.err


def test_a_continuum_of_equilibria_is_one_branch():
    """The TORA at rest (Bupp, Bernstein & Coppola 1998): with x1 = x2 = x4 = u = 0 the
    dynamics vanish for every angle x3 (checked on the equations below), and no other
    cart position can rest. One branch says so, not one per start."""
    eps = 0.2

    def f(x1, x2, x3, x4, u):
        c = 1 - eps**2 * np.cos(x3) ** 2
        return (x2, (-x1 + eps * x4**2 * np.sin(x3) - eps * np.cos(x3) * u) / c, x4,
                (eps * np.cos(x3) * (x1 - eps * x4**2 * np.sin(x3)) + u) / c)
    angles = np.linspace(-np.pi, np.pi, 7)
    assert np.allclose(np.broadcast_arrays(*f(0, 0, angles, 0, 0)), 0)
    d = fi.design(fi.load_model(BOOST.parent / "tora.yaml"))
    rest, moved = analyze(d, [0.0, 0.5]).points
    [branch] = rest.branches
    assert moved.branches == ()
    np.testing.assert_allclose([*branch.state[:2], branch.state[3], branch.input], 0,
                               atol=1e-9)
    [(name, low, high)] = branch.continuum
    assert name == "x3" and low < -1 and high > 1       # the starts spread over the turn
    assert "a continuum of equilibria, found with x3 from" in analyze(d, [0.0]).table()


@on_the_cart_worker
def test_every_rest_point_of_the_double_pendulum_is_found():
    """The cart held at p = 0: each pendulum hangs down or stands up, four rest points,
    found whatever random starts do (the angles' turns are starts of their own).  Down-
    down is marginal (undamped); up-up flips the sign of every gravity term with the same
    mass matrix (cos(th1 - th2) = 1 at both), so its eigenvalues squared are the negatives
    of down-down's."""
    [point] = analyze(cached_design("cart_double_pendulum"), [0.0]).points
    by_angles = {tuple(round(math.remainder(a, 2 * math.pi) / math.pi) % 2 for a in b.state[1:3]):
                 b for b in point.branches}
    assert sorted(by_angles) == [(0, 0), (0, 1), (1, 0), (1, 1)] and len(point.branches) == 4
    assert by_angles[0, 0].stability == "marginal"
    assert all(by_angles[k].stability == "unstable" for k in ((0, 1), (1, 0), (1, 1)))
    down = sorted(np.real(np.square(by_angles[0, 0].eigenvalues)))
    up = sorted(-np.real(np.square(by_angles[1, 1].eigenvalues)))
    np.testing.assert_allclose(up, down, rtol=1e-9)


@pytest.mark.parametrize("name", ["pendulum", "ballbeam", "maglev", "cstr_vdv", "twotank"])
def test_newton_that_stops_on_settled_starts_finds_what_forty_steps_find(name):
    """The search stops a start once a step no longer moves it: the branches are those
    of 40 plain Newton steps from every start (written out here)."""
    d = cached_design(name)
    eq = equilibrium_search(d)
    n = eq.n
    with np.errstate(all="ignore"):    # (the output over the domain's samples)
        outputs = eq.residual(np.column_stack([eq.samples, np.zeros(len(eq.samples))]))[:, -1]
    held = 0
    for y in np.quantile(outputs[np.isfinite(outputs)], [0.2, 0.5, 0.8]):
        Z = np.column_stack([eq.starts, _least_squares_inputs(eq, eq.starts)])
        with np.errstate(all="ignore"):
            for _ in range(40):
                F = eq.residual(Z)
                F[:, -1] -= y
                J = eq.jacobian(Z).reshape(-1, n + 1, n + 1)
                good = np.isfinite(F).all(axis=1) & np.isfinite(J).all(axis=(1, 2))
                Z[~good] = np.nan
                Z[good] -= (np.linalg.pinv(J[good]) @ F[good][..., None])[..., 0]
            F = eq.residual(Z)
            F[:, -1] -= y
        settled = Z[np.isfinite(F).all(axis=1) & (np.abs(F).max(axis=1)
                                                  <= 1e-9 * (1 + np.abs(Z).max(axis=1)))]
        for i in eq.angles:
            low = eq.region[i, 0]
            settled[:, i] = low + np.mod(settled[:, i] - low, 2 * np.pi)
        settled = settled[eq.inside(settled[:, :n])] if len(settled) else settled
        found = branches(d, eq, float(y))
        assert len(settled) >= len(found)
        held += bool(found)
        for z in settled:          # every settled start is one of the branches found
            assert min(np.max(np.abs(z - [*b.state, b.input])) for b in found) < 1e-6 * (
                1 + np.max(np.abs(z)))
    assert held                        # (some held output has an equilibrium)
