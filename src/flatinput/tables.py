"""Sweep result tables on disk: the streamed ``OUT.partial`` file that a resumed
sweep reopens, the final CSV written atomically, and reading either back."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .errors import ModelError
from .files import atomic_write

__all__ = ["read_table", "open_partial", "append_rows", "write_final", "concatenate"]


def read_table(path: str | Path) -> dict:
    """Read a sweep CSV into column arrays (strings stay strings)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(row for row in handle if not row.startswith("#")))
    if not rows:
        return {}
    return _columns_from_rows(rows, list(rows[0]))


def open_partial(partial: Path, fingerprint: str, columns, resume: bool) -> dict:
    """Start or reopen OUT.partial; returns the finished scenarios as columns."""
    header = f"# flatinput sweep {fingerprint}\n"
    if not (resume and partial.exists()):
        with open(partial, "w", newline="") as handle:
            handle.write(header)
            csv.writer(handle).writerow(columns)
            handle.flush()
            os.fsync(handle.fileno())
        return {}
    text = partial.read_text()
    if not text.startswith(header):
        raise ModelError("the partial file belongs to a different sweep; remove it or run "
                         "without --resume", str(partial))
    complete = text[: text.rfind("\n") + 1]          # a torn last line is dropped
    if complete != text:
        partial.write_text(complete)
    lines = complete.splitlines()[1:]
    if lines and lines[0].split(",") != list(columns):
        raise ModelError("the partial file has other columns; remove it", str(partial))
    rows = {int(row["scenario"]): row for row in csv.DictReader(lines)}  # repeated rows once
    return _columns_from_rows(list(rows.values()), columns) if rows else {}


def _formatted(column: np.ndarray) -> list[str]:
    if column.dtype == bool:
        return ["true" if v else "false" for v in column]
    if column.dtype == object:
        return [str(v) for v in column]
    if column.dtype.kind in "iu":
        return [str(int(v)) for v in column]
    return ["" if np.isnan(v) else repr(float(v)) for v in column]


def _write_rows(handle, columns, table) -> None:
    csv.writer(handle).writerows(zip(*(_formatted(table[c]) for c in columns)))


def append_rows(partial: Path, columns, chunk) -> None:
    with open(partial, "a", newline="") as handle:
        _write_rows(handle, columns, chunk)
        handle.flush()
        os.fsync(handle.fileno())


def write_final(path: Path, columns, table) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as handle:
            csv.writer(handle).writerow(columns)
            _write_rows(handle, columns, table)
    atomic_write(path, write)


def concatenate(parts, columns) -> dict:
    """Join column chunks and order them by scenario."""
    if not parts:
        return {c: np.array([], dtype=object if c == "status" else float) for c in columns}
    joined = ({c: parts[0][c] for c in columns} if len(parts) == 1 else
              {c: np.concatenate([p[c] for p in parts]) for c in columns})
    scenario = joined["scenario"]
    if np.all(scenario[1:] > scenario[:-1]):     # one chunk, or chunks in order
        return joined
    order = np.argsort(scenario, kind="stable")
    return {c: v[order] for c, v in joined.items()}


def _columns_from_rows(rows, columns) -> dict:
    """CSV rows (strings) -> typed columns: scenario int, status str, the rest float."""
    out = {}
    for c in columns:
        raw = [r[c] for r in rows]
        if c == "status":
            out[c] = np.array(raw, dtype=object)
        elif c == "tracked":
            out[c] = np.array([v == "true" for v in raw], dtype=bool)
        elif c == "scenario":
            out[c] = np.array([int(v) for v in raw], dtype=int)
        else:
            try:
                out[c] = np.array([float(v) if v != "" else np.nan for v in raw])
            except ValueError:
                out[c] = np.array(raw, dtype=object)
    return out
