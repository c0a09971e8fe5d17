"""Result tables on disk: CSV, Parquet and Feather; one writer's bytes whatever is
installed; the partial folder after a kill; sweeps that keep nothing in memory."""

import csv
import errno
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import flatinput as fi
from flatinput.sweeps import partials
from flatinput.results import tables
from flatinput import read_table, sweep
from flatinput.engines.codegen import numba_available
from flatinput.sweeps.outcome import SweepSummary
from flatinput.results.metrics import TIMING_METRICS

from conftest import cached_design, on_the_default_kernel_worker

pa = pytest.importorskip("pyarrow")
import pyarrow.csv  # noqa: E402
import pyarrow.ipc  # noqa: E402

#: The law of the sweeps whose files and tables are tested here (as in ``_cli``): the
#: continuous one.  A file holds the same columns whichever law filled it, and the
#: default, the predictive plan, takes about four times as long on the Python engine.
LAW = dict(controller="feedback")


def _awkward_columns(count=20_000, seed=3):
    """Floats over the whole double range and at the format's edges, NaN, inf, -0."""
    rng = np.random.default_rng(seed)
    wide = rng.normal(size=count) * 10.0 ** rng.integers(-320, 308, count)
    near = rng.normal(size=count) * 10.0 ** rng.integers(-9, 13, count)
    whole = np.round(rng.normal(size=count) * 10.0 ** rng.integers(0, 20, count))
    edges = np.array([0.0, -0.0, 5e-324, 1.7976931348623157e308, 1e-4, 9.999999999999999e-05,
                      1e-6, 9.99999999999e-07, 1e10, 9999999999.999998, 0.5, 1.0, 2.0**53,
                      np.nan, np.inf, -np.inf, 123456.0, -1e-7, 1e-5])
    x = np.concatenate([wide, near, whole, edges])
    n = len(x)
    return ["scenario", "x", "status", "tracked", "y"], {
        "scenario": np.arange(n), "x": x,
        "status": np.array(["ok", "left_domain", "singular"] * (n // 3 + 1), dtype=object)[:n],
        "tracked": np.arange(n) % 3 == 0, "y": rng.permutation(x)}


def test_python_csv_writer_spells_every_value_as_pyarrow_does(monkeypatch):
    columns, chunk = _awkward_columns()
    arrow = tables.csv_lines(columns, chunk)
    monkeypatch.setattr(tables, "_pyarrow", lambda: None)
    python = tables.csv_lines(columns, chunk)
    assert python == arrow
    # and every number reads back as the very double written
    rows = list(csv.reader(io.StringIO(python.decode())))
    back = np.array([float(r[1]) if r[1] else np.nan for r in rows])
    np.testing.assert_array_equal(back, chunk["x"])
    assert np.array_equal(np.signbit(back), np.signbit(chunk["x"]))


def test_spelling_of_typical_values(monkeypatch):
    monkeypatch.setattr(tables, "_pyarrow", lambda: None)
    values = [0.1, 1.0, -0.0, 1e-5, 2.5e-7, 1e15, 1.5e10, 123.25, 1.23e-4]
    text = tables.csv_lines(["v"], {"v": np.array(values)}).decode().split()
    assert text == ["0.1", "1.0", "-0.0", "0.00001", "2.5e-7", "1e+15", "1.5e+10", "123.25",
                    "0.000123"]


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".feather", ".arrow"])
def test_every_format_holds_the_same_table(tmp_path, suffix):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1, -0.2, 0.3]}, t_final=2.0, engine="python", chunk_size=2, **LAW)
    table = sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / f"s{suffix}", **kw)
    back = read_table(tmp_path / f"s{suffix}")
    assert list(back) == list(table)
    for name in table:
        assert back[name].dtype == table[name].dtype, name
        if table[name].dtype == float:
            np.testing.assert_array_equal(back[name], table[name])
        else:
            assert back[name].tolist() == table[name].tolist()
    assert not (tmp_path / f"s{suffix}.partial").exists()


def test_csv_reads_alike_with_and_without_pyarrow(tmp_path, monkeypatch):
    columns, chunk = _awkward_columns(2000)
    path = tmp_path / "t.csv"
    path.write_bytes((",".join(columns) + "\n").encode() + tables.csv_lines(columns, chunk))
    arrow = read_table(path)
    monkeypatch.setattr(tables, "_pyarrow", lambda: None)
    python = read_table(path)
    assert list(arrow) == list(python) == columns
    for name in columns:
        assert arrow[name].dtype == python[name].dtype
        np.testing.assert_array_equal(arrow[name], python[name])


def test_missing_pyarrow_is_named_and_csv_still_works(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "_pyarrow", lambda: None)
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1]}, t_final=1.0, engine="python", **LAW)
    with pytest.raises(fi.FileError, match=r"pip install 'flatinput\[arrow\]'"):
        sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.parquet", **kw)
    assert list(tmp_path.iterdir()) == []
    sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.csv", **kw)
    assert read_table(tmp_path / "s.csv")["status"].tolist() == ["ok"]


def test_unknown_extension_and_keep_without_a_file_are_refused(tmp_path):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1]}, t_final=1.0)
    with pytest.raises(fi.FileError, match=r"s\.xlsx.*\.csv, \.parquet"):
        sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.xlsx", **kw)
    with pytest.raises(fi.OptionError, match="keep=False needs"):
        sweep(d, "c", ["0.1", "0", "pi/2"], keep=False, **kw)
    assert list(tmp_path.iterdir()) == []


def test_a_folder_that_is_not_a_partial_is_never_removed(tmp_path):
    d = cached_design("pendulum")
    folder = tmp_path / "s.csv.partial"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    # (the folder is the sweep's, whatever runs it: the Python engine, so that no
    # kernel is compiled for this test alone)
    kw = dict(values={"c": [0.1]}, t_final=1.0, engine="python", **LAW)
    with pytest.raises(fi.FileError, match="not a sweep's rows"):
        sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.csv", **kw)
    assert (folder / "notes.txt").read_text() == "mine"
    (folder / "notes.txt").unlink()                   # an old partial of ours is replaced
    (folder / "rows.csv").write_text("scenario\n")
    sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.csv", **kw)
    assert not folder.exists() and read_table(tmp_path / "s.csv")["scenario"].tolist() == [0]


def test_resume_never_writes_through_a_symbolic_link(tmp_path, monkeypatch):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1, 0.2]}, t_final=1.0, engine="python", chunk_size=1)

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(partials.PartialTable, "finish", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.csv", **kw)
    monkeypatch.undo()
    rows = tmp_path / "s.csv.partial" / "rows.csv"
    elsewhere = tmp_path / "precious.txt"
    elsewhere.write_bytes(rows.read_bytes() + b"torn")
    rows.unlink()
    rows.symlink_to(elsewhere)
    with pytest.raises(fi.FileError, match="symbolic link"):
        sweep(d, "c", ["0.1", "0", "pi/2"], out=tmp_path / "s.csv", resume=True, **kw)
    assert elsewhere.read_bytes().endswith(b"torn") and not (tmp_path / "s.csv").exists()


def test_a_summary_counts_what_the_rows_say(tmp_path):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1, 0.5, -0.8, 0.0]}, t_final=3.0, engine="python", chunk_size=3,
              **LAW)
    table = sweep(d, "c", ["0.2", "0", "pi/2"], **kw)
    summary = sweep(d, "c", ["0.2", "0", "pi/2"], out=tmp_path / "s.parquet", keep=False, **kw)
    assert isinstance(summary, SweepSummary)
    statuses = {s: int(np.sum(table["status"] == s)) for s in set(table["status"])}
    assert summary.statuses == statuses == table.summary.statuses
    assert summary.tracked == int(table["tracked"].sum()) == table.summary.tracked
    assert summary.scenarios == 4 and str(summary).startswith("4 scenarios: tracked ")
    assert str(summary).endswith(f"wrote {tmp_path / 's.parquet'}")


#: The small sweep that the torn-partial tests interrupt, and its arguments.
_SMALL = dict(values={"c": np.linspace(-0.5, 0.5, 7).tolist()}, t_final=1.0, engine="python",
              chunk_size=2, **LAW)


def _torn_partial(out, monkeypatch):
    """Interrupt the small sweep just before it finishes ``out`` and tear the last chunk
    of its rows, as a kill in the middle of a write does; returns the rows' path."""
    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(partials.PartialTable, "finish", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], out=out, **_SMALL)
    monkeypatch.undo()
    rows = out.with_name(out.name + ".partial") / ("rows.csv" if out.suffix == ".csv"
                                                   else "rows.arrows")
    data = rows.read_bytes()
    rows.write_bytes(data[:len(data) - 37])
    return rows


def _assert_whole(out, table=None):
    """``out`` (and ``table``) hold the small sweep's rows as an uninterrupted run."""
    whole = sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], **_SMALL)
    back = read_table(out)
    assert back["scenario"].tolist() == list(range(7))
    assert list(back) == list(whole)
    for name in _results(whole):
        assert back[name].tolist() == (table or back)[name].tolist() == whole[name].tolist() or (
            whole[name].dtype == float and np.array_equal(back[name], whole[name],
                                                          equal_nan=True)), name


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_torn_last_chunk_is_dropped_on_resume(tmp_path, suffix, monkeypatch):
    """A kill in the middle of a write leaves half a chunk: resume drops it and
    reruns those scenarios, so the final table has each scenario once."""
    out = tmp_path / f"s{suffix}"
    _torn_partial(out, monkeypatch)
    table = sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], out=out, resume=True,
                  **_SMALL)
    _assert_whole(out, table)


class _FullDisk:
    """A file whose writes fail once with ENOSPC when they reach ``room`` bytes (a
    full disk that the replaced stream then frees)."""

    def __init__(self, handle, room):
        self.handle, self.room, self.failed = handle, room, False

    def write(self, data):
        if not self.failed and self.handle.tell() + len(data) > self.room:
            self.failed = True
            self.handle.write(bytes(data)[: max(0, self.room - self.handle.tell())])
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.handle.write(data)

    def __getattr__(self, name):
        return getattr(self.handle, name)


def test_a_resume_on_a_full_disk_fails_and_leaves_the_rows_for_the_next(tmp_path,
                                                                        monkeypatch):
    """On 12fad53 the copy's ENOSPC was taken for a torn batch: the torn copy replaced
    the rows and the next chunks went after it (issue 26: 2,000 rows of garbage, exit 0)."""
    out = tmp_path / "s.parquet"
    rows = _torn_partial(out, monkeypatch)
    kept = rows.read_bytes()

    def full_disk(path, mode="r", *args, **kwargs):
        handle = open(path, mode, *args, **kwargs)
        return _FullDisk(handle, len(kept) // 2) if str(path).endswith("rows.new") else handle
    monkeypatch.setattr(partials, "open", full_disk, raising=False)
    with pytest.raises(OSError, match="No space left"):
        sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], out=out, resume=True,
              **_SMALL)
    monkeypatch.undo()
    assert rows.read_bytes() == kept and not rows.with_suffix(".new").exists()
    assert not out.exists()
    sweep(cached_design("pendulum"), "c", ["0.1", "0", "pi/2"], out=out, resume=True, **_SMALL)
    _assert_whole(out)


def _cli(out, *extra):
    # The Python engine keeps each chunk slow enough (~0.05 s) to be killed mid-sweep;
    # the numba kernel would finish all 20 chunks within a few milliseconds.  (The
    # continuous law: what is tested is the partial file, and the predictive plan would
    # make the chunks 0.6 s.)
    return [sys.executable, "-m", "flatinput", "sweep", "pendulum", "--reference", "c",
            "--x0", "y0,0,pi/2", "--grid", "c=-0.75:0.75:12", "--grid", "y0=-0.9:0.9:10",
            "--gains", "2,6,4", "--controller", "feedback", "--compensator", "exact",
            "--t-final", "2", "--chunk-size", "6", "--engine", "python", "--out", str(out),
            *extra]


def _interrupt(out, folder, sig, jobs: str) -> list[int] | None:
    """Start the sweep, send ``sig`` once three chunks are kept and wait: the worker
    processes it had, or None where it finished before the signal took effect."""
    if out.exists():
        out.unlink()
    process = subprocess.Popen(_cli(out, "--jobs", jobs), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _rows_kept(folder) < 3 * 6:
        time.sleep(0.02)
    workers = _children(process.pid)
    process.send_signal(sig)
    process.communicate(timeout=30)
    if process.returncode == 0:
        return None
    # the exit status says what stopped it, as a shell reports it
    assert process.returncode == {signal.SIGTERM: 143, signal.SIGINT: 130}.get(sig, -sig)
    return workers


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux's /proc; none once it has exited)."""
    if not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists():
        pytest.skip("no /proc children listing here")
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    """Whether ``pid`` still runs (a zombie, exited but not reaped, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _rows_kept(folder) -> int:
    """Complete rows in a partial folder, read independently of flatinput."""
    if (folder / "rows.csv").exists():
        return max(0, (folder / "rows.csv").read_bytes().count(b"\n") - 1)
    if not (folder / "rows.arrows").exists():
        return 0
    count = 0
    with open(folder / "rows.arrows", "rb") as handle:
        try:
            for batch in pyarrow.ipc.open_stream(handle):
                count += batch.num_rows
        except (pa.ArrowInvalid, OSError):
            pass
    return count


@pytest.fixture(scope="module")
def uncut(tmp_path_factory):
    """The sweep run through once, in each format."""
    folder = tmp_path_factory.mktemp("uncut")
    for suffix in (".csv", ".parquet"):
        run = subprocess.run(_cli(folder / f"full{suffix}", "--jobs", "1"), capture_output=True)
        assert run.returncode == 0, run.stderr
    return folder


# (one worker runs the four, ``--dist loadgroup``: ``uncut``, two sweeps of 120
# scenarios in processes of their own, was run in each worker that ran one of them)
@pytest.mark.xdist_group("interrupted_sweeps")
@pytest.mark.parametrize("suffix, sig, jobs", [(".csv", signal.SIGTERM, "1"),
                                               (".csv", signal.SIGKILL, "2"),
                                               (".parquet", signal.SIGKILL, "1"),
                                               (".parquet", signal.SIGINT, "2")])
def test_interrupted_sweep_resumes_without_loss_or_doubles(tmp_path, uncut, suffix, sig, jobs):
    out = tmp_path / f"cut{suffix}"
    folder = tmp_path / f"cut{suffix}.partial"
    for _ in range(3):      # on a loaded machine the sweep may end before the signal lands
        workers = _interrupt(out, folder, sig, jobs)
        if workers is not None:
            break
    else:
        pytest.fail("the sweep finished before each of three signals")
    assert jobs == "1" or workers
    deadline = time.monotonic() + 15              # the workers do not outlive the sweep
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.05)
    assert not [p for p in workers if _alive(p)]
    assert not out.exists()                       # no final file that looks complete
    kept = _rows_kept(folder)
    assert 0 < kept < 120
    finished = subprocess.run(_cli(out, "--resume", "--jobs", jobs), capture_output=True,
                              text=True)
    assert finished.returncode == 0, finished.stderr
    assert not folder.exists()
    full = uncut / f"full{suffix}"
    if suffix == ".csv":                          # same rows, same order, none doubled
        assert _csv_results(out) == _csv_results(full)
    table, reference = read_table(out), read_table(full)
    assert table["scenario"].tolist() == list(range(120))
    assert list(table) == list(reference)
    for name in _results(reference):
        np.testing.assert_array_equal(table[name], reference[name])


def _results(table):
    """The column names of ``table`` that are results: the Python engine's own step
    times (timing columns) differ from run to run."""
    return [name for name in table if name not in TIMING_METRICS]


def _csv_results(path):
    """The text of a CSV file's cells, timing columns left out."""
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    keep = [i for i, name in enumerate(rows[0]) if name not in TIMING_METRICS]
    return [[row[i] for i in keep] for row in rows]


@pytest.mark.parametrize("with_pyarrow", [True, False])
@pytest.mark.parametrize("name, data", [
    ("ragged.csv", b"a,b\n1,2\n3\n"), ("empty.csv", b""), ("quote.csv", b'a,b\n"1,2\n'),
    ("text.csv", b"scenario,status\nx,ok\n"), ("bin.parquet", b"\x00garbage"),
    ("bin.feather", b"PAR1xx"), ("table.xlsx", b"a,b\n")])
def test_malformed_tables_are_refused_in_one_line(tmp_path, monkeypatch, with_pyarrow,
                                                  name, data):
    if not with_pyarrow:
        monkeypatch.setattr(tables, "_pyarrow", lambda: None)
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(fi.FileError) as error:
        read_table(path)
    message = str(error.value)
    assert name in message and "\n" not in message and len(message) < 400


@on_the_default_kernel_worker
@pytest.mark.skipif(not numba_available(), reason="numba not installed")
def test_a_compiled_sweep_with_a_bar_moves_it_in_steps(monkeypatch):
    """Issue 25: on numba a 10,000-scenario sweep was one chunk, so its bar jumped from 0
    to 100 %; with a bar shown the chunks are a twentieth of the sweep (1,000 at least)."""
    from flatinput.sweeps import streaming
    seen = []
    real = streaming.chunks

    def counted(indices, table, size):
        seen.append(size)
        return real(indices, table, size)
    monkeypatch.setattr(streaming, "chunks", counted)
    d = cached_design("pendulum")
    # (the law of test_plans' sweep: its kernel)
    kw = dict(random={"y0": (-0.5, 0.5)}, seed=0, t_final=1.0, gains=[2, 6, 4],
              engine="numba")
    table = fi.sweep(d, "0", ["y0", "0", "pi/2"], samples=4000, progress=True, **kw)
    assert seen == [1000] and len(table["status"]) == 4000
    fi.sweep(d, "0", ["y0", "0", "pi/2"], samples=4000, progress=False, **kw)
    assert seen[-1] == 10_000


def test_a_sweep_table_shows_itself_briefly():
    """A notebook or a REPL shows the outcome and the columns, not the arrays; the HTML
    view the first and last five rows."""
    d = cached_design("pendulum")
    table = fi.sweep(d, "c", ["0.1", "0", "1.5"], values={"c": np.linspace(0.1, 0.3, 12)},
                     t_final=1.0, engine="python", **LAW)
    text = repr(table)
    assert text.startswith("<SweepTable: 12 scenarios:") and "columns scenario, c," in text
    assert len(text) < 1000
    page = table._repr_html_()
    assert page.count("<tr>") == 1 + 5 + 1 + 5 and "<td>...</td>" in page
    assert f"<td>{table['c'][-1]:.6g}</td>" in page and "<th>status</th>" in page


def test_other_readers_see_the_same_dtypes_in_csv_and_parquet(tmp_path):
    """pandas infers from the text: integral floats (durations, counts, holds' zero
    ranges, swept 0 and 5) are written 2.0, not 2, so a CSV reads as the Parquet file."""
    pd = pytest.importorskip("pandas")
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1, 0.5], "y0": [0.0, 5.0]}, t_final=2.0, engine="python", **LAW)
    for suffix in (".csv", ".parquet"):
        sweep(d, "c", ["y0", "0", "pi/2"], out=tmp_path / f"s{suffix}", **kw)
    from_csv = pd.read_csv(tmp_path / "s.csv").dtypes.astype(str).to_dict()
    from_parquet = pd.read_parquet(tmp_path / "s.parquet").dtypes.astype(str).to_dict()
    assert from_csv == from_parquet
    assert from_csv["y0"] == from_csv["duration"] == "float64"
    assert from_csv["degraded_steps"] == "int64"                      # a count: ints as ints
    schema = pyarrow.csv.read_csv(tmp_path / "s.csv").schema
    assert {str(schema.field(n).type) for n in ("y0", "duration", "time_at_limit")} == {"double"}
    assert str(schema.field("degraded_steps").type) == "int64"


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_failed_scenarios_count_is_null_in_an_integer_column(tmp_path, suffix):
    """A scenario the engine could not run has no count: null in the file's int64
    column (an empty CSV field), NaN when read back; pandas reads both files as float
    (its integers have no missing value), pyarrow (and polars) as int64."""
    pd = pytest.importorskip("pandas")
    import pyarrow.parquet
    d = cached_design("pendulum")
    c = [0.0] * 41
    c[1] = 1.5                             # not among the 20 scenarios checked (nothing_lost)
    out = tmp_path / f"s{suffix}"
    table = sweep(d, "0.1 + 0.01*log(t - c + 1)", ["0.1", "0", "pi/2"], values={"c": c},
                  t_final=1.0, engine="python", out=out, keep=True, **LAW)
    assert table["status"][1] == "failed" and np.isnan(table["degraded_steps"][1])
    arrow = (pyarrow.csv.read_csv if suffix == ".csv" else pyarrow.parquet.read_table)(out)
    counts = arrow.column("degraded_steps")
    assert str(counts.type) == "int64" and counts.null_count == 1 and counts[0].as_py() == 0
    frame = pd.read_csv(out) if suffix == ".csv" else pd.read_parquet(out)
    assert str(frame["degraded_steps"].dtype) == "float64"
    back = read_table(out)
    np.testing.assert_array_equal(back["degraded_steps"], table["degraded_steps"])
    if suffix == ".csv":
        assert out.read_text().splitlines()[2].count(",,") >= 1       # the failed row's blanks


def test_a_trajectory_csv_is_spelled_as_sweep_files_and_reads_back(tmp_path):
    from flatinput.cli import main
    out = tmp_path / "run.csv"
    assert main(["simulate", "pendulum", "--reference", "0.5*sin(0.5*t)", "--x0",
                 "0,0.25,pi/2", "--gains", "2,6,4", "--t-final", "2", "--csv", str(out)]) == 0
    result = fi.simulate(cached_design("pendulum"), "0.5*sin(0.5*t)", [0, 0.25, np.pi / 2],
                         2.0, gains=[2, 6, 4])
    rows = list(csv.reader(io.StringIO(out.read_text())))
    assert rows[0] == ["t", "x1", "x2", "x3", "u", "u_f", "y", "y_ref", "error"]
    assert rows[1][0] == "0.0"                       # not "0": a float to every reader
    back = np.array([[float(v) for v in row] for row in rows[1:]])
    np.testing.assert_array_equal(back[:, 0], result.t)
    np.testing.assert_array_equal(back[:, 1:4], result.x)
    np.testing.assert_array_equal(back[:, 4], result.u)
