"""Sweep result tables on disk: CSV, Parquet and Feather (Arrow IPC) files.

CSV text is written by pyarrow when it is installed and otherwise by
:func:`csv_lines` in Python, which spells every value the same way (tested
byte for byte): numbers in their shortest round-trip form, positional for
decimal exponents -6 to 9 (``0.000125``, ``42.0``, ``-0.5``) and scientific
otherwise (``1e-7``, ``1.5e+10``), with ``.0`` after a float that would read as
an integer, so that CSV readers infer the dtypes the other formats hold; an
empty field for NaN; ``true``/``false``.  The counts
(:data:`~flatinput.results.metrics.COUNT_METRICS`) are integers in every format,
null (an empty CSV field) where an engine could not run the scenario; in memory
they are floats, NaN there, as numpy has no integer with a missing value.
:mod:`flatinput.sweeps.partials` streams a sweep's rows into these formats.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from ..errors import FileError
from .metrics import COUNT_METRICS

__all__ = ["FORMATS", "table_format", "read_table", "csv_lines", "numbers_csv", "concatenate",
           "require_pyarrow", "arrow_schema", "arrow_batch"]

#: Result-file formats by file extension.
FORMATS = {".csv": "csv", ".parquet": "parquet", ".feather": "arrow", ".arrow": "arrow"}



def table_format(path: str | os.PathLike, source: str | None = None) -> str:
    """``csv``, ``parquet`` or ``arrow``, from the file extension (else a FileError
    naming the file ``source``, or the ``out`` option)."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise FileError(f"cannot tell the format of {Path(path).name!r}: use a name ending in "
                         f"{', '.join(FORMATS)}", source, None if source else "out")
    return FORMATS[suffix]


def require_pyarrow(purpose: str, source: str | None = None):
    """The pyarrow module, or a FileError (naming the file ``source``, else the
    ``out`` option) that says how to get it."""
    module = _pyarrow()
    if module is None:
        raise FileError(f"{purpose} needs the optional dependency pyarrow: "
                         "pip install 'flatinput[arrow]'", source,
                         None if source else "out")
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
    """The type of a sweep column: scenario int, status text, tracked bool, the counts
    ``count`` (integers that may be missing), the rest float."""
    if name in COUNT_METRICS:
        return "count"
    return {"scenario": "int", "status": "str", "tracked": "bool"}.get(name, "float")


# --- writing ---------------------------------------------------------------------------

def csv_lines(columns, chunk: dict) -> bytes:
    """The CSV rows (no header) of the columns ``columns`` of ``chunk``."""
    pa = _pyarrow()
    if pa is not None and len(chunk[columns[0]]):
        import pyarrow.compute as pc
        batch = arrow_batch(pa, columns, chunk, nan_as_null=True)
        arrays = [_decimal(pa, pc, a, chunk[name]) if _kind(name) == "float" else a
                  for name, a in zip(batch.schema.names, batch.columns)]
        buffer = io.BytesIO()
        pa.csv.write_csv(pa.RecordBatch.from_arrays(arrays, names=batch.schema.names), buffer,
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
        elif kind == "count":
            cells.append(["" if v != v else str(int(v)) for v in values.astype(float).tolist()])
        else:
            cells.append(list(map(str, values.tolist())))
    return "".join(",".join(row) + "\n" for row in zip(*cells)).encode()


def numbers_csv(names, columns) -> str:
    """A CSV file's text: the header ``names``, then the float ``columns`` spelled as
    in sweep files (a trajectory: ``simulate --csv``, ``invert --csv``)."""
    keys = [f"_{i}" for i in range(len(names))]          # (every one a float column)
    chunk = {k: np.asarray(c, dtype=float) for k, c in zip(keys, columns)}
    body = csv_lines(keys, chunk) if len(chunk[keys[0]]) else b""
    return ",".join(names) + "\n" + body.decode()


def _decimal(pa, pc, array, values):
    """The float ``array`` (of ``values``) as Arrow's texts, with ``.0`` after those
    that would read as integers (``2``, ``-0``): a CSV reader then infers floats, as
    the other formats hold.  Arrow writes an integral value below 1e10 without a
    point or an exponent."""
    texts = pc.cast(array, pa.string())
    values = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        whole = np.isfinite(values) & (values == np.floor(values)) & (np.abs(values) < 1e10)
    if not whole.any():
        return texts
    # (a replace at the end appends; scalar arguments would import pandas, 0.2-0.3 s)
    appended = pc.utf8_replace_slice(texts, start=1 << 30, stop=1 << 30, replacement=".0")
    return pc.if_else(_array(pa, "bool", whole, False), appended, texts)


def _float_texts(values: np.ndarray) -> list[str]:
    """Arrow's spelling of floats: ``repr`` already agrees for non-integral
    values in [1e-4, 1e10), the rest is respelled from its digits; ``.0`` after
    those that would read as integers (see :func:`_decimal`)."""
    texts = list(map(repr, values.tolist()))
    size = np.abs(values)
    with np.errstate(invalid="ignore"):
        respell = ~((size >= 1e-4) & (size < 1e10)) | (values == np.floor(values))
    for i in np.flatnonzero(respell).tolist():
        text = _arrow_spelling(texts[i])
        texts[i] = text + ".0" if text and not any(c in text for c in ".en") else text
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


def arrow_schema(pa, columns):
    types = {"int": pa.int64(), "count": pa.int64(), "str": pa.string(), "bool": pa.bool_(),
             "float": pa.float64()}
    return pa.schema([(name, types[_kind(name)]) for name in columns])


def arrow_batch(pa, columns, chunk, nan_as_null=False):
    """``chunk`` as an Arrow record batch (NaN as null for CSV's empty fields)."""
    schema = arrow_schema(pa, columns)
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
        text = b"".join([encoded[c] for c in codes.reshape(-1).tolist()])
        return pa.Array.from_buffers(pa.string(), n, [None, pa.py_buffer(offsets),
                                                      pa.py_buffer(text)])
    if kind == "bool":
        bits = np.packbits(values.astype(bool), bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    valid = None
    if kind == "count" or (nan_as_null and kind == "float"):    # (a count's NaN: null always)
        missing = np.isnan(np.asarray(values, dtype=np.float64))
        if missing.any():
            valid = pa.py_buffer(np.packbits(~missing, bitorder="little"))
            values = np.where(missing, 0.0, values)
    whole = kind in ("int", "count")
    data = np.ascontiguousarray(values, dtype=np.int64 if whole else np.float64)
    return pa.Array.from_buffers(pa.int64() if whole else pa.float64(), n,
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
        field is empty or a count is null), other text columns as object arrays.
    """
    path = Path(path)
    kind = table_format(path, source=str(path))
    if not path.is_file():
        raise FileError("no such file", source=str(path))
    pa = _pyarrow()
    if kind == "csv" and pa is None:
        return _read_csv_python(path, columns)
    pa = require_pyarrow(f"reading {path.suffix} files", source=str(path))
    try:
        if kind == "csv":
            table = pa.csv.read_csv(path, convert_options=pa.csv.ConvertOptions(
                column_types={"scenario": pa.int64(), "status": pa.string(),
                              "tracked": pa.bool_(),
                              **dict.fromkeys(COUNT_METRICS, pa.int64())},
                include_columns=columns))
        elif kind == "parquet":
            import pyarrow.parquet
            table = pyarrow.parquet.read_table(path, columns=columns)
        else:
            import pyarrow.feather
            table = pyarrow.feather.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as error:
        raise FileError(f"cannot read the table: {str(error).splitlines()[0]}",
                         source=str(path)) from None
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
    """The CSV reader without pyarrow: every row must have the header's fields."""
    def refuse(problem):
        return FileError(f"cannot read the table: {problem}", source=str(path))
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise refuse("empty CSV file")
        rows = []
        for number, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise refuse(f"line {number} has {len(row)} fields for {len(header)} columns")
            rows.append(dict(zip(header, row)))
    wanted = list(columns or header)
    unknown = [c for c in wanted if c not in header]
    if unknown:
        raise refuse(f"no column {', '.join(unknown)}")
    try:
        return _columns_from_rows(rows, wanted)
    except ValueError as error:
        raise refuse(str(error)) from None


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
        elif kind in ("int", "count"):
            bad = next((v for v in raw if not v.lstrip("-").isdigit()
                        and not (kind == "count" and v == "")), None)
            if bad is not None:
                raise ValueError(f"column {c}: {bad!r} is not a whole number")
            out[c] = (np.array([int(v) for v in raw], dtype=int) if kind == "int" else
                      np.array([float(v) if v else np.nan for v in raw]))
        else:
            try:
                out[c] = np.array([float(v) if v != "" else np.nan for v in raw])
            except ValueError:
                out[c] = np.array(raw, dtype=object)
    return out
