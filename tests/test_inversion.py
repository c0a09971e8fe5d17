"""Stable inversion (issue 27): the bounded input through non-minimum-phase internal
dynamics, checked against a closed form and against the plant itself."""

import ctypes
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import flatinput as fi
from flatinput.cli import main
from flatinput.errors import DesignError

from conftest import cached_design, mirrored, size_source

MODELS = Path(__file__).resolve().parent.parent / "examples" / "models"


def design_of(name: str):
    return cached_design(str(MODELS / f"{name}.yaml"))


@pytest.fixture(scope="module")
def linear_nmp():
    return cached_design("linear_nmp")


def _closed_form(reference, t: float, t1: float) -> float:
    """u*(t) of (1 - s)/((s + 1)(s + 2)) by partial fractions: U = -(s + 4) Y + 6/(1 - s) Y,
    the last factor taken anti-causally: 6 int_t^inf exp(t - s) y(s) ds (y held after t1)."""
    y, dy = reference.derivatives(t, 1)
    low = max(t, reference.t0)
    inside = quad(lambda s: math.exp(t - s) * reference.derivatives(s, 0)[0], low, t1,
                  epsabs=1e-13, epsrel=1e-13)[0] if low < t1 else 0.0
    before = reference.start * (1 - math.exp(t - reference.t0)) if t < reference.t0 else 0.0
    after = reference.stop * math.exp(t - max(t, t1))
    return -dy - 4 * y + 6 * (before + inside + after)


def test_the_linear_case_matches_the_partial_fraction_inverse(linear_nmp):
    reference = fi.Transition(0.0, 1.0, t0=0.0, duration=2.0, smoothness=3)
    inv = linear_nmp.stable_inversion(reference, (0.0, 2.0))
    assert inv.start["eigenvalues"] == (1 + 0j,)          # the zero at s = +1
    assert inv.preview == pytest.approx(math.log(1e10))
    times = np.linspace(inv.t[0], inv.t[-1], 120)
    error = max(abs(float(inv.input(t)) - _closed_form(reference, t, 2.0)) for t in times)
    assert error < 1e-6
    assert float(inv.input(-1.0)) > 0.5                  # it moves before the output does
    # A reference that does not start at 0 and ends elsewhere: the same closed form.
    shifted = fi.Transition(0.5, -0.25, t0=1.0, duration=1.5, smoothness=4)
    inv = linear_nmp.stable_inversion(shifted, (1.0, 2.5))
    error = max(abs(float(inv.input(t)) - _closed_form(shifted, t, 2.5))
                for t in np.linspace(inv.t[0], inv.t[-1], 80))
    assert error < 1e-6


def test_the_plant_driven_by_u_star_follows_the_reference():
    """Van de Vusse on its non-minimum-phase branch (u = 25, internal eigenvalue +250):
    the model integrated by SciPy from x*(t0 - preview) with u*(t) gives y = y*."""
    d = design_of("cstr_vdv")
    reference = fi.Transition(1.0, 1.05, t0=0.0, duration=0.2, smoothness=3)
    inv = d.stable_inversion(reference, (0.0, 0.2))
    assert inv.start["input"] == pytest.approx(25.0)
    assert inv.start["eigenvalues"][0].real == pytest.approx(250.0)
    k1, k2, k3, c = 50.0, 100.0, 10.0, 10.0

    def plant(t, x):
        u = float(inv.input(t))
        return [-k1 * x[0] - k3 * x[0] ** 2 + u * (c - x[0]), k1 * x[0] - k2 * x[1] - u * x[1]]

    run = solve_ivp(plant, (inv.t[0], inv.t[-1]), inv.state_at(inv.t[0]), rtol=1e-11,
                    atol=1e-12, dense_output=True, max_step=1e-3)
    times = np.linspace(inv.t[0], inv.t[-1], 200)
    error = max(abs(run.sol(t)[1] - reference.derivatives(t, 0)[0]) for t in times)
    assert error < 1e-6
    assert np.all(np.abs(inv.x - np.array([run.sol(t) for t in inv.t])) < 1e-5)
    # Bounded and in the domain, where the forward compensator diverges (below).
    assert 24.9 < inv.u[:, 0].min() and inv.u[:, 0].max() < 29


def test_a_shorter_preview_is_measured_not_hidden(linear_nmp):
    reference = fi.Transition(0.0, 1.0, t0=0.0, duration=2.0, smoothness=3)
    full = linear_nmp.stable_inversion(reference, (0.0, 2.0))
    short = linear_nmp.stable_inversion(reference, (0.0, 2.0), preview=2.0)
    assert short.truncation == pytest.approx(math.exp(-2.0))
    assert any("shorter than needed" in line for line in short.summary())
    # The truncated solution is the full one on the window it has: the pre-actuation it
    # leaves out is what the state at t0 - preview is off by.
    times = np.linspace(-2.0, 2.0, 50)
    assert np.allclose(short.input(times), full.input(times), atol=1e-6)
    assert abs(short.state_at(-2.0)[0] - 0.0) > 1e-3


def test_the_inversion_controller_tracks_where_the_compensator_diverges():
    d = design_of("cstr_vdv")
    reference = fi.Transition(1.0, 1.05, t0=0.2, duration=0.3, smoothness=3)
    common = dict(t_final=1.0, dt=0.005, h=0.0005)
    inversion = fi.simulate(d, reference, [2.5, 1.0], controller="inversion", **common)
    assert inversion.status == "ok" and inversion.tracked
    assert inversion.metrics["max_error"] < 2e-4             # 0.4 % of the 0.05 move
    assert inversion.metrics["rms_error_settled"] < 1e-6
    assert not inversion.warnings        # it does not run the internal dynamics forward
    feedback = fi.simulate(d, reference, [2.5, 1.0], controller="feedback", gains=[50, 50],
                           **common)
    assert not feedback.tracked
    assert any("unstable branch" in w for w in feedback.warnings)


def test_the_inversion_controller_on_the_boost_converter():
    d = design_of("boost")
    reference = fi.Transition(30.0, 40.0, t0=0.08, duration=0.01, smoothness=3)
    result = fi.simulate(d, reference, [2.0, 30.0], 0.15, dt=1e-4, h=1e-5,
                         controller="inversion", u_init=0.5)
    assert result.status == "ok" and result.tracked
    assert result.metrics["max_error"] < 0.01             # volts, on a 10 V move
    assert 0.49 < result.u.min() and result.u.max() < 0.66


def test_what_it_refuses(linear_nmp):
    with pytest.raises(DesignError, match="m = 0"):      # maglev: r = n, nothing to invert
        design_of("maglev").stable_inversion(fi.Constant(0.05), (0, 1))
    zero_at_origin = fi.System(states=["x1", "x2"], input="u", output="x2",
                               dynamics={"x1": "x2", "x2": "-2*x1 - 3*x2 + u"}, name="s/(..)")
    with pytest.raises(DesignError, match="imaginary axis"):
        fi.design(zero_at_origin).stable_inversion(fi.Transition(0.0, 1.0), (0.0, 1.0))
    # (s^2 + 1)/((s + 1)(s + 2)(s + 3)): zeros at +-j, marginal internal dynamics.
    zeros_on_axis = fi.System(states=["x1", "x2", "x3"], input="u", output="x1 + x3",
                              dynamics={"x1": "x2", "x2": "x3",
                                        "x3": "-6*x1 - 11*x2 - 6*x3 + u"}, name="(s^2+1)/(..)")
    with pytest.raises(DesignError, match="imaginary axis"):
        fi.design(zeros_on_axis).stable_inversion(fi.Transition(0.0, 1.0), (0.0, 1.0))
    with pytest.raises(fi.OptionError, match="t_span"):
        linear_nmp.stable_inversion(fi.Transition(0.0, 1.0), (1.0, 0.0))
    with pytest.raises(fi.OptionError, match="preview"):
        linear_nmp.stable_inversion(fi.Transition(0.0, 1.0), (0.0, 1.0), preview=-1)


def test_the_invert_command(tmp_path, capsys):
    out = tmp_path / "u.csv"
    code = main(["invert", "linear_nmp", "--transition", "0,1,2", "--csv", str(out),
                 "--json", str(tmp_path / "u.json"), "--plot", str(tmp_path / "u.png")])
    assert code == 0
    text = capsys.readouterr().out
    assert "pre-actuation from t = -23.0259 (preview 23.03, needed 23.03)" in text
    header, first, *rest = out.read_text().splitlines()
    assert header == "t,y_ref,u,u_1,x1,x2"
    assert float(first.split(",")[0]) == pytest.approx(-math.log(1e10))
    data = json.loads((tmp_path / "u.json").read_text())
    assert data["start"]["eigenvalues"] == [[1.0, 0.0]] and len(data["table"]["u"]) == 2001
    assert (tmp_path / "u.png").stat().st_size > 10_000
    assert main(["invert", "linear_nmp", "--reference", "tanh(t)"]) == 2
    assert "--t-span" in capsys.readouterr().err
    assert main(["invert", "linear_nmp", "--transition", "0,1"]) == 2
    assert "FROM,TO,DURATION" in capsys.readouterr().err
    assert main(["invert", "linear_nmp", "--transition", "0,1,2", "--preview", "nan"]) == 2


def test_a_reference_given_as_text_is_refused_with_the_spelling_to_use(linear_nmp):
    with pytest.raises(fi.OptionError, match="ExpressionReference"):
        linear_nmp.stable_inversion("tanh(t)", (-5, 5))
    inv = linear_nmp.stable_inversion(fi.ExpressionReference("tanh(t)"), (-5, 5))
    assert any("not at rest at t = 5" in note for note in inv.notes)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_the_c_export_gives_the_simulators_inputs(tmp_path):
    """The exported tables and step, fed the simulator's sampled states, return its
    inputs (strict C99 with -Werror)."""
    d = design_of("boost")
    reference = fi.Transition(30.0, 40.0, t0=0.08, duration=0.01, smoothness=3)
    settings = dict(t_final=0.15, dt=1e-4, h=1e-5)
    assert main(["export", str(MODELS / "boost.yaml"), "--c", str(tmp_path), "--controller",
                 "inversion", "--transition", "30,40,0.01,0.08", "--t-final", "0.15",
                 "--dt", "1e-4", "--du-max", "20"]) == 0
    library = tmp_path / "libboost.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal",
                    "-Werror", "-O2", "-shared", "-fPIC", str(tmp_path / "boost_controller.c"),
                    size_source(tmp_path, "boost"), "-I", str(tmp_path), "-o", str(library)],
                   check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))

    class Controller(ctypes.Structure):
        _fields_ = [("k", ctypes.c_long), ("status", ctypes.c_int), ("held", ctypes.c_double),
                    ("u_min", ctypes.c_double), ("u_max", ctypes.c_double),
                    ("du_max", ctypes.c_double)]

    run = fi.simulate(d, reference, [2.0, 30.0], controller="inversion", u_init=0.5,
                      du_max=20.0, **settings)     # (u*: 24.5 1/s at most: it binds)
    assert run.metrics["time_at_limit"] > 0
    assert run.status == "ok" and run.tracked
    c = mirrored(lib, "boost", Controller)
    lib.boost_controller_init(ctypes.byref(c), ctypes.c_double(0.5))
    lib.boost_controller_step.restype = ctypes.c_double
    worst = 0.0
    for k in range(1500):
        x = run.x[k * 10]
        u = lib.boost_controller_step(ctypes.byref(c), (ctypes.c_double * 2)(*x))
        worst = max(worst, abs(u - run.u[k * 10]))
    assert worst < 1e-9 and c.status == 0
    lib.boost_controller_step(ctypes.byref(c), (ctypes.c_double * 2)(*run.x[-1]))
    lib.boost_controller_step(ctypes.byref(c), (ctypes.c_double * 2)(*run.x[-1]))
    assert c.status == 1                                  # past the table: said
