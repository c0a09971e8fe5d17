"""The sampled-data law (issue 23): u[k] from the nominal model's prediction over
the hold, against the continuous law in the same sampled loop."""

import math
from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.engines.codegen import numba_available
from flatinput.program.sampled import sampled_coefficients

from conftest import cached_design

MODELS = Path(__file__).resolve().parent.parent / "examples" / "models"

#: Khalil's magnetic suspension on the shared examples' sine (r = n = 3, m = 0).
MAGLEV = dict(reference="0.05 + 0.01*sin(t)", x0=[0.05, 0, 6.2642], poles=[-5, -5, -5],
              u_init=6.2642, t_final=10, dt=0.01, h=0.001)
#: Khalil's field-controlled DC motor (r = 2, m = 1).
MOTOR = dict(reference="10 + sin(0.5*t)", x0=[1.12702, 8.87298, 10], poles=[-2, -2, -2],
             u_init=2.25403, t_final=20, dt=0.01, h=0.001)


def design_of(name: str):
    return cached_design(str(MODELS / f"{name}.yaml"))


def settled(design, controller: str, settings: dict, scale: int = 1, **extra) -> float:
    run = dict(settings, dt=settings["dt"] / scale, h=settings["h"] / scale, **extra)
    result = fi.simulate(design, controller=controller, **run)
    assert result.status == "ok", result.message
    return result.metrics["rms_error_settled"]


def test_the_hold_costs_maglev_its_accuracy_and_the_sampled_law_wins_it_back():
    """The continuous law's error halves with dt (first order); the sampled law's
    falls by at least 4 (second order or better) and is 1e4 times smaller."""
    d = design_of("maglev")
    held = [settled(d, "feedback", MAGLEV, s) for s in (1, 2)]
    sampled = [settled(d, "sampled", MAGLEV, s) for s in (1, 2)]
    assert 1.5 < held[0] / held[1] < 3
    assert sampled[0] / sampled[1] > 4
    assert sampled[0] < 1e-6 < 1e-3 < held[0]


def test_a_relative_degree_two_plant_with_an_internal_state():
    d = design_of("dcmotor_field")
    held, sampled = settled(d, "feedback", MOTOR), settled(d, "sampled", MOTOR)
    assert sampled < 1e-6 and sampled < held / 1000


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_kernel_runs_the_same_step():
    d = design_of("maglev")
    run = dict(MAGLEV, t_final=2.0)
    python = fi.simulate(d, controller="sampled", engine="python", **run)
    kernel = fi.simulate(d, controller="sampled", engine="numba", **run)
    assert python.status == kernel.status == "ok"
    assert np.max(np.abs(python.u - kernel.u)) < 1e-9
    assert np.max(np.abs(python.x - kernel.x)) < 1e-9


def test_where_the_equation_has_no_root_the_fallback_is_counted(pendulum):
    """The pendulum's relative degree is singular at u = 0: from rest the sampled
    equation of y, y' has no root near the compensator's answer, which is taken
    and counted degraded, never hidden."""
    result = fi.simulate(pendulum, "0.5*sin(0.5*t)", [0, 0.25, math.pi / 2], 4.0,
                         gains=[2, 6, 4], controller="sampled")
    assert result.status == "ok"
    assert result.metrics["degraded_steps"] > 0


def test_the_poles_it_follows():
    # (s + 2)^3, all three: sigma's filter (s + 2)^2 and mu = exp(-2 dt) (the triple
    # root comes back split by ~1e-5)
    assert sampled_coefficients([8, 12, 6], 3, 0.1) == pytest.approx((4, 4, math.exp(-0.2)),
                                                                     rel=1e-4)
    # s^3 + 4 s^2 + 6 s + 2 (the seed's gains), r = 2: -0.456, then the pair's real part
    # -1.772, the faster one sigma's pole
    c0, mu = sampled_coefficients([2, 6, 4], 2, 0.1)
    assert c0 == pytest.approx(0.4563110, abs=1e-6)
    assert mu == pytest.approx(math.exp(-0.1 * 1.7718445), abs=1e-6)
    with pytest.raises(fi.OptionError, match="a real pole"):
        sampled_coefficients([2, 2], 2, 0.1)          # -1 +- 1j: no real one
    with pytest.raises(fi.OptionError, match="stable"):
        sampled_coefficients([-1], 1, 0.1)


@pytest.mark.parametrize("options, needle", [
    ({"substeps": 3}, "even whole number"), ({"substeps": 0}, "even whole number"),
    ({"horizon": 5}, "unknown sampled option(s) horizon")])
def test_bad_options_are_named(pendulum, options, needle):
    with pytest.raises(fi.OptionError) as error:
        fi.simulate(pendulum, "0.2", [0, 0, 1.5], 0.5, controller="sampled",
                    controller_options=options)
    assert needle in str(error.value)
