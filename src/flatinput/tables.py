"""Sweep result tables on disk: CSV, Parquet and Feather (Arrow IPC) files, and
the folder ``OUT.partial/`` that an interrupted sweep resumes from.

A sweep appends its finished chunks, in scenario order, to
``OUT.partial/rows.csv`` (the final CSV's own bytes) or, for Parquet and
Feather, to ``OUT.partial/rows.arrows`` (an Arrow IPC stream, which stays
readable up to its last complete chunk after a kill); ``sweep.json`` there
says which sweep the rows belong to.  On completion the rows become ``OUT``
in one step: the CSV is renamed, the stream is copied batch by batch into the
Parquet or Feather file.  No value is formatted twice, and no file is read
whole.

CSV text is written by pyarrow when it is installed and otherwise by
:func:`csv_lines` in Python, which spells every value the same way (tested
byte for byte): numbers in their shortest round-trip form, positional for
decimal exponents -6 to 9 (``0.000125``, ``42``, ``-0.5``) and scientific
otherwise (``1e-7``, ``1.5e+10``); an empty field for NaN; ``true``/``false``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np

from .errors import ModelError
from .files import atomic_text, atomic_write, sync

__all__ = ["FORMATS", "table_format", "read_table", "csv_lines", "concatenate",
           "PartialTable", "require_pyarrow"]

#: Result-file formats by file extension.
FORMATS = {".csv": "csv", ".parquet": "parquet", ".feather": "arrow", ".arrow": "arrow"}

#: Rows per Parquet row group and Feather record batch in a final file.
ROW_GROUP = 1 << 17

_PARTIAL_VERSION = 2


def table_format(path: str | Path, field: str = "out") -> str:
    """``csv``, ``parquet`` or ``arrow``, from the file extension (else a ModelError
    naming ``field``)."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ModelError(f"cannot tell the format of {Path(path).name!r}: use a name ending in "
                         f"{', '.join(FORMATS)}", field=field)
    return FORMATS[suffix]


def require_pyarrow(purpose: str):
    """The pyarrow module, or a ModelError that says how to get it."""
    module = _pyarrow()
    if module is None:
        raise ModelError(f"{purpose} needs the optional dependency pyarrow: "
                         "pip install 'flatinput[arrow]'", field="out")
    return module


def _pyarrow():
    try:
        import pyarrow
        import pyarrow.csv  # noqa: F401  (submodules used below)
        import pyarrow.ipc  # noqa: F401
    except ImportError:
        return None
    return pyarrow


def _kind(name: str) -> str:
    """The type of a sweep column: scenario int, status text, tracked bool, the rest float."""
    return {"scenario": "int", "status": "str", "tracked": "bool"}.get(name, "float")


# --- writing ---------------------------------------------------------------------------

def csv_lines(columns, chunk: dict) -> bytes:
    """The CSV rows (no header) of the columns ``columns`` of ``chunk``."""
    pa = _pyarrow()
    if pa is not None and len(chunk[columns[0]]):
        buffer = io.BytesIO()
        pa.csv.write_csv(_batch(pa, columns, chunk, nan_as_null=True), buffer,
                         pa.csv.WriteOptions(include_header=False, quoting_style="none"))
        return buffer.getvalue()
    cells = []
    for name in columns:
        values = np.asarray(chunk[name])
        kind = _kind(name)
        if kind == "bool":
            cells.append(["true" if v else "false" for v in values.tolist()])
        elif kind == "float":
            cells.append(_float_texts(values.astype(float)))
        else:
            cells.append(list(map(str, values.tolist())))
    return "".join(",".join(row) + "\n" for row in zip(*cells)).encode()


def _float_texts(values: np.ndarray) -> list[str]:
    """Arrow's spelling of floats: ``repr`` already agrees for non-integral
    values in [1e-4, 1e10), the rest is respelled from its digits."""
    texts = list(map(repr, values.tolist()))
    size = np.abs(values)
    with np.errstate(invalid="ignore"):
        respell = ~((size >= 1e-4) & (size < 1e10)) | (values == np.floor(values))
    for i in np.flatnonzero(respell).tolist():
        texts[i] = _arrow_spelling(texts[i])
    return texts


def _arrow_spelling(text: str) -> str:
    """One float's ``repr`` text as Arrow spells it (see the module docstring)."""
    if text in ("nan", "inf", "-inf"):
        return "" if text == "nan" else text
    sign, text = ("-", text[1:]) if text.startswith("-") else ("", text)
    mantissa, _, exponent = text.partition("e")
    whole, _, fraction = mantissa.partition(".")
    digits = (whole + fraction).lstrip("0")
    if not digits.rstrip("0"):
        return sign + "0"
    # the value is 0.<digits> * 10**point
    point = int(exponent or 0) + len(whole) - (len(whole + fraction) - len(digits))
    digits = digits.rstrip("0")
    if -6 <= point - 1 < 10:
        if point <= 0:
            return f"{sign}0.{'0' * -point}{digits}"
        if point >= len(digits):
            return sign + digits + "0" * (point - len(digits))
        return f"{sign}{digits[:point]}.{digits[point:]}"
    tail = f".{digits[1:]}" if len(digits) > 1 else ""
    return f"{sign}{digits[0]}{tail}e{'+' if point >= 1 else '-'}{abs(point - 1)}"


def _schema(pa, columns):
    types = {"int": pa.int64(), "str": pa.string(), "bool": pa.bool_(), "float": pa.float64()}
    return pa.schema([(name, types[_kind(name)]) for name in columns])


def _batch(pa, columns, chunk, nan_as_null=False):
    """``chunk`` as an Arrow record batch (NaN as null for CSV's empty fields)."""
    schema = _schema(pa, columns)
    return pa.RecordBatch.from_arrays(
        [_array(pa, _kind(f.name), np.asarray(chunk[f.name]), nan_as_null) for f in schema],
        schema=schema)


def _array(pa, kind: str, values: np.ndarray, nan_as_null: bool):
    """One column as an Arrow array, built from its buffers: ``pyarrow.array``
    would import pandas (0.2-0.3 s) on its first call."""
    n = len(values)
    if kind == "str":
        labels, codes = np.unique(values.astype(str), return_inverse=True)
        encoded = [label.encode() for label in labels.tolist()]
        lengths = np.array([len(e) for e in encoded], dtype=np.int64)[codes.reshape(-1)]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
        data = b"".join([encoded[c] for c in codes.reshape(-1).tolist()])
        return pa.Array.from_buffers(pa.string(), n, [None, pa.py_buffer(offsets),
                                                      pa.py_buffer(data)])
    if kind == "bool":
        bits = np.packbits(values.astype(bool), bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    data = np.ascontiguousarray(values, dtype=np.int64 if kind == "int" else np.float64)
    valid = None
    if nan_as_null and kind == "float":
        missing = np.isnan(data)
        if missing.any():
            valid = pa.py_buffer(np.packbits(~missing, bitorder="little"))
    return pa.Array.from_buffers(pa.int64() if kind == "int" else pa.float64(), n,
                                 [valid, pa.py_buffer(data)])


def concatenate(parts, columns) -> dict:
    """Join column chunks and order them by scenario."""
    if not parts:
        return {c: np.array([], dtype={"str": object, "int": int, "bool": bool}.get(
            _kind(c), float)) for c in columns}
    joined = ({c: parts[0][c] for c in columns} if len(parts) == 1 else
              {c: np.concatenate([p[c] for p in parts]) for c in columns})
    scenario = joined["scenario"]
    if np.all(scenario[1:] > scenario[:-1]):     # one chunk, or chunks in order
        return joined
    order = np.argsort(scenario, kind="stable")
    return {c: v[order] for c, v in joined.items()}


# --- reading ---------------------------------------------------------------------------

def read_table(path: str | Path, columns=None) -> dict[str, np.ndarray]:
    """Read a sweep's CSV, Parquet or Feather file into column arrays.

    Parameters
    ----------
    path : str or Path
        The file; its extension gives the format.
    columns : sequence of str, optional
        Read only these columns.

    Returns
    -------
    dict
        Column name -> numpy array: ``scenario`` int, ``status`` text
        (object array), ``tracked`` bool, numbers float (NaN where a CSV
        field is empty), other text columns as object arrays.
    """
    path = Path(path)
    kind = table_format(path, field=str(path))
    if not path.is_file():
        raise ModelError(f"no such file: {path}", field=str(path))
    pa = _pyarrow()
    if kind == "csv" and pa is None:
        return _read_csv_python(path, columns)
    pa = require_pyarrow(f"reading {path.suffix} files")
    try:
        if kind == "csv":
            table = pa.csv.read_csv(path, convert_options=pa.csv.ConvertOptions(
                column_types={"scenario": pa.int64(), "status": pa.string(),
                              "tracked": pa.bool_()}, include_columns=columns))
        elif kind == "parquet":
            import pyarrow.parquet
            table = pyarrow.parquet.read_table(path, columns=columns)
        else:
            import pyarrow.feather
            table = pyarrow.feather.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as error:
        raise ModelError(f"cannot read the table: {str(error).splitlines()[0]}",
                         field=str(path)) from None
    return _from_arrow(pa, table)


def _from_arrow(pa, table) -> dict:
    out = {}
    for name, column in zip(table.column_names, table.columns):
        if pa.types.is_null(column.type):
            out[name] = np.full(len(column), np.nan)
        elif pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
            out[name] = np.asarray(column.to_numpy(zero_copy_only=False), dtype=object)
        else:
            values = column.to_numpy(zero_copy_only=False)
            kind = _kind(name)
            out[name] = values.astype({"int": int, "bool": bool}.get(kind, float)) if (
                values.dtype != object) else values
    return out


def _read_csv_python(path: Path, columns=None) -> dict:
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        return {}
    return _columns_from_rows(rows, list(columns or rows[0]))


def _columns_from_rows(rows, columns) -> dict:
    """CSV rows (strings) -> typed columns by :func:`_kind`; text that is not a
    number stays text."""
    out = {}
    for c in columns:
        raw = [r[c] for r in rows]
        kind = _kind(c)
        if kind == "str":
            out[c] = np.array(raw, dtype=object)
        elif kind == "bool":
            out[c] = np.array([v == "true" for v in raw], dtype=bool)
        elif kind == "int":
            out[c] = np.array([int(v) for v in raw], dtype=int)
        else:
            try:
                out[c] = np.array([float(v) if v != "" else np.nan for v in raw])
            except ValueError:
                out[c] = np.array(raw, dtype=object)
    return out


# --- the partial folder ------------------------------------------------------------------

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
            self._writer = self.pa.ipc.new_stream(self._handle, _schema(self.pa, self.columns))
        self._sync()

    def _check(self) -> None:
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
        with open(self.rows, "rb+") as handle:           # a torn last line is cut off
            size = handle.seek(0, os.SEEK_END)
            end = size
            while end > 0:
                handle.seek(max(0, end - 65536))
                block = handle.read(end - max(0, end - 65536))
                cut = block.rfind(b"\n")
                if cut >= 0:
                    end = max(0, end - 65536) + cut + 1
                    break
                end = max(0, end - 65536)
            handle.truncate(end)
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
        writer = pa.ipc.new_stream(sink, _schema(pa, self.columns))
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
            self._writer.write_batch(_batch(self.pa, self.columns, chunk))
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
        schema = _schema(pa, self.columns)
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
