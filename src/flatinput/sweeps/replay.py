"""A command-line sweep run again as it was, without its design: no SymPy.

The first run of ``flatinput sweep ...`` on the compiled kernel keeps, beside its
plan, what its rows need once the kernels exist: the sweep as plain data
(:class:`~flatinput.sweeps.compiled.CompiledSweep`), how its scenarios are
drawn, its columns, warnings and provenance.  The record's name is a digest of
flatinput's code, the working folder and the command's words; it also holds a
digest of the model file.  The same command again (another ``--resume``, the
same sweep after a kill, a rerun) finds it and streams the rows through the same
code as the first run (:func:`~flatinput.sweeps.streaming.stream_sweep`): 0.8 s
of a 2.0 s 100-scenario pendulum sweep was the design and SymPy's import
(``benchmarks/replay.py``).  A
changed model file or code, a kernel gone from the cache, or a record that does
not read as one, runs the command as usual (and writes the record again).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import TypeGuard


from ..engines.kernel_cache import cache_dir
from ..errors import Terminated
from .compiled import CompiledSweep
from .outcome import SweepSummary
from ..support.cache_folder import read_record, write_record
from .plans import MAX_RECORDS, plan_key, plans_dir
from .scenarios import expand_scenarios, table_digest
from .streaming import progress_and_chunks, stream_sweep

__all__ = ["replay", "replay_key", "replayable", "record_replay", "save_record", "load_record",
           "given_path", "model_unchanged", "report", "interrupted"]


def replay_key(argv) -> str:
    """The record name of the command line ``argv`` (its words after ``flatinput``),
    run in this folder by this code."""
    return plan_key("replay", os.getcwd(), [str(a) for a in argv])


def given_path(argv, flag: str) -> Path | None:
    """The path the command line ``argv`` gives ``flag`` (``--out FILE`` or
    ``--out=FILE``; the last one), or None.  A replay writes where the command says,
    never where its record says: a record in the cache is not trusted with paths
    (an abbreviated flag is not read, and such a command runs as usual)."""
    found = None
    for word, after in zip(argv, [*argv[1:], None]):
        if word == flag and after is not None:
            found = after
        elif word.startswith(flag + "="):
            found = word[len(flag) + 1:]
    return None if found is None else Path(found)


def _record_path(key: str) -> Path:
    return plans_dir(cache_dir()) / f"replay-{key}.json"


def replayable(runs, out, keep: bool, random, seed, source: str) -> TypeGuard[CompiledSweep]:
    """Whether a sweep can be replayed: on the compiled kernel in this process, to a
    file, its scenarios drawn the same way each time, from a model file."""
    return (isinstance(runs, CompiledSweep) and out is not None and not keep
            and (not random or seed is not None) and Path(source).is_file())


def record_replay(key: str, model_argument: str, source: str, runs: CompiledSweep,
                  scenarios: dict, table, columns, warnings, fingerprint, provenance, out,
                  resume, chunk_size, progress, explain):
    """Write the record ``key`` of a sweep about to run; returns ``explain`` wrapped so
    that what it says (after the run, where scenarios did not track) is recorded too."""
    fields = {"command": "sweep", "compiled": runs.to_json(), "scenarios": scenarios,
              "table": table_digest(table), "columns": list(columns),
              "warnings": list(warnings), "fingerprint": fingerprint,
              "provenance": provenance, "out": str(out), "resume": bool(resume),
              "chunk_size": chunk_size, "progress": progress, "explain": None}
    save_record(key, model_argument, source, fields)

    def explained() -> list[str]:
        texts = list(explain())
        save_record(key, model_argument, source, {**fields, "explain": texts})
        return texts
    return explained


def save_record(key: str, model_argument: str, source: str, fields: dict) -> None:
    """Write the record ``key`` of a command line on the model file ``source`` (named
    ``model_argument`` there): ``fields``, and what says whether the model is the same
    (a cache that cannot be written, or a value JSON cannot hold, is skipped)."""
    path = _record_path(key)
    record = {**fields, "model_argument": str(model_argument),
              "argument_is_file": Path(model_argument).is_file(),
              "model": str(Path(source).resolve()), "model_digest": _digest(Path(source))}
    try:
        text = json.dumps(record)
    except (TypeError, ValueError):
        return
    write_record(path.parent, path.name, text, MAX_RECORDS)


def load_record(argv) -> dict | None:
    """The record of the command line ``argv``, or None."""
    try:
        record = json.loads(read_record(_record_path(replay_key(argv))))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def model_unchanged(record: dict) -> bool:
    """Whether the record's model argument still names the same file, with the same
    bytes (a file of a built-in model's name in this folder would now be loaded
    instead)."""
    return (Path(record["model_argument"]).is_file() == record["argument_is_file"]
            and _digest(Path(record["model"])) == record["model_digest"])


def replay(argv) -> int | None:
    """Run the command line ``argv`` (``sweep ...``) from its record, printing what the
    command prints; None where there is no usable record (run it as usual)."""
    record = load_record(argv)
    try:
        if record is None or record["command"] != "sweep" or not model_unchanged(record):
            return None
        compiled = CompiledSweep.from_json(record["compiled"])
        if not compiled.kernels_present():
            return None
        names, table = expand_scenarios(**record["scenarios"])
        if list(names) != list(compiled.names) or table_digest(table) != record["table"]:
            return None
        if Path(record["out"]) != given_path(argv, "--out"):
            return None
        explained = record["explain"]
        show, chunks = progress_and_chunks(record["progress"], True, len(table),
                                           record["chunk_size"])
        arguments = (compiled, table, list(record["columns"]), list(record["warnings"]),
                     str(record["fingerprint"]), record["provenance"], Path(record["out"]),
                     bool(record["resume"]), False, chunks, 1, None, show,
                     lambda: list(explained or []))
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return None
    try:
        summary = stream_sweep(*arguments)
    except KeyboardInterrupt as exc:
        return interrupted(record["out"], exc)
    return report(summary)


def report(summary: SweepSummary) -> int:
    """Print what ``flatinput sweep`` says after its rows: the warnings on stderr, then
    the summary; returns the exit code."""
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


def interrupted(out, exc: KeyboardInterrupt) -> int:
    """Say where an interrupted sweep's rows are; returns the exit code."""
    print(f"flatinput: interrupted; finished rows are kept in {out}.partial "
          "(rerun with --resume)", file=sys.stderr)
    return 143 if isinstance(exc, Terminated) else 130


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
