"""A command-line sweep run again from its record: the same rows and words, no SymPy;
and the command run as usual where the record no longer describes it."""

import json
import shutil
import subprocess
import sys

import pytest

from flatinput.engines.kernel_cache import cache_dir
from flatinput.model.builtin import builtin_path

pytest.importorskip("numba")

# One worker runs these tests (``--dist loadgroup``): each starts with a command that
# compiles the pendulum's kernels in a process of its own, and two workers starting
# together compiled the same kernels side by side (11-13 s each, where one loads them).
pytestmark = pytest.mark.xdist_group("replay")

# holds of 4 s: 10 of the 12 do not track, so the record keeps what explains them
SWEEP = ["sweep", "model.yaml", "--reference", "c", "--x0", "y0,0,pi/2",
         "--grid", "c=-0.9:0.9:4", "--grid", "y0=-0.9:0.9:3", "--gains", "2,6,4",
         "--t-final", "4", "--out", "rows.csv", "--no-progress"]

# the command line in a process of its own, which says last whether it imported SymPy
PROBE = ("import sys\nfrom flatinput.cli import main\ncode = main(sys.argv[1:])\n"
         "print('sympy' in sys.modules, file=sys.stderr)\nsys.exit(code)")


def _sweep(folder):
    """(exit code, stdout, stderr without the probe's line, SymPy imported, rows)."""
    done = subprocess.run([sys.executable, "-c", PROBE, *SWEEP], cwd=folder,
                          capture_output=True, text=True, timeout=600)
    *said, imported = done.stderr.strip().splitlines()
    return (done.returncode, done.stdout, said, imported == "True",
            (folder / "rows.csv").read_bytes())


def _record(folder, cache):
    """The one record of a command run in ``folder`` (the kernel cache is the suite's:
    the records of other tests' folders are there too)."""
    (record,) = [path for path in (cache / "plans").glob("replay-*.json")
                 if _model_of(path).startswith(str(folder.resolve()))]
    return record


def _model_of(path) -> str:
    """The model file a record names ('' for one that another test has torn)."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return ""
    return record.get("model", "") if isinstance(record, dict) else ""


@pytest.fixture
def folder(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(builtin_path("pendulum"), work / "model.yaml")
    return work, cache_dir().parent


def test_the_same_sweep_again_imports_no_sympy_and_writes_the_same(folder):
    work, cache = folder
    code, out, said, imported, rows = _sweep(work)
    assert code == 0 and imported and "not tracked 10" in out
    # what explains the untracked holds was looked for after the run, and recorded
    assert json.loads(_record(work, cache).read_text())["explain"] == []
    again = _sweep(work)
    assert again == (code, out, said, False, rows)


def test_a_changed_model_a_damaged_record_or_a_missing_kernel_run_as_usual(folder):
    work, cache = folder
    first = _sweep(work)
    with open(work / "model.yaml", "a") as model:        # the same model, other bytes
        model.write("# edited\n")
    edited = _sweep(work)
    assert edited[3] and edited[:3] == first[:3] and edited[4] == first[4]
    assert not _sweep(work)[3]                            # recorded again
    record = _record(work, cache)
    record.write_text("{")
    torn = _sweep(work)
    assert torn[3] and torn[4] == first[4]
    text = record.read_text()
    name = json.loads(text)["compiled"]["periods"][0]["name"]
    record.write_text(text.replace(name, "flatinput_kernel_" + "0" * 20))
    gone = _sweep(work)
    assert gone[3] and gone[4] == first[4]
    assert not _sweep(work)[3]


EXPORT = ["export", "model.yaml", "--c", "out", "--gains", "2,6,4"]


def _export(folder):
    """(exit code, stdout, SymPy imported, the two files' bytes)."""
    done = subprocess.run([sys.executable, "-c", PROBE, *EXPORT], cwd=folder,
                          capture_output=True, text=True, timeout=600)
    files = sorted((folder / "out").glob("model_controller.*"))
    return (done.returncode, done.stdout, done.stderr.strip().splitlines()[-1] == "True",
            [path.read_bytes() for path in files])


def test_the_same_export_again_writes_the_same_files_without_sympy(folder):
    work, cache = folder
    code, out, imported, files = _export(work)
    assert code == 0 and imported and len(files) == 2 and b"model_controller_step" in files[1]
    assert out.endswith("model_controller.c (controller: predictive)\n")  # auto's choice
    shutil.rmtree(work / "out")                           # written again, from the record
    assert _export(work) == (code, out, False, files)
    with open(work / "model.yaml", "a") as model:        # the same model, other bytes
        model.write("# edited\n")
    assert _export(work) == (code, out, True, files)
    _record(work, cache).write_text("[]")                # not a record: derived again
    assert _export(work) == (code, out, True, files)


# a hold that does not track in 4 s: its warnings are the loop's probes, after the run
SIMULATE = ["simulate", "model.yaml", "--reference", "0.9", "--x0", "-0.9,0,pi/2",
            "--gains", "2,6,4", "--t-final", "4", "--engine", "numba", "--controller", "feedback",
            "--csv", "run.csv", "--json", "run.json"]


def _simulate(folder, argv=SIMULATE):
    """(exit code, stdout, stderr without the probe's line, SymPy imported, the files'
    bytes)."""
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], cwd=folder,
                          capture_output=True, text=True, timeout=600)
    *said, imported = done.stderr.strip().splitlines()
    files = [(folder / name).read_bytes() for name in ("run.csv", "run.json")
             if (folder / name).exists()]
    return done.returncode, done.stdout, said, imported == "True", files


def test_the_same_compiled_run_again_imports_no_sympy_and_says_the_same(folder):
    work, cache = folder
    code, out, said, imported, files = _simulate(work)
    assert code == 0 and imported and "tracked: no" in out and len(files) == 2
    assert any("warning" in line for line in said)       # the loop's probes, recorded
    for name in ("run.csv", "run.json"):
        (work / name).unlink()
    assert _simulate(work) == (code, out, said, False, files)


def test_a_changed_model_or_a_record_of_another_kernel_simulates_as_usual(folder):
    work, cache = folder
    first = _simulate(work)
    record = _record(work, cache)
    data = json.loads(record.read_text())
    data["run"]["identity"] = "another loop's kernel"    # a kernel generated for another
    record.write_text(json.dumps(data))
    again = _simulate(work)
    assert again[3] and again[:3] == first[:3] and again[4] == first[4]
    data = json.loads(record.read_text())
    data["run"]["settings"][0] = 1e12                    # a run no array could record
    record.write_text(json.dumps(data))
    huge = _simulate(work)
    assert huge[3] and huge[:3] == first[:3] and huge[4] == first[4]
    with open(work / "model.yaml", "a") as model:
        model.write("# edited\n")
    edited = _simulate(work)
    assert edited[3] and edited[:3] == first[:3] and edited[4] == first[4]
    assert not _simulate(work)[3]


def test_the_python_engine_is_not_replayed(folder):
    work, cache = folder
    python = [*SIMULATE[:SIMULATE.index("--engine")], "--engine", "python"]
    assert all(_simulate(work, python)[3] for _ in range(2))
    assert not [path for path in (cache / "plans").glob("replay-*.json")
                if _model_of(path).startswith(str(work.resolve()))]


def test_a_record_does_not_say_where_files_are_written(folder):
    """A record edited to write elsewhere (the cache is the user's, but a record is
    not trusted with paths): each command runs as usual and writes where it says."""
    work, cache = folder
    outside = work.parent / "elsewhere"
    outside.mkdir()

    def edit(command, change):            # (this folder's record of ``command``)
        (path,) = [p for p in (cache / "plans").glob("replay-*.json")
                   if _model_of(p).startswith(str(work.resolve()))
                   and json.loads(p.read_text())["command"] == command]
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))

    first_sweep = _sweep(work)
    edit("sweep", lambda data: data.update(out=str(outside / "rows.csv")))
    again = _sweep(work)
    assert again[3] and again[4] == first_sweep[4]          # (derived again, SymPy)
    first_export = _export(work)

    def elsewhere(data):
        for entry in data["files"]:
            entry[0] = str(outside / "out" / entry[0].split("/")[-1])
    edit("export", elsewhere)
    assert _export(work) == (first_export[0], first_export[1], True, first_export[3])
    first_run = _simulate(work)
    edit("simulate", lambda data: data.update(files=[str(outside / "run.json"), None, None]))
    rerun = _simulate(work)
    assert rerun[3] and rerun[:3] == first_run[:3] and rerun[4] == first_run[4]
    assert not list(outside.rglob("*"))                     # nothing written there
