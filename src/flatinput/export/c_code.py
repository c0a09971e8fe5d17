"""C99 export of the discrete flat-input controller (feedback law + compensator).

``<name>_controller.h`` declares::

    struct <name>_controller { double history[M]; double dt; double gains[N];
                               long degraded_steps; long singular_steps; int status;
                               struct <name>_parameters parameters; };  /* if any */
    void <name>_controller_init(struct <name>_controller *c, double u_init);
    double <name>_controller_step(struct <name>_controller *c, const double *x,
                                  const double *ref);

``x`` is the measured state and ``ref`` holds y*, y*', ..., y*^(n) at the
sample time; the step returns u[k].  Only ``math.h``, no allocation.  The
code is printed from the step description of :mod:`flatinput.laws.stepgen` and
the step program (:mod:`flatinput.program`), which the compiled kernel and
the reference engine run too, so every compensator whose equation is a
rule, a polynomial of degree at most two in u[k] or solved by Newton is
covered: linear, one root; quadratic, the real root nearest u[k-1]
(``lookahead``: the one whose one-period prediction on the nominal model keeps
the larger domain margin), and where there is none the vertex (least residual,
``exact`` and its variants) or ``singular``; otherwise the step program's
safeguarded Newton from u[k-1].  The implicit compensators hold the exported gains
in their equation.  A step without solution sets ``singular`` and returns
u[k-1].

With ``controller="shaped"`` the step is the rollout search of
:class:`~flatinput.laws.controllers.ShapedFeedbackController`, step for step (the
struct gains ``double lead``, the offset that won the last sample), and ``ref``
holds ``<NAME>_PREVIEW`` rows of y*, ..., y*^(n): the reference at t, t + dt,
..., t + horizon dt.  With ``controller="sampled"`` the step solves the sampled-data
law's equation (:mod:`flatinput.program.sampled`; the struct gains ``double beta``
and, for m >= 1, ``double past[3]``), and ``ref`` holds ``<NAME>_WINDOW`` = 3 rows:
the reference at t, t + dt/2 and t + dt.  Its coefficients come from the exported
gains and dt.  With ``controller="predictive"`` the step plans ``<NAME>_HORIZON``
inputs by Gauss-Newton (:mod:`flatinput.program.predictive`; the struct holds the
plan, its sample count and its work arrays), and ``ref`` holds ``<NAME>_PREVIEW``
rows as for ``shaped``.
"""

from __future__ import annotations

import re
from pathlib import Path

import sympy as sp

from ..laws.compensators import COMPENSATORS, DEFAULT_COMPENSATOR, make_compensator
from ..errors import DesignError, OptionError
from ..symbolic.printers import c_block as _block
from ..program import c_source
from ..program.actuator import actuator
from ..program.prediction import advance
from ..program.predictive import PLAN_ARRAYS, plan_options
from ..program.sampled import OLDER, sampled_coefficients, sampled_prediction
from ..laws.sampled import sampled_order
from ..program.shaped import refinement_steps, shaping_offsets
from ..laws.stepgen import controller_step
from ..symbolic.kernels import numeric_model
from ..laws.registry import (CONTROLLERS, DEFAULT_CONTROLLER, check_law,
                              resolve_controller, unsupported)
from ..laws.sensing import check_sensing, estimated_constant
from ..laws.spec import actuator_limits
from ..program.loop import positive, resolve_gains
from .c_inversion import export_inversion_c
from .c_pieces import compensator_c, prediction_c, search_c, spelled
from .c_observer import observer_functions_c, observer_header, observer_source
from .c_text import header_text, source_text, write_controller

__all__ = ["export_c", "c_identifier"]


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
             gains=None, poles=None, name: str | None = None, controller: str = DEFAULT_CONTROLLER,
             controller_options=None, reference=None, t_final: float | None = None,
             u_min: float | None = None, u_max: float | None = None,
             du_max: float | None = None, measured=None, observer: str | None = None,
             observer_options=None) -> tuple[Path, Path]:
    """Write ``<name>_controller.h`` and ``.c`` into ``directory``.

    Parameters
    ----------
    design : FlatInputDesign
    directory : str or Path
    compensator : str
        A key of :data:`~flatinput.laws.compensators.COMPENSATORS` whose class exports "c".
    dt : float
        Controller period baked into the code.
    gains, poles : optional
        lambda_0..lambda_{n-1}, or error-dynamics poles (default all at -1).
    name : str, optional
        Identifier prefix (default: the model's identifier).
    controller : str
        ``"feedback"``; ``"shaped"``: the demand shaped by the rollout search of
        :class:`~flatinput.laws.controllers.ShapedFeedbackController`, whose step then
        takes the reference previewed over its horizon; or ``"sampled"``: the
        sampled-data law of :class:`~flatinput.laws.sampled.SampledFeedbackController`,
        whose step takes the reference at t, t + dt/2 and t + dt.
        ``"inversion"``: the stable-inversion controller for one ``reference`` over
        [0, ``t_final``], its tables baked in (:mod:`flatinput.export.c_inversion`).
    controller_options : mapping, optional
        The shaped controller's options (``horizon``, ``delta``, ``substeps``,
        ``domain_margin``) or the sampled law's (``substeps``, ``order``), baked into
        the code (the sampled law's coefficients too, from the gains and dt).
    u_min, u_max, du_max : float, optional
        The actuator's limits the struct starts with (default the model's, else
        none); the step applies them, and its history holds the applied input.
    reference, t_final : optional
        The inversion controller's reference (a Transition, an ExpressionReference), horizon.
    measured, observer, observer_options : optional
        What the sensors measure and the filter that estimates the state from it
        (as :func:`~flatinput.engines.simulation.simulate` takes them): with
        ``observer="ekf"`` the code gains ``<name>_controller_step_measured``, which
        takes the measured channels (:mod:`flatinput.export.c_observer`).

    Returns
    -------
    (Path, Path)
        The header and the source file.

    Raises
    ------
    DesignError
        For a design without a flat input, a compensator equation of degree above two
        or a compensator or controller the export does not cover.
    OptionError
        For an unknown compensator or controller, a bad dt, gains or controller
        option (named).
    """
    design.require_flat_input("the C export")
    system = design.system
    n, m = design.n, design.m
    prefix = c_identifier(name or system.identifier)
    dt = positive(dt, "dt")
    check_law(controller, compensator)
    lam = list(resolve_gains(n, gains, poles))
    controller = resolve_controller(controller, design, lam, controller_options)
    shaped, sampled = controller == "shaped", controller == "sampled"
    predictive = controller == "predictive"
    if "c" not in CONTROLLERS[controller].exports:      # the classes say, before any work
        raise DesignError(unsupported("c", controller, compensator))
    options = CONTROLLERS[controller].loop_options(dict(controller_options or {}), dt, lam)
    measured, observer, observer_options = check_sensing(design, measured, observer,
                                                         observer_options)
    estimated = observer != "none"
    if controller == "inversion" and estimated:
        raise OptionError("the inversion controller's C step takes the state (its tables "
                          "hold x*); export it without an observer", field="observer")
    if controller == "inversion":
        return export_inversion_c(design, directory, prefix, dt, reference, t_final, options,
                                  actuator_limits(system, u_min, u_max, du_max))
    reason = unsupported("c", controller, compensator)
    if reason:
        covered = [k for k, cls in COMPENSATORS.items() if "c" in cls.exports]
        raise DesignError(f"the C export covers the {', '.join(covered)} compensators, "
                          f"not {compensator!r}: {reason}")
    comp = make_compensator(compensator, numeric_model(design), dt, lam)
    reason = comp.unsupported("c")                       # and what this design rules out
    if reason:
        raise DesignError(reason)
    # the same description the kernel prints, with the parameters left to run time
    step = controller_step(design, comp, parameters=True,
                           predicts=shaped or sampled or estimated or predictive,
                           tangent=predictive)
    if sampled:
        options = {**options, "order": sampled_order(design, options),
                   "coefficients": sampled_coefficients(lam, dt)}
    if predictive:
        options = plan_options(options, design.relative_degree)
    law = options if sampled or shaped or predictive else None
    fields = _field_names(p.name for p in system.parameters)
    upper = prefix.upper()
    offsets = shaping_offsets(options["delta"]) if shaped else ()
    steps = refinement_steps(options["delta"], options["refine"]) if shaped else ()
    observer_parts, filtering, chosen = [("", ""), ("", "")], "", dict(observer_options)
    constant = estimated and shaped and estimated_constant(chosen, predicted=True) is not None
    if estimated:
        p = f"const struct {prefix}_parameters *p" if fields else "const void *p"
        filtering = observer_functions_c(design, measured, fields, prefix, p, observer, chosen)
        observer_parts = [observer_header(design, measured, prefix, observer, chosen),
                          observer_source(design, measured, prefix, chosen, bool(fields),
                                          observer, dt)]
    helpers = _functions_c(step, fields, prefix, upper, controller if law else None, law,
                           observer if estimated else None, filtering, constant)
    body = _step_body(step, prefix, upper, bool(fields), controller, options, constant)
    header = header_text(system, prefix, compensator, n, m, dt, fields, step.gains is not None,
                         options if shaped else None, offsets, steps,
                         options if sampled else None, observer_parts[0],
                         options if predictive else None)
    limits = actuator_limits(system, u_min, u_max, du_max)
    source = source_text(system, prefix, helpers, body, m, dt, lam, fields, shaped, sampled,
                         limits, observer_parts[1], options if predictive else None)
    return write_controller(directory, prefix, header, source)


def _step_body(step, prefix: str, upper: str, has_parameters: bool, controller: str,
               options: dict, constant: bool = False) -> list[str]:
    """The lines of ``<prefix>_controller_step``: the demand of the feedback law, then
    u[k] by the compensator, the shaped search (with ``constant``, on the filter's model
    at its estimate ``c->estimate[n]``), the sampled law's step or the predictive plan,
    the status counts and the history's shift."""
    n, m = step.n, step.m
    shaped, sampled = controller == "shaped", controller == "sampled"
    predictive = controller == "predictive"
    P = "&c->parameters" if has_parameters else "0"
    demand = " + ".join(f"c->gains[{i}] * (ref[{i}] - y[{i}])" for i in range(n))
    body = ["    const double dt = c->dt;",
            "    const double previous = c->history[0];   /* u[k-1] */",
            f"    double y[{n}], u = previous;",
            "    const double limits[3] = {c->u_min, c->u_max, c->du_max};   /* the actuator */",
            f"    {prefix}_outputs(x, c->history, dt, {P}, y);",
            f"    const double v = ref[{n}] + {demand};"]
    if shaped:
        places, degree = max(step.degree, 1), step.degree
        arguments = ", ".join(a for a in (spelled("x", n), spelled("c->history", m)) if a)
        estimate = f", c->estimate[{n}]" if constant else ""
        body += ["    {   /* the search; where every candidate fails, the plain law's step */",
                 f"        double found[{places}], ranked[{places}], coeff[{degree + 1}], "
                 f"cand[{places}], r_[3];",
                 f"        {prefix}_shaped_step({arguments}, v, previous, dt, ref, c->gains, "
                 f"limits, c->lead, found, ranked, coeff, cand{estimate}, {P}, r_);",
                 "        u = r_[0];",
                 "        c->lead = r_[2];",
                 f"        c->status = r_[1] < 0.5 ? {upper}_OK : r_[1] < 1.5 ? {upper}_DEGRADED "
                 f": {upper}_SINGULAR;",
                 "    }"]
    elif predictive:
        places, degree = max(step.degree, 1), step.degree
        arguments = ", ".join(a for a in (spelled("x", n), spelled("c->history", m)) if a)
        arrays = ", ".join(f"c->{name}" for name in PLAN_ARRAYS)
        body += ["    {   /* the plan; where no plan keeps the domain, the plain law's step */",
                 f"        double found[{places}], ranked[{places}], coeff[{degree + 1}], r_[2];",
                 f"        {prefix}_plan_step({arguments}, v, previous, dt, ref, c->gains, "
                 f"found, ranked, coeff, limits, {arrays}, c->sample == 0, {P}, r_);",
                 "        u = r_[0];",
                 "        if (c->sample < 1000000000) c->sample += 1;   /* (0: the first) */",
                 f"        c->status = r_[1] < 0.5 ? {upper}_OK : r_[1] < 1.5 ? {upper}_DEGRADED "
                 f": {upper}_SINGULAR;",
                 "    }"]
    elif sampled:
        places, degree, older = max(step.degree, 1), step.degree, options["order"] - 1 if m else 0
        arguments = ", ".join(a for a in (spelled("x", n), spelled("c->history", m),
                                          spelled("c->past", older)) if a)
        body += ["    {   /* the sampled equation, from the compensator's root */",
                 f"        double found[{places}], ranked[{places}], coeff[{degree + 1}], r_[3];",
                 f"        {prefix}_sampled_step({arguments}, v, previous, dt, ref, c->beta, "
                 f"found, ranked, coeff, limits, {P}, r_);",
                 "        u = r_[0];",
                 f"        c->status = r_[1] < 0.5 ? {upper}_OK : r_[1] < 1.5 ? {upper}_DEGRADED "
                 f": {upper}_SINGULAR;",
                 f"        if (c->status != {upper}_SINGULAR) c->beta = r_[2];",
                 "    }"]
        if m:
            shift = "".join(f"c->past[{i}] = c->past[{i - 1}]; " for i in range(OLDER - 1, 0, -1))
            body.append(f"    if (c->status != {upper}_SINGULAR) {{ {shift}c->past[0] = "
                        f"c->history[{m - 1}]; }}")
    else:
        body.append(f"    c->status = {prefix}_step_input(x, c->history, v, previous, dt, limits, "
                    f"{P}, &u);")
    body += [f"    if (c->status == {upper}_SINGULAR) {{ c->singular_steps += 1; "
             "return previous; }",
             f"    if (c->status == {upper}_DEGRADED) c->degraded_steps += 1;",
             "    /* the actuator's limits: the history holds the applied input */",
             f"    u = {prefix}_actuator(u, previous, c->u_min, c->u_max, c->du_max, dt, {P});"]
    if m > 1:
        body.append(f"    for (int i = {m - 1}; i > 0; --i) c->history[i] = c->history[i - 1];")
    body.append("    c->history[0] = u;")
    body.append("    return u;")
    return body


def _functions_c(step, fields, prefix: str, upper: str, law: str | None = None,
                 options: dict | None = None, estimated: str | None = None,
                 observer: str = "", constant: bool = False) -> str:
    """The static C functions of the step.

    ``<prefix>_outputs`` (Phi_0..Phi_{n-1} from the state and the input history); the
    step program's pieces (:mod:`flatinput.program`), named ``<prefix>_<name>``:
    the predictions where the law predicts (:func:`~.c_pieces.prediction_c`), the
    compensator (:func:`~.c_pieces.compensator_c`), ``observer`` (the observer's
    functions, printed) and, for ``law`` "shaped", "sampled" or "predictive", its step
    (:func:`~.c_pieces.search_c`, with ``options``; ``constant``: the shaped search
    predicts on the filter's model); else ``<prefix>_step_input``, the compensator's
    step as the step function takes it (``<NAME>_OK``, ``_DEGRADED`` or
    ``_SINGULAR``).  Each takes
    the model parameters ``p`` (``struct <prefix>_parameters``, or nothing to read
    without parameters).  With ``estimated`` (an observer predicts the state) the
    predictions include the right-hand side and RK4 whatever the law (and, for the
    high-gain observer, det Q and the margins).
    """
    n, m, fn, degree, options = step.n, step.m, step.functions, step.degree, options or {}
    p = f"const struct {prefix}_parameters *p" if fields else "const void *p"
    P = {**{sp.Symbol(f"x_{i}"): sp.Symbol(f"x[{i}]") for i in range(n)},
         **{sp.Symbol(f"h_{i}"): sp.Symbol(f"h[{i}]") for i in range(m)},
         **{sp.Symbol(f"lw_{j}"): sp.Symbol(f"lw[{j}]") for j in range(m)},
         **{sp.Symbol(f"p_{i}"): sp.Symbol(f"p->{f}") for i, f in enumerate(fields)},
         sp.Symbol("u0"): sp.Symbol("previous"), sp.Symbol("u"): sp.Symbol("u")}
    parts = ["", "/* Phi_0..Phi_{n-1}: the output derivatives from x and the input history. */",
             f"static void {prefix}_outputs(const double *x, const double *h, double dt, {p}, "
             "double *y)",
             "{", "    (void)x; (void)h; (void)dt; (void)p;"]
    if m:
        parts += [f"    double lw[{m}];", *_block(fn["lower_derivatives"][1], P,
                                                  [f"lw[{j}]" for j in range(m)])]
    parts += [*_block(fn["phi_lower"][1], P, [f"y[{i}]" for i in range(n)]), "}"]
    # the lookahead choice needs two roots: a rule or a linear equation has one
    lookahead = (step.root_choice == "lookahead" and step.solution == "polynomial"
                 and degree == 2)
    if lookahead or law or estimated:
        ahead = (None if not law or constant else     # (constant: the search's own)
                 sampled_prediction(n, options["substeps"]) if law == "sampled" else
                 advance(n, options["substeps"],
                         "advance_plan" if law == "predictive" else "advance"))
        parts.append(prediction_c(step, fields, prefix, p, lookahead, ahead,
                                   margins=lookahead or law in ("shaped", "predictive")
                                   or estimated == "highgain",
                                   least=law != "predictive" or estimated == "highgain"))
    parts.append("/* The actuator (the step program's). */\n"
                 + c_source([actuator()], prefix=prefix,
                            context=(p, "p")))
    parts += [compensator_c(step, fields, prefix, p), observer]
    places, X, H = max(degree, 1), spelled("x", n), spelled("h", m)
    arguments = ", ".join(a for a in (X, H) if a)
    if not law:      # (the law's step calls the compensator itself)
        parts.append(f"""/* The compensator's step for demand v: {upper}_OK, _DEGRADED or _SINGULAR. */
static int {prefix}_step_input(const double *x, const double *h, double v, double previous,
                       double dt, const double *limits, {p}, double *u)
{{
    double found[{places}], ranked[{places}], coeff[{degree + 1}], r_[2];
    (void)h;
    {prefix}_compensate({arguments}, v, previous, dt, found, ranked, coeff, limits, p, r_);
    *u = r_[0];
    return r_[1] < 0.5 ? {upper}_OK : r_[1] < 1.5 ? {upper}_DEGRADED : {upper}_SINGULAR;
}}""")
    else:
        parts.append(search_c(step, fields, prefix, p, law, options, constant))
    return "\n".join(parts) + "\n"
