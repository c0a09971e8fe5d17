"""Several controllers over the same scenarios: tables, region maps, a report."""

from __future__ import annotations

import base64
import html
import json
import re
import sys
import time
from functools import partial
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import OptionError
from ..support.files import atomic_text, atomic_write, json_text
from ..laws.registry import (COMPENSATORS, CONTROLLERS, DEFAULT_COMPENSATOR, DEFAULT_CONTROLLER,
                              default_controller)
from ..program.loop import STATUSES, resolve_gains
from ..symbolic.design import FlatInputDesign
from ..symbolic.report import markdown_escape
from ..laws.spec import as_tolerance
from ..sweeps.runner import sweep
from ..sweeps.scenarios import expand_scenarios
from ..model.expressions import one_line

__all__ = ["compare", "parse_controller", "DEFAULT_CONTROLLERS", "default_set", "summarise",
           "step_time_text"]

#: Controllers compared by default: the flat-input design with four compensators
#: and the four baselines (on a design, :func:`default_set`: those that apply, and
#: first the design's default law where it is another).
DEFAULT_CONTROLLERS = ("feedback:paper", "feedback:exact", "feedback:lookahead",
                       "feedback:implicit_lookahead", "static", "switched", "approximate",
                       "linear")


def default_set(design, controllers, gains=None, poles=None) -> list[str]:
    """``controllers``; where they are :data:`DEFAULT_CONTROLLERS`, those of them whose
    compensator is written for the design's m (``paper``: m = 1), and first the law a run
    that names none runs on ``design`` where it is not among them
    (:func:`~flatinput.laws.registry.default_controller`: ``sampled`` on a regular
    plant), so that the default comparison runs and shows the default law."""
    controllers = list(controllers)
    if tuple(controllers) != DEFAULT_CONTROLLERS or not isinstance(design, FlatInputDesign) \
            or design.flat_input_problem:
        return controllers
    def written_for_m(spec: str) -> bool:
        orders = COMPENSATORS[parse_controller(spec).get("compensator",
                                                         DEFAULT_COMPENSATOR)].orders
        return orders is None or design.m in orders
    controllers = [spec for spec in controllers if written_for_m(spec)]
    law = default_controller(design, resolve_gains(design.n, gains, poles))
    names = {parse_controller(spec)["controller"] for spec in controllers}
    return controllers if law in names else [law, *controllers]


def parse_controller(spec: str) -> dict:
    """``"feedback:exact"`` -> {"controller": "feedback", "compensator": "exact"}."""
    name, _, compensator = spec.partition(":")
    if name not in CONTROLLERS and name != DEFAULT_CONTROLLER:
        raise OptionError(f"unknown controller {name!r} (choose from {DEFAULT_CONTROLLER}, "
                          f"{', '.join(CONTROLLERS)})",
                         field="controllers", expression=spec)
    options = {"controller": name}
    if compensator:
        options["compensator"] = compensator
    return options


def summarise(table: dict) -> dict:
    """Tracked count, status counts and error percentiles of one sweep table.

    ``tracked`` counts the runs that tracked (see :class:`~flatinput.results.metrics.Tolerance`);
    ``ok_not_tracked`` those that stayed in the domain without tracking, which no
    count of successes includes.
    """
    status = table["status"]
    ok = status == "ok"
    tracked = np.asarray(table["tracked"], dtype=bool)

    def percentiles(values):
        values = values[np.isfinite(values)]
        return (dict(zip(("p50", "p90", "max"), map(float, np.percentile(values, [50, 90, 100]))))
                if len(values) else {"p50": None, "p90": None, "max": None})

    return {"scenarios": int(len(status)), "tracked": int(tracked.sum()),
            "ok_not_tracked": int((ok & ~tracked).sum()),
            "statuses": {s: int((status == s).sum()) for s in STATUSES},
            "final_error": percentiles(table["final_error"][ok]),
            "rms_error_settled": percentiles(table["rms_error_settled"][ok]),
            "median_max_abs_u": float(np.median(table["max_abs_u"])) if len(status) else None,
            **_timing(table)}


def _timing(table: dict) -> dict:
    """Controller step times of a table the Python engine wrote (else nothing)."""
    if "step_time_median" not in table or not len(table["status"]):
        return {}
    return {"step_time": {"median": float(np.nanmedian(table["step_time_median"])),
                          "max": float(np.nanmax(table["step_time_max"]))},
            "solver_failures": int(np.nansum(table["solver_failures"])),
            "step_overruns": int(np.nansum(table["step_overruns"]))}


#: Options that choose scenarios (a timing run replaces them by the first scenario).
_SCENARIO_OPTIONS = ("values", "grid", "random", "samples", "seed")


def _timed(design, reference, x0, tolerance, options) -> dict:
    """The step times of a controller whose sweep ran on an engine that does not time
    steps: its first scenario once more, through the reference simulator."""
    first = _first_scenario(options)
    skip = (*_SCENARIO_OPTIONS, "engine", "jobs", "scheduler", "chunk_size", "out", "resume")
    loop = {k: v for k, v in options.items() if k not in skip}
    again = sweep(design, reference, x0, values=first or None, engine="python",
                  tolerance=tolerance, progress=False, jobs=1, **loop)
    return _timing(again)


def _label(spec: str) -> str:
    """The file name of a controller's rows: ``feedback:exact`` -> ``feedback-exact``."""
    return spec.replace(":", "-")


def _first_scenario(options, expanded: tuple | None = None) -> dict:
    """``values`` holding the sweep's first scenario alone (of its ``expanded`` scenario
    table, where given)."""
    names, table = expanded or expand_scenarios(*(options.get(k) for k in _SCENARIO_OPTIONS))
    return {name: [float(value)] for name, value in zip(names, table[0])}


#: A comparison of at least this many scenarios starts with an estimate of its time
#: (its probes cost six scenarios a controller).
ESTIMATE_FROM = 20


def _estimate(design, reference, x0, tolerance, options, first: dict, scenarios: int
              ) -> float:
    """Seconds the controller's sweep of ``scenarios`` will take, from probes of its
    ``first`` scenario on its own engine: once (which compiles, where the engine does),
    once more alone and four times over; the difference of the last two is the cost
    of a scenario, the rest the sweep's own."""
    skip = (*_SCENARIO_OPTIONS, "out", "resume", "chunk_size")
    loop = {k: v for k, v in options.items() if k not in skip}

    def probe(copies: int) -> float:
        axis = next(iter(first))
        values = {**first, axis: first[axis] * copies}
        started = time.perf_counter()
        sweep(design, reference, x0, values=values, tolerance=tolerance, progress=False,
              **loop)
        return time.perf_counter() - started

    probe(1)
    alone, four = probe(1), probe(4)
    per_scenario = max(four - alone, 0.0) / 3
    jobs = max(int(options.get("jobs") or 1), 1)
    return alone + per_scenario * scenarios / jobs


def _duration(seconds: float) -> str:
    """'45 s', '12 min', '2 h 05 min'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    minutes = seconds / 60
    if minutes < 90:
        return f"{minutes:.0f} min"
    return f"{int(minutes // 60)} h {minutes % 60:02.0f} min"


def compare(design, reference: str, x0: Sequence, out: str | Path,
            controllers: Sequence[str] = DEFAULT_CONTROLLERS, tolerance=None,
            title: str = "", resume: bool = False, progress: bool | None = None,
            **sweep_options) -> dict:
    """Run each controller over the same scenarios and write a report to ``out``.

    Parameters
    ----------
    design : FlatInputDesign
    reference, x0
        As :func:`flatinput.sweep` (expressions in the swept names).
    out : str or Path
        Folder for ``<controller>.csv``, ``status_map.png``, ``error_map.png``,
        ``summary.json``, ``report.md`` and ``report.html``.
    controllers : sequence of str
        Specs like ``"feedback:exact"`` or ``"switched"`` (by default
        :data:`DEFAULT_CONTROLLERS`: :func:`default_set` of this design).
    tolerance : float, (float, float) or Tolerance, optional
        What counts as tracking (relative part, or (relative, floor); default
        :class:`~flatinput.results.metrics.Tolerance`): the report counts tracked runs.
    title : str
        The report's title.
    resume : bool
        Read back each controller whose ``<controller>.csv`` is this comparison's
        finished sweep, continue one that was interrupted, run the others.
    progress : bool, optional
        On stderr (default: when stderr is a terminal): first, for 20 scenarios or
        more (:data:`ESTIMATE_FROM`), the estimated time of each controller's sweep
        from probes of its first scenario; then a line as each controller ends:
        its count, the time so far and, at the pace so far, the time left.
    **sweep_options
        Scenario axes (``values``, ``grid``, ``random``, ...) and loop options.

    Returns
    -------
    dict
        Label -> summary (see :func:`summarise`), with the sweep's ``warnings``
        (also on the report, under "Warnings").
    """

    controllers = default_set(design, controllers, sweep_options.get("gains"),
                              sweep_options.get("poles"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables, summaries = {}, {}
    show = sys.stderr.isatty() if progress is None else progress
    if show:
        _announce(design, reference, x0, out, controllers, tolerance, resume, sweep_options)
    start = time.monotonic()
    for i, spec in enumerate(controllers, 1):
        options = {**sweep_options, **parse_controller(spec)}
        tables[spec] = sweep(design, reference, x0, out=out / f"{_label(spec)}.csv",
                             tolerance=tolerance, resume=resume, **options)
        summaries[spec] = {**summarise(tables[spec]), "warnings": list(tables[spec].warnings)}
        if show:
            spent = time.monotonic() - start
            left = spent / i * (len(controllers) - i)
            print(f"flatinput: compare {i}/{len(controllers)} {spec}: tracked "
                  f"{summaries[spec]['tracked']}/{summaries[spec]['scenarios']}; "
                  f"{spent:.0f} s so far" + (f", about {left:.0f} s left at this pace"
                                             if i < len(controllers) else ""),
                  file=sys.stderr, flush=True)
        if "step_time" not in summaries[spec] and len(tables[spec]["status"]):
            summaries[spec].update(_timed(design, reference, x0, tolerance, options),
                                   step_time_from="the first scenario")
    axes = [k for k in (sweep_options.get("grid") or {})] + \
        [k for k in (sweep_options.get("values") or {})]
    figures = []
    if len(axes) >= 2:
        from ..results.plotting import plot_region_maps   # matplotlib only when maps are drawn
        x, y = axes[1], axes[0]
        for value, name in (("status", "status_map.png"), ("final_error", "error_map.png")):
            atomic_write(out / name, partial(plot_region_maps, tables, x, y, value,
                                             title=f"{title} {value}".strip()))
            figures.append(name)
    atomic_text(out / "summary.json", json_text(summaries, indent=2))
    markdown = _markdown(summaries, title, reference, x0, sweep_options,
                         as_tolerance(tolerance), figures)
    atomic_text(out / "report.md", markdown)
    atomic_text(out / "report.html", _html(markdown, out, figures))
    return summaries


def _announce(design, reference, x0, out: Path, controllers, tolerance, resume: bool,
              sweep_options) -> None:
    """The estimate of the comparison's time on stderr, before it starts (controllers
    a resumed comparison finished are not run again)."""
    expanded = expand_scenarios(*(sweep_options.get(k) for k in _SCENARIO_OPTIONS))
    scenarios = len(expanded[1])
    if scenarios < ESTIMATE_FROM:
        return
    first = _first_scenario(sweep_options, expanded)
    parts = []
    for spec in controllers:
        if resume and (out / f"{_label(spec)}.csv").exists():
            continue
        options = {**sweep_options, **parse_controller(spec)}
        parts.append((spec, _estimate(design, reference, x0, tolerance, options, first,
                                      scenarios)))
    if parts:
        total = sum(seconds for _, seconds in parts)
        print(f"flatinput: compare {scenarios} scenarios x {len(parts)} controllers: about "
              f"{_duration(total)} (" + ", ".join(f"{spec} {_duration(seconds)}"
                                                  for spec, seconds in parts) + ")",
              file=sys.stderr, flush=True)


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.3g}"


def step_time_text(summary: dict, which: str) -> str:
    """The ``which`` (median, max) step time of a :func:`summarise` summary, in ms or
    us; "-" where the engine timed no step."""
    value = summary.get("step_time", {}).get(which)
    if value is None:
        return "-"
    return f"{value * 1e3:.3g} ms" if value >= 1e-3 else f"{value * 1e6:.3g} us"


def _markdown(summaries, title, reference, x0, options, tolerance, figures) -> str:
    lines = [f"# {markdown_escape(one_line(title)) or 'Controller comparison'}", "",
             f"Reference y* = `{reference}`, x(0) = `({', '.join(map(str, x0))})`; "
             f"tracked: status ok and {tolerance.describe()} (settled: the second half "
             "of the run unless settle_time says otherwise). A run that stayed in the "
             "domain without tracking is counted as \"ok, not tracked\". Step time: wall "
             "time of one controller step in the reference simulator (Python; NMPC's "
             "IPOPT is compiled), over all scenarios where the sweep ran there, else "
             "over the first scenario run once more.",
             "", "| controller | tracked | ok, not tracked | left domain | singular | "
             "diverged | settled RMS error p50 | p90 | max | final error p50 | "
             "median max abs u | step time median | step time max | solver failures |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for spec, s in summaries.items():
        st, fe, se = s["statuses"], s["final_error"], s["rms_error_settled"]
        lines.append(f"| {spec} | {s['tracked']}/{s['scenarios']} | {s['ok_not_tracked']} | "
                     f"{st['left_domain']} | {st['singular']} | {st['diverged']} | "
                     f"{_fmt(se['p50'])} | {_fmt(se['p90'])} | {_fmt(se['max'])} | "
                     f"{_fmt(fe['p50'])} | {_fmt(s['median_max_abs_u'])} | "
                     f"{step_time_text(s, 'median')} | {step_time_text(s, 'max')} | "
                     f"{s.get('solver_failures', '-')} |")
    settings = {k: v for k, v in options.items() if k not in ("values", "grid", "random")}
    axes = {k: options.get(k) for k in ("values", "grid", "random") if options.get(k)}
    lines += ["", f"Scenarios: `{json.dumps(axes, default=str)}`; "
                  f"loop: `{json.dumps(settings, default=str)}`.", ""]
    warned = [(spec, text) for spec, s in summaries.items() for text in s.get("warnings", [])]
    if warned:
        lines += ["## Warnings", "", *(f"- {spec}: {markdown_escape(text)}"
                                       for spec, text in warned), ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _html(markdown: str, folder: Path, figures) -> str:
    """A self-contained page: the Markdown table as HTML, figures inlined."""
    body: list[str] = []
    table: list[str] = []
    for line in markdown.splitlines():
        if line.startswith("|"):
            if set(line) <= {"|", "-"}:
                continue
            cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
            tag = "th" if not table else "td"
            table.append("<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>")
            continue
        if table:
            body.append(_wide_table(table))
            table = []
        if line.startswith("# "):       # the Markdown-escaped title, as plain text again
            plain = html.unescape(re.sub(r"\\(.)", r"\1", line[2:]))
            body.append(f"<h1>{html.escape(plain)}</h1>")
        elif line.startswith("!["):
            name = line[line.index("(") + 1:-1]
            data = base64.b64encode((folder / name).read_bytes()).decode()
            body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"></p>')
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    if table:
        body.append(_wide_table(table))
    # a table wider than the page scrolls in its own box; long settings lines wrap
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:"
             "collapse}td,th{border:1px solid #999;padding:.2em .5em;text-align:right}"
             "img{max-width:100%}.wide{overflow-x:auto}p{overflow-wrap:anywhere}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><style>{style}</style>"
            f"<title>flatinput comparison</title></head><body>{''.join(body)}</body></html>\n")


def _wide_table(rows: list) -> str:
    """HTML table rows in a box that scrolls sideways where the table is wider than the page."""
    return "<div class='wide'><table>" + "".join(rows) + "</table></div>"
