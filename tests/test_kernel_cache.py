"""The kernel cache runs only what flatinput wrote there (issue 26's cache items):
planted code never runs (a canary file never appears), a plan that names a path or
another loop's kernel is not followed, links are not written through, the cache is
private, and damaged entries are made again."""

import json
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from flatinput.engines import kernel_cache

from flatinput.sweeps import plans
from flatinput.errors import FileError
from flatinput.engines.kernel_cache import (cache_dir, clear_cache, identity_line, import_kernel,
                                    store_kernel)
from flatinput import read_table


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path / "cache"))
    return cache_dir()


def _canary_code(canary) -> str:
    return f"\nopen({str(canary)!r}, 'w').write('ran')\n"


def _forget(name):
    sys.modules.pop(name, None)


def test_a_kernel_runs_only_from_the_bytes_its_name_states(cache, tmp_path):
    name = store_kernel(b"VALUE = 1\n")
    _forget(name)
    assert import_kernel(name).VALUE == 1
    canary = tmp_path / "EXECUTED"
    with open(cache / f"{name}.py", "a") as handle:     # code appended to a kernel
        handle.write(_canary_code(canary))
    _forget(name)
    assert import_kernel(name) is None
    assert not canary.exists() and not (cache / f"{name}.py").exists()
    assert store_kernel(b"VALUE = 1\n") == name           # made again, as it was
    _forget(name)
    assert import_kernel(name).VALUE == 1


@pytest.mark.parametrize("name", ["flatinput_kernel_x/../../../elsewhere/evil",
                                  "../evil", "flatinput_kernel_0123456789abcdef0123.py",
                                  "/tmp/evil", "", None, 5])
def test_a_kernel_name_is_a_name_never_a_path(cache, tmp_path, name):
    canary = tmp_path / "EXECUTED"
    for folder in (tmp_path, tmp_path / "elsewhere"):
        folder.mkdir(exist_ok=True)
        (folder / "evil.py").write_text(_canary_code(canary))
    assert import_kernel(name) is None
    assert not canary.exists()


def test_a_kernel_generated_for_another_loop_is_not_taken(cache):
    name = store_kernel(identity_line("loop A").encode() + b"VALUE = 2\n")
    _forget(name)
    assert import_kernel(name, "loop B") is None
    assert import_kernel(name, "loop A").VALUE == 2
    assert import_kernel(name, "loop B") is None         # once imported too


def test_links_planted_in_the_cache_are_not_written_through(cache, tmp_path):
    source = b"VALUE = 3\n"
    name = kernel_cache.kernel_name(source)
    victim = tmp_path / "victim"
    victim.write_text("precious")
    for target in (cache / f"{name}.py", cache / f"{name}.tmp{os.getpid()}",
                   cache / f"{name}.py.tmp{os.getpid()}"):
        target.symlink_to(victim)
    store_kernel(source)
    assert victim.read_text() == "precious"
    assert not (cache / f"{name}.py").is_symlink()
    _forget(name)
    assert import_kernel(name).VALUE == 3


def test_a_folder_where_a_kernel_goes_is_refused_in_one_line(cache):
    """It was read as a kernel's bytes ("3: Is a directory", the descriptor's number)."""
    source = b"VALUE = 7\n"
    name = kernel_cache.kernel_name(source)
    (cache / f"{name}.py").mkdir()
    assert import_kernel(name) is None
    with pytest.raises(FileError, match=f"{name}.py: FLATINPUT_CACHE: cannot store a "
                                        "generated kernel: Is a directory"):
        store_kernel(source)
    assert (cache / f"{name}.py").is_dir()        # not ours: left as it is


def test_the_cache_is_private_under_any_umask(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path / "cache"))
    old = os.umask(0)
    try:
        folder = cache_dir()
        plans.save_plan(folder, "k", {"engine": "python"})
        name = store_kernel(b"VALUE = 4\n")
    finally:
        os.umask(old)
    for path in (folder.parent, folder, folder / "__pycache__", plans.plans_dir(folder)):
        assert path.stat().st_mode & 0o777 == 0o700, path
    for path in (plans.plans_dir(folder) / "k.json", folder / f"{name}.py"):
        assert path.stat().st_mode & 0o777 == 0o600, path


def test_a_cache_others_may_write_or_own_is_refused(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    (shared / "kernels").mkdir(parents=True)
    monkeypatch.setenv("FLATINPUT_CACHE", str(shared))
    os.chmod(shared, 0o777)
    with pytest.raises(FileError, match="may be written by others"):
        cache_dir()
    if os.geteuid() == 0:                       # root can hand the folder to nobody
        os.chown(shared, 65534, 65534)
        os.chmod(shared, 0o755)
        with pytest.raises(FileError, match="belongs to another user"):
            cache_dir()
    os.chmod(shared, 0o700)


@pytest.mark.parametrize("plan", [{"engine": "numba", "kernels": []},
                                  {"engine": "numba", "kernels": {"abc": "x"}},
                                  {"engine": "rm -rf", "kernels": {}},
                                  {"kernels": {"0.1": 5}}, {"warnings": {"k": "text"}},
                                  ["engine"], {"engine": "python", "other": 1},
                                  {"engine": "numpy"}])   # (a retired engine)
def test_a_malformed_plan_is_made_again(cache, plan):
    folder = plans.plans_dir(cache)
    folder.mkdir(exist_ok=True)
    (folder / "k.json").write_text(json.dumps(plan))
    assert plans.load_plan(cache, "k") == {}


def test_pruning_spares_the_kernels_another_process_may_be_loading(cache):
    old = store_kernel(b"VALUE = 5\n")
    os.utime(cache / f"{old}.py", (time.time() - 1000, time.time() - 1000))
    recent = store_kernel(b"VALUE = 6\n")
    assert clear_cache(keep_bytes=0, spare=kernel_cache.SPARE_SECONDS) == 1
    assert not (cache / f"{old}.py").exists() and (cache / f"{recent}.py").exists()
    assert clear_cache(keep_bytes=0) == 1            # `flatinput cache clear` takes all


def _sweep(out, cache, reference="c", gains="2,6,4"):
    # (the continuous law: its kernel compiles in half the predictive plan's time, and
    # the cache is the same whichever law a kernel prints)
    return subprocess.run(
        [sys.executable, "-m", "flatinput", "sweep", "pendulum", "--reference", reference,
         "--x0", "0.2,0,pi/2", "--values", "c=0.1,0.3", "--gains", gains, "--t-final", "2",
         "--metrics", "final_error,rms_error_settled,reference_range", "--engine", "numba",
         "--controller", "feedback", "--compensator", "paper", "--out", str(out)],
        capture_output=True, text=True, env={**os.environ, "FLATINPUT_CACHE": str(cache)})


def test_sweeps_run_no_planted_code_and_refuse_a_wrong_plan(tmp_path):
    """One cache attacked three ways between sweeps of the compiled engine: code
    appended to the kernel, a plan (or the record that replays a command) naming a path
    outside the cache, and one naming another loop's kernel; then numba's compiled
    pieces truncated."""
    pytest.importorskip("numba")
    cache = tmp_path / "cache"
    canary = tmp_path / "EXECUTED"
    # (the suite's kept answers, if any: the first command then derives no design from
    # scratch, 1.5 of its 6 s; they are checked by their own digests, and not attacked here)
    answers = cache_dir().parent / "answers"
    if answers.is_dir():
        shutil.copytree(answers, cache / "answers")

    def plans_only():
        return [p for p in (cache / "plans").glob("*.json") if not p.name.startswith("replay-")]

    def forget_commands():           # (so that the next sweep reads its plan)
        for path in (cache / "plans").glob("replay-*.json"):
            path.unlink()
    first = _sweep(tmp_path / "a.csv", cache)
    assert first.returncode == 0, first.stderr
    [ours] = plans_only()
    record = json.loads(ours.read_text())
    mine = record["kernels"]["0.1"]
    regained = _sweep(tmp_path / "g.csv", cache, gains="3,6,4")    # gains are arguments
    assert regained.returncode == 0, regained.stderr
    assert {json.loads(p.read_text())["kernels"]["0.1"]
            for p in plans_only()} == {mine}
    for p in plans_only():
        if p != ours:
            p.unlink()
    other = _sweep(tmp_path / "other.csv", cache, reference="c*cos(0.1*t)")  # another loop
    assert other.returncode == 0, other.stderr
    [theirs] = [json.loads(p.read_text())["kernels"]["0.1"]
                for p in plans_only() if p != ours]
    assert theirs != mine
    kernels = cache / "kernels"

    with open(kernels / f"{mine}.py", "a") as handle:
        handle.write(_canary_code(canary))
    (tmp_path / "evil.py").write_text(_canary_code(canary))
    attacks = [None, "flatinput_kernel_x/../../../evil", theirs]
    for attack in attacks:
        if attack is not None:
            ours.write_text(json.dumps({**record, "kernels": {"0.1": attack}}))
        forget_commands()
        again = _sweep(tmp_path / "b.csv", cache)
        assert again.returncode == 0, again.stderr
        assert not canary.exists()
        assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes(), attack
    [command] = (cache / "plans").glob("replay-*.json")    # the last sweep's record
    written = json.loads(command.read_text())
    for attack in attacks[1:]:
        periods = [{**written["compiled"]["periods"][0], "name": attack}]
        command.write_text(json.dumps({**written, "compiled": {**written["compiled"],
                                                               "periods": periods}}))
        again = _sweep(tmp_path / "b.csv", cache)
        assert again.returncode == 0, again.stderr
        assert not canary.exists()
        assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes(), attack
    # (the kernel's pieces, and those of the functions it shares with other kernels,
    # a module each: the kernel loads every one)
    shared = set(re.findall(r"_shared_module\('(\w+)'\)", (kernels / f"{mine}.py").read_text()))
    pieces = [piece for name in (mine, *shared)
              for piece in (kernels / "__pycache__").glob(f"{name}.*.nbc")]
    compiled = {piece.name.split(".")[0] for piece in pieces}
    assert mine in compiled and len(compiled & shared) > 10
    for piece in pieces:
        piece.write_bytes(piece.read_bytes()[:100])
    damaged = _sweep(tmp_path / "c.csv", cache)
    assert damaged.returncode == 0, damaged.stderr
    assert read_table(tmp_path / "c.csv")["final_error"].tolist() == read_table(
        tmp_path / "a.csv")["final_error"].tolist()
    assert np.isfinite(read_table(tmp_path / "c.csv")["final_error"]).all()
