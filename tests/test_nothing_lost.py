"""Issue 26's reproductions: a result row is written only by the scenario that ran and
every engine gives the same row; one sweep at a time writes a partial folder; the
environment's troubles are one line; the Python API refuses what the command line
refuses.  (The full disk during a resume is in test_tables.py, the cache in
test_kernel_cache.py.)"""

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

import flatinput as fi
from flatinput.engines import codegen
from flatinput.sweeps import partials
from flatinput.engines.codegen import ROW, metrics_from_kernel, run_kernel
from flatinput.program.eigen_roots import HELPERS
from flatinput.errors import FileError, OptionError
from flatinput.program.loop import Status
from flatinput.results.metrics import METRIC_NAMES
from flatinput.program.roots import polynomial_roots
from flatinput import read_table, sweep

from hostile_corpus import DIVIDING

ENGINES = ["numba", "python"]

def _engines():
    return [e for e in ENGINES if e != "numba" or codegen.numba_available()]


def _same_rows(tables: dict) -> None:
    """Every engine's table holds the same statuses, times and metrics, row by row."""
    first, *others = tables.values()
    for engine, table in zip(list(tables)[1:], others):
        assert table["status"].tolist() == first["status"].tolist(), engine
        for name in ("status_time", *METRIC_NAMES):
            np.testing.assert_allclose(table[name], first[name], rtol=1e-9, atol=1e-12,
                                       equal_nan=True, err_msg=f"{engine}: {name}")


@pytest.fixture(scope="module")
def dividing():
    return fi.design(fi.System.from_dict(yaml.safe_load(DIVIDING)))


def test_a_scenario_that_divides_by_zero_is_its_own_row_on_every_engine(dividing):
    """On 12fad53 the compiled kernel raised in scenario 20 and returned it and the
    rest of its thread's block as 'ok' with zero metrics."""
    values = [1.0] * 20 + [0.0] + [1.0] * 19
    tables = {engine: sweep(dividing, "0.3", ["0.2", "0", "pi/2"], values={"L": values},
                            gains=[2, 6, 4], t_final=1.0, engine=engine)
              for engine in _engines()}
    _same_rows(tables)
    for table in tables.values():
        assert table["status"][20] == "diverged" and table["status_time"][20] == 0.01
        others = np.delete(np.arange(40), 20)
        assert set(table["status"][others]) == {"ok"}
        assert np.all(table["duration"][others] == 1.0)
        assert np.all(table["rms_error"][others] > 0.01)      # they ran: y moved from 0.2


def test_extreme_starts_and_demands_agree_on_every_engine(pendulum):
    """y0 = +-1e300 beside valid and out-of-domain starts, and a demand of 1e299
    (y* = 1e299), which asks for u ~ 1e149.  On 12fad53 the kernel gave the valid
    (0.1, 1) and (0.1, 4) starts 'ok' with zeros, and for y* = 1e299 its eigenvalues
    of the unscaled companion gave u ~ 1e-11 and an 'ok' run with an infinite RMS."""
    tables = {engine: sweep(pendulum, "c", ["y0", "0", "x3"],
                            values={"y0": [1e300, 0.1, -1e300], "x3": [1, 4, 0],
                                    "c": [0.3, 1e299]},
                            gains=[2, 6, 4], t_final=2.0, engine=engine)
              for engine in _engines()}
    _same_rows(tables)
    table = tables[_engines()[0]]          # y0 slowest, c fastest: (0.1, x3, c) at 6..11
    assert table["status"].tolist()[6:12:2] == ["ok", "left_domain", "left_domain"]
    assert table["duration"][6] == 2.0 and table["status_time"][8] == 0.0
    assert table["status"][7] == "diverged" and table["status_time"][7] == 0.01


def test_a_huge_gain_is_refused_on_every_engine(pendulum):
    """--gains 1e300,6,4 (on 12fad53 'ok' on numba only, then 'diverged' on all): the
    error dynamics s^3 + 4 s^2 + 6 s + 1e300 are unstable, refused before any run."""
    for engine in _engines():
        with pytest.raises(OptionError, match=r"s\^3 \+ 4 s\^2 \+ 6 s \+ 1e\+300 have a pole"):
            sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [0.3]},
                  gains=[1e300, 6, 4], t_final=1.0, engine=engine)


def test_roots_of_a_badly_scaled_polynomial():
    roots = polynomial_roots(np.array([[4.8, 1.0, -1e299], [1.0, -3.0, 2.0]]))
    np.testing.assert_allclose(np.sort(roots.real, axis=1),
                               [[-np.sqrt(1e299 / 4.8), np.sqrt(1e299 / 4.8)], [1.0, 2.0]],
                               rtol=1e-12)


@pytest.mark.skipif(not codegen.numba_available(), reason="numba is not installed")
def test_the_kernel_finds_the_roots_of_a_badly_scaled_polynomial():
    import numba
    namespace = {"np": np, "math": math}
    exec(HELPERS, namespace)                      # the kernel's own root finder
    real_roots = numba.njit(error_model="numpy")(namespace["_real_roots"])
    for c, expected in [([4.8, 1.0, -1e299], [-np.sqrt(1e299 / 4.8), np.sqrt(1e299 / 4.8)]),
                        ([1.0, -3.0, 2.0], [1.0, 2.0])]:
        out = np.empty(2)
        assert real_roots(np.array(c), out) == 2
        np.testing.assert_allclose(np.sort(out), expected, rtol=1e-12)
    assert real_roots(np.array([1e-300, 1e300, 1.0]), np.empty(2)) == 0   # overflowed


def test_a_reference_whose_derivative_is_not_finite_is_refused_before_a_sweep(pendulum,
                                                                            tmp_path):
    out = tmp_path / "t.csv"
    with pytest.raises(OptionError, match=r"y\*'' is not finite at t = 0 \(a = 0.1\)"):
        sweep(pendulum, "a*t**1.5", ["0", "0", "pi/2"], values={"a": [0.1, 0.2]}, out=out)
    assert not out.exists() and not out.with_name("t.csv.partial").exists()


class _RaisingKernel:
    """A stand-in for a compiled module: ``run_rows`` runs its range row by row, and a
    row whose value is 0 raises there, after it has started its first sample."""

    def __init__(self):
        self.calls = 0

    def run_rows(self, first, stop, values, plant, gains, settings, out):
        self.calls += 1
        for row in range(first, stop):
            out[row, ROW["duration"]] = 0.5        # the sample it has reached
            if values[row, 0] == 0.0:
                raise ZeroDivisionError("the scenario's own failure")
            out[row, ROW["status"]] = Status.OK
            out[row, ROW["status_time"]] = np.nan
            out[row, ROW["final_error"]] = values[row, 0]
            out[row, ROW["duration"]] = 1.0
        return 0


@pytest.mark.parametrize("threads", [1, 2])
def test_a_scenario_that_raises_fails_alone_and_its_range_goes_on(threads):
    values = np.array([[1.0], [0.0], [2.0], [3.0], [4.0], [0.0], [5.0], [6.0], [7.0]])
    kernel = _RaisingKernel()
    raw = run_kernel(kernel, values, np.zeros((9, 0)), np.zeros(0), np.zeros(7),
                     threads=threads)
    columns = metrics_from_kernel(raw, 0.01)
    assert columns["status"].tolist() == ["ok", "failed", "ok", "ok", "ok", "failed", "ok",
                                          "ok", "ok"]
    np.testing.assert_array_equal(columns["final_error"][[0, 2, 3, 4, 6, 7, 8]],
                                  [1, 2, 3, 4, 5, 6, 7])
    assert np.isnan(columns["final_error"][1]) and np.isnan(columns["duration"][5])
    assert columns["status_time"][1] == 0.5 and np.isnan(columns["status_time"][0])
    # the warm-up call, one per range and one more after each raising row
    assert kernel.calls <= 1 + min(9, 8 * threads) + 2


class _InterruptedKernel:
    """A stand-in whose first range is interrupted (Ctrl-C) and whose others take a
    while."""

    def __init__(self):
        self.calls = 0

    def run_rows(self, first, stop, *arguments):
        self.calls += 1
        if first == 0 and stop > 0:
            raise KeyboardInterrupt
        time.sleep(0.5 if stop > first else 0.0)
        return 0


def test_an_interrupted_sweep_runs_no_range_that_had_not_started():
    kernel = _InterruptedKernel()
    with pytest.raises(KeyboardInterrupt):
        run_kernel(kernel, np.zeros((160, 1)), np.zeros((160, 0)), np.zeros(0), np.zeros(7),
                   threads=2)
    # the warm-up call, the interrupted range, the one beside it and perhaps one more
    # that a thread took before the interruption reached the caller: not all 16
    assert kernel.calls <= 5


# -- one writer per partial folder ----------------------------------------------------


def test_a_second_writer_of_a_partial_folder_is_refused(tmp_path):
    out = tmp_path / "s.csv"
    first = partials.PartialTable(out, "sweep-a", ["scenario", "x"], resume=False)
    for resume in (False, True):
        with pytest.raises(FileError, match="another sweep is writing these rows"):
            partials.PartialTable(out, "sweep-b" if not resume else "sweep-a",
                                  ["scenario", "x"], resume=resume)
    first.append({"scenario": np.arange(2), "x": np.array([0.5, 1.5])})
    first.close()                                      # interrupted: the lock is free
    second = partials.PartialTable(out, "sweep-a", ["scenario", "x"], resume=True)
    assert second.recover()["x"].tolist() == [0.5, 1.5]
    second.finish()
    assert read_table(out)["x"].tolist() == [0.5, 1.5]
    assert not out.with_name("s.csv.partial").exists()


def _cli(out, *extra):
    # seconds on the Python engine, in one process: long enough for two more sweeps to
    # start meanwhile (on two processes the first ended 1.5 s after its first rows, as
    # long as a new process takes to reach the lock, and the test skipped in three of
    # five runs of the suite)
    return [sys.executable, "-m", "flatinput", "sweep", "pendulum", "--reference", "c",
            "--x0", "y0,0,pi/2", "--grid", "c=-0.75:0.75:12", "--grid", "y0=-0.9:0.9:20",
            "--gains", "2,6,4", "--compensator", "exact", "--controller", "feedback",
            "--t-final", "6", "--jobs", "1",
            "--chunk-size", "6", "--engine", "python", "--out", str(out), *extra]


def test_sweeps_started_on_one_out_while_it_is_written_are_refused(tmp_path):
    """On 12fad53 a second sweep, or the first's --resume, wrote into the same partial
    rows (the first then wrote the other's rows as its own, or doubled scenarios)."""
    alone = tmp_path / "alone.csv"
    assert subprocess.run(_cli(alone), capture_output=True).returncode == 0
    out = tmp_path / "same.csv"
    rows = tmp_path / "same.csv.partial" / "rows.csv"
    first = subprocess.Popen(_cli(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    while first.poll() is None and not (rows.exists() and rows.read_bytes().count(b"\n") > 1):
        time.sleep(0.01)          # (not a busy wait: it took a core from the sweeps)
    started = [subprocess.Popen(_cli(out, *extra), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
               for extra in (["--resume"], ["--t-final", "3"])]      # both at once
    others = []
    for process in started:
        stdout, stderr = process.communicate(timeout=120)
        others.append(subprocess.CompletedProcess(process.args, process.returncode, stdout,
                                                  stderr))
    first.communicate(timeout=120)
    assert first.returncode == 0
    for other in others:
        if other.returncode == 0:       # the first had finished: it wrote its own file
            pytest.skip("the first sweep ended before the others started")
        assert other.returncode == 2
        assert other.stderr.strip().endswith("another sweep is writing these rows (its "
                                             "partial folder is locked); wait for it to "
                                             "end, or choose another --out")
        assert len(other.stderr.strip().splitlines()) <= 5   # warnings, then one line
    assert _untimed(out) == _untimed(alone)


def _untimed(path) -> list[list[str]]:
    """A table's cells but its step times and overruns, which the Python engine measures
    anew each run."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    keep = [i for i, name in enumerate(rows[0])
            if not name.startswith(("step_time", "step_overruns"))]
    assert len(keep) < len(rows[0])
    return [[row[i] for i in keep] for row in rows]


def test_an_environment_error_is_one_line(tmp_path):
    """A cache path that is a file, an out folder one cannot write: one line, exit 2."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    runs = [subprocess.run([sys.executable, "-m", "flatinput", "cache"], capture_output=True,
                           text=True, env={**os.environ, "FLATINPUT_CACHE": str(blocker)})]
    folder = tmp_path / "ro"
    folder.mkdir()
    os.chmod(folder, 0o500)
    try:
        if not os.access(folder, os.W_OK):       # root writes into read-only folders
            runs.append(subprocess.run(_cli(folder / "s.csv"), capture_output=True, text=True))
    finally:
        os.chmod(folder, 0o700)
    for run in runs:
        assert run.returncode == 2, run.stderr
        assert run.stderr.strip().splitlines()[-1].startswith("flatinput: error: ")
        assert "Traceback" not in run.stderr
    assert str(blocker) in runs[0].stderr


# -- the environment, in one line ------------------------------------------------------


def test_local_processes_are_capped_at_the_cores_and_the_chunks(pendulum, monkeypatch):
    """On 12fad53 --jobs 100000 --chunk-size 10 forked more than 2,200 processes."""
    from flatinput.sweeps import executors
    made = []

    class Recording(executors.ProcessPoolExecutor):
        def __init__(self, max_workers, **kwargs):
            made.append(max_workers)
            super().__init__(max_workers=max_workers, **kwargs)
    monkeypatch.setattr(executors, "ProcessPoolExecutor", Recording)
    table = sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [0.1, 0.2, 0.3]},
                  t_final=0.5, engine="python", jobs=100_000, chunk_size=1)
    assert len(table["scenario"]) == 3
    assert made and max(made) <= min(3, len(os.sched_getaffinity(0)))


@pytest.mark.parametrize("options", [{"noise": -1}, {"noise": float("nan")},
                                     {"values": {"c": [0.1], "noise": [0.1, -1.0]}}])
def test_a_negative_noise_level_is_refused_by_sweep_as_by_simulate(pendulum, options):
    options = {"values": {"c": [0.1]}, **options}
    with pytest.raises(OptionError, match="noise standard deviation must be a number >= 0"):
        sweep(pendulum, "c", ["0.2", "0", "pi/2"], t_final=0.5, **options)


def test_an_unreachable_scheduler_is_one_line(pendulum):
    pytest.importorskip("distributed")
    with pytest.raises(OptionError, match="cannot reach the Dask scheduler 'notaurl'"):
        sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [0.1]}, t_final=0.5,
              scheduler="notaurl", engine="python")


def test_a_json_result_holds_null_not_infinity(tmp_path):
    from flatinput.cli import main
    out = tmp_path / "run.json"
    code = main(["simulate", "pendulum", "--reference", "0.3", "--x0", "1e300,0,1",
                 "--t-final", "1", "--json", str(out)])
    text = out.read_text()
    assert code == 1 and "Infinity" not in text and "NaN" not in text
    data = __import__("json").loads(text)
    # x(0) is beyond the divergence bound: the first step (the compensator's least
    # residual, found in closed form) ends the run (before the step program, the
    # squared coefficients overflowed and the compensator said 'singular' at 0)
    assert data["status"] == "diverged" and data["status_time"] == 0.01
    assert data["metrics"]["rms_error"] is None


def test_standard_output_on_a_full_disk_is_one_line():
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        run = subprocess.run([sys.executable, "-m", "flatinput", "models"], stdout=full,
                             stderr=subprocess.PIPE, text=True)
    assert run.returncode == 2
    assert run.stderr.strip() == "flatinput: error: writing the output: No space left on device"


def test_a_killed_conversion_leaves_no_hidden_file_after_the_next_run(pendulum, tmp_path):
    pytest.importorskip("pyarrow")
    out = tmp_path / "s.parquet"
    stale = [tmp_path / ".s-abcd1234.parquet", tmp_path / ".s-_x_y_z_0.parquet"]
    kept = [tmp_path / ".s-1-abcd1234.parquet", tmp_path / ".other-abcd1234.parquet"]
    for path in stale + kept:
        path.write_bytes(b"PAR1")
    sweep(pendulum, "c", ["0.2", "0", "pi/2"], values={"c": [0.1]}, t_final=0.5, out=out,
          engine="python")
    assert not any(p.exists() for p in stale) and all(p.exists() for p in kept)


# -- the Python API refuses what the command line refuses ------------------------------


_X0 = [0.1, 0.0, math.pi / 2]

SIMULATE_MISUSE = [
    ({"x0": "0.1,0,1.5"}, "x0 must be a list of numbers"),
    ({"x0": None}, "x0 must be a list of numbers"),
    ({"x0": np.full((3, 1), 0.5)}, "one row of numbers"),
    ({"x0": np.array([0.1, 0, 1.5 + 1j])}, "must be a number"),
    ({"x0": [math.nan, 0, 1.5]}, "must be a finite number"),
    ({"x0": ["0.1", 0, 1.5]}, "must be a number"),
    ({"gains": "2,6,4"}, "gains must be a list of numbers"),
    ({"controller": "shaped", "controller_options": "delta=1"}, "must be a mapping"),
    ({"plant_parameters": [1]}, "plant_parameters must map"),
    ({"t_final": True}, "t_final must be a number"),
    ({"t_final": "2"}, "t_final must be a number"),
    ({"settle_time": -1.0}, r"settle_time must lie in \[0, t_final"),
    ({"settle_time": 5.0}, r"settle_time must lie in \[0, t_final"),
    ({"u_init": "0"}, "u_init must be a number"),
]


@pytest.mark.parametrize("change, message", SIMULATE_MISUSE)
def test_simulate_refuses_misused_arguments_in_one_error(pendulum, change, message):
    arguments = {"x0": _X0, "t_final": 0.5, **change}
    with pytest.raises(OptionError, match=message):
        fi.simulate(pendulum, "0.1", **arguments)


SWEEP_MISUSE = [
    ({"values": {"c": "0.1,0.2"}}, "values c: expected a list of values"),
    ({"values": {"c": []}}, "values c: expected a list of values"),
    ({"values": {"c": [0.1, "x"]}}, r"values c\[1\] must be a number"),
    ({"values": [("c", 0.1)]}, "values must map swept names"),
    ({"grid": {"c": (0, 1)}}, r"grid c: expected \(start, stop, count\)"),
    ({"grid": {"c": (0, 1, True)}}, "grid count must be a whole number"),
    ({"random": {"c": (0, 1, 2)}, "samples": 3}, r"random c: expected \(low, high\)"),
    ({"values": {"c": [0.1]}, "out": 5}, "out must be a file path"),
    ({"values": {"c": [0.1]}, "resume": True}, "resume=True continues the partial rows"),
    ({"values": {"c": [0.1]}, "x0": "0.1,0,pi/2"}, "x0 must be a list"),
    ({"values": {"c": [0.1]}, "t_final": True}, "t_final must be a number"),
]


@pytest.mark.parametrize("change, message", SWEEP_MISUSE)
def test_sweep_refuses_misused_arguments_in_one_error(pendulum, change, message):
    arguments = {"x0": ["0.1", "0", "pi/2"], "t_final": 0.5, **change}
    with pytest.raises(OptionError, match=message):
        sweep(pendulum, "c", **arguments)


def test_a_model_is_accepted_where_a_design_is_and_none_is_refused(pendulum):
    runs = [fi.simulate(model, "0.1", _X0, t_final=0.5)
            for model in ("pendulum", fi.load_model("pendulum"), pendulum)]
    assert {r.status for r in runs} == {"ok"}
    assert runs[0].y.tolist() == runs[1].y.tolist() == runs[2].y.tolist()
    assert len(sweep("pendulum", "c", ["0.1", "0", "pi/2"], values={"c": [0.1]},
                     t_final=0.5, engine="python")["scenario"]) == 1
    for bad in (None, 5):
        with pytest.raises(OptionError, match="takes a System|expected a design"):
            fi.simulate(bad, "0.1", _X0, t_final=0.5)
    with pytest.raises(OptionError, match="design\\(\\) takes a System"):
        fi.design(None)


def test_a_scenario_whose_reference_fails_later_is_its_own_row_on_the_python_engine(
        pendulum):
    """The sweep checks the reference of some scenarios before it runs; another one
    that cannot be evaluated at t = 0.5 (c = 0.5) ends 'failed', the others run."""
    c = [0.0] * 41
    c[1] = 1.5                             # scenario 1 is not among the 20 checked of 41
    table = sweep(pendulum, "0.1 + 0.01*log(t - c + 1)", ["0.1", "0", "pi/2"],
                  values={"c": c}, t_final=1.0, engine="python")
    assert table["status"].tolist() == ["ok"] + ["failed"] + ["ok"] * 39
    assert np.isnan(table["final_error"][1]) and np.all(np.delete(table["duration"], 1) == 1)
