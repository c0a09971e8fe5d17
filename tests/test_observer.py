"""Measured outputs and the extended Kalman filter (issue 24): what is measured, the
filter against the Kalman filter's Riccati equation, the same run on every engine,
and the refusals that name why."""

import ctypes
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import flatinput as fi
from flatinput.cli import main
from flatinput.engines.codegen import numba_available
from flatinput.engines.compiled_run import CompiledRun
from flatinput.laws.sensing import observer_row, python_sensing
from flatinput.laws.spec import LoopSpec
from flatinput.program import python_functions
from flatinput.program.noise import measure, noise_rows, uniform
from flatinput.program.observer import LoopSensing, covariance
from flatinput.symbolic.kernels import numeric_model

SINE = dict(reference="0.5*sin(0.5*t)", x0=[0.2, 0, math.pi / 2], t_final=20.0,
            gains=[2, 6, 4])
Y_ONLY = dict(measured=["y"], observer="ekf")
# the pendulum with a parameter g
GRAVITY = str(Path(__file__).parents[1] / "examples" / "models" / "pendulum_gravity.yaml")
needs_numba = pytest.mark.skipif(not numba_available(), reason="numba is not installed")

# an oscillator with damping, its position measured: observable, linear
OSCILLATOR = fi.System(["x1", "x2"], "u", "x1", {"x1": "x2", "x2": "-k*x1 - 0.5*x2 + u"},
                       parameters={"k": 1.0}, measured=["x1"], name="oscillator")


def _filter(design, **options):
    spec = LoopSpec.make(design, 1.0, dt=0.1, h=0.01, measured=["x1"], observer="ekf",
                         observer_options=options)
    sense = LoopSensing(design.n, 0, 1, False, "ekf", spec.sensing["constant"] is not None)
    return python_functions(sense.functions(), python_sensing(spec, numeric_model(design)))


def _split(out, size):
    return out[:size], out[size:]


def test_the_filters_covariance_solves_the_kalman_riccati_equation():
    """On a linear plant the EKF is the Kalman filter: iterated, its covariance after the
    update converges to the one the discrete algebraic Riccati equation gives (SciPy),
    with the transition matrix exp(A dt) and the process noise integrated exactly."""
    design = fi.design(OSCILLATOR)
    f = _filter(design, substeps=200)
    q, r, dt = 0.3, 0.01 ** 2, 0.1
    e, P = (0.0, 0.0), (1.0, 0.0, 1.0)
    for _ in range(400):
        e, P = (lambda out: (out[:2], out[2:]))(f["ekf_predict"](*e, *P, 0.0, dt, q, 200))
        e, P = (lambda out: (out[:2], out[2:]))(f["ekf_update"](*e, *P, 0.0, r))
    A = np.array([[0.0, 1.0], [-1.0, -0.5]])
    F = scipy.linalg.expm(A * dt)
    # Q_d = int_0^dt exp(A s) q^2 exp(A s)^T ds, by Van Loan's block exponential
    block = scipy.linalg.expm(np.block([[-A, q * q * np.eye(2)], [np.zeros((2, 2)), A.T]]) * dt)
    Qd = block[2:, 2:].T @ block[:2, 2:]
    H = np.array([[1.0, 0.0]])
    prior = scipy.linalg.solve_discrete_are(F.T, H.T, Qd, np.array([[r]]))
    gain = prior @ H.T / (H @ prior @ H.T + r)
    posterior = prior - gain @ H @ prior
    ours = np.array([[P[0], P[1]], [P[1], P[2]]])
    np.testing.assert_allclose(ours, posterior, rtol=1e-3)


def test_an_estimated_disturbance_is_the_kalman_filter_of_the_augmented_model():
    """With a disturbance d on x2's equation (d' = 0, random walk of intensity q_c) the
    linear plant's filter is the Kalman filter of the model augmented with d: its
    covariance converges to the augmented discrete Riccati equation's (SciPy)."""
    design = fi.design(OSCILLATOR)
    f = _filter(design, substeps=200, disturbance="x2")
    q, q_c, r, dt = 0.3, 0.05, 0.01 ** 2, 0.1
    e, P = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
    for _ in range(600):
        e, P = _split(f["ekf_predict"](*e, *P, 0.0, dt, q, q_c, 200), 3)
        e, P = _split(f["ekf_update"](*e, *P, 0.0, r), 3)
    A = np.array([[0.0, 1.0, 0.0], [-1.0, -0.5, 1.0], [0.0, 0.0, 0.0]])
    F = scipy.linalg.expm(A * dt)
    W = np.diag([q * q, q * q, q_c * q_c])
    block = scipy.linalg.expm(np.block([[-A, W], [np.zeros((3, 3)), A.T]]) * dt)
    Qd = block[3:, 3:].T @ block[:3, 3:]
    H = np.array([[1.0, 0.0, 0.0]])
    prior = scipy.linalg.solve_discrete_are(F.T, H.T, Qd, np.array([[r]]))
    posterior = prior - prior @ H.T @ H @ prior / (H @ prior @ H.T + r)
    ours = np.array([[P[0], P[1], P[2]], [P[1], P[3], P[4]], [P[2], P[4], P[5]]])
    np.testing.assert_allclose(ours, posterior, rtol=2e-3)


@pytest.mark.parametrize("constant", [{"parameter": "g"}, {"disturbance": "x2"}])
def test_a_constant_held_fixed_leaves_the_filter_as_it_was(constant):
    """A constant the filter may not move (no initial variance, no process noise) leaves
    it the plain filter: on the pendulum (its Jacobian depends on u and on g) a period's
    prediction and an update give the plain filter's state and covariance to 1e-15."""
    design = fi.design(fi.load_model(GRAVITY))

    def functions(options, augmented):
        spec = LoopSpec.make(design, 1.0, measured=["y"], observer="ekf",
                             observer_options=options)
        sense = LoopSensing(3, 0, 1, False, "ekf", augmented)
        return python_functions(sense.functions(), python_sensing(spec, numeric_model(design)))
    plain, held = functions({}, False), functions(constant, True)
    start = 1.0 if "parameter" in constant else 0.0
    e, P = (0.3, 0.1, 1.2), (0.01, 0.001, 0.002, 0.02, 0.003, 0.03)
    grown = (0.01, 0.001, 0.002, 0.0, 0.02, 0.003, 0.0, 0.03, 0.0, 0.0)   # P with a 0 row
    a = plain["ekf_update"](*plain["ekf_predict"](*e, *P, 0.4, 0.1, 1e-3, 4), 0.35, 1e-6)
    b = held["ekf_update"](*held["ekf_predict"](*e, start, *grown, 0.4, 0.1, 1e-3, 0.0, 4),
                           0.35, 1e-6)
    np.testing.assert_allclose(b[:3], a[:3], rtol=1e-15, atol=1e-15)
    assert b[3] == start
    kept = [4, 5, 6, 8, 9, 11]                      # the state's block of the triangle
    np.testing.assert_allclose([b[i] for i in kept], a[3:], rtol=1e-13, atol=1e-18)
    assert [b[i] for i in (7, 10, 12, 13)] == [0.0] * 4


def test_the_filter_finds_a_mismatched_parameter():
    """The oscillator's stiffness k is 1.1 in the plant and 1.0 in the model: a filter
    that estimates k (``parameter``) from noisy x1 under a known input finds 1.1 within
    1 %, and its position estimate misses by less than half as much as without it (the
    plant integrated here by SciPy, independently of the program)."""
    design = fi.design(OSCILLATOR)
    dt, r = 0.1, 1e-3 ** 2
    times = np.arange(0.0, 60.0 + dt / 2, dt)
    forcing = lambda t: math.sin(0.7 * t) + 0.5 * math.sin(1.9 * t)       # noqa: E731
    # the filter holds u over each period: so does the plant's input
    held = lambda t: forcing(dt * math.floor(t / dt + 1e-9))                # noqa: E731
    plant = scipy.integrate.solve_ivp(
        lambda t, x: [x[1], -1.1 * x[0] - 0.5 * x[1] + held(t)], (0.0, times[-1]),
        [0.0, 0.0], t_eval=times, rtol=1e-11, atol=1e-12, max_step=dt / 20).y
    noise = np.random.default_rng(3).normal(0.0, 1e-3, len(times))
    errors = {}
    for options, size in (({"parameter": "k"}, 3), ({}, 2)):
        f = _filter(design, **options)
        e = [0.0, 0.0, 1.0][:size]
        P = [0.0] * (size * (size + 1) // 2)
        for a in range(size):
            P[a * size - a * (a - 1) // 2] = 0.01 if a < 2 else 0.09
        miss = []
        for k, t in enumerate(times[:-1]):
            e, P = _split(f["ekf_update"](*e, *P, plant[0, k] + noise[k], r), size)
            miss.append(abs(e[0] - plant[0, k]))
            e, P = _split(f["ekf_predict"](*e, *P, forcing(t), dt, 1e-3,
                                           *([1e-3] if size == 3 else []), 20), size)
        errors[size] = float(np.mean(miss[-200:]))
        if size == 3:
            assert e[2] == pytest.approx(1.1, rel=1e-2)
    assert errors[3] < 0.5 * errors[2], errors


def test_an_update_moves_the_estimate_by_the_kalman_gain():
    """One update by hand: S = P00 + r, K = P[:, 0] / S."""
    f = _filter(fi.design(OSCILLATOR))
    out = f["ekf_update"](0.0, 0.0, 2.0, 0.5, 1.0, 1.0, 0.5)     # z = 1, r = 0.5
    S = 2.0 + 0.5
    np.testing.assert_allclose(out[:2], [2.0 / S, 0.5 / S], rtol=1e-15)
    np.testing.assert_allclose(out[2:], [2.0 - 4.0 / S, 0.5 - 1.0 / S, 1.0 - 0.25 / S],
                               rtol=1e-15)
    assert len(covariance(2)) == 3


def test_the_high_gain_error_decays_with_the_designed_eigenvalues():
    """On a double integrator (Q = I: the observer is linear) the error map of one
    sample, correction then prediction, has both eigenvalues at exp(-bandwidth dt)
    (finite differences of the printed pieces), and the error left after 30 samples
    is that of the designed (A_d (I - l C))^30."""
    design = fi.design(fi.System(["x1", "x2"], "u", "x1", {"x1": "x2", "x2": "u"},
                                 measured=["x1"]))
    spec = LoopSpec.make(design, 1.0, dt=0.1, h=0.01, observer="highgain",
                         observer_options={"bandwidth": 5.0})
    namespace = python_sensing(spec, numeric_model(design))
    f = {**namespace, **python_functions(LoopSensing(2, 0, 1, False, "highgain").functions(),
                                         namespace)}
    gains = observer_row(spec)[1:]

    def one_sample(error):        # the plant at rest at 0: the estimate is the error
        e = f["highgain_update"](*error, 0.0, *gains, 1.0)
        for _ in range(4):
            e = f["rk4_nominal"](*e, 0.0, 0.025)
        return np.array(e)
    J = np.column_stack([one_sample(np.eye(2)[i] * 1e-3) / 1e-3 for i in range(2)])
    np.testing.assert_allclose(np.linalg.eigvals(J), [math.exp(-0.5)] * 2, atol=1e-4)
    error = np.array([0.1, -0.2])
    for _ in range(30):
        error = one_sample(error)
    np.testing.assert_allclose(error, np.linalg.matrix_power(J, 30) @ [0.1, -0.2],
                               atol=1e-12)
    with pytest.raises(fi.OptionError, match="reads y alone"):
        LoopSpec.make(design, 1.0, measured=["x1", "x2"], observer="highgain")


def test_the_law_tracks_from_the_output_alone(pendulum):
    """Only y measured, without noise: the filter's estimate serves the law as the state
    does (same settled error to 1e-5); with noise on y the run still tracks."""
    full = fi.simulate(pendulum, **SINE)
    estimated = fi.simulate(pendulum, **SINE, **Y_ONLY)
    assert estimated.tracked and full.tracked
    assert abs(estimated.metrics["rms_error_settled"] - full.metrics["rms_error_settled"]) < 1e-5
    noisy = fi.simulate(pendulum, **SINE, **Y_ONLY, noise={"std": {"y": 1e-3}, "seed": 2})
    assert noisy.tracked and noisy.settings["measured"] == ["y"]
    assert noisy.metrics["rms_error_settled"] < 0.01


def test_the_filter_keeps_up_with_a_mismatched_plant():
    """The plant's stiffness 10 % off the model's: the filter, on the nominal model,
    still gives the law a state it tracks with (both engines; its bias doubles the
    settled error of the run that measures the whole state, 0.019 against 0.008)."""
    linear = fi.design(OSCILLATOR)
    for engine in ("python", *(("numba",) if numba_available() else ())):
        r = fi.simulate(linear, "0.3*sin(t)", [0.0, 0.0], 20.0, gains=[1, 2], engine=engine,
                        observer="ekf", noise={"std": 1e-3, "seed": 1},
                        plant_parameters={"k": 1.1})
        assert r.tracked, engine


@needs_numba
@pytest.mark.parametrize("controller, compensator", [("feedback", "implicit_lookahead"),
                                                     ("shaped", "lookahead")])
def test_every_engine_runs_the_same_filter(pendulum, controller, compensator):
    """The reference engine (the law called from Python) and the kernel (the law printed)
    run the one printed filter: the same inputs to 1e-9 on a noisy run."""
    runs = [fi.simulate(pendulum, **SINE, **Y_ONLY, controller=controller,
                        compensator=compensator, engine=engine, u_min=-2, u_max=2,
                        noise={"std": 1e-3, "seed": 5}) for engine in ("python", "numba")]
    np.testing.assert_allclose(runs[0].u, runs[1].u, atol=1e-9)
    np.testing.assert_allclose(runs[0].x, runs[1].x, atol=1e-9)
    # the kernel's call as a record keeps (simulate's replay): the same run again
    again = CompiledRun.from_json(json.loads(json.dumps(runs[1].compiled_run.to_json()))).run()
    assert np.array_equal(again.u, runs[1].u) and again.metrics == runs[1].metrics


@needs_numba
def test_a_sweep_row_is_the_run_with_its_seed(pendulum):
    """Scenario i of a noisy sweep with the filter draws from noise_seed + i, as simulate."""
    table = fi.sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [0.3, -0.3]},
                     t_final=10.0, gains=[2, 6, 4], noise=1e-3, noise_seed=4, **Y_ONLY)
    for i, c in enumerate([0.3, -0.3]):
        run = fi.simulate(pendulum, str(c), [0.2, 0, math.pi / 2], 10.0, gains=[2, 6, 4],
                          noise={"std": 1e-3, "seed": 4 + i}, **Y_ONLY)
        assert table["status"][i] == run.status
        assert abs(table["rms_error_settled"][i] - run.metrics["rms_error_settled"]) < 1e-9


@needs_numba
def test_a_sweep_estimates_the_constant_as_simulate_does(gravity):
    """A sweep over the plant's g behind the filter that estimates g: each row is the
    single run with that plant and seed."""
    sensing = dict(Y_ONLY, observer_options={"parameter": "g"})
    table = fi.sweep(gravity, "0.3", ["0.2", "0", "pi/2"], values={"g": [0.9, 1.1]},
                     t_final=10.0, gains=[2, 6, 4], noise=1e-3, noise_seed=4, **sensing)
    for i, g in enumerate([0.9, 1.1]):
        run = fi.simulate(gravity, "0.3", [0.2, 0, math.pi / 2], 10.0, gains=[2, 6, 4],
                          noise={"std": 1e-3, "seed": 4 + i}, plant_parameters={"g": g},
                          **sensing)
        assert table["status"][i] == run.status == "ok"
        assert abs(table["final_error"][i] - run.metrics["final_error"]) < 1e-9


@pytest.mark.parametrize("options, problem", [
    (dict(measured=["y"]), "only y is measured: choose an observer"),
    (dict(measured=["x2"], observer="ekf"), "not observable from x2: .* rank is 2 of 3"),
    (dict(observer="kalman"), "unknown observer 'kalman'"),
    (dict(observer="ekf", observer_options={"gain": 1}), "unknown ekf option 'gain'"),
    (dict(observer="highgain"), "reads y alone"),
    (dict(measured=["y"], observer="highgain", observer_options={"bandwidth": 0}),
     "bandwidth must be positive"),
    (dict(observer="ekf", observer_options={"process_std": -1}), "must not be negative"),
    (dict(observer="ekf", observer_options={"substeps": 0}), "whole number from 1 to 1000"),
    (dict(observer_options={"substeps": 2}), "need an observer"),
    (dict(measured=["y"], observer="ekf", noise={"std": {"x3": 1e-3}}), "'x3', which is not "
                                                                         "measured"),
    (dict(measured=["u"], observer="ekf"), "must not depend on the input"),
    (dict(observer="ekf", observer_options={"parameter": "g"}),
     r"parameter of the model \(it declares none: .*disturbance\), got 'g'"),
    (dict(observer="ekf", observer_options={"disturbance": "x9"}),
     r"disturbance enters \(x1, x2, x3\), got 'x9'"),
    (dict(observer="ekf", observer_options={"disturbance": "x2", "parameter": "g"}),
     "estimates one constant"),
    (dict(measured=["y"], observer="highgain", observer_options={"disturbance": "x2"}),
     "unknown highgain option 'disturbance'"),
    (dict(observer="ekf", observer_options={"constant_std": -1}), "must not be negative"),
    (dict(observer="ekf", observer_options={"certainty_equivalence": 1}),
     "needs a constant to estimate"),
    (dict(observer="ekf", observer_options={"disturbance": "x2", "certainty_equivalence": 2}),
     "certainty_equivalence is 0 or 1, got 2"),
])
def test_what_cannot_be_estimated_is_refused_saying_why(pendulum, options, problem):
    with pytest.raises(fi.OptionError, match=problem):
        fi.simulate(pendulum, **SINE, **options)


def test_a_model_file_names_what_is_measured(tmp_path):
    path = tmp_path / "tank.yaml"
    text = ("states: [h]\ninput: u\noutput: h\ndynamics: {h: -sqrt(h) + u}\n"
            "measured: [2*h]\ndomain: ['h > 0']\n")
    path.write_text(text)
    assert [name for name, _ in fi.load_model(path).measured] == ["2*h"]
    path.write_text(text.replace("[2*h]", "[h, u]"))
    with pytest.raises(fi.ModelError, match=r"tank.yaml: measured\[1\].*input"):
        fi.load_model(path)


def test_the_command_line_measures_and_estimates(capsys, tmp_path):
    code = main(["simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0",
                 "0.2,0,pi/2", "--gains", "2,6,4", "--measured", "y", "--observer", "ekf",
                 "--noise", "y=1e-3", "--noise-seed", "3"])
    assert code == 0 and "tracked: yes" in capsys.readouterr().out
    code = main(["simulate", GRAVITY, "--reference", "0.5*sin(0.5*t)", "--x0", "0.2,0,pi/2",
                 "--measured", "y", "--observer", "ekf", "--observer-options",
                 "parameter=g,constant_std=0.02", "--json", str(tmp_path / "run.json")])
    assert code == 0 and "tracked: yes" in capsys.readouterr().out
    saved = json.loads((tmp_path / "run.json").read_text())["settings"]["observer_options"]
    assert saved["parameter"] == "g" and saved["constant_std"] == 0.02
    assert main(["simulate", GRAVITY, "--reference", "0.2", "--measured", "y", "--observer",
                 "ekf", "--observer-options", "disturbance=x2,disturbance=x3"]) == 2
    assert "disturbance is given twice" in capsys.readouterr().err
    assert main(["sweep", "pendulum", "--reference", "c", "--x0", "0,0,pi/2", "--values",
                 "c=0.1", "--out", "/dev/null/x", "--noise", "y=1e-3"]) == 2
    assert "noise per channel is for simulate" in capsys.readouterr().err


@pytest.fixture(scope="module")
def gravity():
    return fi.design(fi.load_model(GRAVITY))


@needs_numba
def test_every_engine_runs_the_filter_that_estimates_a_parameter(gravity):
    """The filter that estimates g as well, on a plant whose g is 10 % low: the reference
    engine and the kernel give the same inputs to 1e-9, and the run tracks."""
    runs = [fi.simulate(gravity, **SINE, **Y_ONLY, controller="shaped",
                        compensator="lookahead", engine=engine, u_min=-2, u_max=2,
                        observer_options={"parameter": "g"}, plant_parameters={"g": 0.9},
                        noise={"std": 1e-3, "seed": 5}) for engine in ("python", "numba")]
    np.testing.assert_allclose(runs[0].u, runs[1].u, atol=1e-9)
    assert runs[0].tracked


def test_the_shaped_search_predicts_on_the_filters_model():
    """The ball and beam's hardest grid sine on a plant whose G is 10 % low, only r
    measured: the shaped search whose rollouts use the filter's estimate of G
    (certainty equivalence) tracks it within the grid's 0.05 (settled RMS 0.031); behind
    the filter that estimates G but rollouts on the nominal model, it misses (0.074);
    behind the plain filter, by far (0.26).  With G held at its nominal value the
    estimating filter and search are the plain ones (1e-9)."""
    design = fi.design(fi.load_model("ballbeam"))
    settings = dict(reference="0.8*sin(1.5*t)", x0=[0.0, 1.2, 0.0, 0.0], t_final=20.0,
                    controller="shaped", compensator="lookahead", engine="python",
                    measured=["y"], observer="ekf", u_min=-2.0, u_max=2.0, du_max=20.0,
                    noise={"std": {"y": 1e-3}, "seed": 7}, plant_parameters={"G": 8.829})
    certain = {"parameter": "G", "certainty_equivalence": 1}
    plain = fi.simulate(design, **settings)
    estimating = fi.simulate(design, **settings, observer_options={"parameter": "G"})
    predicting = fi.simulate(design, **settings, observer_options=certain)
    held = fi.simulate(design, **settings, observer_options={
        **certain, "constant_std": 0.0, "constant_initial_std": 0.0})
    assert predicting.tracked and predicting.metrics["rms_error_settled"] < 0.05
    assert estimating.metrics["rms_error_settled"] > 0.06
    assert not plain.tracked and plain.metrics["rms_error_settled"] > 0.1
    np.testing.assert_allclose(held.u, plain.u, rtol=0, atol=1e-9)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
@pytest.mark.parametrize("controller, compensator, observer, constant", [
    ("feedback", "implicit_lookahead", "ekf", {}), ("shaped", "lookahead", "ekf", {}),
    ("feedback", "implicit_lookahead", "highgain", {}), ("shaped", "lookahead", "highgain", {}),
    ("feedback", "implicit_lookahead", "ekf", {"disturbance": "x2"}),
    ("shaped", "lookahead", "ekf", {"parameter": "g", "certainty_equivalence": 1})])
def test_the_c_step_filters_the_same_measurements(pendulum, gravity, tmp_path, controller,
                                                  compensator, observer, constant):
    """C fed the simulator's noisy measurements of y (the same draws, made here from the
    noise program and the recorded states) returns the simulator's inputs to 1e-9:
    its observer and its law are the simulator's (with g estimated too, on a plant
    whose g is 10 % high: the shaped search then predicts on the filter's g)."""
    design, plant = (gravity, {"g": 1.1}) if "parameter" in constant else (pendulum, None)
    options = {**({"measurement_std": 1e-3} if observer == "ekf" else {}), **constant}
    settings = dict(**SINE, measured=["y"], observer=observer, controller=controller,
                    compensator=compensator, u_min=-2.0, u_max=2.0, observer_options=options)
    run = fi.simulate(design, **settings, noise={"std": 1e-3, "seed": 5},
                      plant_parameters=plant)
    assert run.tracked
    header, source = fi.export_c(design, tmp_path, compensator=compensator,
                                 controller=controller, gains=SINE["gains"], measured=["y"],
                                 observer=observer, u_min=-2.0, u_max=2.0,
                                 observer_options=options)
    name = header.stem.removesuffix("_controller")
    library = tmp_path / f"lib{name}.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wfloat-equal",
                    "-Wdouble-promotion", "-Werror", "-O2", "-shared", "-fPIC",
                    str(source), "-o", str(library)], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    step = getattr(lib, f"{name}_controller_step_measured")
    step.restype = ctypes.c_double
    c = ctypes.create_string_buffer(4096)          # the struct, opaque here
    getattr(lib, f"{name}_controller_init")(c, ctypes.c_double(0.0))
    getattr(lib, f"{name}_controller_estimate_from")(c, (ctypes.c_double * 3)(*SINE["x0"]))
    draw = python_functions([uniform(), measure(3, 1)], {"sensor": lambda *x: (x[0],)})
    state = list(noise_rows([1e-3], [5])[0, 1:])
    reference = fi.ExpressionReference(SINE["reference"]).require(3)
    rows = 21 if controller == "shaped" else 1         # the shaped step previews y*
    for k in range(200):
        z, *state = draw["measure"](*run.x[10 * k], *state, 1e-3)
        ref = [v for j in range(rows) for v in reference.derivatives(0.1 * (k + j), 3)]
        u = step(c, (ctypes.c_double * 1)(z), (ctypes.c_double * len(ref))(*ref))
        assert u == pytest.approx(run.u[10 * k], rel=1e-9, abs=1e-12), k


def test_a_constant_the_sensor_cannot_tell_from_a_state_is_said(gravity):
    """At the pendulum's rest (x3 = pi/2, u = 0) a disturbance on x2 moves x2' exactly as
    x3 does: the linearisation with the disturbance is unobservable in a direction that
    moves x3, and a run that does not track says so.  The parameter g is unobservable
    there alone (it multiplies cos x3 = 0), and a point that does not rest is no test:
    neither is said."""
    from flatinput.engines.holds import constant_warnings

    def said(options, x0):
        spec = LoopSpec.make(gravity, 20.0, measured=["y"], observer="ekf",
                             observer_options=options)
        return constant_warnings(spec, x0)
    rest = [0.2, 0.0, math.pi / 2]
    assert "cannot tell a disturbance on x2 from x3" in said({"disturbance": "x2"}, rest)[0]
    assert said({"parameter": "g"}, rest) == []
    assert said({"disturbance": "x2"}, [0.2, 0.1, 1.2]) == []       # x2' != 0 there
    assert said({}, rest) == []
    run = fi.simulate(gravity, "-0.75", [-0.8, 0.0, math.pi / 2], 20.0, controller="shaped",
                      compensator="lookahead", engine="python", measured=["y"],
                      observer="ekf", observer_options={"disturbance": "x2"},
                      u_min=-2.0, u_max=2.0, du_max=20.0, plant_parameters={"g": 0.9},
                      noise={"std": {"y": 1e-3}, "seed": 1})
    assert not run.tracked
    assert any("cannot tell a disturbance on x2 from x3" in w for w in run.warnings)


def test_a_sweep_says_where_its_filter_cannot_tell_the_constant(gravity):
    """The same check at the starts of a sweep's spread scenarios, where some did not
    track (holds cut at 2 s): said for the disturbance on x2, not for g."""
    def warnings(options):
        table = fi.sweep(gravity, "-0.75", ["y0", "0", "pi/2"], values={"y0": [-0.8, 0.2]},
                         t_final=2.0, gains=[2, 6, 4], engine="python", measured=["y"],
                         observer="ekf", observer_options=options)
        assert not table["tracked"].all()
        return [w for w in table.warnings if "cannot tell" in w]
    (said,) = warnings({"disturbance": "x2"})
    assert said.startswith("in some scenarios: at x(0) with u = 0 the measured channels "
                           "cannot tell a disturbance on x2 from x3")
    assert warnings({"parameter": "g"}) == []
