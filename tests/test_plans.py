"""Sweep plans: what a repeated sweep does not derive again, and when it does."""

import numpy as np
import pytest

from flatinput.sweeps import loops

from flatinput.sweeps import plans
from flatinput.support.cache_folder import read_record, write_record
import flatinput.sweeps.runner as sweep_module
from flatinput.sweeps import preparation

from conftest import cached_design, on_the_default_kernel_worker

pytest.importorskip("numba")
pytestmark = on_the_default_kernel_worker

ARGS = ("0", ["y0", "0", "pi/2"])
KW = dict(random={"y0": (-1, 1)}, samples=40, seed=0, gains=[2, 6, 4], t_final=4.0,
          engine="auto", progress=False)


@pytest.fixture
def plan_folder(tmp_path, monkeypatch):
    """Plans in a scratch folder; the kernels stay in the shared cache."""
    monkeypatch.setattr(plans, "plans_dir", lambda kernels: tmp_path / "plans")
    return tmp_path / "plans"


def _forbid_symbolic_work(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("derived again")
    monkeypatch.setattr(preparation, "choose_engine", refuse)
    monkeypatch.setattr(loops, "compiled_sweep_kernel", refuse)
    monkeypatch.setattr(preparation, "reference_warnings", refuse)
    monkeypatch.setattr(preparation, "hold_warnings", refuse)
    monkeypatch.setattr(loops, "_KERNELS", {})


def test_a_repeated_sweep_reuses_its_plan(plan_folder, monkeypatch):
    d = cached_design("pendulum")
    first = sweep_module.sweep(d, *ARGS, **KW)
    assert len(list(plan_folder.glob("*.json"))) == 1
    assert not first["tracked"].all()          # so the run's explanations are in the plan too
    fresh = sweep_module.design(d.system)            # no memo of the first design
    _forbid_symbolic_work(monkeypatch)
    again = sweep_module.sweep(fresh, *ARGS, **dict(KW, samples=60, seed=1))
    assert again.warnings == first.warnings
    repeat = sweep_module.sweep(fresh, *ARGS, **KW)
    for name in first:
        np.testing.assert_array_equal(repeat[name], first[name])


def test_a_plan_is_not_used_by_other_code_or_a_pruned_kernel(plan_folder, monkeypatch):
    d = cached_design("pendulum")
    first = sweep_module.sweep(d, *ARGS, **KW)
    (record,) = plan_folder.glob("*.json")
    calls = []
    real = preparation.choose_engine
    with monkeypatch.context() as patched:
        patched.setattr(preparation, "choose_engine",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
        patched.setattr(plans, "code_fingerprint", lambda: "another flatinput")
        sweep_module.sweep(d, *ARGS, **KW)
    assert calls == [1] and len(list(plan_folder.glob("*.json"))) == 2
    # a record naming a kernel that is gone: the kernel is generated and the record mended
    record.write_text(record.read_text().replace("flatinput_kernel_", "flatinput_kernel_gone"))
    monkeypatch.setattr(loops, "_KERNELS", {})
    again = sweep_module.sweep(d, *ARGS, **KW)
    np.testing.assert_array_equal(again["final_error"], first["final_error"])
    assert "flatinput_kernel_" in record.read_text() and "gone" not in record.read_text()
    record.write_text("{not json")                     # a torn record is derived again
    again = sweep_module.sweep(d, *ARGS, **KW)
    np.testing.assert_array_equal(again["final_error"], first["final_error"])
    assert plans.load_plan(plan_folder, record.stem)["engine"] == "numba"


def test_cache_clear_removes_plans(tmp_path, monkeypatch, capsys):
    from flatinput.cli import main
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    folder = plans.plans_dir(tmp_path / "kernels")
    plans.save_plan(tmp_path / "kernels", "abc", {"engine": "python"})
    assert plans.load_plan(tmp_path / "kernels", "abc") == {"engine": "python"}
    assert main(["cache", "clear"]) == 0
    assert "1 sweep plan(s)" in capsys.readouterr().out and not list(folder.iterdir())


def test_the_least_recently_used_records_go_beyond_the_bound(tmp_path):
    """A code change orphans every record, so the folder is bounded: writing one more
    than ``keep`` removes the least recently used, and reading a record uses it."""
    import os
    folder = tmp_path / "plans"
    for i in range(4):
        write_record(folder, f"r{i}.json", "{}", keep=4)
        os.utime(folder / f"r{i}.json", (1000.0 + i, 1000.0 + i))     # r0 the oldest
    assert read_record(folder / "r0.json") == "{}"        # r0 used: now r1 is
    write_record(folder, "r4.json", "{}", keep=4)
    assert sorted(p.name for p in folder.glob("*.json")) == ["r0.json", "r2.json",
                                                             "r3.json", "r4.json"]
    assert oct(os.stat(folder).st_mode & 0o777) == "0o700"
    assert oct(os.stat(folder / "r4.json").st_mode & 0o777) == "0o600"
