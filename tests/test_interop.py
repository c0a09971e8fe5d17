"""python-control adapters: the seed loop through python-control, flatsys planning."""

import math

import numpy as np
import pytest

import flatinput as fi

from conftest import cached_design

control = pytest.importorskip("control")
flatsys = pytest.importorskip("control.flatsys")


def test_seed_loop_through_python_control_matches_simulate():
    """Per-interval pattern: discrete controller at t_k, plant integrated over [t_k, t_k+dt]."""
    d = cached_design("pendulum")
    systems = fi.to_control(d, dt=0.1, gains=[2, 6, 4], compensator="exact")
    plant, controller = systems["plant"], systems["controller"]
    A, w = 0.4, 0.7
    x = np.array([0.0, A * w, math.pi / 2])
    z = np.zeros(controller.nstates)
    tight = {"rtol": 1e-11, "atol": 1e-12, "method": "DOP853"}
    inputs_log, states_log = [], [x.copy()]
    for k in range(100):
        t = 0.1 * k
        ref = [A * w**j * math.sin(w * t + j * math.pi / 2) for j in range(4)]
        signal = np.concatenate([x, ref])
        u = float(controller.output(t, z, signal)[0])
        z = controller.dynamics(t, z, signal)
        times = np.linspace(t, t + 0.1, 11)
        response = control.input_output_response(plant, times, np.full(11, u), x,
                                                 solve_ivp_kwargs=tight)
        x = response.states[:, -1]
        inputs_log.append(u)
        states_log.append(x.copy())
    ours = fi.simulate(d, f"{A}*sin({w}*t)", [0.0, A * w, math.pi / 2], 10.0, gains=[2, 6, 4],
                       compensator="exact", integrator="DOP853", rtol=1e-11, atol=1e-12,
                       controller="feedback")
    np.testing.assert_allclose(inputs_log, ours.u[:-1:10], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(np.array(states_log), ours.x[::10], rtol=1e-7, atol=1e-9)


def test_flat_system_maps_and_point_to_point():
    d = cached_design("pendulum")
    flat = fi.to_control(d, gains=[2, 6, 4])["flat_system"]
    x, u = np.array([0.2, -0.1, 1.2]), np.array([0.3])
    zflag = flat.forward(x, u)
    x_back, u_back = flat.reverse(zflag)
    np.testing.assert_allclose(x_back, x, atol=1e-12)
    np.testing.assert_allclose(u_back, u, atol=1e-12)
    # rest-to-rest between two equilibria of the flat-input system (x2 = 0, x3 = pi/2)
    x0, xf = [0.0, 0.0, math.pi / 2], [0.5, 0.0, math.pi / 2]
    trajectory = flatsys.point_to_point(flat, np.linspace(0, 4, 41), x0, [0], xf, [0],
                                                basis=flatsys.PolyFamily(8))
    states, inputs = trajectory.eval(np.linspace(0, 4, 41))
    np.testing.assert_allclose(states[:, 0], x0, atol=1e-8)
    np.testing.assert_allclose(states[:, -1], xf, atol=1e-8)
    # the planned input drives the flat-input system along the planned states
    fine = np.linspace(0, 4, 2001)
    planned_states, planned_inputs = trajectory.eval(fine)
    response = control.input_output_response(flat, fine, planned_inputs[0], x0,
                                             solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    assert np.max(np.abs(np.asarray(response.states) - planned_states)) < 1e-3


def test_numeric_inverse_flat_system():
    flat = fi.to_control(cached_design("ballbeam"))["flat_system"]
    x, u = np.array([0.1, 0.05, 0.2, -0.1]), np.array([0.4])
    x_back, u_back = flat.reverse(flat.forward(x, u))
    np.testing.assert_allclose(x_back, x, atol=1e-9)
    np.testing.assert_allclose(u_back, u, atol=1e-9)


@pytest.mark.parametrize("compensator", ["exact", "paper", "lookahead"])
def test_interconnect_closed_loop_matches_simulate(compensator):
    """control.interconnect of the sampled plant, the controller and a reference
    generator; input_output_response reproduces simulate (the same RK4 at h)."""
    d = cached_design("pendulum")
    loop = fi.closed_loop(d, "0.5*sin(0.5*t)", gains=[2, 6, 4], compensator=compensator)
    assert isinstance(loop, control.InterconnectedSystem) and loop.dt == 0.1
    x0 = [0.0, 0.25, math.pi / 2]
    T = np.arange(201) * 0.1
    response = control.input_output_response(loop, T, X0=[*x0, 0.0])
    ours = fi.simulate(d, "0.5*sin(0.5*t)", x0, 20.0, gains=[2, 6, 4], compensator=compensator,
                       controller="feedback")
    assert ours.status == "ok"
    np.testing.assert_allclose(response.outputs[0], ours.y[::10], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(response.outputs[1][:-1], ours.u[:-1:10], rtol=1e-9,
                               atol=1e-12)


def test_plant_mismatch_through_python_control_matches_simulate():
    """A plant with G = 9.0 under the controller designed at G = 9.81, both ways."""
    d = cached_design("ballbeam")
    options = dict(gains=[1, 4, 6, 4], compensator="implicit_lookahead",
                   plant_parameters={"G": 9.0})
    loop = fi.closed_loop(d, "0.3*sin(0.5*t)", **options)
    x0 = [0.0, 0.15, 0.0, 0.0]
    response = control.input_output_response(loop, np.arange(101) * 0.1, X0=[*x0, 0.0])
    ours = fi.simulate(d, "0.3*sin(0.5*t)", x0, 10.0, controller="feedback", **options)
    matched = fi.simulate(d, "0.3*sin(0.5*t)", x0, 10.0, gains=[1, 4, 6, 4],
                          compensator="implicit_lookahead", controller="feedback")
    assert ours.status == "ok"
    np.testing.assert_allclose(response.outputs[1][:-1], ours.u[:-1:10], rtol=1e-9,
                               atol=1e-12)
    assert np.max(np.abs(ours.u - matched.u)) > 1e-4       # the mismatch matters


def test_the_controller_holds_its_input_where_the_compensator_has_no_solution():
    """python-control evaluates systems at zero while connecting them: the paper rule
    divides by zero there; the controller holds u[k-1] instead of raising."""
    controller = fi.to_control(cached_design("pendulum"), compensator="paper")["controller"]
    assert controller.output(0.0, np.array([0.7]), np.zeros(7))[0] == 0.7


def test_point_to_point_with_a_cost_on_the_flat_system():
    """The optimiser explores flags no state produces (|y_2| > 1 under x3 = acos(-y_2));
    the reverse map stays on its branch, so a cost can be minimised."""
    import warnings
    import control.optimal as opt
    d = cached_design("pendulum")
    flat = fi.to_control(d, gains=[2, 6, 4])["flat_system"]
    x0, xf = [0.0, 0.0, math.pi / 2], [0.5, 0.0, math.pi / 2]
    T = np.linspace(0, 4, 21)
    cost = opt.quadratic_cost(flat, np.zeros((3, 3)), np.eye(1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = flatsys.point_to_point(flat, T, x0, [0], xf, [0], basis=flatsys.PolyFamily(8))
        best = flatsys.point_to_point(flat, T, x0, [0], xf, [0], cost=cost,
                                      basis=flatsys.PolyFamily(10))
    states, inputs = best.eval(T)
    np.testing.assert_allclose(states[:, 0], x0, atol=1e-8)
    np.testing.assert_allclose(states[:, -1], xf, atol=1e-8)
    assert np.all((states[2] > 0) & (states[2] < math.pi))
    assert np.sum(inputs**2) < np.sum(plain.eval(T)[1] ** 2)       # the cost was lowered
