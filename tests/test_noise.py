"""Measurement noise drawn by the step program: MRG32k3a against an independent integer
implementation, in Python and in C, normal draws of the right law, and the same draws
on the Python engine, the numba kernel and in a sweep."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest


import flatinput as fi
from conftest import cached_design
from flatinput.engines.codegen import numba_available
from flatinput.program import c_source, python_functions
from flatinput.program.noise import STATE_SIZE, measure, noise_rows, splitmix64, uniform

M1, M2 = 2**32 - 209, 2**32 - 22853


def reference_draws(state, count):
    """MRG32k3a in exact integer arithmetic, as L'Ecuyer (1999) states it, written
    apart from the program: (x_n) = (1403580 x_{n-2} - 810728 x_{n-3}) mod m1,
    (y_n) = (527612 y_{n-1} - 1370589 y_{n-3}) mod m2, z = (x - y) mod m1 (m1 for 0);
    the draw is z / (m1 + 1)."""
    x, y = [int(v) for v in state[:3]], [int(v) for v in state[3:]]
    out = []
    for _ in range(count):
        xn = (1403580 * x[1] - 810728 * x[0]) % M1
        yn = (527612 * y[2] - 1370589 * y[0]) % M2
        x, y = [x[1], x[2], xn], [y[1], y[2], yn]
        z = (xn - yn) % M1
        out.append(z if z > 0 else M1)
    return out


@pytest.fixture(scope="module")
def draw():
    return python_functions([uniform(), measure(2)], {})


def _draws(function, state, count):
    out, state = [], list(state)
    for _ in range(count):
        u, *state = function(*state)
        out.append(u)
    return out


@pytest.mark.parametrize("seed", [0, 5, 123456789])
def test_the_generator_is_mrg32k3a(draw, seed):
    state = noise_rows([1.0], [seed])[0, 1:]
    draws = np.array(_draws(draw["uniform"], state, 2000))
    z = np.array(reference_draws(state, 2000), dtype=float)
    np.testing.assert_array_equal(np.rint(draws * (M1 + 1)), z)     # the same integers
    np.testing.assert_allclose(draws, z / (M1 + 1), rtol=4.5e-16, atol=0)   # z * norm: 1 ulp


def test_rosetta_codes_published_integers(draw):
    """Rosetta Code's MRG32k3a task: seed 1234567 gives these five integers (z + 1)."""
    state = [0.0, 0.0, 1234567.0, 0.0, 0.0, 1234567.0]
    integers = [round(u * (M1 + 1)) + 1 for u in _draws(draw["uniform"], state, 5)]
    assert integers == [1459213977, 2827710106, 4245671317, 3877608661, 2595287583]


def test_c_draws_what_python_draws(draw, tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    source = tmp_path / "noise.c"
    source.write_text("#include <math.h>\n" + c_source([uniform()]) + """
void c_draws(double *q, int count, double *out)
{ double r[7]; for (int i = 0; i < count; ++i) { uniform(q[0], q[1], q[2], q[3], q[4], q[5], r);
  out[i] = r[0]; for (int j = 0; j < 6; ++j) q[j] = r[j + 1]; } }
""")
    library = tmp_path / "libnoise.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", str(source), "-o",
                    str(library), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    state = noise_rows([1.0], [7])[0, 1:]
    q, out = state.copy(), np.zeros(500)
    lib.c_draws(q.ctypes.data_as(ctypes.c_void_p), 500, out.ctypes.data_as(ctypes.c_void_p))
    assert out.tolist() == _draws(draw["uniform"], state, 500)


def test_measured_states_carry_normal_errors_of_the_given_size(draw):
    state, errors = list(noise_rows([0.0], [3])[0, 1:]), []
    for _ in range(20_000):
        a, b, *state = draw["measure"](1.0, -2.0, *state, 0.5, 0.5)
        errors += [a - 1.0, b + 2.0]
    errors = np.array(errors) / 0.5
    assert abs(errors.mean()) < 0.02 and abs(errors.std() - 1) < 0.02
    # the law: within a standard deviation 68.3 %, within two 95.4 %
    assert abs(np.mean(np.abs(errors) < 1) - 0.6827) < 0.01
    assert abs(np.mean(np.abs(errors) < 2) - 0.9545) < 0.005
    # the two entries of a sample, and consecutive samples, are uncorrelated
    pairs = errors.reshape(-1, 2)
    assert abs(np.corrcoef(pairs[:, 0], pairs[:, 1])[0, 1]) < 0.03
    assert abs(np.corrcoef(errors[:-1], errors[1:])[0, 1]) < 0.03


def test_seeding_is_splitmix64():
    """Vigna's published first outputs for seed 1234567, and the noise rows' states."""
    words = splitmix64(np.array([1234567], dtype=np.uint64), 5)[0].tolist()
    assert words == [6457827717110365317, 3203168211198807973, 9817491932198370423,
                     4593380528125082431, 16408922859458223821]
    state = noise_rows([1.0], [1234567])[0, 1:]
    assert state.tolist() == [float(w % m) for w, m in zip(
        splitmix64(np.array([1234567], dtype=np.uint64), 6)[0].tolist(), [M1] * 3 + [M2] * 3)]


def test_seeds_give_their_own_streams():
    rows = noise_rows([1e-3, 2e-3, 0.0], [0, 1, 0])
    assert rows.shape == (3, 1 + STATE_SIZE) and rows[:, 0].tolist() == [1e-3, 2e-3, 0.0]
    assert not np.array_equal(rows[0, 1:], rows[1, 1:])
    np.testing.assert_array_equal(rows[0, 1:], rows[2, 1:])
    assert np.all(rows[:, 1:4] < M1) and np.all(rows[:, 4:] < M2) and np.all(rows >= 0)


@pytest.mark.skipif(not numba_available(), reason="numba not installed")
@pytest.mark.parametrize("controller", ["feedback", "shaped"])
def test_the_kernel_draws_what_the_python_engine_draws(controller):
    d = cached_design("pendulum")
    kw = dict(gains=[2, 6, 4], compensator="lookahead", controller=controller,
              noise={"std": 1e-3, "seed": 4})
    runs = [fi.simulate(d, "0.3*sin(0.5*t)", [0, 0.15, 1.5708], 8.0, engine=engine, **kw)
            for engine in ("python", "numba")]
    quiet = fi.simulate(d, "0.3*sin(0.5*t)", [0, 0.15, 1.5708], 8.0, gains=[2, 6, 4],
                        compensator="lookahead", controller=controller)
    assert runs[0].status == runs[1].status == "ok"
    for name in ("x", "u"):
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-11)
    assert np.max(np.abs(runs[0].u - quiet.u)) > 1e-4          # the noise is there
    assert runs[0].settings["noise"] == 1e-3


def test_noisy_sweeps_choose_an_engine_with_sensors():
    from flatinput.sweeps.preparation import choose_engine
    noisy = {"compensator": "exact", "noise": 1e-3}
    assert choose_engine(noisy, []) == ("numba" if numba_available() else "python")
    assert choose_engine({"compensator": "exact"}, ["noise"]) == (
        "numba" if numba_available() else "python")
    # a law that measures nothing takes no noise: feedforward runs where it runs without
    assert choose_engine({"controller": "feedforward", "noise": 1e-3}, []) == (
        "numba" if numba_available() else "python")


@pytest.mark.parametrize("noise, match", [({"std": 1e-3, "seed": -5}, "whole number in"),
                                          ({"std": 1e-3, "seed": "abc"}, "whole number in"),
                                          ({"std": 1e-3, "seed": 1.5}, "whole number in"),
                                          ({"std": 1e-3, "sed": 1}, "'std' and 'seed'"),
                                          ({"std": 1e-3, "seed": 2**63}, "whole number in"),
                                          ({"std": -1.0}, "number >= 0")])
def test_bad_noise_options_are_refused_naming_them(noise, match):
    d = cached_design("pendulum")
    with pytest.raises(fi.OptionError, match=match):
        fi.simulate(d, "0.1", [0.1, 0, 1.5], 1.0, compensator="exact", noise=noise)
    if "seed" in noise and "std" in noise:
        with pytest.raises(fi.OptionError, match="noise_seed: the noise seed"):
            fi.sweep(d, "c", ["0.1", "0", "pi/2"], values={"c": [0.1]}, t_final=1.0,
                     compensator="exact", noise=1e-3, noise_seed=noise["seed"])
