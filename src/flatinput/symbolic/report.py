"""Printing a :class:`~flatinput.symbolic.design.FlatInputDesign`: JSON, text, Markdown, LaTeX
(HTML: :mod:`flatinput.symbolic.report_html`).

The JSON form (:func:`design_to_dict`) is a stable interface read by other
tools: every expression is a SymPy-parseable string in the model's names plus
``y_k``, ``u_k`` and ``u_f``.  The readable forms follow the order of the
seed paper's derivation.
"""

from __future__ import annotations

import json
import re
from contextvars import ContextVar
from functools import lru_cache, wraps

import sympy as sp

from .forms import Note, latex_text
from .printers import latex
from .calculus import is_small
from .latex_layout import TEXT_LINE, broken, matrix_rows, wide_matrix

__all__ = ["design_to_dict", "design_to_json", "design_to_text", "design_to_markdown",
           "design_to_latex", "expr_str", "markdown_escape", "reporting", "sections",
           "FORMAT_VERSION", "LATEX_BUDGET"]

#: Version of the JSON layout; bumped on any incompatible change.
FORMAT_VERSION = 1

_PRINT_BUDGET = 3000  # nodes; larger expressions are printed without sorting terms
LATEX_BUDGET = 1500  # nodes; larger expressions are not typeset


#: Inside a report of a design: its ``engine_forms`` (id -> (SymPy expr, engine form)).
_ENGINE_FORMS: ContextVar[dict] = ContextVar("engine_forms", default={})


def reporting(function):
    """Run a ``design_to_*`` function with the design's engine forms at hand."""
    @wraps(function)
    def wrapper(d, *args, **kwargs):
        d.require_flat_input("the design report")
        token = _ENGINE_FORMS.set(d.engine_forms)
        try:
            return function(d, *args, **kwargs)
        finally:
            _ENGINE_FORMS.reset(token)
    return wrapper


def expr_str(expr) -> str:
    """A SymPy-parseable string of ``expr``.

    Small expressions use :func:`sympy.sstr`.  Huge ones (the six-state model's
    high derivatives run to megabytes) are printed by SymEngine, fifty times
    faster and equally parseable by :func:`sympy.sympify`; inside a report,
    straight from the form the design computed them in.
    """
    form = _ENGINE_FORMS.get().get(id(expr))
    if form is not None and form[0] is expr:
        return str(form[1])
    return _sympy_str(expr)


@lru_cache(maxsize=256)
def _sympy_str(expr) -> str:
    """expr_str without engine forms; cached, since alpha = det Q and the same rows
    appear in several sections."""
    if is_small(expr, _PRINT_BUDGET):
        return sp.sstr(expr)
    try:
        import symengine
        return str(symengine.sympify(expr))
    except (ImportError, RuntimeError, TypeError):  # pragma: no cover - fallback printer
        return sp.sstr(expr, order="none")


def _list(exprs) -> list[str] | None:
    return None if exprs is None else [expr_str(e) for e in exprs]


@reporting
def design_to_dict(d) -> dict:
    """The stable JSON-ready description of a design.

    Keys: ``name``, ``states``, ``input``, ``output``, ``parameters``, ``n``,
    ``relative_degree``, ``m``, ``observability_map``, ``observability_matrix``,
    ``observability_det``, ``alpha``, ``flat_input_vector_field``, ``ocf_map``,
    ``io_flat`` (``q``, ``p_f``), ``output_derivatives``, ``io_original``
    (``q``, ``p``, or null), ``compensator``, ``psi_uf``, ``psi_x``,
    ``relative_degree_singular_set``, ``operating_input``, ``internal_dynamics``
    (see :meth:`~flatinput.symbolic.internal.InternalDynamics.to_dict`, null when m = 0),
    and further keys that explain missing parts (``reasons``, ``notes``).
    """
    system = d.system
    flat, original = d.io_flat, d.io_original
    singular = d.relative_degree_singular_set
    zero_set = d.observability_zero_set
    return {
        "format_version": FORMAT_VERSION,
        "name": system.name,
        "identifier": system.identifier,
        "states": [s.name for s in system.states],
        "input": system.input.name,
        "output": expr_str(system.output),
        "parameters": {s.name: v for s, v in system.parameters.items()},
        "operating_input": system.operating_value,
        "domain": [expr_str(r) for r in system.domain],
        "n": d.n,
        "relative_degree": d.relative_degree,
        "m": d.m,
        "observability_map": _list(d.observability_map),
        "observability_matrix": [_list(row) for row in d.observability_matrix.tolist()],
        "observability_det": expr_str(d.observability_det),
        "observability_zero_set": {"description": zero_set.description,
                                   "on_domain": zero_set.on_domain},
        "observability_condition_sampled": d.observability_condition_sampled,
        "alpha": expr_str(d.alpha),
        "alpha_is_default": d.alpha_is_default,
        "flat_input_vector_field": _list(d.flat_input_vector_field),
        "ocf_map": _list(d.ocf_map),
        "ocf_inverse_is_numeric": d.ocf_inverse_is_numeric,
        "io_flat": None if flat is None else {"q": expr_str(flat.q), "p_f": expr_str(flat.p_f)},
        "output_derivatives": _list(d.output_derivatives),
        "io_original": (None if original is None
                        else {"q": expr_str(original.q), "p": expr_str(original.p)}),
        "compensator": None if d.compensator is None else expr_str(d.compensator),
        "psi_uf": None if d.psi_uf is None else expr_str(d.psi_uf),
        "psi_x": _list(d.psi_x),
        "relative_degree_singular_set": {"expression": expr_str(singular.expression),
                                         "factors": _list(singular.factors),
                                         "description": singular.description,
                                         "on_domain": singular.on_domain},
        "reasons": {"ocf_inverse": d.ocf_inverse_reason, "io_original": d.io_original_reason},
        "internal_dynamics": (None if d.m == 0 else d.internal_dynamics().to_dict()),
        "notes": list(dict.fromkeys(d.notes)),
    }


def design_to_json(d, indent: int | None = 2) -> str:
    """:func:`design_to_dict` as JSON text."""
    return json.dumps(design_to_dict(d), indent=indent)


def sections(d):
    """The derivation as (title, [(label, expression or text)]) in the paper's order."""
    system = d.system
    flat, original = d.io_flat, d.io_original
    n = d.n
    yield "Model", [
        *[(f"d{x}/dt", f) for x, f in zip(system.states, system.dynamics)],
        ("y", system.output),
        *([("domain", sp.And(*system.domain, evaluate=False))] if system.domain else []),
        *([("parameters", ", ".join(f"{k} = {v:g}" for k, v in system.parameters.items()))]
          if system.parameters else []),
        *([("u_op", f"{system.operating_value:g}"),
           ("", "operating input: the drift is f(x, u_op) and the compensator is expanded "
                "around u_op")] if system.operating_value != 0 else []),
    ]
    yield f"1. Observability of the drift f(x, {system.operating_value:g})", [
        *[(f"L_f0^{k} h", e) for k, e in enumerate(d.observability_map)],
        ("Q", d.observability_matrix),
        ("det Q", d.observability_det),
        ("", d.observability_zero_set.description),
    ]
    yield "2. Flat input", [
        ("alpha", d.alpha),
        ("gamma", d.flat_input_vector_field),
        *[(f"d{x}/dt", f) for x, f in zip(system.states, d.flat_input_system.dynamics)],
    ]
    yield "3. Observer canonical form and flat I/O representation", [
        *[(f"xi_{k + 1}", e) for k, e in enumerate(d.ocf_map)],
        *([(f"{x}", e) for x, e in zip(system.states, d.ocf_inverse)] if d.ocf_inverse
          else [("phi^-1", f"numeric only: {d.ocf_inverse_reason}")]),
        *([(f"y_{n}", flat.q + flat.p_f * sp.Symbol("u_f")),
           ("q", flat.q), ("p_f", flat.p_f)] if flat else []),
    ]
    yield "4. Output derivatives of the real system", [
        *[(f"y_{k}", e) for k, e in enumerate(d.output_derivatives)],
        ("", f"relative degree r = {d.relative_degree}, m = n - r = {d.m}"),
        ("", d.relative_degree_singular_set.description),
    ]
    io = ([(f"y_{n}", original.q + original.p), ("p", original.p),
           ("compensator", d.compensator)] if original
          else [("", f"no closed form: {d.io_original_reason}")])
    yield "5. Original I/O representation and the dynamic compensator", io
    yield "6. Differential parameterisation", (
        [("u_f", d.psi_uf), *[(f"xbar_{x}", e) for x, e in zip(system.states, d.psi_x)]]
        if d.psi_uf is not None else [("", "needs the closed-form flat I/O representation")])
    yield "7. Internal dynamics where the output is held", _internal_rows(d)
    if d.notes:
        yield "Notes", [("", note) for note in dict.fromkeys(d.notes)]


def _internal_rows(d) -> list:
    """Section 7 as text rows: the branches at the default held outputs."""
    if d.m == 0:
        return [("", "none: r = n, the output is flat")]
    return [("", line) for line in d.internal_dynamics().summary()]


def _plain(value) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, sp.MatrixBase):
        return "[" + "; ".join(", ".join(expr_str(e) for e in row)
                               for row in value.tolist()) + "]"
    if isinstance(value, sp.Eq):
        return f"{expr_str(value.lhs)} = {expr_str(value.rhs)}"
    if isinstance(value, sp.And):
        return ", ".join(expr_str(arg) for arg in value.args)
    return expr_str(value)


@reporting
def design_to_text(d) -> str:
    """Plain-text derivation, one ``label = expression`` per line."""
    lines = [f"Flat-input design: {d.system.name} (n = {d.n}, r = {d.relative_degree}, "
             f"m = {d.m})"]
    for title, rows in sections(d):
        lines += ["", title]
        for label, value in rows:
            lines.append(f"  {label} = {_plain(value)}" if label else f"  {_plain(value)}")
    return "\n".join(lines) + "\n"


_LATEX_LABELS = {"alpha": r"\alpha", "domain": r"\text{domain}", "parameters": r"\text{parameters}", "gamma": r"\gamma", "det Q": r"\det Q",
                 "p_f": "p_f", "u_f": "u_f", "phi^-1": r"\phi^{-1}", "compensator": ""}


def _accented(accent: str, name: str) -> str:
    """``accent`` over a state's name, its subscript outside: ``\\dot{x}_{1}``, not
    ``\\dot{x_{1}}``."""
    base, _, subscript = latex(sp.Symbol(name)).partition("_")
    return rf"{accent}{{{base}}}" + (f"_{subscript}" if subscript else "")


def _latex_label(label: str) -> str:
    if label in _LATEX_LABELS:
        return _LATEX_LABELS[label]
    if label.startswith("L_f0^"):
        return rf"L_{{f_0}}^{{{label[5:].split()[0]}}} h"
    if label.startswith("d") and label.endswith("/dt"):
        return _accented(r"\dot", label[1:-3])
    if label.startswith("xbar_"):
        return _accented(r"\bar", label[5:])
    return latex(sp.Symbol(label)) if label.replace("_", "").isalnum() else label


def _latex_value(value, wrap: bool = False) -> str:
    r"""``value`` for math mode; with ``wrap``, a sentence longer than a line as a
    paragraph (``\parbox``, where LaTeX wraps it; MathJax has none)."""
    if wrap and isinstance(value, str) and len(value) > TEXT_LINE:
        inline = value.latex(inline=True) if isinstance(value, Note) else latex_text(value)
        return rf"\parbox[t]{{0.75\linewidth}}{{\raggedright {inline}}}"
    if isinstance(value, Note):
        return value.latex()
    if isinstance(value, str):
        return rf"\text{{{latex_text(value)}}}"
    if not is_small(value if not isinstance(value, sp.MatrixBase) else sp.Add(*value),
                    LATEX_BUDGET):
        return r"\text{(a large expression; see the JSON output)}"
    if isinstance(value, sp.Eq):
        return f"{broken(value.lhs)} = {broken(value.rhs)}"
    return broken(value) if isinstance(value, sp.Expr) else latex(value)


@reporting
def design_to_latex(d, notebook: bool = False, standalone: bool = False) -> str:
    """LaTeX of the derivation: a fragment (``align*`` blocks under ``\\subsection*``,
    for ``\\input`` into a paper that loads amsmath), or with ``standalone=True`` a
    complete document (article, amsmath, amssymb).

    With ``notebook=True`` the result is a single display for Jupyter.
    """
    blocks, prose = [], {}
    for title, rows in sections(d):
        lines = []
        for label, value in rows:
            label_tex = _latex_label(label) if label else ""
            if label_tex and wide_matrix(value, LATEX_BUDGET):
                lines += matrix_rows(label_tex, value)
                continue
            rendered = _latex_value(value, wrap=not notebook)
            lines.append(f"{label_tex} &= {rendered}" if label_tex else f"& {rendered}")
        blocks.append((title, " \\\\\n".join(lines)))
        if all(not label and isinstance(value, str) for label, value in rows):
            # sentences (notes, the internal dynamics) go in a list, where lines wrap
            prose[title] = [value.latex(inline=True) if isinstance(value, Note) else
                            latex_text(value) for _, value in rows]
    if notebook:
        inner = " \\\\\n".join(rf"&\textbf{{{latex_text(t)}}} \\" + "\n" + b for t, b in blocks)
        return "$$\\begin{aligned}\n" + inner + "\n\\end{aligned}$$"
    out = [f"% flatinput design of {d.system.name}"]     # one line: see system.one_line
    if standalone:
        out += [r"\documentclass{article}", r"\usepackage{amsmath,amssymb}",
                r"\usepackage[margin=2cm]{geometry}", r"\allowdisplaybreaks",
                r"\sloppy", r"\begin{document}",     # (\sloppy: a long title breaks too)
                rf"\section*{{Flat-input design: {latex_text(d.system.name)}}}"]
    else:
        out.append("% a fragment: \\input it where amsmath is loaded (or use --standalone)")
    for title, body in blocks:
        out.append(rf"\subsection*{{{latex_text(title)}}}")
        if title in prose:
            out += [r"\begin{itemize}", *(rf"\item {item}" for item in prose[title]),
                    r"\end{itemize}"]
        else:
            out += [r"\begin{align*}", body, r"\end{align*}"]
    if standalone:
        out.append(r"\end{document}")
    return "\n".join(out) + "\n"


@reporting
def design_to_markdown(d) -> str:
    """Markdown with LaTeX math (``$$ ... $$``), for notebooks and issue trackers."""
    out = [f"# Flat-input design: {markdown_escape(d.system.name)}", "",
           f"n = {d.n}, relative degree r = {d.relative_degree}, m = {d.m}"]
    for title, rows in sections(d):
        out += ["", f"## {title}", ""]
        for label, value in rows:
            if isinstance(value, str):
                out.append(f"- {label + ': ' if label else ''}{value}")
            else:
                label_tex = _latex_label(label)
                out.append(f"$$ {label_tex} = {_latex_value(value)} $$")
    return "\n".join(out) + "\n"


def markdown_escape(text: str) -> str:
    r"""Text that Markdown shows as written: no raw HTML, no emphasis, links or code.

    Examples
    --------
    >>> print(markdown_escape("<b>*x*</b> $y$"))
    &lt;b&gt;\*x\*&lt;/b&gt; \$y\$
    """
    import html
    return re.sub(r"([\\`*_{}\[\]()#+\-.!|~$])", r"\\\1", html.escape(text))
