"""C99 export of the discrete flat-input controller (feedback law + compensator).

``<name>_controller.h`` declares::

    struct <name>_controller { double history[M]; double dt; double gains[N];
                               long degraded_steps; int singular; };
    void <name>_controller_init(struct <name>_controller *c, double u_init);
    double <name>_controller_step(struct <name>_controller *c, const double *x,
                                  const double *ref);

``x`` is the measured state and ``ref`` holds y*, y*', ..., y*^(n) at the
sample time; the step returns u[k].  Only ``math.h``, no allocation.  The
code is printed from the step description of :mod:`flatinput.stepgen`, the
one the compiled kernel prints, so every compensator whose equation is a
rule or a polynomial of degree at most two in u[k] is covered: linear, one
root; quadratic, the real root nearest u[k-1] (``lookahead``: the one whose
one-period prediction on the nominal model keeps the larger domain margin),
and where there is none the vertex (least residual, ``exact`` and its
variants) or ``singular``.  The implicit compensators hold the exported gains
in their equation.  A step without solution sets ``singular`` and returns
u[k-1].
"""

from __future__ import annotations

import re
from pathlib import Path

import sympy as sp

from .compensators import COMPENSATORS, DEFAULT_COMPENSATOR, make_compensator
from .errors import DesignError, ModelError
from .files import atomic_text
from .printers import c_block as _block
from .stepgen import controller_step
from .system import one_line
from .kernels import numeric_model
from .laws import unsupported
from .loop import positive, resolve_gains

__all__ = ["export_c", "c_identifier"]


def _comment_text(text: str, limit: int = 80) -> str:
    """``text`` safe inside a C block comment: :func:`~flatinput.system.one_line`,
    in ASCII (others as ``?``), with no ``*/`` or ``/*``."""
    safe = "".join(c if " " <= c <= "~" else "?" for c in one_line(text, limit))
    return safe.replace("*/", "* /").replace("/*", "/ *")


def c_identifier(name: str) -> str:
    """A valid ASCII C identifier from a name (``pendulum``, ``my-model`` -> ``my_model``)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    ident = ident if ident and not ident[0].isdigit() else "_" + ident
    return ident + "_" if ident in _C_KEYWORDS else ident


_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split())


def _field_names(names) -> list[str]:
    """Distinct C identifiers for the model's parameter names, in order."""
    fields: list[str] = []
    for name in names:
        field = c_identifier(name)
        while field in fields:
            field += "_"
        fields.append(field)
    return fields


def export_c(design, directory: str | Path, compensator: str = DEFAULT_COMPENSATOR, dt: float = 0.1,
             gains=None, poles=None, name: str | None = None) -> tuple[Path, Path]:
    """Write ``<name>_controller.h`` and ``.c`` into ``directory``.

    Parameters
    ----------
    design : FlatInputDesign
    directory : str or Path
    compensator : str
        A key of :data:`~flatinput.compensators.COMPENSATORS` whose class exports "c".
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
    try:
        dt = positive(dt, "dt")
    except ModelError as exc:
        raise DesignError(str(exc)) from None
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
    # the same description the kernel prints, with the parameters left to run time
    step = controller_step(design, comp, parameters=True)
    fn = step.functions
    fields = _field_names(p.name for p in system.parameters)
    X = {sp.Symbol(f"x_{i}"): sp.Symbol(f"x[{i}]") for i in range(n)}
    C = {**X, **{sp.Symbol(f"h_{i}"): sp.Symbol(f"c->history[{i}]") for i in range(m)},
         **{sp.Symbol(f"lw_{j}"): sp.Symbol(f"lw[{j}]") for j in range(m)},
         **{sp.Symbol(f"p_{i}"): sp.Symbol(f"c->parameters.{f}") for i, f in enumerate(fields)},
         sp.Symbol("u0"): sp.Symbol("previous")}
    # the lookahead helpers take the parameters as an argument
    P = {**X, **{sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)}}
    upper = prefix.upper()
    singular = f"{{ c->status = {upper}_SINGULAR; c->singular_steps += 1; return previous; }}"
    body = [*([f"    double lw[{m}];"] if m else []), f"    double y[{n}];",
            "    const double dt = c->dt;",
            "    (void)dt;  /* unused when the equation has no input derivative */",
            "    const double previous = c->history[0];   /* u[k-1] */",
            f"    c->status = {upper}_OK;"]
    if m:   # lower input derivatives: backward differences of the history
        body += _block(fn["lower_derivatives"][1], C, [f"lw[{j}]" for j in range(m)])
    body += _block(fn["phi_lower"][1], C, [f"y[{i}]" for i in range(n)])
    demand = " + ".join(f"c->gains[{i}] * (ref[{i}] - y[{i}])" for i in range(n))
    body.append(f"    const double v = ref[{n}] + {demand};")
    body.append("    double u;")
    if step.solution == "rule":
        body.append("    double a0, at, b;")
        body += _block(fn["paper_parts"][1], C, ["a0", "at", "b"])
        body += ["    u = (v - a0 + b * previous / dt) / (at + b / dt);",
                 f"    if (!isfinite(u)) {singular}"]
    else:
        degree = step.degree
        coefficients = [f"k{i}" for i in range(degree + 1)]
        body.append(f"    double {', '.join(coefficients)};")
        body += _block(fn["coefficients"][1], C, coefficients)
        body.append(f"    k{degree} -= v;")
        fallback = step.without_root == "least_residual"
        # two real roots: the nearest to u[k-1], or by lookahead the one whose
        # one-period prediction keeps the larger margin (the nearer on a tie)
        choose = ("            const int first = fabs(r1 - previous) <= fabs(r2 - previous);\n"
                  "            const double near = first ? r1 : r2, far = first ? r2 : r1;\n"
                  "            u = (_score(x, far, dt, P) > _score(x, near, dt, P)) ? far : near;"
                  .replace("P", "&c->parameters" if fields else "0")
                  if step.root_choice == "lookahead" else
                  "            u = (fabs(r1 - previous) <= fabs(r2 - previous)) ? r1 : r2;")
        if degree == 1:
            body += ["    u = -k1 / k0;",
                     f"    if (!isfinite(u)) {singular}"]
        else:
            body += [
                "    if (fabs(k0) <= 0.0) {      /* (no == on doubles: -Wfloat-equal) */",
                "        u = -k2 / k1;",
                f"        if (!isfinite(u)) {singular}",
                "    } else {",
                "        const double disc = k1 * k1 - 4.0 * k0 * k2;",
                "        if (disc >= 0.0) {",
                "            const double q = -0.5 * (k1 + copysign(sqrt(disc), k1));",
                "            const double r1 = q / k0;",
                "            const double r2 = (fabs(q) > 0.0) ? k2 / q : r1;",
                choose,
                "        } else {",
                ("            u = -k1 / (2.0 * k0);  /* least residual: the vertex */\n"
                 f"            c->status = {upper}_DEGRADED;\n"
                 "            c->degraded_steps += 1;" if fallback else
                 f"            {singular}"),
                "        }",
                f"        if (!isfinite(u)) {singular}",
                "    }"]
    helpers = (_predictor_c(step, P, prefix if fields else None)
               if step.root_choice == "lookahead" and step.degree == 2 else "")
    if m > 1:
        body.append(f"    for (int i = {m - 1}; i > 0; --i) c->history[i] = c->history[i - 1];")
    body.append("    c->history[0] = u;")
    body.append("    return u;")
    guard = f"{upper}_CONTROLLER_H"
    # The implicit compensators hold the gains in their equation: the demand must use the same.
    gains_note = ("; the compensator equation holds these\n"
                  "                                     values: keep them as exported"
                  if step.gains is not None else "")
    title = _comment_text(system.name)
    names = ", ".join(s.name for s in system.states)
    if fields:
        listed = ", ".join(f"{f} = {float(v)!r}" for f, v in zip(fields, system.nominal.values()))
        parameters_note = (f"\n * The controller's model parameters are in c->parameters: init "
                           f"sets the nominal\n * values ({_comment_text(listed)}); set "
                           "them after init to retune\n * the controller to another plant.")
        parameters_struct = ("\n/* The model's parameters, in its units. */\n"
                             f"struct {prefix}_parameters {{\n" +
                             "".join(f"    double {f};\n" for f in fields) + "};\n")
        parameters_member = (f"\n    struct {prefix}_parameters parameters;  "
                             "/* the controller's model; init: nominal */")
        parameters_init = "".join(f"    c->parameters.{f} = {float(v)!r};\n"
                                  for f, v in zip(fields, system.nominal.values()))
    else:
        parameters_note = " The model has no parameters."
        parameters_struct = parameters_member = parameters_init = ""
    header = f"""/* Generated by flatinput from the model '{title}': do not edit.
 * Discrete flat-input controller: feedback linearisation + '{compensator}' compensator,
 * n = {n}, m = {m}.
 *
 * Call contract:
 *   - call {prefix}_controller_init once, with u_init = the input held before the
 *     first sample (u[-1]);
 *   - then call {prefix}_controller_step once every dt = {dt!r} (the model's time unit),
 *     at the sample times, and hold its return value u[k] (the model's input,
 *     '{_comment_text(system.input.name)}') constant until the next call (zero-order hold);
 *   - x: the measured state, {n} values in the order ({_comment_text(names)}), in the
 *     model's units; ref: y*, y*', ..., y*^({n}), the reference and its first {n}
 *     time derivatives at the sample time;
 *   - after each step, c->status says how it went: {upper}_OK, {upper}_DEGRADED (no
 *     real root: the least-residual input was taken), or {upper}_SINGULAR (no finite
 *     input: u[k-1] is returned and held); degraded_steps and singular_steps count them.
 *{parameters_note}
 */
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define {upper}_OK 0
#define {upper}_DEGRADED 1
#define {upper}_SINGULAR 2
{parameters_struct}
struct {prefix}_controller {{
    double history[{max(m, 1)}];  /* u[k-1], ..., u[k-m] (u[k-1] when m = 0) */
    double dt;
    double gains[{n}];            /* lambda_0 .. lambda_{n - 1}{gains_note} */
    long degraded_steps;          /* steps without a real root (least residual taken) */
    long singular_steps;          /* steps without a finite input (u[k-1] held) */
    int status;                   /* of the last step: {upper}_OK, _DEGRADED or _SINGULAR */\
{parameters_member}
}};

void {prefix}_controller_init(struct {prefix}_controller *c, double u_init);
/* x: measured state ({n} values); ref: y*, y*', ..., y*^({n}) at the sample time. */
double {prefix}_controller_step(struct {prefix}_controller *c, const double *x,
                                const double *ref);

#ifdef __cplusplus
}}
#endif

#endif
"""
    gains_init = "\n".join(f"    c->gains[{i}] = {float(g)!r};" for i, g in enumerate(lam))
    source = f"""/* Generated by flatinput from the model '{title}': do not edit. */
#include <math.h>
#include "{prefix}_controller.h"
{helpers}
void {prefix}_controller_init(struct {prefix}_controller *c, double u_init)
{{
    for (int i = 0; i < {max(m, 1)}; ++i) c->history[i] = u_init;
    c->dt = {float(dt)!r};
{gains_init}
    c->degraded_steps = 0;
    c->singular_steps = 0;
    c->status = {upper}_OK;
{parameters_init}}}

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


def _predictor_c(step, C, prefix: str | None) -> str:
    """Static C functions of the lookahead root choice: the controller model's
    right-hand side, domain margins and det Q, and ``_score``, the smallest
    margin along one held period (ten RK4 steps, as the engines predict),
    rounded to 1e-12; -inf where the prediction leaves the domain or fails.
    Each takes the model parameters ``p`` (``struct <prefix>_parameters``, or
    nothing to read when ``prefix`` is None)."""
    n, fn = step.n, step.functions
    U = {**C, sp.Symbol("u"): sp.Symbol("u")}
    p = f"const struct {prefix}_parameters *p" if prefix else "const void *p"
    parts = ["\n/* The lookahead root choice: one held period predicted on the controller's "
             "model. */",
             f"static void _rhs_nominal(const double *x, double u, double *out, {p})", "{",
             "    (void)p;",
             *_block(fn["rhs_nominal"][1], U, [f"out[{i}]" for i in range(n)]), "}",
             f"static double _det_q(const double *x, {p})", "{", "    double d;", "    (void)p;",
             *_block(fn["det_q"][1], C, ["d"]), "    return d;", "}"]
    k = len(fn["margins_nominal"][1]) if step.has_margins else 0
    if k:
        parts += [f"static void _margins_nominal(const double *x, double *out, {p})", "{",
                  "    (void)p;",
                  *_block(fn["margins_nominal"][1], C, [f"out[{i}]" for i in range(k)]), "}"]
    margins = (f"""        double margins[{k}];
        _margins_nominal(x, margins, p);
        for (int i = 0; i < {k}; ++i) {{
            if (!isfinite(margins[i])) return -INFINITY;
            if (margins[i] < worst) worst = margins[i];
        }}
""" if k else "")
    parts.append(f"""static double _score(const double *x0, double u, double dt, {p})
{{
    double x[{n}], z[{n}], k1[{n}], k2[{n}], k3[{n}], k4[{n}];
    const double h = dt / 10.0;
    for (int i = 0; i < {n}; ++i) x[i] = x0[i];
    const double sign = copysign(1.0, _det_q(x, p));
    double worst = INFINITY;
    for (int s = 0; s < 10; ++s) {{
        _rhs_nominal(x, u, k1, p);
        for (int i = 0; i < {n}; ++i) z[i] = x[i] + 0.5 * h * k1[i];
        _rhs_nominal(z, u, k2, p);
        for (int i = 0; i < {n}; ++i) z[i] = x[i] + 0.5 * h * k2[i];
        _rhs_nominal(z, u, k3, p);
        for (int i = 0; i < {n}; ++i) z[i] = x[i] + h * k3[i];
        _rhs_nominal(z, u, k4, p);
        for (int i = 0; i < {n}; ++i)
            x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
{margins}        const double dq = sign * _det_q(x, p);
        if (!isfinite(dq)) return -INFINITY;
        if (dq < worst) worst = dq;
    }}
    return isfinite(worst) ? rint(worst * 1e12) / 1e12 : -INFINITY;
}}
""")
    return "\n".join(parts)
