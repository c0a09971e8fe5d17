"""What ``flatinput simulate`` writes and prints, and the record that makes a compiled
run again for the same command line without the design.

A run on the compiled kernel (``--engine numba``) keeps, as the record of its command
line (:mod:`flatinput.sweeps.replay` names and checks it), the kernel's call as plain
data (:class:`~flatinput.engines.compiled_run.CompiledRun`), the run's warnings and
where it wrote its files.  The same command again runs the cached kernel from the
record and writes and prints through :func:`show_run`, as the first run did: no
SymPy.  The Python engine is not replayed: it measures each step's time anew.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..engines.compiled_run import CompiledRun
from ..results.metrics import Tolerance
from ..results.tables import numbers_csv
from ..support.files import atomic_text, json_text
from ..sweeps.replay import given_path, load_record, model_unchanged, save_record

__all__ = ["show_run", "record_run", "replay_run"]


def show_run(result, json_path=None, csv_path=None, plot_path=None) -> int:
    """Write the run's files (``--json``, ``--csv``, ``--plot``), print its warnings
    on stderr and its status, verdict and metrics; returns the exit code."""
    if json_path:
        atomic_text(json_path, json_text(result.to_dict(), indent=1))
    if csv_path:
        x = np.asarray(result.x).reshape(len(result.t), -1)
        atomic_text(csv_path, numbers_csv(
            ["t", *result.settings["states"], "u", "u_f", "y", "y_ref", "error"],
            [result.t, *x.T, result.u, result.u_f, result.y, result.y_ref, result.error]))
    if plot_path:
        from ..results.plotting import plot_run   # matplotlib only when a figure is asked for
        plot_run(result, plot_path)
    for warning in result.warnings:
        print(f"flatinput: warning: {warning}", file=sys.stderr)
    when = "" if result.status_time is None else f" at t = {result.status_time:.4g}"
    print(f"status: {result.status}{when}: {result.message}")
    settled, metrics = result.metrics["rms_error_settled"], result.metrics
    bound = Tolerance.of_run(result.settings).bound(metrics["reference_range"],
                                                    metrics["initial_error"])
    print(f"tracked: {'yes' if result.tracked else 'no'} (settled RMS error "
          f"{'-' if settled is None else f'{settled:.3g}'}, tolerance {bound:.3g})")
    print(f"controller: {result.settings['controller']}")      # (what auto chose)
    for key, value in metrics.items():
        print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
    return 0 if result.status == "ok" else 1


def record_run(key: str, model_argument: str, source: str, result, json_path, csv_path,
               plot_path) -> None:
    """Keep, as the record ``key``, what :func:`replay_run` needs to make the compiled
    run ``result`` of the model file ``source`` again; nothing for another engine's."""
    run = result.compiled_run
    if isinstance(run, CompiledRun) and Path(source).is_file():
        save_record(key, model_argument, source, {
            "command": "simulate", "run": run.to_json(), "warnings": list(result.warnings),
            "files": [json_path, csv_path, plot_path]})


def replay_run(argv) -> int | None:
    """Run the command line ``argv`` (``simulate ...``) again from its record, writing
    and printing what it did; None where there is no usable record."""
    record = load_record(argv)
    try:
        if record is None or record["command"] != "simulate" or not model_unchanged(record):
            return None
        run = CompiledRun.from_json(record["run"])
        warnings = [str(text) for text in record["warnings"]]
        json_path, csv_path, plot_path = (None if f is None else str(f)
                                          for f in record["files"])
        for path, flag in ((json_path, "--json"), (csv_path, "--csv"), (plot_path, "--plot")):
            if (Path(path) if path else None) != given_path(argv, flag):    # (argv's, only)
                return None
        module = run.kernel()
        if module is None:
            return None
        result = run.run(module)
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return None          # (not a record this code wrote: the command runs as usual)
    result.warnings = warnings
    return show_run(result, json_path, csv_path, plot_path)
