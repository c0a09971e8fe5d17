"""Running a prepared sweep's scenarios, chunk by chunk, into its partial file and
its summary, with a progress bar; what the sweep says after it.  Needs no design
(a repeated command-line sweep runs through here without SymPy,
:mod:`flatinput.sweeps.replay`)."""

from __future__ import annotations

import importlib.util
import os
import signal
import sys

import numpy as np

from pathlib import Path

from ..errors import Terminated
from ..results.tables import concatenate
from .executors import execute
from .outcome import SweepSummary, SweepTable
from .partials import PartialTable, finished_rows
from .scenarios import chunks

__all__ = ["stream_sweep", "run_chunks", "explain_failures", "progress_and_chunks"]


def progress_and_chunks(progress, compiled: bool, rows: int, chunk_size) -> tuple[bool, int]:
    """Whether a sweep of ``rows`` scenarios shows a progress bar (``progress``, else
    where stderr is a terminal or in Jupyter), and its chunk size (``chunk_size``, else
    10,000 on the compiled kernel, whose threads a large chunk keeps busy, and 100 on the
    Python engine; with a bar, twenty steps of 1,000 scenarios at least)."""
    show = (sys.stderr.isatty() or "ipykernel" in sys.modules) if progress is None else progress
    if chunk_size is None:
        chunk_size = 10_000 if compiled else 100
        if compiled and show:
            chunk_size = min(chunk_size, max(1_000, -(-rows // 20)))
    return bool(show), int(chunk_size)


def stream_sweep(runs, table, columns: list, warnings: list, fingerprint: str,
                 provenance: dict | None, out, resume: bool, keep: bool, chunk_size: int,
                 jobs: int, scheduler, show: bool, explain):
    """Run the prepared sweep (``runs``: what :func:`~flatinput.sweeps.executors.run_chunk`
    takes) over ``table`` into ``out`` (its partial rows first) and its summary; the
    rows of a finished file of this very sweep (``fingerprint``) are read back with
    ``resume``.  ``explain()`` says what may explain untracked scenarios.  Returns the
    :class:`SweepTable` (``keep``) or the :class:`SweepSummary`."""
    verdict = ["tracked"] if "tracked" in columns else []
    summary = SweepSummary(warnings=warnings, path=None if out is None else Path(out),
                           tracked=0 if verdict else None)
    done = finished_rows(Path(out), fingerprint) if resume and out is not None else None
    if done is not None and list(done) == columns:   # this very sweep finished: read back
        summary.add(done)
        explain_failures(summary, explain)
        return SweepTable(done, warnings) if keep else summary
    partial = (PartialTable(Path(out), fingerprint, columns, resume, provenance)
               if out is not None else None)
    kept = run_chunks(runs, table, partial, summary, chunk_size, jobs, scheduler, show,
                      columns if keep else ["scenario", "status", *verdict], keep)
    explain_failures(summary, explain)
    if not keep:
        return summary
    return SweepTable(concatenate([k for k in kept if len(k["scenario"])], columns), warnings)


def explain_failures(summary: SweepSummary, explain) -> None:
    """Add to ``summary.warnings`` what may explain its untracked scenarios, if any
    (``explain``, from :func:`~flatinput.sweeps.preparation.prepare`)."""
    if summary.tracked is not None and summary.tracked < summary.scenarios:
        summary.warnings += [text for text in explain() if text not in summary.warnings]


def run_chunks(job, table, partial, summary: SweepSummary, chunk_size: int, jobs: int, scheduler,
         show: bool, recovered: list, keep: bool) -> list:
    """Run the scenarios not yet in ``partial``, streaming each finished chunk to it and
    counting it in ``summary``; returns the chunks (with the recovered ``recovered``
    columns first) when ``keep``.  SIGTERM stops it as Ctrl-C does: rows kept."""
    kept = []
    previous_handler = _raise_on_sigterm()
    try:
        if partial is not None:
            done = partial.recover(recovered)
            summary.add(done)
            if keep:
                kept.append(done)
        start = partial.done if partial is not None else 0
        # no more local processes than cores, nor than chunks to run
        jobs = max(1, min(jobs, len(os.sched_getaffinity(0)),
                          -(-(len(table) - start) // chunk_size)))
        with _progress_bar(len(table), start, show) as bar:
            for chunk in execute(job, chunks(np.arange(start, len(table)), table, chunk_size),
                                 jobs, scheduler):
                if partial is not None:
                    partial.append(chunk)
                summary.add(chunk)
                if keep:
                    kept.append(chunk)
                bar.update(len(chunk["scenario"]))
        if partial is not None:
            partial.finish()
    finally:
        signal.signal(signal.SIGTERM, previous_handler)
        if partial is not None:
            partial.close()
    return kept


def _raise_on_sigterm():
    def handler(signum, frame):
        raise Terminated("terminated")
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        return signal.getsignal(signal.SIGTERM)


def _progress_bar(total: int, done: int, enabled: bool):
    """A tqdm bar (scenarios, scenarios/s, time left): a widget in a notebook that
    has ipywidgets, text on stderr elsewhere."""
    if enabled and "ipykernel" in sys.modules and importlib.util.find_spec("ipywidgets"):
        from tqdm.notebook import tqdm
    else:
        from tqdm import tqdm
    return tqdm(total=total, initial=done, unit=" scenarios", unit_scale=True,
                disable=not enabled or total == 0, file=sys.stderr, smoothing=0.3,
                dynamic_ncols=True)
