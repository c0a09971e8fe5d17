"""The folder ``OUT.partial/`` of a sweep under way, which an interrupted sweep
resumes from.

A sweep appends its finished chunks, in scenario order, to
``OUT.partial/rows.csv`` (the final CSV's own bytes) or, for Parquet and
Feather, to ``OUT.partial/rows.arrows`` (an Arrow IPC stream, which stays
readable up to its last complete chunk after a kill); ``sweep.json`` there
says which sweep the rows belong to.  On completion the rows become ``OUT``
in one step: the CSV is renamed, the stream is copied batch by batch into the
Parquet or Feather file.  No value is formatted twice, and no file is read
whole.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from .errors import ModelError
from .files import atomic_text, atomic_write, sync
from .tables import (arrow_batch, arrow_schema, concatenate, csv_lines, read_table,
                     require_pyarrow, table_format)

__all__ = ["PartialTable", "ROW_GROUP"]

#: Rows per Parquet row group and Feather record batch in a final file.
ROW_GROUP = 1 << 17

_PARTIAL_VERSION = 2


def _cut_torn_line(path: Path, block: int = 65536) -> None:
    """Truncate ``path`` after its last newline: a kill can tear the last line."""
    with open(path, "rb+") as handle:
        end = handle.seek(0, os.SEEK_END)
        while end > 0:
            start = max(0, end - block)
            handle.seek(start)
            cut = handle.read(end - start).rfind(b"\n")
            if cut >= 0:
                handle.truncate(start + cut + 1)
                return
            end = start
        handle.truncate(0)


class PartialTable:
    """``OUT.partial/``: the finished rows of a sweep under way, in scenario order.

    Parameters
    ----------
    out : Path
        The final file; its extension gives the format.
    fingerprint : str
        What the rows depend on (:meth:`flatinput.sweep.SweepSpec.fingerprint`).
    columns : list of str
        The columns, in order.
    resume : bool
        Keep the rows an interrupted run left (else start afresh).
    """

    def __init__(self, out: Path, fingerprint: str, columns, resume: bool):
        self.out, self.columns = Path(out), list(columns)
        self.format = table_format(out)
        self.pa = (require_pyarrow(f"writing {self.out.suffix} files")
                   if self.format != "csv" else None)
        self.folder = Path(str(out) + ".partial")
        self.rows = self.folder / ("rows.csv" if self.format == "csv" else "rows.arrows")
        self._meta = {"flatinput sweep": fingerprint, "version": _PARTIAL_VERSION,
                      "columns": self.columns, "format": self.format}
        self._handle = self._writer = None
        self.done = 0
        if resume and (self.folder.exists() or self.folder.is_symlink()):
            self._check()
        else:
            self._start()

    def _start(self) -> None:
        if self.folder.is_dir() and not self.folder.is_symlink():
            ours = {"sweep.json", "rows.csv", "rows.arrows", "rows.new"}
            if not {p.name for p in self.folder.iterdir()} <= ours:
                raise ModelError("exists and holds files that are not a sweep's rows; "
                                 "remove it or choose another --out", str(self.folder))
            shutil.rmtree(self.folder)
        elif self.folder.exists() or self.folder.is_symlink():
            self.folder.unlink()
        self.folder.mkdir()
        atomic_text(self.folder / "sweep.json", json.dumps(self._meta))
        self._handle = open(self.rows, "wb")
        if self.format == "csv":
            self._handle.write((",".join(self.columns) + "\n").encode())
        else:
            self._writer = self.pa.ipc.new_stream(self._handle,
                                                  arrow_schema(self.pa, self.columns))
        self._sync()

    def _check(self) -> None:
        if self.folder.is_symlink() or self.rows.is_symlink():
            # a resume truncates and appends: never to a file elsewhere
            raise ModelError("the partial folder or its rows are a symbolic link; flatinput "
                             "resumes only from files it wrote; remove it", str(self.folder))
        if not self.folder.is_dir():
            raise ModelError("the partial file was left by an older flatinput (a file, not a "
                             "folder); remove it or run without --resume", str(self.folder))
        try:
            meta = json.loads((self.folder / "sweep.json").read_text())
        except (OSError, ValueError):
            meta = None
        if not isinstance(meta, dict) or meta.get("flatinput sweep") != self._meta[
                "flatinput sweep"] or meta.get("version") != _PARTIAL_VERSION:
            raise ModelError("the partial folder belongs to a different sweep; remove it or "
                             "run without --resume", str(self.folder))
        if meta != self._meta:
            raise ModelError("the partial folder has other columns or another format; "
                             "remove it", str(self.folder))
        if not self.rows.is_file():
            raise ModelError(f"the partial folder has no {self.rows.name}; remove it",
                             str(self.folder))

    def recover(self, columns=None) -> dict:
        """Reopen the rows of an interrupted run (a torn last chunk is dropped)
        and return ``columns`` of them (all by default); :attr:`done` counts them."""
        wanted = list(self.columns if columns is None else columns)
        if self._handle is not None:            # started afresh
            return concatenate([], wanted)
        if self.format == "csv":
            loaded = self._recover_csv(wanted)
        else:
            loaded = self._recover_stream(wanted)
        scenario = loaded["scenario"] if "scenario" in loaded else np.array([], int)
        self.done = len(scenario)
        if not np.array_equal(scenario, np.arange(self.done)):
            self.close()
            raise ModelError("the partial rows are not the first scenarios in order; "
                             "remove the folder", str(self.folder))
        self._sync()
        return {c: loaded[c] for c in wanted}

    def _recover_csv(self, wanted) -> dict:
        _cut_torn_line(self.rows)
        with open(self.rows, "rb") as handle:
            header = handle.readline().decode().rstrip("\n")
        if header.split(",") != self.columns:
            raise ModelError("the partial rows have other columns; remove the folder",
                             str(self.folder))
        needed = list(dict.fromkeys(["scenario", *wanted]))
        loaded = read_table(self.rows, needed)
        self._handle = open(self.rows, "ab")
        return loaded or concatenate([], needed)

    def _recover_stream(self, wanted) -> dict:
        """Copy the complete batches into a fresh stream, which stays open for
        the next ones (a kill during the copy leaves the old stream intact)."""
        pa = self.pa
        fresh = self.rows.with_suffix(".new")
        sink = open(fresh, "wb")
        writer = pa.ipc.new_stream(sink, arrow_schema(pa, self.columns))
        parts = []
        with open(self.rows, "rb") as source:
            try:
                for batch in pa.ipc.open_stream(source):
                    writer.write_batch(batch)
                    parts.append({c: batch.column(c).to_numpy(zero_copy_only=False)
                                  for c in {"scenario", *wanted}})
            except (pa.ArrowInvalid, OSError):
                pass                                      # the torn last batch
        os.replace(fresh, self.rows)
        self._handle, self._writer = sink, writer
        return concatenate(parts, ["scenario", *wanted]) if parts else concatenate(
            [], ["scenario", *wanted])

    def append(self, chunk: dict) -> None:
        """Add one finished chunk (the next scenarios in order) and flush it to disk."""
        if self.format == "csv":
            self._handle.write(csv_lines(self.columns, chunk))
        else:
            self._writer.write_batch(arrow_batch(self.pa, self.columns, chunk))
        self._sync()

    def _sync(self) -> None:
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def finish(self) -> None:
        """Make the rows the final file (atomically) and remove the folder."""
        if self.format == "csv":
            self.close()
            os.replace(self.rows, self.out)
            sync(self.out.parent)
        else:
            self._writer.close()
            self.close()
            atomic_write(self.out, self._convert)
        shutil.rmtree(self.folder)

    def _convert(self, target: str) -> None:
        """Copy the stream into a Parquet or Feather file, ROW_GROUP rows at a time."""
        pa = self.pa
        schema = arrow_schema(pa, self.columns)
        if self.format == "parquet":
            import pyarrow.parquet
            writer = pyarrow.parquet.ParquetWriter(target, schema)
            write = writer.write_table
        else:
            writer = pa.ipc.new_file(target, schema)
            write = writer.write_table
        with open(self.rows, "rb") as source:
            group, rows = [], 0
            for batch in pa.ipc.open_stream(source):
                group.append(batch)
                rows += batch.num_rows
                if rows >= ROW_GROUP:
                    write(pa.Table.from_batches(group, schema).combine_chunks())
                    group, rows = [], 0
            if group or not rows:
                write(pa.Table.from_batches(group, schema).combine_chunks())
        writer.close()

    def close(self) -> None:
        """Close the files (the rows stay for a resume)."""
        if self._handle is not None and not self._handle.closed:
            self._handle.close()
