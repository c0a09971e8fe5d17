"""The ``flatinput`` command-line tool.

Every :class:`~flatinput.errors.FlatInputError` is printed as one line on
stderr and ends the program with exit code 2, without a traceback.
:mod:`~flatinput.cli.parser` holds the commands' options and
:mod:`~flatinput.cli.commands` what each command does.
"""

from __future__ import annotations

import errno
import importlib
import os
import sys
from typing import Sequence

from ..support.budget import check_seconds, symbolic_budget
from ..errors import FlatInputError, Terminated

__all__ = ["main", "load_design", "build_parser"]


#: The commands that a record can run again as they ran (their results follow from the
#: command line, the model file and flatinput's code alone): the module and function
#: that do it, imported only for those commands.
_REPLAYED = {"sweep": ("..sweeps.replay", "replay"),
             "export": ("..export.c_files", "replay_export"),
             "simulate": (".run_replay", "replay_run")}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        replayed = _REPLAYED.get(argv[0]) if argv else None
        if replayed is not None:         # the same command again: from its record, no SymPy
            module, function = replayed
            code = getattr(importlib.import_module(module, __name__), function)(argv)
            if code is not None:
                return code
        from .parser import build_parser
        args = build_parser().parse_args(argv)
        if replayed is not None:
            from ..sweeps.replay import replay_key
            args.replay = replay_key(argv)   # (the command writes its record under it)
        seconds = getattr(args, "time_budget", None)
        if seconds is not None:
            seconds = check_seconds(seconds, "--time-budget")
        with symbolic_budget(seconds):
            return args.run(args)
    except FlatInputError as exc:
        print(f"flatinput: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("flatinput: interrupted", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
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


def __getattr__(name: str):
    # (the commands and their options import every layer: loaded where they are used)
    if name == "load_design":
        from .commands import load_design
        return load_design
    if name == "build_parser":
        from .parser import build_parser
        return build_parser
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
