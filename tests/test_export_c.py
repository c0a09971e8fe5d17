"""The C99 controller compiles with -Wall -Werror and matches the Python controller."""

import ctypes
import itertools
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.cli import main
from flatinput.engines.references import as_reference
from flatinput.laws.compensators import make_compensator
from flatinput.symbolic.kernels import numeric_model

from conftest import cached_design, mirrored, size_source

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

# The pendulum plant and an RK4 loop written by hand in C: the loop is closed in C.
PENDULUM_LOOP = r"""
#include <math.h>
#include "pendulum_controller.h"
static void f(const double *x, double u, double *d)
{ d[0] = x[1]; d[1] = -cos(x[2]) + x[0] * u * u; d[2] = u; }
int run_loop(double *x, double A, double w, int samples, int substeps, double h, double *us)
{
    struct pendulum_controller c;
    pendulum_controller_init(&c, 0.0);
    for (int k = 0; k < samples; ++k) {
        double t = k * substeps * h;
        double ref[4] = {A * sin(w * t), A * w * cos(w * t), -A * w * w * sin(w * t),
                         -A * w * w * w * cos(w * t)};
        double u = pendulum_controller_step(&c, x, ref);
        if (c.status == PENDULUM_SINGULAR) return k;
        us[k] = u;
        for (int j = 0; j < substeps; ++j) {
            double k1[3], k2[3], k3[3], k4[3], z[3];
            f(x, u, k1);
            for (int i = 0; i < 3; ++i) z[i] = x[i] + 0.5 * h * k1[i];
            f(z, u, k2);
            for (int i = 0; i < 3; ++i) z[i] = x[i] + 0.5 * h * k2[i];
            f(z, u, k3);
            for (int i = 0; i < 3; ++i) z[i] = x[i] + h * k3[i];
            f(z, u, k4);
            for (int i = 0; i < 3; ++i)
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    return samples;
}
"""


#: What a firmware build would ask of the generated code.
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal", "-Werror"]


def _clang():
    """A clang command: the system's, or the one the ziglang wheel ships (``zig cc``)."""
    if shutil.which("clang"):
        return ["clang"]
    try:
        import ziglang  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


@pytest.mark.skipif(_clang() is None, reason="no clang (pip install ziglang provides one)")
@pytest.mark.parametrize("model", ["pendulum", "ballbeam"])
def test_every_export_compiles_clean_with_clang(tmp_path, model):
    from flatinput.laws.compensators import COMPENSATORS
    version = subprocess.run([*_clang(), "--version"], capture_output=True, text=True)
    assert "clang" in version.stdout
    d = cached_design(model)
    for (name, cls), controller in itertools.product(COMPENSATORS.items(),
                                                     ("feedback", "shaped", "sampled",
                                                      "predictive")):
        if "c" not in cls.exports:
            continue
        folder = tmp_path / f"{name}-{controller}"
        _, source = fi.export_c(d, folder, compensator=name, controller=controller)
        run = subprocess.run([*_clang(), *STRICT, "-c", str(source), "-o", str(folder / "c.o")],
                             capture_output=True, text=True,
                             env={**os.environ, "ZIG_GLOBAL_CACHE_DIR": str(tmp_path / "zig")})
        assert run.returncode == 0 and run.stderr == "", (name, run.stderr)


def _build(tmp_path, name, extra=""):
    """The exported controller ``name`` (and ``extra`` C) as a shared library, with
    ``<name>_controller_size()``, the struct's size, for :func:`mirrored`."""
    sources = [str(tmp_path / f"{name}_controller.c"), size_source(tmp_path, name)]
    if extra:
        (tmp_path / "loop.c").write_text(extra)
        sources.append(str(tmp_path / "loop.c"))
    library = tmp_path / f"lib{name}.so"
    subprocess.run(["gcc", *STRICT, "-O2", "-shared", "-fPIC",
                    "-I", str(tmp_path), *sources, "-o", str(library), "-lm"], check=True,
                   capture_output=True)
    return ctypes.CDLL(str(library))


def _controller_struct(n, m, parameters=()):
    """The exported struct, field by field (``parameters``: the model's names)."""
    fields = [("history", ctypes.c_double * max(m, 1)), ("dt", ctypes.c_double),
              ("gains", ctypes.c_double * n), ("degraded_steps", ctypes.c_long),
              ("singular_steps", ctypes.c_long), ("status", ctypes.c_int),
              ("u_min", ctypes.c_double), ("u_max", ctypes.c_double), ("du_max", ctypes.c_double)]
    if parameters:
        class Parameters(ctypes.Structure):
            _fields_ = [(name, ctypes.c_double) for name in parameters]
        fields.append(("parameters", Parameters))

    class Controller(ctypes.Structure):
        _fields_ = fields
    return Controller


@pytest.mark.parametrize("model, compensator, reference, x0, gains", [
    ("pendulum", "exact", (0.4, 0.7), [0.0, 0.28, math.pi / 2], [2, 6, 4]),
    ("pendulum", "paper", (0.2, 0.3), [0.0, 0.06, math.pi / 2], [2, 6, 4]),
    ("pendulum", "secant", (0.4, 0.7), [0.0, 0.28, math.pi / 2], [2, 6, 4]),
    ("pendulum", "lookahead", (0.4, 0.7), [0.0, 0.28, math.pi / 2], [2, 6, 4]),
    ("pendulum", "implicit", (0.4, 0.7), [0.0, 0.28, math.pi / 2], [2, 6, 4]),
    ("pendulum", "implicit_lookahead", (0.8, 1.5), [0.0, 1.2, math.pi / 2], [2, 6, 4]),
    ("ballbeam", "lookahead", (0.3, 0.5), [0.0, 0.15, 0.0, 0.0], [1, 4, 6, 4]),
    ("ballbeam", "exact", (0.3, 0.5), [0.0, 0.15, 0.0, 0.0], [1, 4, 6, 4]),
])
def test_c_step_matches_python_step(tmp_path, capsys, model, compensator, reference, x0, gains):
    assert main(["export", model, "--c", str(tmp_path), "--compensator", compensator,
                 "--controller", "feedback", "--gains", ",".join(map(str, gains))]) == 0
    assert f"{model}_controller.c" in capsys.readouterr().out
    header = (tmp_path / f"{model}_controller.h").read_text()
    assert f"struct {model}_controller" in header and "#include <stdlib.h>" not in header
    assert "malloc" not in (tmp_path / f"{model}_controller.c").read_text()
    lib = _build(tmp_path, model)
    d = cached_design(model)
    A, w = reference
    result = fi.simulate(d, f"{A}*sin({w}*t)", x0, 20.0, gains=gains, compensator=compensator,
                         controller="feedback")
    assert result.status == "ok"
    c = mirrored(lib, model, _controller_struct(d.n, d.m,
                                                 [p.name for p in d.system.parameters]))
    getattr(lib, f"{model}_controller_init")(ctypes.byref(c), ctypes.c_double(0.0))
    step = getattr(lib, f"{model}_controller_step")
    step.restype = ctypes.c_double
    n = d.n
    # The implicit equation subtracts Phi_i at u[k] and at u[k-1], nearly equal: it
    # amplifies the round-off of the reference (sin(w t + j pi/2) here, the symbolic
    # derivatives in the simulator) more than the others do.
    rel = 1e-10 if compensator.startswith("implicit") else 1e-12
    worst = 0.0
    for k in range(200):
        t = k * 0.1
        ref = [A * w**j * math.sin(w * t + j * math.pi / 2) for j in range(n + 1)]
        x = result.x[k * 10]
        u = step(ctypes.byref(c), (ctypes.c_double * n)(*x), (ctypes.c_double * (n + 1))(*ref))
        assert c.status != 2 and c.singular_steps == 0     # (1: degraded, counted below)
        assert u == pytest.approx(result.u[k * 10], rel=rel, abs=1e-15)
        worst = max(worst, abs(u - result.u[k * 10]) / max(abs(u), 1e-300))
    print(f"{model} {compensator}: largest relative difference {worst:.1e}")
    assert c.degraded_steps == result.metrics["degraded_steps"]


@pytest.mark.parametrize("compensator", ["lookahead", "implicit_lookahead", "exact"])
def test_parameters_set_at_run_time_retune_the_controller(tmp_path, compensator):
    """Exported at G = 9.81 and set to G = 9.0 after init, the C controller gives the
    inputs of the Python controller designed at G = 9.0."""
    import yaml
    from importlib.resources import files
    data = yaml.safe_load((files("flatinput.model.builtin") / "ballbeam.yaml").read_text())
    data["parameters"]["G"] = 9.0
    retuned = fi.design(fi.System.from_dict(data))
    d = cached_design("ballbeam")
    header, _ = fi.export_c(d, tmp_path, compensator=compensator, gains=[1, 4, 6, 4],
                            controller="feedback")
    assert "struct ballbeam_parameters {" in header.read_text()
    assert "G = 9.81" in header.read_text()
    lib = _build(tmp_path, "ballbeam")
    c = mirrored(lib, "ballbeam", _controller_struct(4, 1, ["B", "G"]))
    lib.ballbeam_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    assert (c.parameters.B, c.parameters.G) == (0.7143, 9.81)
    c.parameters.G = 9.0
    step = lib.ballbeam_controller_step
    step.restype = ctypes.c_double
    A, w = 0.3, 0.5
    result = fi.simulate(retuned, f"{A}*sin({w}*t)", [0.0, 0.15, 0.0, 0.0], 10.0,
                         gains=[1, 4, 6, 4], compensator=compensator, controller="feedback")
    nominal = fi.simulate(d, f"{A}*sin({w}*t)", [0.0, 0.15, 0.0, 0.0], 10.0,
                          gains=[1, 4, 6, 4], compensator=compensator, controller="feedback")
    assert result.status == "ok"
    moved = 0.0
    for k in range(100):
        ref = [A * w**j * math.sin(w * k * 0.1 + j * math.pi / 2) for j in range(5)]
        u = step(ctypes.byref(c), (ctypes.c_double * 4)(*result.x[k * 10]),
                 (ctypes.c_double * 5)(*ref))
        assert u == pytest.approx(result.u[k * 10], rel=1e-10, abs=1e-14)
        moved = max(moved, abs(result.u[k * 10] - nominal.u[k * 10]))
    assert moved > 1e-3           # the retuned inputs differ from the nominal ones


def test_c_closed_loop_matches_simulate(tmp_path):
    d = cached_design("pendulum")
    fi.export_c(d, tmp_path, compensator="exact", gains=[2, 6, 4], controller="feedback")
    lib = _build(tmp_path, "pendulum", PENDULUM_LOOP)
    x = (ctypes.c_double * 3)(0.0, 0.28, math.pi / 2)
    us = (ctypes.c_double * 200)()
    done = lib.run_loop(x, ctypes.c_double(0.4), ctypes.c_double(0.7), 200, 10,
                        ctypes.c_double(0.01), us)
    assert done == 200
    result = fi.simulate(d, "0.4*sin(0.7*t)", [0.0, 0.28, math.pi / 2], 20.0, gains=[2, 6, 4],
                         compensator="exact", controller="feedback")
    np.testing.assert_allclose(np.array(us), result.u[:-1:10], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.array(x), result.x[-1], rtol=1e-9, atol=1e-12)


def test_export_refuses_high_degree(tmp_path):
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + u**3 + u"])
    with pytest.raises(fi.DesignError, match="degree <= 2"):
        fi.export_c(fi.design(system), tmp_path, compensator="exact")


def test_export_refuses_what_it_cannot_print_and_writes_nothing(tmp_path):
    with pytest.raises(fi.OptionError, match="unknown compensator"):
        fi.export_c(cached_design("pendulum"), tmp_path, compensator="nope")
    assert not list(tmp_path.iterdir())


def test_c_step_solves_an_equation_by_newton_as_the_simulator_does(tmp_path):
    """x2' = -x1 + sin(u) + u is not polynomial in u: the compensator solves it by the
    step program's safeguarded Newton, printed in C like every other piece."""
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + sin(u) + u"], name="newton")
    d = fi.design(system)
    compensator = make_compensator("exact", numeric_model(d), 0.1)
    assert compensator.solution == "newton" and compensator.unsupported("c") is None
    fi.export_c(d, tmp_path, compensator="exact", gains=[2, 3], name="newton",
                controller="feedback")
    lib = _build(tmp_path, "newton")
    result = fi.simulate(d, "0.5*sin(t)", [0.0, 0.5], 10.0, gains=[2, 3], compensator="exact",
                         controller="feedback")
    assert result.status == "ok" and result.tracked
    c = mirrored(lib, "newton", _controller_struct(2, 0, []))
    lib.newton_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.newton_controller_step.restype = ctypes.c_double
    for k in range(100):
        ref = [0.5 * math.sin(k * 0.1 + j * math.pi / 2) for j in range(3)]
        u = lib.newton_controller_step(ctypes.byref(c), (ctypes.c_double * 2)(*result.x[k * 10]),
                                       (ctypes.c_double * 3)(*ref))
        assert c.status == 0
        assert u == pytest.approx(result.u[k * 10], rel=1e-10, abs=1e-13), k


def test_identifier_from_file_name(tmp_path):
    path = tmp_path / "2nd-order model.yaml"
    path.write_text("states: [a, b]\ninput: u\noutput: a\ndynamics: {a: b, b: -a + u}\n")
    h, c = fi.export_c(fi.design(fi.load_model(path)), tmp_path / "out")
    assert h.name == "_2nd_order_model_controller.h"
    _build(tmp_path / "out", "_2nd_order_model")


@pytest.mark.parametrize("compensator, plain", [("lookahead", "exact"),
                                                ("implicit_lookahead", "implicit")])
def test_c_lookahead_takes_the_far_root_where_the_simulator_does(tmp_path, compensator, plain):
    """A hold where the lookahead choice departs from the nearest root at t = 0.1:
    the C step takes the same root as the simulator at every sample."""
    d = cached_design("pendulum")
    fi.export_c(d, tmp_path, compensator=compensator, gains=[2, 6, 4], controller="feedback")
    lib = _build(tmp_path, "pendulum")
    x0 = [0.2, 0.0, math.pi / 2]
    result = fi.simulate(d, "0.75", x0, 20.0, gains=[2, 6, 4], compensator=compensator,
                         controller="feedback")
    nearest = fi.simulate(d, "0.75", x0, 20.0, gains=[2, 6, 4], compensator=plain,
                          controller="feedback")
    assert result.status == "ok"
    assert result.u[10] != pytest.approx(nearest.u[10], rel=1e-6)   # the far root
    c = mirrored(lib, "pendulum", _controller_struct(d.n, d.m,
                                                      [p.name for p in d.system.parameters]))
    lib.pendulum_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.pendulum_controller_step.restype = ctypes.c_double
    for k in range(200):
        x = result.x[k * 10]
        u = lib.pendulum_controller_step(ctypes.byref(c), (ctypes.c_double * 3)(*x),
                                         (ctypes.c_double * 4)(0.75, 0.0, 0.0, 0.0))
        assert c.status != 2 and c.singular_steps == 0     # (1: degraded, counted below)
        assert u == pytest.approx(result.u[k * 10], rel=1e-10, abs=1e-15)


def test_the_status_is_per_step_and_the_header_states_the_contract(tmp_path):
    """A step without a solution holds u[k-1] and says so; the next good step is OK again."""
    d = cached_design("pendulum")
    fi.export_c(d, tmp_path, compensator="paper", gains=[2, 6, 4], controller="feedback")
    header = (tmp_path / "pendulum_controller.h").read_text()
    for needle in ("extern \"C\"", "PENDULUM_SINGULAR 2", "dt = 0.1", "(x1, x2, x3)",
                   "zero-order hold", "The model has no parameters"):
        assert needle in header, needle
    lib = _build(tmp_path, "pendulum")
    c = mirrored(lib, "pendulum", _controller_struct(d.n, d.m,
                                                      [p.name for p in d.system.parameters]))
    lib.pendulum_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.pendulum_controller_step.restype = ctypes.c_double
    ref = (ctypes.c_double * 4)(0.1, 0.0, 0.0, 0.0)
    nan = (ctypes.c_double * 3)(math.nan, 0.0, 1.5)
    assert lib.pendulum_controller_step(ctypes.byref(c), nan, ref) == 0.0     # u[k-1] held
    assert (c.status, c.singular_steps) == (2, 1)
    good = (ctypes.c_double * 3)(0.1, 0.0, 1.5)
    lib.pendulum_controller_step(ctypes.byref(c), good, ref)
    assert (c.status, c.singular_steps) == (0, 1)


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed")
def test_the_header_is_usable_from_cpp(tmp_path):
    fi.export_c(cached_design("ballbeam"), tmp_path, compensator="exact")
    main_cpp = tmp_path / "main.cpp"
    main_cpp.write_text('#include "ballbeam_controller.h"\nint main() { ballbeam_controller c; '
                        'ballbeam_controller_init(&c, 0.0); return c.status; }\n')
    subprocess.run(["gcc", *STRICT, "-c", str(tmp_path / "ballbeam_controller.c"), "-o",
                    str(tmp_path / "c.o")], check=True)
    subprocess.run(["g++", "-Wall", "-Werror", str(main_cpp), str(tmp_path / "c.o"), "-o",
                    str(tmp_path / "main"), "-lm"], check=True)
    assert subprocess.run([str(tmp_path / "main")], timeout=60).returncode == 0


def test_the_closed_loop_runs_clean_under_the_sanitizers(tmp_path):
    """AddressSanitizer and UndefinedBehaviorSanitizer over the seed sine's 200 steps."""
    d = cached_design("pendulum")
    fi.export_c(d, tmp_path, compensator="lookahead", gains=[2, 6, 4], controller="feedback")
    (tmp_path / "loop.c").write_text(PENDULUM_LOOP + """
#include <stdio.h>
int main(void)
{
    double x[3] = {0.0, 0.25, 1.5707963267948966}, us[200];
    int done = run_loop(x, 0.5, 0.5, 200, 10, 0.01, us);
    printf("%d %.17g\\n", done, us[199]);
    return done == 200 ? 0 : 1;
}
""")
    binary = tmp_path / "loop"
    build = subprocess.run(["gcc", *STRICT, "-g", "-fsanitize=address,undefined",
                            "-fno-sanitize-recover=all", "-I", str(tmp_path),
                            str(tmp_path / "loop.c"), str(tmp_path / "pendulum_controller.c"),
                            "-o", str(binary), "-lm"], capture_output=True, text=True)
    if build.returncode != 0 and "sanitize" in build.stderr:
        pytest.skip("this gcc has no sanitizer runtime")
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(binary)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    done, last = run.stdout.split()
    result = fi.simulate(d, "0.5*sin(0.5*t)", [0.0, 0.25, math.pi / 2], 20.0, gains=[2, 6, 4],
                         compensator="lookahead", controller="feedback")
    assert int(done) == 200 and float(last) == pytest.approx(result.u[-2], rel=1e-9)


def _shaped_struct(d):
    """The shaped export's struct: the plain one, then the search's last winning offset."""
    plain = _controller_struct(d.n, d.m, [p.name for p in d.system.parameters])

    class Shaped(ctypes.Structure):
        _fields_ = [*plain._fields_, ("lead", ctypes.c_double)]
    return Shaped


@pytest.mark.parametrize("compensator, reference, x0, options", [
    ("lookahead", "0.4*sin(1.5*t)", [0.0, 0.6, math.pi / 2], {}),   # the plain law loses it
    ("lookahead", "0.25", [0.6, 0.0, math.pi / 2], {}),             # and misses this hold
    ("lookahead", "0.4*sin(1.5*t)", [0.0, 0.6, math.pi / 2],
     {"refine": 3, "delta": 0.5}),                                  # three compass steps
    ("implicit_lookahead", "0.4*sin(1.5*t)", [0.0, 0.6, math.pi / 2], {}),
    ("exact", "0.2*sin(0.7*t)", [0.0, 0.14, math.pi / 2], {}),    # nearest root, no lookahead
    ("paper", "0.2*sin(0.3*t)", [0.0, 0.06, math.pi / 2], {}),    # a rule
])
def test_c_shaped_step_matches_the_simulator(tmp_path, capsys, compensator, reference, x0,
                                             options):
    """The exported search takes the simulator's input at every sample, the reference
    previewed over its horizon as rows of y*, ..., y*^(n)."""
    given = ["--controller-options", ",".join(f"{k}={v}" for k, v in options.items())]
    assert main(["export", "pendulum", "--c", str(tmp_path), "--compensator", compensator,
                 "--gains", "2,6,4", "--controller", "shaped", *(given if options else [])]) == 0
    header = (tmp_path / "pendulum_controller.h").read_text()
    assert "#define PENDULUM_HORIZON 20" in header and "row j holding" in header
    lib = _build(tmp_path, "pendulum")
    d = cached_design("pendulum")
    result = fi.simulate(d, reference, x0, 20.0, gains=[2, 6, 4], compensator=compensator,
                         controller="shaped", controller_options=options)
    assert result.status == "ok"
    shape = as_reference(reference).require(3)
    c = mirrored(lib, "pendulum", _shaped_struct(d))
    lib.pendulum_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.pendulum_controller_step.restype = ctypes.c_double
    worst = 0.0
    for k in range(200):
        rows = [v for j in range(21) for v in shape.derivatives(k * 0.1 + j * 0.1, 3)]
        u = lib.pendulum_controller_step(ctypes.byref(c), (ctypes.c_double * 3)(*result.x[k * 10]),
                                         (ctypes.c_double * len(rows))(*rows))
        assert c.status != 2 and c.singular_steps == 0
        assert u == pytest.approx(result.u[k * 10], rel=1e-9, abs=1e-12), k
        worst = max(worst, abs(u - result.u[k * 10]) / max(abs(u), 1e-300))
    print(f"shaped {compensator}: largest relative difference {worst:.1e}")
    assert c.degraded_steps == result.metrics["degraded_steps"]


def test_shaped_export_options_are_baked_and_checked(tmp_path):
    d = cached_design("pendulum")
    h, source = fi.export_c(d, tmp_path, compensator="lookahead", gains=[2, 6, 4],
                                     controller="shaped",
                                     controller_options={"horizon": 7, "delta": 0.5})
    assert "#define PENDULUM_HORIZON 7" in h.read_text()
    text = source.read_text()
    offered = re.findall(r"pendulum_offer\([^;]*?demand, ([^,]+), previous", text)
    assert offered == ["lead", "0.0", "-0.5", "0.5", "-1.5", "1.5",   # the last winner first
                       "centre - 0.25", "centre + 0.25", "centre - 0.125", "centre + 0.125"]
    _build(tmp_path, "pendulum")
    _, plain = fi.export_c(d, tmp_path / "e", compensator="lookahead",
                                    controller="shaped", controller_options={"refine": 0})
    assert "compass" not in plain.read_text()
    _build(tmp_path / "e", "pendulum")
    with pytest.raises(fi.OptionError, match="horizon must be a number"):
        fi.export_c(d, tmp_path / "a", controller="shaped",
                             controller_options={"horizon": 0})
    with pytest.raises(fi.OptionError, match="takes no options"):
        fi.export_c(d, tmp_path / "b", controller="feedback",
                             controller_options={"horizon": 3})
    with pytest.raises(fi.DesignError, match="C export covers the feedback, shaped"):
        fi.export_c(d, tmp_path / "c", controller="nmpc")
    with pytest.raises(fi.OptionError, match="unknown controller"):
        fi.export_c(d, tmp_path / "d", controller="nope")
    assert not any((tmp_path / f).exists() for f in "abcd")


EXAMPLES = Path(__file__).parent.parent / "examples" / "models"


@pytest.mark.parametrize("model", ["slotine_io3", "cstr_vdv", "twotank"])
def test_every_example_export_compiles_clean_with_gcc(tmp_path, model):
    """Beyond the built-in models: a linear compensator equation (Slotine & Li's
    example), a model with parameters (the CSTR), sqrt(2) in the model (the two tanks:
    strict C99 has no M_SQRT2); gcc -O2 also checks initialisation."""
    from flatinput.laws.compensators import COMPENSATORS
    d = fi.design(fi.load_model(EXAMPLES / f"{model}.yaml"))
    built = 0
    for (name, cls), controller in itertools.product(COMPENSATORS.items(),
                                                     ("feedback", "shaped", "sampled",
                                                      "predictive")):
        if "c" not in cls.exports:
            continue
        folder = tmp_path / f"{name}-{controller}"
        try:
            _, source = fi.export_c(d, folder, compensator=name, controller=controller)
        except fi.DesignError as error:      # the paper's rule at m = 0: said, not printed
            assert "needs m = 1" in str(error) and not folder.exists()
            continue
        run = subprocess.run(["gcc", *STRICT, "-O2", "-c", str(source), "-o",
                              str(folder / "c.o")], capture_output=True, text=True)
        assert run.returncode == 0 and run.stderr == "", (name, controller, run.stderr)
        built += 1
    assert built >= 8


def test_c_shaped_step_matches_the_simulator_on_a_textbook_example(tmp_path):
    """Slotine & Li's example: one root per step (a linear equation), a box domain."""
    d = fi.design(fi.load_model(EXAMPLES / "slotine_io3.yaml"))
    fi.export_c(d, tmp_path, compensator="lookahead", controller="shaped")
    lib = _build(tmp_path, "slotine_io3")
    reference, x0 = "0.2*sin(0.5*t)", [0.0, 0.0, 0.0]
    result = fi.simulate(d, reference, x0, 10.0, compensator="lookahead", controller="shaped")
    assert result.status == "ok" and result.tracked
    n = d.n
    shape = as_reference(reference).require(n)
    c = mirrored(lib, "slotine_io3", _shaped_struct(d))
    lib.slotine_io3_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.slotine_io3_controller_step.restype = ctypes.c_double
    for k in range(100):
        rows = [v for j in range(21) for v in shape.derivatives(k * 0.1 + j * 0.1, n)]
        u = lib.slotine_io3_controller_step(ctypes.byref(c),
                                            (ctypes.c_double * n)(*result.x[k * 10]),
                                            (ctypes.c_double * len(rows))(*rows))
        assert c.status == 0
        assert u == pytest.approx(result.u[k * 10], rel=1e-9, abs=1e-12), k


def test_a_new_rule_is_one_class_on_every_engine_and_in_c(tmp_path, monkeypatch):
    """Adding a compensator rule touches one module: a class that gives its equation
    and declares its strategies.  This one, defined here, is ``secant``'s equation
    with ``lookahead``'s root choice; registered, it runs on the Python engine, the
    compiled kernel and the C export from the one step program, with the same inputs."""
    from flatinput.laws.compensators import COMPENSATORS, SecantCompensator

    class SecantLookahead(SecantCompensator):
        """``secant`` with the root choice of ``lookahead``."""
        name = "secant_lookahead"
        root_choice = "lookahead"

    monkeypatch.setitem(COMPENSATORS, "secant_lookahead", SecantLookahead)
    d = cached_design("pendulum")
    x0, gains = [0.2, 0.0, math.pi / 2], [2, 6, 4]     # the hold of the far-root test
    run = {engine: fi.simulate(d, "0.75", x0, 20.0, gains=gains, engine=engine,
                               compensator="secant_lookahead",
                               controller="feedback") for engine in ("python", "numba")}
    assert run["python"].status == run["numba"].status == "ok"
    np.testing.assert_allclose(run["numba"].u, run["python"].u, rtol=1e-9, atol=1e-12)
    secant = fi.simulate(d, "0.75", x0, 20.0, gains=gains, compensator="secant",
                         controller="feedback")
    assert secant.status == "left_domain"        # the nearest root leaves; its choice stays
    fi.export_c(d, tmp_path, compensator="secant_lookahead", gains=gains, controller="feedback")
    assert "lookahead_score" in (tmp_path / "pendulum_controller.c").read_text()
    lib = _build(tmp_path, "pendulum")
    c = mirrored(lib, "pendulum", _controller_struct(d.n, d.m))
    lib.pendulum_controller_init(ctypes.byref(c), ctypes.c_double(0.0))
    lib.pendulum_controller_step.restype = ctypes.c_double
    for k in range(200):
        u = lib.pendulum_controller_step(ctypes.byref(c),
                                         (ctypes.c_double * 3)(*run["python"].x[k * 10]),
                                         (ctypes.c_double * 4)(0.75, 0.0, 0.0, 0.0))
        assert u == pytest.approx(run["python"].u[k * 10], rel=1e-10, abs=1e-15)


def _sampled_struct(d):
    """The exported struct of the sampled law: the plain one, beta, and (m >= 1) the
    OLDER inputs older than the history (a struct shorter than C's would let the step
    write past its end)."""
    from flatinput.program.sampled import OLDER
    plain = _controller_struct(d.n, d.m, [p.name for p in d.system.parameters])
    extra = [("beta", ctypes.c_double)] + ([("past", ctypes.c_double * OLDER)] if d.m else [])

    class Sampled(ctypes.Structure):
        _fields_ = [*plain._fields_, *extra]
    return Sampled


MODELS = Path(__file__).resolve().parent.parent / "examples" / "models"


@pytest.mark.parametrize("model, run, options", [
    (str(MODELS / "maglev.yaml"),                           # m = 0, model parameters
     dict(reference="0.05 + 0.01*sin(t)", x0=[0.05, 0, 6.2642], poles=[-5, -5, -5],
          u_init=6.2642, t_final=2.0, dt=0.01, h=0.001), {}),
    (str(MODELS / "ge_hang_zhang.yaml"),                   # m = 0, solved by Newton
     dict(reference="sin(t)", x0=[0, 1], poles=[-2, -2], t_final=5.0, dt=0.05, h=0.005), {}),
    ("pendulum", dict(reference="0.5*sin(0.5*t)", x0=[0, 0.25, math.pi / 2], gains=[2, 6, 4],
                      t_final=10.0), {}),                  # m = 1
    # (fed the simulator's states, the third-order reading has an alternating input
    # mode that grows 2.3 times a sample near t = 7.5 s: 6 s here)
    ("pendulum", dict(reference="0.5*sin(0.5*t)", x0=[0, 0.25, math.pi / 2], gains=[2, 6, 4],
                      t_final=6.0), {"order": 3}),         # with degraded steps
])
def test_c_sampled_step_matches_the_simulator(tmp_path, model, run, options):
    """The exported sampled law takes the simulator's input at every sample, the
    reference given at t, t + dt/2 and t + dt."""
    d = cached_design(model)
    result = fi.simulate(d, controller="sampled", controller_options=options, **run)
    assert result.status == "ok"
    fi.export_c(d, tmp_path, dt=run.get("dt", 0.1), gains=run.get("gains"),
                poles=run.get("poles"), controller="sampled", controller_options=options,
                name="plant")
    header = (tmp_path / "plant_controller.h").read_text()
    assert "#define PLANT_WINDOW 3" in header and "hold these" in header
    lib = _build(tmp_path, "plant")
    n, dt = d.n, run.get("dt", 0.1)
    substeps = round(dt / run.get("h", 0.01))
    shape = as_reference(run["reference"]).require(n)
    c = mirrored(lib, "plant", _sampled_struct(d))
    lib.plant_controller_init(ctypes.byref(c), ctypes.c_double(run.get("u_init", 0.0)))
    lib.plant_controller_step.restype = ctypes.c_double
    for k in range(round(run["t_final"] / dt)):
        rows = [v for j in range(3) for v in shape.derivatives(k * dt + j * dt / 2, n)]
        x = result.x[k * substeps]
        u = lib.plant_controller_step(ctypes.byref(c), (ctypes.c_double * n)(*x),
                                      (ctypes.c_double * len(rows))(*rows))
        assert c.status != 2
        assert u == pytest.approx(result.u[k * substeps], rel=1e-9, abs=1e-12), k
    assert c.degraded_steps == result.metrics["degraded_steps"]


def _predictive_struct(d, horizon=20):
    """The exported struct of the predictive law: the plain one, the sample count, the
    plan and its work arrays (program/predictive.py's, in their order)."""
    from flatinput.laws.predictive import PREDICTIVE_OPTIONS
    from flatinput.program.predictive import plan_arrays, plan_options
    plain = _controller_struct(d.n, d.m, [p.name for p in d.system.parameters])
    plan = plan_options({**PREDICTIVE_OPTIONS, "horizon": horizon}, d.relative_degree)

    class Predictive(ctypes.Structure):
        _fields_ = [*plain._fields_, ("sample", ctypes.c_long),
                    *((str(a), ctypes.c_double * a.shape[0]) for a in plan_arrays(plan, d.n))]
    return Predictive


@pytest.mark.parametrize("model, run, horizon", [
    ("pendulum", dict(reference="0.5*sin(0.5*t)", x0=[0.2, 0, math.pi / 2], gains=[2, 6, 4],
                      t_final=20.0), 22),                  # the sensor start, m = 1
    (str(MODELS / "maglev.yaml"),                           # m = 0, model parameters
     dict(reference="0.05 + 0.01*sin(t)", x0=[0.05, 0, 6.2642], poles=[-5, -5, -5],
          u_init=6.2642, t_final=2.0, dt=0.01, h=0.001), 20),
])
def test_c_predictive_step_matches_the_simulator(tmp_path, model, run, horizon):
    """The exported plan takes the simulator's input at every sample (the plan kept in
    the struct, the reference previewed over the horizon), fed the simulator's states.
    The horizon is one time constant of the error dynamics: s^3 + 4 s^2 + 6 s + 2's
    slowest pole is -0.456 (2.19 s, 22 samples of 0.1 s), -5's 0.2 s (20 of 0.01 s)."""
    d = cached_design(model)
    result = fi.simulate(d, controller="predictive", **run)
    assert result.status == "ok" and result.tracked
    dt = run.get("dt", 0.1)
    fi.export_c(d, tmp_path, dt=dt, gains=run.get("gains"), poles=run.get("poles"),
                controller="predictive", name="plant")
    header = (tmp_path / "plant_controller.h").read_text()
    assert f"#define PLANT_HORIZON {horizon}\n" in header and "Gauss-Newton" in header
    lib = _build(tmp_path, "plant")
    n, substeps = d.n, round(dt / run.get("h", 0.01))
    shape = as_reference(run["reference"]).require(n)
    c = mirrored(lib, "plant", _predictive_struct(d, horizon))
    lib.plant_controller_init(ctypes.byref(c), ctypes.c_double(run.get("u_init", 0.0)))
    lib.plant_controller_step.restype = ctypes.c_double
    worst = 0.0
    for k in range(round(run["t_final"] / dt)):
        rows = [v for j in range(horizon + 1) for v in shape.derivatives(k * dt + j * dt, n)]
        x = result.x[k * substeps]
        u = lib.plant_controller_step(ctypes.byref(c), (ctypes.c_double * n)(*x),
                                      (ctypes.c_double * len(rows))(*rows))
        assert c.status == 0, k
        worst = max(worst, abs(u - result.u[k * substeps]))
    assert worst < 1e-9, worst
    assert c.sample == round(run["t_final"] / dt)


@pytest.mark.parametrize("controller", ["feedback", "shaped", "sampled", "predictive"])
def test_no_file_scope_name_is_one_the_c_standard_reserves(tmp_path, controller):
    """C99 7.1.3: identifiers that begin with an underscore are reserved at file scope."""
    import re

    fi.export_c(cached_design("pendulum"), tmp_path, compensator="lookahead", gains=[2, 6, 4],
                controller=controller)
    text = (tmp_path / "pendulum_controller.c").read_text()
    defined = re.findall(r"^(?:static\s+)?(?:const\s+)?\w+\s+\**(\w+)\s*\(", text, re.M)
    assert defined and not [name for name in defined if name.startswith("_")]
