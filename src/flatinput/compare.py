"""Several controllers over the same scenarios: tables, region maps, a report."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import ModelError
from .files import atomic_text, atomic_write
from .laws import CONTROLLERS
from .loop import STATUSES
from .sweep import sweep

__all__ = ["compare", "parse_controller", "DEFAULT_CONTROLLERS", "summarise"]

#: Controllers compared by default: the flat-input design with four compensators
#: and the four baselines.
DEFAULT_CONTROLLERS = ("feedback:paper", "feedback:exact", "feedback:lookahead",
                       "feedback:implicit_lookahead", "static", "switched", "approximate",
                       "linear")


def parse_controller(spec: str) -> dict:
    """``"feedback:exact"`` -> {"controller": "feedback", "compensator": "exact"}."""
    name, _, compensator = spec.partition(":")
    if name not in CONTROLLERS:
        raise ModelError(f"unknown controller {name!r} (choose from {', '.join(CONTROLLERS)})",
                         field="controllers", expression=spec)
    options = {"controller": name}
    if compensator:
        options["compensator"] = compensator
    return options


def summarise(table: dict, tolerance: float | None) -> dict:
    """Success count, status counts and final-error percentiles of one sweep table."""
    status = table["status"]
    ok = status == "ok"
    success = ok & (table["final_error"] < tolerance) if tolerance is not None else ok
    errors = table["final_error"][ok]
    percentiles = (dict(zip(("p50", "p90", "max"),
                            map(float, np.percentile(errors, [50, 90, 100]))))
                   if len(errors) else {"p50": None, "p90": None, "max": None})
    return {"scenarios": int(len(status)), "success": int(success.sum()),
            "statuses": {s: int((status == s).sum()) for s in STATUSES},
            "final_error": percentiles,
            "median_max_abs_u": float(np.median(table["max_abs_u"])) if len(status) else None}


def compare(design, reference: str, x0: Sequence, out: str | Path,
            controllers: Sequence[str] = DEFAULT_CONTROLLERS, tolerance: float | None = 1e-2,
            title: str = "", **sweep_options) -> dict:
    """Run each controller over the same scenarios and write a report to ``out``.

    Parameters
    ----------
    design : FlatInputDesign
    reference, x0
        As :func:`flatinput.sweep.sweep` (expressions in the swept names).
    out : str or Path
        Folder for ``<controller>.csv``, ``status_map.png``, ``error_map.png``,
        ``summary.json``, ``report.md`` and ``report.html``.
    controllers : sequence of str
        Specs like ``"feedback:exact"`` or ``"switched"``.
    tolerance : float or None
        A run succeeds if it ends ``ok`` with final error below this (None: ``ok`` only).
    **sweep_options
        Scenario axes (``values``, ``grid``, ``random``, ...) and loop options.

    Returns
    -------
    dict
        Label -> summary (see :func:`summarise`).
    """

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables, summaries = {}, {}
    for spec in controllers:
        options = {**sweep_options, **parse_controller(spec)}
        label = spec.replace(":", "-")
        tables[spec] = sweep(design, reference, x0, out=out / f"{label}.csv", **options)
        summaries[spec] = summarise(tables[spec], tolerance)
    axes = [k for k in (sweep_options.get("grid") or {})] + \
        [k for k in (sweep_options.get("values") or {})]
    figures = []
    if len(axes) >= 2:
        from .plotting import plot_region_maps   # matplotlib only when maps are drawn
        x, y = axes[1], axes[0]
        for value, name in (("status", "status_map.png"), ("final_error", "error_map.png")):
            atomic_write(out / name, lambda p, v=value: plot_region_maps(
                tables, x, y, v, p, title=f"{title} {v}".strip(),
                tolerance=tolerance if v == "status" else None))
            figures.append(name)
    atomic_text(out / "summary.json", json.dumps(summaries, indent=2))
    markdown = _markdown(summaries, title, reference, x0, sweep_options, tolerance, figures)
    atomic_text(out / "report.md", markdown)
    atomic_text(out / "report.html", _html(markdown, out, figures))
    return summaries


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.3g}"


def _markdown(summaries, title, reference, x0, options, tolerance, figures) -> str:
    lines = [f"# {title or 'Controller comparison'}", "",
             f"Reference y* = `{reference}`, x(0) = `({', '.join(map(str, x0))})`; "
             f"success: status ok" + (f" and final error < {tolerance:g}" if tolerance else "") + ".",
             "", "| controller | success | ok | left domain | singular | diverged | "
             "final error p50 | p90 | max | median max abs u |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for spec, s in summaries.items():
        st, fe = s["statuses"], s["final_error"]
        lines.append(f"| {spec} | {s['success']}/{s['scenarios']} | {st['ok']} | "
                     f"{st['left_domain']} | {st['singular']} | {st['diverged']} | "
                     f"{_fmt(fe['p50'])} | {_fmt(fe['p90'])} | {_fmt(fe['max'])} | "
                     f"{_fmt(s['median_max_abs_u'])} |")
    settings = {k: v for k, v in options.items() if k not in ("values", "grid", "random")}
    axes = {k: options.get(k) for k in ("values", "grid", "random") if options.get(k)}
    lines += ["", f"Scenarios: `{json.dumps(axes, default=str)}`; "
                  f"loop: `{json.dumps(settings, default=str)}`.", ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _html(markdown: str, folder: Path, figures) -> str:
    """A self-contained page: the Markdown table as HTML, figures inlined."""
    body, table = [], []
    for line in markdown.splitlines():
        if line.startswith("|"):
            if set(line) <= {"|", "-"}:
                continue
            cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
            tag = "th" if not table else "td"
            table.append("<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>")
            continue
        if table:
            body.append("<table>" + "".join(table) + "</table>")
            table = []
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("!["):
            name = line[line.index("(") + 1:-1]
            data = base64.b64encode((folder / name).read_bytes()).decode()
            body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"></p>')
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    if table:
        body.append("<table>" + "".join(table) + "</table>")
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:"
             "collapse}td,th{border:1px solid #999;padding:.2em .5em;text-align:right}"
             "img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><style>{style}</style>"
            f"<title>flatinput comparison</title></head><body>{''.join(body)}</body></html>\n")
