"""python-control adapters: the plant, the discrete controller, the flat-input system.

Needs the optional dependency ``control`` (``pip install 'flatinput[control]'``).
"""

from __future__ import annotations

import numpy as np

from ..laws.compensators import DEFAULT_COMPENSATOR, make_compensator
from ..laws.controllers import feedback_demand
from ..errors import FlatInputError
from ..symbolic.printers import scalar_function
from ..symbolic.kernels import numeric_model, rk4_step
from ..program.loop import resolve_gains, steps_per_period
from ..symbolic.design import U_F

__all__ = ["to_control", "closed_loop"]


def _control():
    try:
        import control
    except ImportError:
        raise FlatInputError("python-control is not installed: pip install 'flatinput[control]'") \
            from None
    return control


def to_control(design, dt: float = 0.1, gains=None, poles=None,
               compensator: str = DEFAULT_COMPENSATOR,
               plant_parameters=None, h: float = 0.01) -> dict:
    """python-control systems of a flat-input design.

    Parameters
    ----------
    design : FlatInputDesign
    dt : float
        Controller period of the discrete controller.
    gains, poles : optional
        lambda_0..lambda_{n-1}, or error-dynamics poles (default all at -1).
    compensator : str
        Discrete compensator rule (see :mod:`flatinput.laws.compensators`).
    plant_parameters : dict, optional
        Parameter values of the plant system.
    h : float
        RK4 step of the sampled plant (``dt`` must be a multiple of it).

    Returns
    -------
    dict
        ``"plant"``: continuous ``NonlinearIOSystem`` xdot = f(x, u), y = h(x)
        (input ``u``, outputs ``y``).  ``"sampled_plant"``: the same plant
        sampled with ``dt`` behind a zero-order hold (RK4 at ``h``, as
        :func:`~flatinput.engines.simulation.simulate` integrates), outputs the states
        and ``y``: it connects to the controller with ``control.interconnect``.
        ``"controller"``: discrete ``NonlinearIOSystem`` with ``dt``, state the
        compensator history (u[k-1], ..., u[k-m]), inputs the measured state and
        y*, ..., y*^(n), output u[k]; where the compensator has no solution
        (python-control's trial evaluation at zero among them) it holds
        u[k-1], as the exported C controller does.  ``"flat_system"``: the flat-input system as a
        ``control.flatsys.FlatSystem`` (input u_f, flat output y) whose
        forward map is phi and whose reverse map is phi^-1 with
        u_f = (y_n - L_f0^n h) / alpha.

    Examples
    --------
    >>> import flatinput as fi
    >>> systems = fi.to_control(fi.design(fi.load_model("pendulum")), gains=[2, 6, 4])
    >>> systems["controller"].dt, systems["controller"].ninputs
    (0.1, 7)
    """
    control = _control()
    system = design.system
    n, m = design.n, design.m
    lam = list(resolve_gains(n, gains, poles))
    model = numeric_model(design, plant_parameters)     # the plant
    nominal = numeric_model(design)
    comp = make_compensator(compensator, nominal, dt, lam)
    states = [s.name for s in system.states]

    def plant_update(t, x, u, params):
        return np.array(model.plant_rhs(*x, float(np.atleast_1d(u)[0])), dtype=float)

    def plant_output(t, x, u, params):
        return np.array(model.plant_output(*x), dtype=float)

    plant = control.nlsys(plant_update, plant_output, inputs=["u"], outputs=["y"],
                          states=states, name=f"{system.identifier}_plant")
    steps = steps_per_period(dt, h)

    def sampled_update(t, x, u, params):
        z = [float(v) for v in x]
        held = float(np.atleast_1d(u)[0])
        for _ in range(steps):
            z = rk4_step(model.plant_rhs, z, held, h)
        return np.array(z)

    def sampled_output(t, x, u, params):
        return np.array([*x, model.plant_output(*x)[0]], dtype=float)

    sampled = control.nlsys(sampled_update, sampled_output, dt=dt, inputs=["u"],
                            outputs=[*states, "y"], states=states,
                            name=f"{system.identifier}_sampled_plant")

    def step(z, inputs):
        x, ref = list(inputs[:n]), list(inputs[n:])
        history = list(z[:m])
        _, v = feedback_demand(nominal, comp, lam, x, history, ref)   # the controller's model
        try:
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                result = comp.step(x, history, v)   # (undefined at the trial point: held)
        except (ValueError, ZeroDivisionError, OverflowError):
            result = None
        if result is None or not result.ok or not np.isfinite(result.u):
            # no solution here (python-control's trial evaluation at zero among
            # such points): hold u[k-1], like the exported C controller
            return (history[0] if m else 0.0), history
        return result.u, history

    def controller_update(t, z, inputs, params):
        u, history = step(z, inputs)
        return np.array([u, *history[:-1]]) if m else np.zeros(0)

    def controller_output(t, z, inputs, params):
        return np.array([step(z, inputs)[0]])

    controller = control.nlsys(
        controller_update, controller_output, dt=dt,
        inputs=[*states, *[f"ref_{k}" for k in range(n + 1)]], outputs=["u"],
        states=[f"u_past{i + 1}" for i in range(m)], name=f"{system.identifier}_controller")
    return {"plant": plant, "sampled_plant": sampled, "controller": controller,
            "flat_system": _flat_system(control, design)}


def closed_loop(design, reference, dt: float = 0.1, h: float = 0.01, **options):
    """The sampled-data loop of :func:`~flatinput.engines.simulation.simulate` as one
    python-control system, built with ``control.interconnect``.

    The sampled plant, the controller and a reference generator (outputs
    y*, ..., y*^(n) at the sample times) are connected by signal name.  Its
    states are the plant's and then the compensator history; its outputs ``y``
    and ``u``.  ``control.input_output_response(loop, T, X0=[*x0, u_init, ...])``
    with ``T`` the sample times reproduces ``simulate`` (same RK4 at ``h``).

    Parameters
    ----------
    design : FlatInputDesign
    reference : str, float or Reference
        y*(t), as :func:`~flatinput.engines.simulation.simulate` takes it.
    dt, h : float
        Controller period and the plant's RK4 step.
    **options
        ``gains``, ``poles``, ``compensator``, ``plant_parameters`` of :func:`to_control`.
    """
    from ..engines.references import as_reference

    control = _control()
    n = design.n
    systems = to_control(design, dt=dt, h=h, **options)
    ref = as_reference(reference).require(n)
    names = [f"ref_{k}" for k in range(n + 1)]
    generator = control.nlsys(None, lambda t, x, u, params: np.array(ref.derivatives(t, n)),
                              dt=dt, inputs=[], outputs=names, name="reference")
    return control.interconnect([systems["sampled_plant"], systems["controller"], generator],
                                inputs=[], outputs=["y", "u"], name="flat_input_loop")


def _on_branch(expr):
    """``expr`` with the arguments of acos, asin and sqrt held in their real domains.

    An optimiser (``flatsys.point_to_point`` with a cost) explores flat flags
    that no state produces, such as |y_2| > 1 under the pendulum's
    x3 = acos(-y_2): the reverse map then returns the nearest state on its
    branch, at the domain's edge, instead of raising a math domain error.
    """
    import sympy as sp

    return expr.replace(
        lambda e: isinstance(e, (sp.acos, sp.asin)),
        lambda e: type(e)(sp.Max(-1, sp.Min(1, e.args[0])))).replace(
        lambda e: isinstance(e, sp.Pow) and e.exp == sp.Rational(1, 2),
        lambda e: sp.sqrt(sp.Max(0, e.base)))


def _flat_system(control, design):
    system = design.system
    n = design.n
    nominal = system.nominal
    states = list(system.states)
    forward_map = scalar_function([*design.observability_map, design.drift_lie_derivative],
                                  states, nominal)
    alpha = scalar_function([design.alpha], states, nominal)
    flat_dynamics = design.flat_input_system.dynamics
    update = scalar_function(flat_dynamics, [*states, U_F], nominal)
    inverse = (scalar_function([_on_branch(e) for e in design.ocf_inverse],
                               [*design.output_derivative_symbols[:n]], nominal)
               if design.ocf_inverse is not None else None)

    def forward(x, u, params=None):
        values = forward_map(*x)
        top = values[n] + alpha(*x)[0] * float(np.atleast_1d(u)[0])
        return [np.array([*values[:n], top])]

    def reverse(zflag, params=None):
        flag = np.asarray(zflag[0], dtype=float)
        x = (np.array(inverse(*flag[:n]), dtype=float) if inverse is not None
             else design.ocf_inverse_numeric(flag[:n]))
        with np.errstate(divide="ignore", invalid="ignore"):   # alpha = 0 on the edge: inf
            u_f = np.float64(flag[n] - forward_map(*x)[n]) / np.float64(alpha(*x)[0])
        return x, np.array([u_f])

    def updfcn(t, x, u, params):
        return np.array(update(*x, float(np.atleast_1d(u)[0])), dtype=float)

    from control import flatsys

    return flatsys.FlatSystem(forward, reverse, updfcn=updfcn, inputs=["u_f"],
                                      outputs=["y"], states=[s.name for s in states],
                                      name=f"{system.identifier}_flat_input")
