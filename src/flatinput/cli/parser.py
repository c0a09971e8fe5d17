"""The argument parser of the ``flatinput`` tool: its commands, their options and help."""

from __future__ import annotations

import argparse
import os

from .. import __version__
from ..support.budget import DESIGN_SECONDS
from ..errors import capped
from ..laws.registry import (COMPENSATORS, CONTROLLERS, DEFAULT_COMPENSATOR,
                              DEFAULT_CONTROLLER, ENGINES)
from ..laws.sensing import OBSERVERS
from ..studies.compare import DEFAULT_CONTROLLERS
from .commands import (analyze_command, cache_command, compare_command, design_command,
                       export_command, invert_command, models_command, reproduce_command,
                       simulate_command, sweep_command)


EXIT_CODES = """exit codes:
  0    done (simulate: the run ended ok)
  1    simulate: the run ended otherwise (left_domain, singular, diverged)
  2    bad input or options, or the method does not apply (one line on stderr)
  130  interrupted (Ctrl-C)
  143  terminated (SIGTERM; a sweep keeps its finished rows)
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
    for add in (_add_design_commands, _add_simulation_commands, _add_sweep_commands,
                _add_export_command, _add_tool_commands):
        add(commands)
    return parser


def _add_design_commands(commands) -> None:
    """models, design, analyze."""
    models = commands.add_parser("models", help="list the built-in models")
    models.set_defaults(run=models_command)

    design = commands.add_parser("design", help="derive the flat-input design of a model")
    _add_design_options(design)
    design.add_argument("--standalone", action="store_true",
                        help="with --format latex: a complete document instead of a fragment")
    design.add_argument("--format", choices=("text", "markdown", "latex", "json", "html"),
                        default="text", help="output format (default: text); html is a "
                        "self-contained page with the figure of a default run")
    design.set_defaults(run=design_command)

    ana = commands.add_parser("analyze", help="equilibria and internal dynamics where the "
                              "output is held")
    _add_design_options(ana)
    ana.add_argument("--output-values", metavar="A,B,...", help="held outputs y* to analyse")
    ana.add_argument("--output-range", metavar="A:B:COUNT",
                     help="COUNT held outputs from A to B (default: 11 over the output's "
                          "range on the design domain)")
    ana.add_argument("--json", metavar="FILE.json", help="write the analysis as JSON")
    ana.set_defaults(run=analyze_command)

    inv = commands.add_parser("invert", help="the bounded input that makes the output follow "
                              "a reference: stable inversion, non-minimum-phase too")
    _add_design_options(inv)
    target = inv.add_mutually_exclusive_group(required=True)
    target.add_argument("--transition", metavar="FROM,TO,DURATION[,T0]",
                        help="a rest-to-rest polynomial move of y from FROM to TO over "
                             "[T0, T0 + DURATION] (T0 default 0)")
    target.add_argument("--reference", metavar="EXPR",
                        help="y*(t), an expression in t, at rest (or nearly) outside --t-span")
    inv.add_argument("--t-span", metavar="T0,T1",
                     help="where the reference moves (with --reference; required there)")
    inv.add_argument("--preview", type=float,
                     help="pre-actuation time before T0 (default: what leaves out < 1e-10)")
    inv.add_argument("--post", type=float,
                     help="post-actuation time after T1 (default: what leaves out < 1e-10)")
    inv.add_argument("--near-input", type=float,
                     help="start on the equilibrium whose input is nearest this (default: "
                          "the one nearest the model's initial_state)")
    inv.add_argument("--samples", type=int, default=2001, help="rows of the table (2001)")
    inv.add_argument("--csv", metavar="FILE.csv", help="write t, y*, u*, its derivatives, x*")
    inv.add_argument("--json", metavar="FILE.json", help="write the summary and the table")
    inv.add_argument("--plot", metavar="FILE.png", help="write a figure of y*, u*, x*")
    inv.set_defaults(run=invert_command)


def _add_simulation_commands(commands) -> None:
    """simulate."""
    sim = commands.add_parser("simulate", help="simulate the sampled-data closed loop")
    _add_design_options(sim)
    sim.add_argument("--reference", required=True, metavar="EXPR",
                     help="y*(t), an expression in t, e.g. '0.5*sin(0.5*t)'")
    sim.add_argument("--x0", metavar="A,B,...", help="initial state (default: the model's)")
    _add_loop_options(sim)
    sim.add_argument("--integrator", default="rk4",
                     help="rk4 or a solve_ivp method (RK45, DOP853, LSODA, ...)")
    sim.add_argument("--engine", choices=("python", "numba"), default="python",
                     help="the reference engine, or the compiled kernel (numba: compiles "
                          "once per design and law, then runs in milliseconds)")
    sim.add_argument("--plot", metavar="FILE.png", help="write a figure")
    sim.add_argument("--json", metavar="FILE.json", help="write the run as JSON")
    sim.add_argument("--csv", metavar="FILE.csv", help="write the trajectories as CSV")
    sim.set_defaults(run=simulate_command)


def _add_sweep_commands(commands) -> None:
    """sweep, compare."""
    swp = commands.add_parser("sweep", help="one closed loop over many scenarios")
    _add_scenario_options(swp)
    swp.add_argument("--out", required=True, metavar="FILE",
                     help="the table: FILE.csv, or FILE.parquet, FILE.feather (need pyarrow)")
    swp.add_argument("--resume", action="store_true",
                     help="continue an interrupted sweep (a finished one is read back)")
    swp.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address")
    swp.add_argument("--chunk-size", type=int,
                     help="scenarios per chunk (default 100, 10000 on the compiled kernel); "
                          "memory grows with it")
    swp.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="progress bar (default: when stderr is a terminal)")
    swp.add_argument("--engine", choices=("auto", *ENGINES), default="auto",
                     help="simulation engine (default: numba where it applies, else python)")
    swp.add_argument("--metrics", metavar="NAME,...",
                     help="metric columns to measure (default: all); fewer make the compiled "
                          "kernel faster")
    swp.set_defaults(run=sweep_command)
    cmp = commands.add_parser("compare", help="several controllers over the same scenarios")
    _add_scenario_options(cmp)
    cmp.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                     help="comma-separated specs (default: %(default)s)")
    cmp.add_argument("--title", help="report title")
    cmp.add_argument("--out", required=True, metavar="DIR")
    cmp.add_argument("--resume", action="store_true",
                     help="read back the controllers this comparison finished in DIR, "
                          "continue an interrupted one, run the rest")
    cmp.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="a line per controller with the time left at the pace so far "
                          "(default: when stderr is a terminal)")
    cmp.set_defaults(run=compare_command)


def _add_export_command(commands) -> None:
    """export (C99)."""
    exp = commands.add_parser("export", help="export the discrete controller as C99 code")
    _add_design_options(exp)
    exp.add_argument("--c", required=True, metavar="DIR", help="folder for <name>_controller.h/.c")
    exp.add_argument("--compensator", default=DEFAULT_COMPENSATOR,
                     choices=[k for k, cls in COMPENSATORS.items() if "c" in cls.exports])
    exp.add_argument("--dt", type=float, default=0.1, help="controller period (default 0.1)")
    exp.add_argument("--controller", default=DEFAULT_CONTROLLER,
                     choices=[DEFAULT_CONTROLLER,
                              *(k for k, cls in CONTROLLERS.items() if "c" in cls.exports)],
                     help="auto (the default: sampled; predictive where the relative "
                          "degree is singular on the domain; feedback where det Q vanishes "
                          "there too), sampled (its step takes the reference at t, "
                          "t + dt/2, t + dt), predictive (its step takes the reference "
                          "previewed over the horizon), feedback, shaped (the demand "
                          "shaped by a rollout search; its step takes the reference "
                          "previewed too), or inversion (tables for one "
                          "reference: --transition or --reference, and --t-final)")
    exp.add_argument("--controller-options", metavar="NAME=V,...",
                     help="the law's options, baked into the code; shaped: horizon "
                          "(20), delta (1), substeps (1), domain_margin (0.02), root_margin "
                          "(0.5); predictive: horizon (20), iterations (10), "
                          "first_iterations (30), input_rate_weight (1e-5), terminal_weight "
                          "(1), domain_margin (0.02), substeps (2)")
    exp_target = exp.add_mutually_exclusive_group()
    exp_target.add_argument("--transition", metavar="FROM,TO,DURATION[,T0]",
                            help="inversion: a rest-to-rest move of y starting at T0 (0)")
    exp_target.add_argument("--reference", metavar="EXPR", help="inversion: y*(t)")
    exp.add_argument("--t-final", type=float, help="inversion: the tables' horizon")
    for name in ("u-min", "u-max", "du-max"):
        exp.add_argument(f"--{name}", type=float, help="the actuator's limit the struct starts "
                         "with (default: the model's, else none)" if name == "u-min" else None)
    _add_sensing_options(exp)
    exp_gains = exp.add_mutually_exclusive_group()
    exp_gains.add_argument("--gains", metavar="L0,L1,...")
    exp_gains.add_argument("--poles", metavar="P1,P2,...", help="as --poles=-1,-1,-1")
    exp.set_defaults(run=export_command)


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
    command.add_argument("--mismatch", action="append", default=[], metavar="PARAM=lo%:hi%:count",
                         help="the plant's parameter PARAM from lo to hi per cent off nominal "
                              "(the controller keeps the nominal): a grid axis of its values")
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
    sim.add_argument("--controller", choices=[DEFAULT_CONTROLLER, *CONTROLLERS],
                     default=DEFAULT_CONTROLLER,
                     help="auto (the default: sampled, u[k] by what holding it does; "
                          "predictive, NMPC's plan, where the relative degree is singular "
                          "on the domain; feedback where det Q vanishes there too), "
                          "sampled, predictive, feedback (the demand at t_k), feedforward, "
                          "shaped (feedback with the demand shaped by a rollout search), "
                          "nmpc, or a baseline")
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
    sim.add_argument("--u-min", type=float, help="the actuator's lower bound on u (default: "
                     "the model's u_min, else none)")
    sim.add_argument("--u-max", type=float, help="the actuator's upper bound on u")
    sim.add_argument("--du-max", type=float, help="the actuator's bound on |du/dt| (per unit "
                     "time); the laws keep the applied input, and time_at_limit says how "
                     "long a limit held it")
    _add_sensing_options(sim)
    sim.add_argument("--noise", metavar="STD|NAME=STD,...",
                     help="measurement noise's standard deviation on every measured "
                          "channel, or per channel as y=1e-3,x3=1e-2 (simulate only)")
    sim.add_argument("--noise-seed", type=int, default=0,
                     help="seed of the noise (a sweep's scenario i: seed + i)")
    sim.add_argument("--continue-outside-domain", action="store_true",
                     help="keep integrating after the state leaves the design domain")
    sim.add_argument("--tolerance", type=float, default=0.05, metavar="REL",
                     help="a run tracked if it ends ok with its settled RMS error within "
                          "REL times the reference's range (default 0.05) ...")
    sim.add_argument("--tolerance-floor", type=float, default=1e-3, metavar="ABS",
                     help="... and never less than ABS, in the output's units (default 1e-3)")


def _add_sensing_options(command) -> None:
    """--measured, --observer, --observer-options (simulate, sweep, compare, export)."""
    command.add_argument("--measured", metavar="EXPRS",
                         help="what the sensors measure, e.g. 'y' or 'x1,x3' (default: the "
                              "model's measured, else the whole state); with less than the "
                              "state an observer is needed")
    command.add_argument("--observer", choices=OBSERVERS, default=None,
                         help="ekf: the law reads an extended Kalman filter's estimate of "
                              "the state; highgain: a high-gain observer's, from y alone "
                              "(default none: the law reads the measured state)")
    command.add_argument("--observer-options", metavar="NAME=V,...",
                         help="ekf: process_std (0.001), initial_std (0.01), "
                              "measurement_std (the noise's; in C 1e-6 until set), substeps "
                              "(4), and a constant it estimates too: parameter=NAME or "
                              "disturbance=STATE (added to that state's equation), "
                              "constant_std (0.01), constant_initial_std (0.1), "
                              "certainty_equivalence (0; 1: shaped and nmpc predict with "
                              "the estimate); highgain: bandwidth (0.1/dt), substeps (4)")


def _add_tool_commands(commands) -> None:
    """cache, reproduce."""
    cache = commands.add_parser("cache", help="the compiled-kernel cache: its size, or clear it")
    cache.add_argument("action", choices=("info", "clear"), nargs="?", default="info")
    cache.set_defaults(run=cache_command)
    rep = commands.add_parser("reproduce", help="regenerate the seed's pendulum example")
    rep.add_argument("--out", default="reproduce-out", help="output folder")
    rep.set_defaults(run=reproduce_command)
