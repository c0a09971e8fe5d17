"""The ``flatinput`` command-line tool.

Every :class:`~flatinput.errors.FlatInputError` is printed as one line on
stderr and ends the program with exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
from typing import Sequence

import numpy as np

from . import __version__
from .budget import DESIGN_SECONDS, check_seconds, deadline, symbolic_budget, symbolic_deadline
from .errors import FlatInputError, InputError, OptionError, capped
from .laws import COMPENSATORS, CONTROLLERS, DEFAULT_COMPENSATOR, ENGINES
from .metrics import Tolerance
from .models import list_models
from .system import load_model
from .design import design
from .report import design_to_json
from .expressions import parse_number
from .files import atomic_text, json_text
from .references import ExpressionReference
from .simulation import default_run, simulate
from .sweep import sweep
from .compare import DEFAULT_CONTROLLERS, compare, parse_controller, step_time_text
from .export_c import export_c
from .reproduce import reproduce

__all__ = ["main", "load_design", "build_parser"]


def _cmd_models(args: argparse.Namespace) -> int:

    for name in list_models():
        system = load_model(name)
        print(f"{name:<22} n={system.n}  {system.name}: {system.description}")
    return 0


def load_design(args: argparse.Namespace, derive: bool = True):
    """The design of ``args.model``, derived within ``--time-budget``, with the
    options every command shares (``--alpha``, ``--backend``); ``derive=False``
    leaves the sections to be derived where they are needed (a sweep whose
    plan is cached needs none of them)."""

    chosen = design(load_model(args.model), alpha=args.alpha, backend=args.backend)
    return chosen.derive() if derive else chosen


def _time_budget(args: argparse.Namespace) -> deadline:
    """The deadline of a command whose work is all symbolic (``--time-budget``)."""
    return symbolic_deadline(f"the symbolic design of {capped(args.model, 80)}")


def _add_design_options(command) -> None:
    """MODEL, --alpha and --backend, read by :func:`load_design`."""
    command.add_argument("model", metavar="MODEL", help="model file (YAML) or built-in name")
    command.add_argument("--alpha", metavar="EXPR",
                         help="free factor of gamma (default: the model's alpha, else det Q)")
    command.add_argument("--backend", choices=("auto", "symengine", "sympy"), default="auto",
                         help="symbolic differentiation engine (default: auto)")
    command.add_argument("--time-budget", default=None, metavar="SECONDS",
                         help="stop the symbolic design after SECONDS (default: "
                              f"$FLATINPUT_TIME_BUDGET, else {DESIGN_SECONDS:g}; 0: no limit)")


def _cmd_design(args: argparse.Namespace) -> int:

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


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .internal import analyze

    design_ = load_design(args)
    if args.output_values and args.output_range:
        raise OptionError("give --output-values or --output-range, not both", "--output-values")
    values = _numbers(args.output_values, "output-values")
    if args.output_range:
        pieces = args.output_range.split(":")
        if len(pieces) != 3:
            raise OptionError("expected a:b:count", "--output-range", expression=args.output_range)
        low, high, count = _numbers(",".join(pieces), "output-range")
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


def _expressions(text: str, field: str) -> list[str]:
    """Split a comma-separated option into its entries (commas inside calls kept)."""
    entries, depth, current = [], 0, ""
    for char in text:
        depth += char == "("
        depth -= char == ")"
        if char == "," and depth == 0:
            entries.append(current)
            current = ""
        else:
            current += char
    entries.append(current)
    if any(not e.strip() for e in entries):
        raise OptionError("empty entry in a comma-separated list", "--" + field, expression=text)
    return [e.strip() for e in entries]


def _numbers(text: str | None, field: str, names: dict | None = None) -> list[float] | None:

    if text is None:
        return None
    values = []
    for entry in _expressions(text, field):
        try:
            values.append(parse_number(entry, names))
        except InputError as exc:
            raise exc.located("--" + field) from None
    return values


def _cmd_simulate(args: argparse.Namespace) -> int:

    result_design = load_design(args)
    system = result_design.system
    x0 = _numbers(args.x0, "x0") if args.x0 is not None else system.initial_state
    if x0 is None:
        raise OptionError("no initial state: give --x0 or set initial_state in the model",
                         "--x0")
    result = simulate(result_design, ExpressionReference(args.reference), x0,
                      integrator=args.integrator, **_simulate_options(args))
    if args.json:
        atomic_text(args.json, json_text(result.to_dict(), indent=1))
    if args.csv:
        names = [s.name for s in system.states]
        lines = [",".join(["t", *names, "u", "u_f", "y", "y_ref", "error"])]
        for i in range(len(result.t)):
            row = [result.t[i], *result.x[i], result.u[i], result.u_f[i], result.y[i],
                   result.y_ref[i], result.error[i]]
            lines.append(",".join(repr(float(v)) for v in row))
        atomic_text(args.csv, "\n".join(lines) + "\n")
    if args.plot:
        from .plotting import plot_run   # matplotlib only when a figure is asked for
        plot_run(result, args.plot)
    for warning in result.warnings:
        print(f"flatinput: warning: {warning}", file=sys.stderr)
    when = "" if result.status_time is None else f" at t = {result.status_time:.4g}"
    print(f"status: {result.status}{when}: {result.message}")
    settled = result.metrics["rms_error_settled"]
    bound = float(Tolerance(args.tolerance, args.tolerance_floor).bound(
        result.metrics["reference_range"], result.metrics["initial_error"]))
    print(f"tracked: {'yes' if result.tracked else 'no'} (settled RMS error "
          f"{'-' if settled is None else f'{settled:.3g}'}, tolerance {bound:.3g})")
    for key, value in result.metrics.items():
        print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
    return 0 if result.status == "ok" else 1


def _axis(text: str, option: str, parts: int) -> tuple[str, list[float]]:
    """Parse NAME=a:b[:c] (or NAME=v1,v2,... for --values)."""

    name, sep, rest = text.partition("=")
    if not sep or not name.strip().isidentifier():
        raise OptionError("expected NAME=...", option, expression=text)
    if parts == 0:
        return name.strip(), _numbers(rest, option.lstrip("-"))
    pieces = rest.split(":")
    if len(pieces) != parts:
        raise OptionError(f"expected NAME={':'.join(['a', 'b', 'count'][:parts])}", option,
                         expression=text)
    return name.strip(), _numbers(",".join(pieces), option.lstrip("-"))


def _simulate_options(args: argparse.Namespace) -> dict:
    options = dict(t_final=args.t_final, dt=args.dt, h=args.h, controller=args.controller,
                   compensator=args.compensator, u_init=args.u_init,
                   stop_at_domain_exit=not args.continue_outside_domain,
                   tolerance=(args.tolerance, args.tolerance_floor))
    gains = _numbers(args.gains, "gains")
    if gains is not None:
        options["gains"] = gains
    if args.poles is not None:
        options["poles"] = _poles(args.poles)
    if args.controller_options:
        options["controller_options"] = _assignments(args.controller_options,
                                                     "controller-options")
    return options


def _assignments(text: str, field: str) -> dict:
    """'horizon=30,u_max=5' as {'horizon': 30.0, 'u_max': 5.0}."""
    pairs = (_axis(entry, f"--{field}", 0) for entry in _expressions(text, field))
    return {name: values[0] for name, values in pairs}


def _poles(text: str) -> list:
    try:  # complex() parses '-1+2j' without evaluating anything
        return [complex(p.replace(" ", "")) if "j" in p else _numbers(p, "poles")[0]
                for p in _expressions(text, "poles")]
    except ValueError:
        raise OptionError("poles must be numbers such as -2 or -1+2j", "--poles",
                         expression=text) from None


def _cmd_sweep(args: argparse.Namespace) -> int:

    options = _simulate_options(args)
    try:
        summary = sweep(load_design(args, derive=False), args.reference,
                        _expressions(args.x0, "x0"),
                        **_sweep_axes(args), out=args.out, resume=args.resume, jobs=args.jobs,
                        scheduler=args.scheduler, chunk_size=args.chunk_size,
                        engine=args.engine, keep=False,
                        metrics=(None if args.metrics is None else
                                 _expressions(args.metrics, "metrics")),
                        progress=args.progress, **options)
    except KeyboardInterrupt:
        print(f"flatinput: interrupted; finished rows are kept in {args.out}.partial "
              "(rerun with --resume)", file=sys.stderr)
        return 130
    for warning in summary.warnings:
        print(f"flatinput: warning: {warning}", file=sys.stderr)
    failed = summary.statuses.get("failed", 0)
    if failed:
        print(f"flatinput: warning: {failed} scenario(s) ended 'failed': the engine raised "
              "inside them and measured nothing (a numerical exception, or a reference or model "
              "that cannot be evaluated there)",
              file=sys.stderr)
    print(summary)
    return 0


def _sweep_axes(args) -> dict:
    values = dict(_axis(v, "--values", 0) for v in args.values)
    grid = {name: (a, b, c) for name, (a, b, c) in
            (_axis(g, "--grid", 3) for g in args.grid)}
    random = {name: tuple(r) for name, r in (_axis(g, "--random", 2) for g in args.random)}
    return dict(values=values, grid=grid, random=random, samples=args.samples, seed=args.seed)


def _cmd_compare(args: argparse.Namespace) -> int:

    chosen = load_design(args)
    system = chosen.system
    controllers = _expressions(args.controllers, "controllers")
    for spec in controllers:
        parse_controller(spec)
    options = _simulate_options(args)
    for key in ("controller", "compensator"):
        options.pop(key)
    summaries = compare(chosen, args.reference, _expressions(args.x0, "x0"), args.out,
                        controllers=controllers, jobs=args.jobs,
                        title=args.title or f"{system.name}: controller comparison",
                        **_sweep_axes(args), **options)
    for spec, summary in summaries.items():
        step = step_time_text(summary, "median")
        timing = "" if step == "-" else f", step time median {step}"
        print(f"{spec:<22} tracked {summary['tracked']}/{summary['scenarios']} "
              f"(ok but not tracked {summary['ok_not_tracked']}{timing})")
    print(f"wrote report.md, report.html and the maps to {args.out}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:

    poles = _poles(args.poles) if args.poles is not None else None
    with _time_budget(args):
        options = (_assignments(args.controller_options, "controller-options")
                   if args.controller_options else None)
        header, source = export_c(load_design(args), args.c, compensator=args.compensator,
                                  dt=args.dt, gains=_numbers(args.gains, "gains"), poles=poles,
                                  controller=args.controller, controller_options=options)
    print(f"wrote {header} and {source}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:

    summary = reproduce(args.out)
    for name, counts in summary["counts"].items():
        print(f"{name:<18} tracked: holds {counts['holds']}/{counts['hold_cases']}  "
              f"sines {counts['sines']}/{counts['sine_cases']}")
    print(f"wrote figures, metrics.md, metrics.json and summary.md to {args.out}")
    return 0


EXIT_CODES = """exit codes:
  0    done (simulate: the run ended ok)
  1    simulate: the run ended otherwise (left_domain, singular, diverged)
  2    bad input or options, or the method does not apply (one line on stderr)
  130  interrupted
  141  the reader of the output went away (a pipe into head), nothing said"""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in the one-line form of every other error, and values
    that start with a minus sign (``--x0 -0.5,0,pi/2``) taken as values."""

    def _parse_optional(self, arg_string):
        # Every option here is long (--name) but -h: '-0.5,0,pi/2' or '-pi/2' is a value.
        if arg_string.startswith("-") and not arg_string.startswith("--") and arg_string != "-h":
            return None
        return super()._parse_optional(arg_string)

    def error(self, message: str):
        message = " ".join(capped(message, 300).split())
        command = " ".join(self.prog.split()[1:2])
        self.exit(2, f"flatinput: error: {message} (flatinput {command + ' ' if command else ''}"
                     "--help shows the options)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``flatinput`` command."""
    parser = _Parser(
        prog="flatinput", epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Trajectory tracking with flat inputs and a dynamic compensator.")
    parser.add_argument("--version", action="version", version=f"flatinput {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    models = commands.add_parser("models", help="list the built-in models")
    models.set_defaults(run=_cmd_models)

    design = commands.add_parser("design", help="derive the flat-input design of a model")
    _add_design_options(design)
    design.add_argument("--standalone", action="store_true",
                        help="with --format latex: a complete document instead of a fragment")
    design.add_argument("--format", choices=("text", "markdown", "latex", "json", "html"),
                        default="text", help="output format (default: text); html is a "
                        "self-contained page with the figure of a default run")
    design.set_defaults(run=_cmd_design)

    ana = commands.add_parser("analyze", help="equilibria and internal dynamics where the "
                              "output is held")
    _add_design_options(ana)
    ana.add_argument("--output-values", metavar="A,B,...", help="held outputs y* to analyse")
    ana.add_argument("--output-range", metavar="A:B:COUNT",
                     help="COUNT held outputs from A to B (default: 11 over the output's "
                          "range on the design domain)")
    ana.add_argument("--json", metavar="FILE.json", help="write the analysis as JSON")
    ana.set_defaults(run=_cmd_analyze)

    sim = commands.add_parser("simulate", help="simulate the sampled-data closed loop")
    _add_design_options(sim)
    sim.add_argument("--reference", required=True, metavar="EXPR",
                     help="y*(t), an expression in t, e.g. '0.5*sin(0.5*t)'")
    sim.add_argument("--x0", metavar="A,B,...", help="initial state (default: the model's)")
    _add_loop_options(sim)
    sim.add_argument("--integrator", default="rk4",
                     help="rk4 or a solve_ivp method (RK45, DOP853, LSODA, ...)")
    sim.add_argument("--plot", metavar="FILE.png", help="write a figure")
    sim.add_argument("--json", metavar="FILE.json", help="write the run as JSON")
    sim.add_argument("--csv", metavar="FILE.csv", help="write the trajectories as CSV")
    sim.set_defaults(run=_cmd_simulate)

    swp = commands.add_parser("sweep", help="one closed loop over many scenarios")
    _add_scenario_options(swp)
    swp.add_argument("--out", required=True, metavar="FILE",
                     help="the table: FILE.csv, or FILE.parquet, FILE.feather (need pyarrow)")
    swp.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    swp.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address")
    swp.add_argument("--chunk-size", type=int,
                     help="scenarios per chunk (default 500, 10000 on the compiled kernel); "
                          "memory grows with it")
    swp.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="progress bar (default: when stderr is a terminal)")
    swp.add_argument("--engine", choices=("auto", *ENGINES), default="auto",
                     help="simulation engine (default: numba where it applies, else NumPy)")
    swp.add_argument("--metrics", metavar="NAME,...",
                     help="metric columns to measure (default: all); fewer make the compiled "
                          "kernel faster")
    swp.set_defaults(run=_cmd_sweep)


    cmp = commands.add_parser("compare", help="several controllers over the same scenarios")
    _add_scenario_options(cmp)
    cmp.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                     help="comma-separated specs (default: %(default)s)")
    cmp.add_argument("--title", help="report title")
    cmp.add_argument("--out", required=True, metavar="DIR")
    cmp.set_defaults(run=_cmd_compare)

    exp = commands.add_parser("export", help="export the discrete controller as C99 code")
    _add_design_options(exp)
    exp.add_argument("--c", required=True, metavar="DIR", help="folder for <name>_controller.h/.c")
    exp.add_argument("--compensator", default=DEFAULT_COMPENSATOR,
                     choices=[k for k, cls in COMPENSATORS.items() if "c" in cls.exports])
    exp.add_argument("--dt", type=float, default=0.1, help="controller period (default 0.1)")
    exp.add_argument("--controller", default="feedback",
                     choices=[k for k, cls in CONTROLLERS.items() if "c" in cls.exports],
                     help="feedback, or shaped (the demand shaped by a rollout search; its "
                          "step takes the reference previewed over the horizon)")
    exp.add_argument("--controller-options", metavar="NAME=V,...",
                     help="the shaped controller's options, baked into the code: horizon "
                          "(20), delta (1), substeps (1), domain_margin (0.02), root_margin "
                          "(0.5)")
    exp_gains = exp.add_mutually_exclusive_group()
    exp_gains.add_argument("--gains", metavar="L0,L1,...")
    exp_gains.add_argument("--poles", metavar="P1,P2,...", help="as --poles=-1,-1,-1")
    exp.set_defaults(run=_cmd_export)
    return _finish_parser(commands, parser)


def _add_scenario_options(command) -> None:
    """Model, reference, x0, scenario axes and loop options of sweep and compare."""
    _add_design_options(command)
    command.add_argument("--reference", required=True, metavar="EXPR",
                         help="y*(t) in t and swept names, e.g. 'c' or 'A*sin(w*t)'")
    command.add_argument("--x0", required=True, metavar="EXPRS",
                         help="initial state in swept names, e.g. 'y0,0,pi/2'")
    command.add_argument("--values", action="append", default=[], metavar="NAME=v1,v2,...")
    command.add_argument("--grid", action="append", default=[],
                         metavar="NAME=start:stop:count")
    command.add_argument("--random", action="append", default=[], metavar="NAME=low:high")
    command.add_argument("--samples", type=int, help="number of random draws")
    command.add_argument("--seed", type=int, default=0, help="seed of the random draws")
    _add_loop_options(command)
    command.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                         help="local worker processes, or the compiled kernel's threads on "
                              "the numba engine (default: all cores)")


def _add_loop_options(sim) -> None:
    """Options shared by simulate, sweep and compare."""
    sim.add_argument("--t-final", type=float, default=20.0, help="end time (default 20)")
    sim.add_argument("--dt", type=float, default=0.1, help="controller period (default 0.1)")
    sim.add_argument("--h", type=float, default=0.01, help="integrator step (default 0.01)")
    gains = sim.add_mutually_exclusive_group()
    gains.add_argument("--gains", metavar="L0,L1,...", help="error-dynamics gains lambda_i")
    gains.add_argument("--poles", metavar="P1,P2,...",
                       help="error-dynamics poles (default all at -1), as --poles=-1+1j,-1-1j,-2")
    sim.add_argument("--controller", choices=CONTROLLERS, default="feedback",
                     help="flat-input feedback/feedforward, shaped (feedback with the demand "
                          "shaped by a rollout search), or a baseline (default feedback)")
    sim.add_argument("--compensator", choices=tuple(COMPENSATORS), default=DEFAULT_COMPENSATOR,
                     help="the dynamic compensator (default %(default)s, the most tracked "
                          "cases of the public grid; paper is the seed's rule)")
    sim.add_argument("--controller-options", metavar="NAME=V,...",
                     help="the controller's own options; nmpc: horizon (20 samples), "
                          "output_weight (100), input_rate_weight (1e-3), prediction_step "
                          "(dt/2), domain_margin (0.02), u_min, u_max, max_iter (100); "
                          "shaped: horizon (20), delta (1), substeps (1), domain_margin "
                          "(0.02), root_margin (0.5)")
    sim.add_argument("--u-init", type=float, default=None,
                     help="u[-1] (default: the model's operating_input, else 0)")
    sim.add_argument("--continue-outside-domain", action="store_true",
                     help="keep integrating after the state leaves the design domain")
    sim.add_argument("--tolerance", type=float, default=0.05, metavar="REL",
                     help="a run tracked if it ends ok with its settled RMS error within "
                          "REL times the reference's range (default 0.05) ...")
    sim.add_argument("--tolerance-floor", type=float, default=1e-3, metavar="ABS",
                     help="... and never less than ABS, in the output's units (default 1e-3)")


def _cmd_cache(args: argparse.Namespace) -> int:
    from .codegen import cache_dir, cache_info, clear_cache
    from .plans import clear_plans

    if args.action == "clear":
        removed = clear_cache()
        plans = clear_plans(cache_dir())
        print(f"removed {removed} kernel(s) and {plans} sweep plan(s) from "
              f"{cache_info()['folder']}")
        return 0
    info = cache_info()
    print(f"{info['folder']}: {info['kernels']} kernel(s), {info['bytes'] / 2**20:.1f} MB "
          f"(bound {info['max_bytes'] / 2**20:.0f} MB, $FLATINPUT_CACHE_MAX_MB; "
          "the least recently used go first)")
    return 0


def _finish_parser(commands, parser):
    cache = commands.add_parser("cache", help="the compiled-kernel cache: its size, or clear it")
    cache.add_argument("action", choices=("info", "clear"), nargs="?", default="info")
    cache.set_defaults(run=_cmd_cache)
    rep = commands.add_parser("reproduce", help="regenerate the seed's pendulum example")
    rep.add_argument("--out", default="reproduce-out", help="output folder")
    rep.set_defaults(run=_cmd_reproduce)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        seconds = getattr(args, "time_budget", None)
        if seconds is not None:
            seconds = check_seconds(seconds, "--time-budget")
        with symbolic_budget(seconds):
            return args.run(args)
    except FlatInputError as exc:
        print(f"flatinput: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flatinput: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:    # the reader went away (flatinput ... | head): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())     # so that the exit's flush cannot fail too
        return 141                                # as a shell reports a tool SIGPIPE ended
    except OSError as exc:     # the environment: a full disk, a read-only folder, ...
        where = exc.filename or "writing the output"
        print(f"flatinput: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        if exc.errno == errno.ENOSPC and exc.filename is None:   # stdout: its exit flush too
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 2
    except RecursionError:     # a safety net: the parser bounds nesting before SymPy sees it
        print("flatinput: error: the model's expressions nest too deeply for SymPy "
              "(RecursionError); flatten them", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
