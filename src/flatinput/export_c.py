"""C99 export of the discrete flat-input controller (feedback law + compensator).

``<name>_controller.h`` declares::

    struct <name>_controller { double history[M]; double dt; double gains[N];
                               long degraded_steps; int singular; };
    void <name>_controller_init(struct <name>_controller *c, double u_init);
    double <name>_controller_step(struct <name>_controller *c, const double *x,
                                  const double *ref);

``x`` is the measured state and ``ref`` holds y*, y*', ..., y*^(n) at the
sample time; the step returns u[k].  Only ``math.h``, no allocation.  The
``paper`` rule and the ``exact``/``strict`` rules with compensator equations
of degree at most two in u[k] are supported (linear: one root; quadratic:
the real root nearest u[k-1], for ``exact`` the vertex when there is none).
A step without solution sets ``singular`` and returns u[k-1].
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import sympy as sp

from .compensators import COMPENSATORS, make_compensator
from .design import input_symbol
from .errors import DesignError, ModelError
from .files import atomic_text
from .printers import c_block as _block
from .kernels import numeric_model
from .laws import unsupported
from .loop import resolve_gains

__all__ = ["export_c", "c_identifier"]


def c_identifier(name: str) -> str:
    """A valid C identifier from a model name (``pendulum``, ``my-model`` -> ``my_model``)."""
    ident = re.sub(r"\W", "_", name)
    return ident if ident and not ident[0].isdigit() else "_" + ident


def export_c(design, directory: str | Path, compensator: str = "exact", dt: float = 0.1,
             gains=None, poles=None, name: str | None = None) -> tuple[Path, Path]:
    """Write ``<name>_controller.h`` and ``.c`` into ``directory``.

    Parameters
    ----------
    design : FlatInputDesign
    directory : str or Path
    compensator : {"paper", "exact", "strict"}
    dt : float
        Controller period baked into the code.
    gains, poles : optional
        lambda_0..lambda_{n-1}, or error-dynamics poles (default all at -1).
    name : str, optional
        Identifier prefix (default: the model's identifier).

    Returns
    -------
    (Path, Path)
        The header and the source file.

    Raises
    ------
    DesignError
        For a compensator equation of degree above two (no closed-form roots in C),
        or another compensator.
    """
    system = design.system
    n, m = design.n, design.m
    prefix = c_identifier(name or system.identifier)
    if compensator not in COMPENSATORS:
        raise DesignError(f"unknown compensator {compensator!r} (choose from "
                          f"{', '.join(COMPENSATORS)})")
    reason = unsupported("c", "feedback", compensator)   # the class says, before any work
    if reason:
        covered = [k for k, cls in COMPENSATORS.items() if "c" in cls.exports]
        raise DesignError(f"the C export covers the {', '.join(covered)} compensators, "
                          f"not {compensator!r}: {reason}")
    try:
        lam = list(resolve_gains(n, gains, poles))
    except ModelError as exc:
        raise DesignError(str(exc)) from None
    comp = make_compensator(compensator, numeric_model(design), dt, lam)
    reason = comp.unsupported("c")                       # and what this design rules out
    if reason:
        raise DesignError(reason)
    nominal = {k: sp.Float(v) for k, v in system.nominal.items()}
    X = {s: sp.Symbol(f"x[{i}]") for i, s in enumerate(system.states)}
    L = {input_symbol(j): sp.Symbol(f"lw[{j}]") for j in range(m)}
    body = [*([f"    double lw[{m}];"] if m else []), f"    double y[{n}];",
            "    const double dt = c->dt;",
            "    (void)dt;  /* unused when the equation has no input derivative */",
            f"    const double previous = {'c->history[0]' if m else '0.0'};"]
    for j in range(m):  # lower input derivatives: backward differences of the history
        terms = " + ".join(f"({(-1) ** i * math.comb(j, i)}.0) * c->history[{i}]"
                           for i in range(j + 1))
        body.append(f"    lw[{j}] = ({terms}) / pow(dt, {j});")
    body += _block([e.xreplace(nominal) for e in design.output_derivatives[:n]], {**X, **L},
                   [f"y[{i}]" for i in range(n)])
    demand = " + ".join(f"c->gains[{i}] * (ref[{i}] - y[{i}])" for i in range(n))
    body.append(f"    const double v = ref[{n}] + {demand};")
    body.append("    double u;")
    if comp.solution == "rule":
        body.append("    double a0, at, b;")
        body += _block([e.xreplace(nominal) for e in comp.rule_exprs],
                       {**X, input_symbol(0): sp.Symbol("previous")}, ["a0", "at", "b"])
        body += ["    u = (v - a0 + b * previous / dt) / (at + b / dt);",
                 "    if (!isfinite(u)) { c->singular = 1; return previous; }"]
    else:
        degree = comp.degree
        past, step = comp.coefficient_args[n:n + m], comp.coefficient_args[-1]
        H = {s: sp.Symbol(f"c->history[{i}]") for i, s in enumerate(past)}
        coefficients = [f"k{i}" for i in range(degree + 1)]
        body.append(f"    double {', '.join(coefficients)};")
        body += _block([e.xreplace(nominal) for e in comp.coefficient_exprs],
                       {**X, **H, step: sp.Symbol("dt")}, coefficients)
        body.append(f"    k{degree} -= v;")
        fallback = comp.without_root == "least_residual"
        if degree == 1:
            body += ["    u = -k1 / k0;",
                     "    if (!isfinite(u)) { c->singular = 1; return previous; }"]
        else:
            body += [
                "    if (k0 == 0.0) {",
                "        u = -k2 / k1;",
                "        if (!isfinite(u)) { c->singular = 1; return previous; }",
                "    } else {",
                "        const double disc = k1 * k1 - 4.0 * k0 * k2;",
                "        if (disc >= 0.0) {",
                "            const double q = -0.5 * (k1 + copysign(sqrt(disc), k1));",
                "            const double r1 = q / k0;",
                "            const double r2 = (q != 0.0) ? k2 / q : r1;",
                "            u = (fabs(r1 - previous) <= fabs(r2 - previous)) ? r1 : r2;",
                "        } else {",
                ("            u = -k1 / (2.0 * k0);  /* least residual: the vertex */\n"
                 "            c->degraded_steps += 1;" if fallback else
                 "            c->singular = 1;\n            return previous;"),
                "        }",
                "        if (!isfinite(u)) { c->singular = 1; return previous; }",
                "    }"]
    if m > 1:
        body.append(f"    for (int i = {m - 1}; i > 0; --i) c->history[i] = c->history[i - 1];")
    if m:
        body.append("    c->history[0] = u;")
    body.append("    return u;")
    guard = f"{prefix.upper()}_CONTROLLER_H"
    header = f"""/* Generated by flatinput from the model '{system.name}': do not edit.
 * Discrete flat-input controller: feedback linearisation + '{compensator}' compensator,
 * dt = {dt!r}, states ({', '.join(s.name for s in system.states)}), n = {n}, m = {m}.
 */
#ifndef {guard}
#define {guard}

struct {prefix}_controller {{
    double history[{max(m, 1)}];  /* u[k-1], ..., u[k-m] */
    double dt;
    double gains[{n}];            /* lambda_0 .. lambda_{n - 1} */
    long degraded_steps;          /* steps without a real root (least residual taken) */
    int singular;                 /* set when a step had no solution */
}};

void {prefix}_controller_init(struct {prefix}_controller *c, double u_init);
/* x: measured state ({n} values); ref: y*, y*', ..., y*^({n}) at the sample time. */
double {prefix}_controller_step(struct {prefix}_controller *c, const double *x,
                                const double *ref);

#endif
"""
    gains_init = "\n".join(f"    c->gains[{i}] = {float(g)!r};" for i, g in enumerate(lam))
    source = f"""/* Generated by flatinput from the model '{system.name}': do not edit. */
#include <math.h>
#include "{prefix}_controller.h"

void {prefix}_controller_init(struct {prefix}_controller *c, double u_init)
{{
    for (int i = 0; i < {max(m, 1)}; ++i) c->history[i] = u_init;
    c->dt = {float(dt)!r};
{gains_init}
    c->degraded_steps = 0;
    c->singular = 0;
}}

double {prefix}_controller_step(struct {prefix}_controller *c, const double *x,
                                const double *ref)
{{
{chr(10).join(body)}
}}
"""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    h_path, c_path = directory / f"{prefix}_controller.h", directory / f"{prefix}_controller.c"
    atomic_text(h_path, header)
    atomic_text(c_path, source)
    return h_path, c_path
