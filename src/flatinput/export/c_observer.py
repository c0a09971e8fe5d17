"""The extended Kalman filter in the C export: for a plant whose sensors measure some
outputs, not the state (:mod:`flatinput.program.observer`, printed).

With ``observer="ekf"`` the controller struct gains the filter's estimate and
covariance, and the source a step that takes the measurements::

    double <name>_controller_step_measured(struct <name>_controller *c,
                                           const double *z, const double *ref);

It updates the estimate with ``z`` (the measured channels, in the order of
``measured``), calls ``<name>_controller_step`` on the estimate, and carries the
estimate over the period under the input it returns: the loop the simulator runs.
``<name>_controller_init`` starts the estimate at the model's initial state (zeros
where it declares none); ``<name>_controller_estimate_from(c, x0)`` restarts it at x0.
"""

from __future__ import annotations

import sympy as sp

from ..laws.sensing import VARIANCE_FLOOR, channels, sensing_functions
from ..program import c_source
from ..program.expressions import expression_function
from ..program.observer import covariance, ekf_predict, ekf_update
from .c_text import comment_text

__all__ = ["observer_functions_c", "observer_header", "observer_source"]


def observer_functions_c(design, measured, fields, prefix: str, p: str) -> str:
    """The sensors' and the filter's functions, printed (the right-hand side and RK4
    of the predictions come with the step's predictions)."""
    n = design.n
    count = len(channels(design.system, measured))
    to_fields = {sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}
    functions = sensing_functions(design, measured, parameters=True)
    program = [expression_function(name, functions[name][0],
                                   [sp.sympify(e).xreplace(to_fields)
                                    for e in functions[name][1]])
               for name in ("sensor_nominal", "sensor_jacobian", "state_jacobian")]
    program += [ekf_update(n, count), ekf_predict(n)]
    return ("/* The extended Kalman filter (the step program's). */\n"
            + c_source(program, names=lambda name: f"{prefix}_{name}", context=(p, "p")))


def observer_header(design, measured, prefix: str) -> tuple[str, str]:
    """(struct members, declarations and contract) the filter adds to the header."""
    n = design.n
    chosen = channels(design.system, measured)
    listed = comment_text(", ".join(name for name, _ in chosen))
    members = (f"\n    double estimate[{n}];          /* the filter's state estimate */"
               f"\n    double covariance[{len(covariance(n))}];        /* its covariance, "
               "upper triangle by rows */"
               "\n    double process_std;           /* process noise per sqrt(time) */"
               f"\n    double measurement_std[{len(chosen)}];  /* of each measured channel */"
               "\n    int observer_substeps;        /* RK4 steps of the prediction */")
    declarations = f"""
/* With only some outputs measured: z holds the {len(chosen)} measured channel(s) ({listed})
 * at the sample time; the extended Kalman filter's estimate is updated with them, the
 * step runs on it, and it is carried over the period under the returned input.
 * init starts the estimate at the model's initial state; estimate_from restarts it. */
double {prefix}_controller_step_measured(struct {prefix}_controller *c, const double *z,
                                         const double *ref);
void {prefix}_controller_estimate_from(struct {prefix}_controller *c, const double *x0);
"""
    return members, declarations


def observer_source(design, measured, prefix: str, options: dict, has_parameters: bool
                    ) -> tuple[str, str]:
    """(init lines, functions) the filter adds to the source."""
    n = design.n
    count = len(channels(design.system, measured))
    size = len(covariance(n))
    start = list(design.system.initial_state or [0.0] * n)
    given = options["measurement_std"]
    std = VARIANCE_FLOOR if given is None else float(given)
    P = "&c->parameters" if has_parameters else "0"
    e = ", ".join(f"c->estimate[{i}]" for i in range(n))
    cov = ", ".join(f"c->covariance[{i}]" for i in range(size))
    variances = ", ".join(f"c->measurement_std[{i}] * c->measurement_std[{i}]"
                          for i in range(count))
    z = ", ".join(f"z[{i}]" for i in range(count))
    init = (f"    {prefix}_controller_estimate_from(c, start_);\n"
            f"    c->process_std = {float(options['process_std'])!r};\n"
            f"    for (int i = 0; i < {count}; ++i) c->measurement_std[i] = {std!r};\n"
            f"    c->observer_substeps = {int(options['substeps'])};\n")
    initial = float(options["initial_std"]) ** 2
    diagonal = [a * n - a * (a - 1) // 2 for a in range(n)]     # P[a][a] in the triangle
    functions = f"""
void {prefix}_controller_estimate_from(struct {prefix}_controller *c, const double *x0)
{{
    for (int i = 0; i < {n}; ++i) c->estimate[i] = x0[i];
    for (int i = 0; i < {size}; ++i) c->covariance[i] = 0.0;
{chr(10).join(f"    c->covariance[{d}] = {initial!r};" for d in diagonal)}
}}

double {prefix}_controller_step_measured(struct {prefix}_controller *c, const double *z,
                                         const double *ref)
{{
    double r_[{n + size}];
    {prefix}_ekf_update({e}, {cov}, {z}, {variances}, {P}, r_);
    for (int i = 0; i < {n}; ++i) c->estimate[i] = r_[i];
    for (int i = 0; i < {size}; ++i) c->covariance[i] = r_[{n} + i];
    const double u = {prefix}_controller_step(c, c->estimate, ref);
    {prefix}_ekf_predict({e}, {cov}, u, c->dt, c->process_std, c->observer_substeps, {P}, r_);
    for (int i = 0; i < {n}; ++i) c->estimate[i] = r_[i];
    for (int i = 0; i < {size}; ++i) c->covariance[i] = r_[{n} + i];
    return u;
}}
"""
    start_line = (f"    const double start_[{n}] = {{"
                  + ", ".join(repr(float(v)) for v in start) + "};\n")
    return start_line + init, functions
