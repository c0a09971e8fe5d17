"""The commands of the ``flatinput`` tool: one function of the parsed arguments each,
returning the exit code."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..support.budget import deadline, symbolic_deadline
from ..errors import OptionError, capped
from ..results.tables import numbers_csv
from ..model.builtin import list_examples, list_models
from ..model.system import load_model
from ..symbolic.design import design
from ..symbolic.report import design_to_json
from ..support.files import atomic_text, json_text, writable
from ..engines.references import ExpressionReference
from ..engines.simulation import default_run, simulate
from ..program.loop import resolve_gains
from ..laws.registry import needs_flat_input, resolve_controller
from ..sweeps.replay import interrupted, report
from ..sweeps.runner import sweep
from ..studies.compare import compare, parse_controller, step_time_text
from ..export.c_code import export_c
from ..export.c_files import record_export
from ..studies.reproduce import reproduce
from .run_replay import record_run, show_run
from .options import (assignments, entries, loop_options, noise_option, numbers, poles_option,
                      sensing_options, sweep_axes, transition)


def models_command(args: argparse.Namespace) -> int:
    """``flatinput models``: the built-in and the example models, a line each."""
    examples = list_examples()
    for title, names in (("built-in models", list_models()),
                         ("example models (published systems, with citations)", examples)):
        print(f"{title}:")
        for name in names:     # (an example's description is a paragraph: its file)
            system = load_model(name)
            about = f": {system.description}" if names is not examples else ""
            print(f"  {name:<22} n={system.n}  {system.name}{about}")
    return 0


def load_design(args: argparse.Namespace, derive: bool = True):
    """The design of ``args.model``, derived within ``--time-budget``, with the
    options every command shares (``--alpha``, ``--backend``); ``derive=False``
    leaves the sections to be derived where they are needed (a sweep whose
    plan is cached needs none of them).  Where every controller the command runs
    needs no flat input (``nmpc``, the baselines), a model without one is designed
    too."""
    names = ([spec.partition(":")[0] for spec in entries(args.controllers, "controllers")]
             if getattr(args, "controllers", None) else [getattr(args, "controller", "")])
    required = any(needs_flat_input(name) for name in names)
    chosen = design(load_model(args.model), alpha=args.alpha, backend=args.backend,
                    require_flat_input=required)
    return chosen.derive() if derive else chosen


def _time_budget(args: argparse.Namespace) -> deadline:
    """The deadline of a command whose work is all symbolic (``--time-budget``)."""
    return symbolic_deadline(f"the symbolic design of {capped(args.model, 80)}")


def design_command(args: argparse.Namespace) -> int:

    with _time_budget(args):          # the report simplifies for reading, within it too
        result = load_design(args)
        text = {
            "json": lambda: design_to_json(result) + "\n",
            "text": result.to_text,
            "markdown": result.to_markdown,
            "latex": lambda: result.to_latex(standalone=args.standalone),
            "html": lambda: result.to_html(run=default_run(result)),
        }[args.format]()
    sys.stdout.write(text)
    return 0


def analyze_command(args: argparse.Namespace) -> int:
    from ..symbolic.internal import analyze

    writable(args.json)
    design_ = load_design(args)
    if args.output_values and args.output_range:
        raise OptionError("give --output-values or --output-range, not both", "--output-values")
    values = numbers(args.output_values, "output-values")
    if args.output_range:
        pieces = args.output_range.split(":")
        if len(pieces) != 3:
            raise OptionError("expected a:b:count", "--output-range", expression=args.output_range)
        low, high, count = numbers(",".join(pieces), "output-range")
        if count < 1 or count != int(count):
            raise OptionError("count must be a whole number >= 1", "--output-range",
                             expression=args.output_range)
        values = list(np.linspace(low, high, int(count)))
    if design_.m == 0:
        print("r = n: no internal dynamics (m = 0); the output is flat")
    with _time_budget(args):
        result = analyze(design_, values)
    print(result.table())
    if args.json:
        atomic_text(args.json, json_text(result.to_dict(), indent=1))
    return 0


def invert_command(args: argparse.Namespace) -> int:
    """``flatinput invert``: the stable inversion along a reference (u*, x*, a figure)."""
    writable(args.csv, args.json)
    _figure_path(args.plot)
    design_ = load_design(args)
    if args.transition is not None:
        if args.t_span is not None:
            raise OptionError("--transition sets the span itself ([T0, T0 + DURATION]); give "
                              "--t-span with --reference", "--t-span")
        reference = transition(args.transition, design_.n)
        span = (reference.t0, reference.t0 + reference.duration)
    else:
        if args.t_span is None:
            raise OptionError("--reference needs --t-span T0,T1 (where it moves)", "--t-span")
        span = numbers(args.t_span, "t-span")
        if len(span) != 2:
            raise OptionError("expected T0,T1", "--t-span", expression=args.t_span)
        reference = ExpressionReference(args.reference).require(design_.n)
    if not 2 <= args.samples <= 1_000_000:
        raise OptionError("must be a whole number from 2 to 1000000", "--samples")
    result = design_.stable_inversion(reference, span, preview=args.preview, post=args.post,
                                      near_input=args.near_input, samples=args.samples)
    for line in result.summary():
        print(line)
    columns = result.to_columns()
    if args.csv:
        atomic_text(args.csv, numbers_csv(list(columns), list(columns.values())))
    if args.json:
        atomic_text(args.json, json_text({"summary": result.summary(), **result.to_dict(),
                                          "table": {k: v.tolist() for k, v in columns.items()}},
                                         indent=1))
    if args.plot:
        from ..results.plotting import plot_inversion
        plot_inversion(result, args.plot, title=f"{design_.system.name}: stable inversion",
                       states=[s.name for s in design_.system.states])
    return 0


def _figure_path(path) -> None:
    """A FileError where ``--plot`` names no figure matplotlib could write there."""
    if path:
        from ..results.plotting import figure_path   # matplotlib only for a figure
        figure_path(path)


def simulate_command(args: argparse.Namespace) -> int:
    writable(args.json, args.csv)       # (before the run, not after it)
    _figure_path(args.plot)
    result_design = load_design(args)
    system = result_design.system
    x0 = numbers(args.x0, "x0") if args.x0 is not None else system.initial_state
    if x0 is None:
        raise OptionError("no initial state: give --x0 or set initial_state in the model",
                         "--x0")
    result = simulate(result_design, ExpressionReference(args.reference), x0,
                      integrator=args.integrator, engine=args.engine,
                      **loop_options(args), **noise_option(args, per_channel=True))
    key = getattr(args, "replay", None)        # (main's: the record of this command line)
    if key is not None:
        record_run(key, args.model, system.source, result, args.json, args.csv, args.plot)
    return show_run(result, args.json, args.csv, args.plot)


def sweep_command(args: argparse.Namespace) -> int:

    options = {**loop_options(args), **noise_option(args, per_channel=False)}
    chosen = load_design(args, derive=False)
    key = getattr(args, "replay", None)        # (main's: the record of this command line)
    try:
        summary = sweep(chosen, args.reference, entries(args.x0, "x0"),
                        **sweep_axes(args, chosen.system), out=args.out, resume=args.resume, jobs=args.jobs,
                        scheduler=args.scheduler, chunk_size=args.chunk_size,
                        engine=args.engine, keep=False,
                        metrics=(None if args.metrics is None else
                                 entries(args.metrics, "metrics")),
                        progress=args.progress,
                        replay=None if key is None else (key, args.model), **options)
    except KeyboardInterrupt as exc:
        return interrupted(args.out, exc)
    return report(summary)


def compare_command(args: argparse.Namespace) -> int:

    controllers = entries(args.controllers, "controllers")
    for spec in controllers:         # (an unknown name is said before any design)
        parse_controller(spec)
    chosen = load_design(args)
    system = chosen.system
    options = {**loop_options(args), **noise_option(args, per_channel=False)}
    for key in ("controller", "compensator"):
        options.pop(key)
    summaries = compare(chosen, args.reference, entries(args.x0, "x0"), args.out,
                        controllers=controllers, jobs=args.jobs, resume=args.resume,
                        progress=args.progress,
                        title=args.title or f"{system.name}: controller comparison",
                        **sweep_axes(args, system), **options)
    for spec, summary in summaries.items():
        step = step_time_text(summary, "median")
        timing = "" if step == "-" else f", step time median {step}"
        print(f"{spec:<22} tracked {summary['tracked']}/{summary['scenarios']} "
              f"(ok but not tracked {summary['ok_not_tracked']}{timing})")
        for warning in summary["warnings"]:
            print(f"flatinput: warning: {spec}: {warning}", file=sys.stderr)
    print(f"wrote report.md, report.html and the maps to {args.out}")
    return 0


def export_command(args: argparse.Namespace) -> int:

    poles = poles_option(args.poles) if args.poles is not None else None
    with _time_budget(args):
        options = (assignments(args.controller_options, "controller-options")
                   if args.controller_options else None)
        chosen = load_design(args)
        reference = None
        if args.transition is not None:
            reference = transition(args.transition, chosen.n)
        elif args.reference is not None:
            reference = ExpressionReference(args.reference).require(chosen.n)
        if args.controller != "inversion" and (reference is not None or args.t_final):
            raise OptionError("--transition, --reference and --t-final are the inversion "
                              "controller's (its tables hold one reference)", "--controller")
        header, source = export_c(chosen, args.c, compensator=args.compensator,
                                  dt=args.dt, gains=numbers(args.gains, "gains"), poles=poles,
                                  controller=args.controller, controller_options=options,
                                  reference=reference, t_final=args.t_final,
                                  u_min=args.u_min, u_max=args.u_max, du_max=args.du_max,
                                  **sensing_options(args))
        law = resolve_controller(args.controller, chosen,
                                 resolve_gains(chosen.n, numbers(args.gains, "gains"), poles))
    said = f"wrote {header} and {source} (controller: {law})"
    key = getattr(args, "replay", None)        # (main's: the record of this command line)
    if key is not None:
        record_export(key, args.model, chosen.system.source, header, source, said)
    print(said)
    return 0


def reproduce_command(args: argparse.Namespace) -> int:

    summary = reproduce(args.out)
    for name, counts in summary["counts"].items():
        print(f"{name:<18} tracked: holds {counts['holds']}/{counts['hold_cases']}  "
              f"sines {counts['sines']}/{counts['sine_cases']}")
    print(f"wrote figures, metrics.md, metrics.json and summary.md to {args.out}")
    return 0


def cache_command(args: argparse.Namespace) -> int:
    from ..engines.codegen import cache_dir, cache_info, clear_cache
    from ..sweeps.plans import clear_plans
    from ..symbolic.kept_answers import clear_answers

    if args.action == "clear":
        removed = clear_cache()
        plans = clear_plans(cache_dir())
        answers = clear_answers()
        print(f"removed {removed} module(s) (kernels and the functions they share), "
              f"{plans} sweep plan(s) and {answers} kept SymPy answer(s) from "
              f"{cache_info()['folder']}")
        return 0
    info = cache_info()
    print(f"{info['folder']}: {info['kernels']} kernel(s) and {info['shared']} module(s) of "
          f"functions they share, {info['bytes'] / 2**20:.1f} MB "
          f"(bound {info['max_bytes'] / 2**20:.4g} MB, $FLATINPUT_CACHE_MAX_MB; "
          "the least recently used go first)")
    return 0
