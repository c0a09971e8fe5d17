"""The folder ``OUT.partial/`` of a sweep under way, which an interrupted sweep
resumes from.

A sweep appends its finished chunks, in scenario order, to
``OUT.partial/rows.csv`` (the final CSV's own bytes) or, for Parquet and
Feather, to ``OUT.partial/rows.arrows`` (an Arrow IPC stream, which stays
readable up to its last complete chunk after a kill); ``sweep.json`` there
says which sweep the rows belong to.  On completion the rows become ``OUT``
in one step: the CSV is renamed, the stream is copied batch by batch into the
Parquet or Feather file.  No value is formatted twice, and no file is read
whole.  One sweep at a time writes there: it holds an exclusive lock on
``OUT.partial/lock`` from before it touches the folder until it is done, and
a second writer is refused.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
from typing import Any
from pathlib import Path

import numpy as np

from ..errors import FileError
from ..support.files import atomic_text, atomic_write, sync
from ..results.tables import (arrow_batch, arrow_schema, concatenate, csv_lines, read_table,
                              require_pyarrow, table_format)

__all__ = ["PartialTable", "ROW_GROUP", "finished_rows"]

#: Rows per Parquet row group and Feather record batch in a final file.
ROW_GROUP = 1 << 17

_PARTIAL_VERSION = 2

#: The files a partial folder holds.
_OURS = frozenset({"sweep.json", "rows.csv", "rows.arrows", "rows.new", "lock"})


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
        What the rows depend on (:meth:`flatinput.sweeps.preparation.SweepSpec.fingerprint`).
    columns : list of str
        The columns, in order.
    resume : bool
        Keep the rows an interrupted run left (else start afresh).
    provenance : dict, optional
        What made the rows (model, reference, options, version): the final file's
        schema metadata under ``flatinput`` (Parquet, Feather), or the sidecar
        ``<out>.provenance.json`` (CSV), written when the rows are complete.
    """

    def __init__(self, out: Path, fingerprint: str, columns, resume: bool,
                 provenance: dict | None = None):
        self.out, self.columns = Path(out), list(columns)
        self.provenance = json.dumps(provenance or {}, default=repr, sort_keys=True)
        self.sidecar = Path(str(out) + ".provenance.json")
        self.format = table_format(out)
        self.pa: Any = (require_pyarrow(f"writing {self.out.suffix} files")
                   if self.format != "csv" else None)
        self.folder = Path(str(out) + ".partial")
        self.rows = self.folder / ("rows.csv" if self.format == "csv" else "rows.arrows")
        self._meta = {"flatinput sweep": fingerprint, "version": _PARTIAL_VERSION,
                      "columns": self.columns, "format": self.format}
        # The rows file and (Arrow formats) its stream writer, open from _start or
        # resume until finish.
        self._handle: Any = None
        self._writer: Any = None
        self._lock: int | None = None
        self.done = 0
        resuming = resume and (self.folder.exists() or self.folder.is_symlink())
        if resuming:
            self._check_folder()
        elif self.folder.is_symlink() or (self.folder.exists() and not self.folder.is_dir()):
            self.folder.unlink()
        elif self.folder.is_dir() and not {p.name for p in self.folder.iterdir()} <= _OURS:
            raise FileError("exists and holds files that are not a sweep's rows; "
                             "remove it or choose another --out", str(self.folder))
        self._take_lock()
        try:
            self._remove_stale_temporaries()
            if resuming:
                self._check()
            else:
                self._start()
        except BaseException:
            self.close()
            raise

    def _take_lock(self) -> None:
        """Hold ``lock`` in the folder (created if need be), or refuse: another sweep
        writes there.  The lock file is the one in the folder at the path (a sweep
        that finished may have removed both meanwhile: then try again)."""
        for _ in range(10):
            self.folder.mkdir(exist_ok=True)
            path = self.folder / "lock"
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
            except FileNotFoundError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise FileError("another sweep is writing these rows (its partial folder "
                                 "is locked); wait for it to end, or choose another --out",
                                 str(self.folder)) from None
            try:
                current = os.stat(path, follow_symlinks=False).st_ino
            except FileNotFoundError:
                current = None
            if current == os.fstat(fd).st_ino:
                self._lock = fd
                return
            os.close(fd)
        raise FileError("the partial folder keeps being replaced by another sweep; "
                         "choose another --out", str(self.folder))

    def _remove_stale_temporaries(self) -> None:
        """The hidden temporary files of ``OUT`` that a killed conversion left (named by
        :func:`~flatinput.support.files.atomic_write`); under the lock no other sweep writes one."""
        pattern = re.compile(rf"\.{re.escape(self.out.stem)}-[a-z0-9_]{{8}}"
                             rf"{re.escape(self.out.suffix)}")
        for path in self.out.parent.iterdir():
            if pattern.fullmatch(path.name) and path.is_file() and not path.is_symlink():
                path.unlink()

    def _start(self) -> None:
        for path in self.folder.iterdir():
            if path.name in _OURS and path.name != "lock":
                path.unlink()
        atomic_text(self.folder / "sweep.json", json.dumps(self._meta))
        self._handle = open(self.rows, "wb")
        if self.format == "csv":
            self._handle.write((",".join(self.columns) + "\n").encode())
        else:
            self._writer = self.pa.ipc.new_stream(self._handle,
                                                  arrow_schema(self.pa, self.columns))
        self._sync()

    def _check_folder(self) -> None:
        """A folder to resume in: this process's own kind of folder, not a link."""
        if self.folder.is_symlink():
            # a resume truncates and appends: never to a file elsewhere
            raise FileError("the partial folder or its rows are a symbolic link; flatinput "
                             "resumes only from files it wrote; remove it", str(self.folder))
        if not self.folder.is_dir():
            raise FileError("the partial file was left by an older flatinput (a file, not a "
                             "folder); remove it or run without --resume", str(self.folder))

    def _check(self) -> None:
        if self.rows.is_symlink():
            raise FileError("the partial folder or its rows are a symbolic link; flatinput "
                             "resumes only from files it wrote; remove it", str(self.folder))
        try:
            meta = json.loads((self.folder / "sweep.json").read_text())
        except (OSError, ValueError):
            meta = None
        if not isinstance(meta, dict) or meta.get("flatinput sweep") != self._meta[
                "flatinput sweep"] or meta.get("version") != _PARTIAL_VERSION:
            raise FileError("the partial folder belongs to a different sweep; remove it or "
                             "run without --resume", str(self.folder))
        if meta != self._meta:
            raise FileError("the partial folder has other columns or another format; "
                             "remove it", str(self.folder))
        if not self.rows.is_file():
            raise FileError(f"the partial folder has no {self.rows.name}; remove it",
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
            raise FileError("the partial rows are not the first scenarios in order; "
                             "remove the folder", str(self.folder))
        self._sync()
        return {c: loaded[c] for c in wanted}

    def _recover_csv(self, wanted) -> dict:
        _cut_torn_line(self.rows)
        with open(self.rows, "rb") as handle:
            header = handle.readline().decode().rstrip("\n")
        if header.split(",") != self.columns:
            raise FileError("the partial rows have other columns; remove the folder",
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
        parts = []
        try:
            writer = pa.ipc.new_stream(sink, arrow_schema(pa, self.columns))
            for batch in _complete_batches(pa, self.rows):
                # a failed write (a full disk) is no torn batch: it propagates, and
                # the old stream stays as it was for the next resume
                writer.write_batch(batch)
                parts.append({c: batch.column(c).to_numpy(zero_copy_only=False)
                              for c in {"scenario", *wanted}})
            sink.flush()
            os.fsync(sink.fileno())
        except BaseException:
            sink.close()
            fresh.unlink()
            raise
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
            self._close_files()
            atomic_text(self.sidecar, self.provenance + "\n")
            os.replace(self.rows, self.out)
            sync(self.out.parent)
        else:
            self._writer.close()
            self._close_files()
            atomic_write(self.out, self._convert)
        for path in self.folder.iterdir():     # the lock last, while it is held
            if path.name != "lock":
                path.unlink()
        (self.folder / "lock").unlink()
        self.folder.rmdir()
        self._release()

    def _convert(self, target: str) -> None:
        """Copy the stream into a Parquet or Feather file, ROW_GROUP rows at a time."""
        pa = self.pa
        schema = arrow_schema(pa, self.columns).with_metadata({"flatinput": self.provenance})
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
        """Close the files and give up the lock (the rows stay for a resume)."""
        self._close_files()
        self._release()

    def _close_files(self) -> None:
        if self._handle is not None and not self._handle.closed:
            self._handle.close()

    def _release(self) -> None:
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


def _complete_batches(pa, path: Path):
    """The record batches of the stream at ``path`` up to the first torn one (a kill or
    a full disk during a write leaves one at the end)."""
    with open(path, "rb") as source:
        try:
            reader = pa.ipc.open_stream(source)
        except (pa.ArrowInvalid, OSError):
            return                                   # not even the schema was written
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError):
                return                               # the torn last batch
            yield batch


def finished_rows(out: Path, fingerprint: str) -> dict | None:
    """The rows of ``out`` where it is the finished file of the sweep ``fingerprint``
    (its provenance names that sweep and counts its rows), else None."""
    out = Path(out)
    if not out.is_file() or Path(str(out) + ".partial").exists():
        return None
    try:
        if table_format(out) == "csv":
            provenance = json.loads(Path(str(out) + ".provenance.json").read_text())
        else:
            pa = require_pyarrow(f"reading {out.suffix} files")
            if table_format(out) == "parquet":
                import pyarrow.parquet
                schema = pyarrow.parquet.read_schema(out)
            else:
                with pa.memory_map(str(out)) as source:
                    schema = pa.ipc.open_file(source).schema
            provenance = json.loads((schema.metadata or {})[b"flatinput"])
        if not isinstance(provenance, dict) or provenance.get("sweep") != fingerprint:
            return None
        rows = read_table(out)
    except (OSError, ValueError, KeyError, FileError):   # not ours, or damaged: run it again
        return None
    return rows if len(rows.get("scenario", ())) == provenance.get("scenarios") else None
