"""The design as a self-contained HTML page: the derivation in MathML (no network
needed) and, optionally, a run's figure."""

from __future__ import annotations

import sympy as sp

from .calculus import is_small
from .forms import Note
from .report import LATEX_BUDGET, reporting, sections

__all__ = ["design_to_html", "design_to_html_fragment"]


def _mathml(value) -> str:
    if isinstance(value, Note):       # text as text, its mathematics as MathML
        return "".join(_mathml(part) if isinstance(part, (str, sp.Basic)) else
                       f"<span>{_html_escape(part[0])}</span>" for part in value.parts)
    if isinstance(value, str):
        return f"<span>{_html_escape(value)}</span>"
    if not is_small(value if not isinstance(value, sp.MatrixBase) else sp.Add(*value),
                    LATEX_BUDGET):
        return "<span>(a large expression; see the JSON output)</span>"
    if isinstance(value, sp.Eq):
        return _mathml(value.lhs) + " = " + _mathml(value.rhs)
    from sympy.printing.mathml import mathml
    return f'<math display="inline">{mathml(value, printer="presentation")}</math>'


def _html_escape(text: str) -> str:
    import html
    return html.escape(text)


@reporting
def design_to_html(d, run=None) -> str:
    """A self-contained page: the derivation (MathML, no network needed) and a run.

    Parameters
    ----------
    d : FlatInputDesign
    run : SimulationResult, optional
        The run whose figure the page shows (none without it);
        :func:`flatinput.engines.simulation.default_run` is the representative run that
        ``flatinput design --format html`` shows.
    """
    import base64
    import io

    body = _derivation(d)
    if run is None:
        return _page(d, body)
    from ..results.plotting import plot_run   # matplotlib (headless) only when a figure is drawn
    buffer = io.BytesIO()
    figure = plot_run(run, title=f"default run ({run.settings['reference']}): {run.status}")
    figure.savefig(buffer, format="png", dpi=100)
    import matplotlib.pyplot as plt
    plt.close(figure)
    image = base64.b64encode(buffer.getvalue()).decode()
    when = "" if run.status_time is None else f" at t = {run.status_time:.3g}"
    body += ["<h2>Default run</h2>",
             f"<p>Status {_html_escape(run.status)}{when}: {_html_escape(run.message)}; "
             f"max |y* - y| = {run.metrics['max_error']:.3g}, "
             f"final error {run.metrics['final_error']:.3g}.</p>",
             f'<p><img alt="default run" src="data:image/png;base64,{image}"></p>']
    return _page(d, body)


def design_to_html_fragment(d) -> str:
    """The derivation of :func:`design_to_html` as one ``<div>``, for a notebook's
    output (``FlatInputDesign._repr_html_``): MathML, which browsers render without
    MathJax."""
    return f"<div>{''.join(_derivation(d))}</div>"


def _derivation(d) -> list:
    """The page's title, sizes and sections, as HTML pieces."""
    body = [f"<h1>Flat-input design: {_html_escape(d.system.name)}</h1>",
            f"<p>n = {d.n}, relative degree r = {d.relative_degree}, m = {d.m}</p>"]
    for title, rows in sections(d):
        body.append(f"<h2>{_html_escape(title)}</h2><table>")
        for label, value in rows:
            body.append(f"<tr><td>{_html_escape(label)}</td><td>{_mathml(value)}</td></tr>")
        body.append("</table>")
    return body


def _page(d, body: list) -> str:
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto}td{padding:.2em .6em;"
             "vertical-align:top}img{max-width:100%}"
             # fonts with an OpenType MATH table, so that brackets and roots stretch
             # (and larger: their glyphs are smaller than the sans-serif text's at one size)
             "math{font-family:'Latin Modern Math','STIX Two Math','STIX Math','Cambria Math',"
             "'DejaVu Math TeX Gyre',math;font-size:1.2em}")
    return ("<!doctype html><html><head><meta charset='utf-8'>"
            f"<title>{_html_escape(d.system.name)}</title><style>{style}</style></head>"
            f"<body>{''.join(body)}</body></html>\n")
