"""The ``flatinput`` command-line tool.

Every :class:`~flatinput.errors.FlatInputError` is printed as one line on
stderr and ends the program with exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from . import __version__
from .errors import FlatInputError

__all__ = ["main"]


def _cmd_models(args: argparse.Namespace) -> int:
    from .models import list_models
    from .system import load_model

    for name in list_models():
        system = load_model(name)
        print(f"{name:<22} n={system.n}  {system.name}: {system.description}")
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    from .design import design
    from .report import design_to_json
    from .system import load_model

    result = design(load_model(args.model), alpha=args.alpha, backend=args.backend)
    text = {
        "json": lambda: design_to_json(result) + "\n",
        "text": result.to_text,
        "markdown": result.to_markdown,
        "latex": result.to_latex,
    }[args.format]()
    sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``flatinput`` command."""
    parser = argparse.ArgumentParser(
        prog="flatinput",
        description="Trajectory tracking with flat inputs and a dynamic compensator.")
    parser.add_argument("--version", action="version", version=f"flatinput {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    models = commands.add_parser("models", help="list the built-in models")
    models.set_defaults(run=_cmd_models)

    design = commands.add_parser("design", help="derive the flat-input design of a model")
    design.add_argument("model", metavar="MODEL", help="model file (YAML) or built-in name")
    design.add_argument("--alpha", metavar="EXPR",
                        help="free factor of gamma (default: the model's alpha, else det Q)")
    design.add_argument("--format", choices=("text", "markdown", "latex", "json"),
                        default="text", help="output format (default: text)")
    design.add_argument("--backend", choices=("auto", "symengine", "sympy"), default="auto",
                        help="symbolic differentiation engine (default: auto)")
    design.set_defaults(run=_cmd_design)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except FlatInputError as exc:
        print(f"flatinput: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flatinput: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
