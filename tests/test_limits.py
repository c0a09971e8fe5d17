"""Actuator limits (issue 24): u[k] within du_max dt of u[k-1] and within [u_min, u_max]
for every law and engine, the laws keeping the applied input (no wind-up), and the
time a limit held the input measured."""

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

import flatinput as fi
from flatinput.cli import main
from flatinput.engines.codegen import numba_available
from flatinput.laws.controllers import ShapedFeedbackController
from flatinput.laws.registry import make_law
from flatinput.laws.spec import LoopSpec
from flatinput.symbolic.kernels import numeric_model

from conftest import mirrored, size_source


SINE = dict(reference="0.5*sin(0.5*t)", x0=[0, 0.25, math.pi / 2], t_final=20.0, gains=[2, 6, 4],
            compensator="exact")
LIMITS = dict(u_min=-0.05, u_max=0.05, du_max=0.02)


def _held(result, dt=0.1, h=0.01) -> np.ndarray:
    """The input of each period, as the run held it."""
    return result.u[:: int(round(dt / h))][: int(round(result.t[-1] / dt))]


def _periods_at_limit(u, u_init, dt, u_min, u_max, du_max) -> int:
    """Counted from the trajectory alone: on a bound, or moved by the largest step."""
    previous = np.r_[u_init, u[:-1]]
    near = 1e-9 * (1 + np.abs(u))
    return int(np.sum((u >= u_max - near) | (u <= u_min + near)
                      | (np.abs(u - previous) >= du_max * dt * (1 - 1e-9))))


def test_the_applied_input_obeys_the_limits_and_the_time_at_them_is_counted(pendulum):
    free = fi.simulate(pendulum, **SINE)
    assert free.metrics["time_at_limit"] == 0.0 and free.tracked
    assert np.max(np.abs(free.u)) > LIMITS["u_max"]          # the limits bite
    limited = fi.simulate(pendulum, **SINE, **LIMITS)
    u = _held(limited)
    steps = np.abs(np.diff(np.r_[0.0, u]))
    assert u.min() >= LIMITS["u_min"] - 1e-15 and u.max() <= LIMITS["u_max"] + 1e-15
    assert steps.max() <= LIMITS["du_max"] * 0.1 * (1 + 1e-12)
    counted = _periods_at_limit(u, 0.0, 0.1, **LIMITS)
    assert counted > 10
    assert limited.metrics["time_at_limit"] == pytest.approx(counted * 0.1)
    assert limited.settings["u_max"] == 0.05 and "u_max" not in free.settings
    # A run that only tracked because the limit was ignored cannot be: this one does not.
    assert not limited.tracked


def test_the_compensator_history_holds_the_applied_input(pendulum):
    """A hand-written loop around the law objects, clamping and telling the law, gives
    the loop program's inputs; one that does not tell the law (wind-up) does not."""
    run = fi.simulate(pendulum, **SINE, **LIMITS, controller="feedback")
    spec = LoopSpec.make(pendulum, 20.0, gains=SINE["gains"], compensator="exact",
                         controller="feedback", **LIMITS)
    model = numeric_model(pendulum)
    reference = fi.ExpressionReference(SINE["reference"]).require(3)

    def replay(tell: bool) -> np.ndarray:
        law, previous, out = make_law(spec, model, SINE["x0"]), 0.0, []
        for k in range(200):
            step, _ = law.step(0.1 * k, list(run.x[10 * k]), reference.derivatives(0.1 * k, 3))
            u = min(max(step.u, previous - 0.02 * 0.1, -0.05), previous + 0.02 * 0.1)
            u = min(max(u, -0.05), 0.05)
            if tell and u != step.u:
                law.applied(u)
            out.append(u)
            previous = u
        return np.array(out)

    recorded = _held(run)
    assert np.max(np.abs(replay(True) - recorded)) < 1e-12
    assert np.max(np.abs(replay(False) - recorded)) > 1e-4      # wind-up would differ


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_kernel_applies_the_same_limits(pendulum):
    python = fi.simulate(pendulum, **SINE, **LIMITS)
    compiled = fi.simulate(pendulum, **SINE, **LIMITS, engine="numba")
    assert np.max(np.abs(python.u - compiled.u)) < 1e-9
    assert compiled.metrics["time_at_limit"] == python.metrics["time_at_limit"]
    table = fi.sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [-0.3, 0.3]},
                     gains=[2, 6, 4], u_max=0.3, u_min=-0.3, du_max=1.0)
    slow = fi.sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [-0.3, 0.3]},
                    gains=[2, 6, 4], u_max=0.3, u_min=-0.3, du_max=1.0, engine="python")
    assert np.allclose(table["time_at_limit"], slow["time_at_limit"])
    assert np.all(table["time_at_limit"] > 0) and np.all(table["max_abs_u"] <= 0.3)


def test_what_does_not_apply_limits_says_so(pendulum):
    for bad, needle in (({"u_min": 1.0, "u_max": 0.5}, "below"), ({"du_max": 0.0}, "positive"),
                        ({"u_max": float("nan")}, "u_max"), ({"u_min": "low"}, "u_min")):
        with pytest.raises(fi.OptionError, match=needle):
            fi.simulate(pendulum, **SINE, **bad)


def test_the_model_file_declares_the_actuator(tmp_path):
    model = tmp_path / "limited.yaml"
    model.write_text("""name: limited pendulum
states: [x1, x2, x3]
input: u
output: x1
parameters: {umax: 0.05}
dynamics: {x1: x2, x2: -cos(x3) + x1*u**2, x3: u}
domain: ["x3 > 0", "x3 < pi"]
u_min: -umax
u_max: umax
du_max: 0.02
""")
    d = fi.design(fi.load_model(str(model)))
    assert (d.system.u_min, d.system.u_max, d.system.du_max) == (-0.05, 0.05, 0.02)
    run = fi.simulate(d, **SINE)
    assert run.metrics["time_at_limit"] > 1.0 and np.max(np.abs(run.u)) <= 0.05
    wider = fi.simulate(d, **SINE, u_max=1.0, du_max=10.0)    # options override the model
    assert np.max(run.u) < np.max(wider.u)
    bad = tmp_path / "bad.yaml"
    bad.write_text(model.read_text().replace("du_max: 0.02", "du_max: -1"))
    with pytest.raises(fi.ModelError, match="du_max"):
        fi.load_model(str(bad))
    bad.write_text(model.read_text().replace("u_min: -umax", "u_min: 2*umax"))
    with pytest.raises(fi.ModelError, match="u_min"):
        fi.load_model(str(bad))


def test_the_command_line_takes_the_limits(capsys):
    code = main(["simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0",
                 "0,0.25,pi/2", "--gains", "2,6,4", "--u-max", "0.05", "--u-min=-0.05",
                 "--du-max", "0.02"])
    out = capsys.readouterr().out
    assert code == 0 and "tracked: no" in out
    line = next(x for x in out.splitlines() if "time_at_limit" in x)
    assert float(line.split(":")[1]) > 1.0


def test_nmpc_gets_the_same_actuator(pendulum):
    pytest.importorskip("casadi")
    run = fi.simulate(pendulum, "0.3", [0.2, 0, math.pi / 2], 6.0, controller="nmpc",
                      u_min=-0.5, u_max=0.5, du_max=2.0)
    u = _held(run)
    assert run.status == "ok"
    assert np.max(np.abs(u)) <= 0.5 + 1e-12
    assert np.max(np.abs(np.diff(np.r_[0.0, u]))) <= 0.2 * (1 + 1e-9)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_the_c_step_applies_the_same_actuator(pendulum, tmp_path):
    """Exported with the limits (then changed in the struct, as firmware would), the C
    step fed the simulator's states returns the simulator's applied inputs."""
    run = fi.simulate(pendulum, **SINE, **LIMITS, controller="feedback")
    fi.export_c(pendulum, tmp_path, compensator="exact", gains=SINE["gains"], u_max=0.3,
                controller="feedback")
    source = tmp_path / "pendulum_controller.c"
    assert "c->u_max = 0.3;" in source.read_text()
    library = tmp_path / "libpendulum.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal",
                    "-Wdouble-promotion", "-Werror", "-O2", "-shared", "-fPIC", str(source),
                    size_source(tmp_path, "pendulum"), "-I", str(tmp_path), "-o", str(library)],
                   check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))

    class Controller(ctypes.Structure):
        _fields_ = [("history", ctypes.c_double * 1), ("dt", ctypes.c_double),
                    ("gains", ctypes.c_double * 3), ("degraded_steps", ctypes.c_long),
                    ("singular_steps", ctypes.c_long), ("status", ctypes.c_int),
                    ("u_min", ctypes.c_double), ("u_max", ctypes.c_double),
                    ("du_max", ctypes.c_double)]

    c = mirrored(lib, "pendulum", Controller)
    lib.pendulum_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    assert (c.u_min, c.u_max, c.du_max) == (-math.inf, 0.3, math.inf)
    c.u_min, c.u_max, c.du_max = LIMITS["u_min"], LIMITS["u_max"], LIMITS["du_max"]
    lib.pendulum_controller_step.restype = ctypes.c_double
    reference = fi.ExpressionReference(SINE["reference"]).require(3)
    applied = _held(run)
    for k in range(200):
        ref = reference.derivatives(0.1 * k, 3)
        u = lib.pendulum_controller_step(ctypes.byref(c), (ctypes.c_double * 3)(*run.x[10 * k]),
                                         (ctypes.c_double * 4)(*ref))
        assert u == pytest.approx(applied[k], rel=1e-12, abs=1e-15)


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_shaped_search_scores_admissible_inputs(pendulum, monkeypatch):
    """The search rolls its candidates out as the actuator applies them: the same on
    both engines, within the limits. On the public grid's hold y* = -0.75 from
    y0 = 0.2 with issue 24's actuator it tracks; ranking the unclamped candidates (the
    law not told the limits) loses it, as it lost 6 of the 16 holds."""
    limits = dict(u_min=-2.0, u_max=2.0, du_max=20.0)
    case = dict(reference="-0.75", x0=[0.2, 0, math.pi / 2], t_final=20.0, gains=[2, 6, 4],
                compensator="lookahead", controller="shaped")
    python = fi.simulate(pendulum, **case, **limits)
    compiled = fi.simulate(pendulum, **case, **limits, engine="numba")
    assert np.max(np.abs(python.u - compiled.u)) < 1e-9
    assert np.max(np.abs(python.u)) <= 2.0 and python.metrics["time_at_limit"] > 0
    assert python.status == "ok" and python.metrics["final_error"] < 1e-2
    monkeypatch.setattr(ShapedFeedbackController, "takes_limits", False)
    blind = fi.simulate(pendulum, **case, **limits)
    assert blind.metrics["final_error"] > 1.0
