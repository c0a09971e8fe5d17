"""The extended Kalman filter in the C export: for a plant whose sensors measure some
outputs, not the state (:mod:`flatinput.program.observer`, printed).

With ``observer="ekf"`` the controller struct gains the filter's estimate and
covariance (with ``"highgain"``, the high-gain observer's estimate and gains), and
the source a step that takes the measurements::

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

from ..laws.sensing import (bandwidth, channels, constant_start, estimated_constant,
                            observer_functions, sensing_functions)
from ..program import c_source
from ..program.expressions import expression_function
from ..program.observer import (VARIANCE_FLOOR, covariance, ekf_functions, highgain_gains,
                                highgain_update)
from .c_text import comment_text

__all__ = ["observer_functions_c", "observer_header", "observer_source"]


def observer_functions_c(design, measured, fields, prefix: str, p: str, observer: str,
                         options: dict) -> str:
    """The sensors' and the observer's functions, printed (the right-hand side, RK4,
    det Q and the domain's margins come with the step's predictions)."""
    n = design.n
    count = len(channels(design.system, measured))
    constant = estimated_constant(options)
    to_fields = {sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}
    wanted = observer_functions(observer, constant)
    functions = sensing_functions(design, measured, parameters=True, wanted=wanted,
                                  constant=constant)
    program = [expression_function(name, functions[name][0],
                                   [sp.sympify(e).xreplace(to_fields)
                                    for e in functions[name][1]])
               for name in sorted(wanted)]
    program += (ekf_functions(n, count, constant is not None) if observer == "ekf" else
                [highgain_update(n)])
    title = "extended Kalman filter" if observer == "ekf" else "high-gain observer"
    return (f"/* The {title} (the step program's). */\n"
            + c_source(program, prefix=prefix, context=(p, "p")))


def observer_header(design, measured, prefix: str, observer: str,
                    options: dict) -> tuple[str, str]:
    """(struct members, declarations and contract) the observer adds to the header."""
    n = design.n
    chosen = channels(design.system, measured)
    listed = comment_text(", ".join(name for name, _ in chosen))
    constant = estimated_constant(options)
    size = n + (constant is not None)
    members = (f"\n    double estimate[{size}];          /* the observer's state estimate"
               + (f", then the estimated {comment_text(' '.join(constant))}"
                  if constant else "") + " */")
    if observer == "ekf":
        members += (f"\n    double covariance[{len(covariance(size))}];        /* its covariance, "
                    "upper triangle by rows */"
                    "\n    double process_std;           /* process noise per sqrt(time) */"
                    f"\n    double measurement_std[{len(chosen)}];  /* of each measured "
                    "channel */"
                    + ("\n    double constant_std;          /* the constant's random walk "
                       "per sqrt(time) */" if constant else ""))
    else:
        members += (f"\n    double observer_gains[{n}];    /* on y, y', ..: poles "
                    "exp(-bandwidth dt) */")
    members += "\n    int observer_substeps;        /* RK4 steps of the prediction */"
    title = ("the extended Kalman filter's" if observer == "ekf" else
             "the high-gain observer's")
    declarations = f"""
/* With only some outputs measured: z holds the {len(chosen)} measured channel(s) ({listed})
 * at the sample time; {title} estimate is corrected with them, the
 * step runs on it, and it is carried over the period under the returned input.
 * init starts the estimate at the model's initial state; estimate_from restarts it. */
double {prefix}_controller_step_measured(struct {prefix}_controller *c, const double *z,
                                         const double *ref);
void {prefix}_controller_estimate_from(struct {prefix}_controller *c, const double *x0);
"""
    return members, declarations


def observer_source(design, measured, prefix: str, options: dict, has_parameters: bool,
                    observer: str, dt: float) -> tuple[str, str]:
    """(init lines, functions) the observer adds to the source."""
    n = design.n
    count = len(channels(design.system, measured))
    augmented = observer == "ekf" and estimated_constant(options) is not None
    m = n + augmented                        # the estimate: the state, then the constant
    size = len(covariance(m)) if observer == "ekf" else 0
    start = list(design.system.initial_state or [0.0] * n)
    P = "&c->parameters" if has_parameters else "0"
    e = ", ".join(f"c->estimate[{i}]" for i in range(m))
    cov = ", ".join(f"c->covariance[{i}]" for i in range(size))
    z = ", ".join(f"z[{i}]" for i in range(count))
    start_line = (f"    const double start_[{n}] = {{"
                  + ", ".join(repr(float(v)) for v in start) + "};\n"
                  f"    {prefix}_controller_estimate_from(c, start_);\n"
                  f"    c->observer_substeps = {int(options['substeps'])};\n")
    copy = f"    for (int i = 0; i < {m}; ++i) c->estimate[i] = r_[i];"
    if observer == "highgain":
        gains = highgain_gains(n, dt, bandwidth(options, dt))
        init = "".join(f"    c->observer_gains[{i}] = {float(g)!r};\n"
                       for i, g in enumerate(gains))
        l = ", ".join(f"c->observer_gains[{i}]" for i in range(n))
        functions = f"""
void {prefix}_controller_estimate_from(struct {prefix}_controller *c, const double *x0)
{{
    for (int i = 0; i < {n}; ++i) c->estimate[i] = x0[i];
}}

double {prefix}_controller_step_measured(struct {prefix}_controller *c, const double *z,
                                         const double *ref)
{{
    double r_[{n}];
    const double sign = copysign(1.0, {prefix}_det_q({e}, {P}));
    {prefix}_highgain_update({e}, {z}, {l}, sign, {P}, r_);
{copy}
    const double u = {prefix}_controller_step(c, c->estimate, ref);
    const double h = c->dt / c->observer_substeps;
    for (int j = 0; j < c->observer_substeps; ++j) {{
        {prefix}_rk4_nominal({e}, u, h, {P}, r_);
    {copy}
    }}
    return u;
}}
"""
        return start_line + init, functions
    given = options["measurement_std"]
    std = VARIANCE_FLOOR if given is None else float(given)
    variances = ", ".join(f"c->measurement_std[{i}] * c->measurement_std[{i}]"
                          for i in range(count))
    init = (f"    c->process_std = {float(options['process_std'])!r};\n"
            f"    for (int i = 0; i < {count}; ++i) c->measurement_std[i] = {std!r};\n")
    spread = [float(options["initial_std"])] * n
    if augmented:
        init += f"    c->constant_std = {float(options['constant_std'])!r};\n"
        spread.append(float(options["constant_initial_std"]))
    diagonal = [a * m - a * (a - 1) // 2 for a in range(m)]     # P[a][a] in the triangle
    starts = (f"\n    c->estimate[{n}] = {constant_start(design.system, options)!r};"
              if augmented else "")
    intensities = "c->process_std, c->constant_std" if augmented else "c->process_std"
    functions = f"""
void {prefix}_controller_estimate_from(struct {prefix}_controller *c, const double *x0)
{{
    for (int i = 0; i < {n}; ++i) c->estimate[i] = x0[i];{starts}
    for (int i = 0; i < {size}; ++i) c->covariance[i] = 0.0;
{chr(10).join(f"    c->covariance[{d}] = {s * s!r};" for d, s in zip(diagonal, spread))}
}}

double {prefix}_controller_step_measured(struct {prefix}_controller *c, const double *z,
                                         const double *ref)
{{
    double r_[{m + size}];
    {prefix}_ekf_update({e}, {cov}, {z}, {variances}, {P}, r_);
{copy}
    for (int i = 0; i < {size}; ++i) c->covariance[i] = r_[{m} + i];
    const double u = {prefix}_controller_step(c, c->estimate, ref);
    {prefix}_ekf_predict({e}, {cov}, u, c->dt, {intensities}, c->observer_substeps, {P},
                         r_);
{copy}
    for (int i = 0; i < {size}; ++i) c->covariance[i] = r_[{m} + i];
    return u;
}}
"""
    return start_line + init, functions
