"""The functions kernels share: which move, what they run, and a cache that lost them."""

import sys

import sympy as sp

from flatinput.engines import codegen, kernel_cache
from flatinput.engines.shared_functions import shared_import, split_shared
from flatinput.laws.compensators import make_compensator
from flatinput.symbolic.kernels import numeric_model

from conftest import cached_design

SOURCE = '''import math

LIMIT = 2.0


def rhs(x):
    return math.sin(x)


def leaf(x):
    return min(x, LIMIT)


def middle(x):
    total = 0.0
    for i in range(3):
        total += leaf(x + i)
    return total


def step(x):
    return leaf(rhs(x))


def run_rows(x):
    return middle(x) + step(x)
'''


def test_only_what_calls_no_model_function_moves():
    kept, shared = split_shared(SOURCE, {"rhs"}, keep={"run_rows"})
    assert "def leaf(" in shared and "def middle(" in shared
    for name in ("rhs", "step", "run_rows"):
        assert f"def {name}(" in kept and f"def {name}(" not in shared
    assert "LIMIT = 2.0" in kept and "LIMIT = 2.0" in shared and "import math" in shared
    # the kept functions reach the shared ones as globals: the same numbers as the whole
    library: dict = {}
    exec(shared, library)
    split = {name: library[name] for name in ("leaf", "middle")}
    exec(kept, split)
    whole: dict = {}
    exec(SOURCE, whole)
    assert split["run_rows"](0.3) == whole["run_rows"](0.3)
    # an entry point or a model function that calls nothing stays; nothing to share
    assert split_shared(SOURCE, {"rhs", "leaf"}, keep={"run_rows"}) == (SOURCE, "")


def test_the_import_lines_name_every_shared_function():
    _, shared = split_shared(SOURCE, {"rhs"})
    lines = shared_import("flatinput_kernel_" + "0" * 20, shared)
    assert "SHARED = _shared_module('flatinput_kernel_00000000000000000000')" in lines
    assert "leaf = SHARED.leaf\n" in lines and "middle = SHARED.middle\n" in lines
    assert "rhs" not in lines


def _kernel(reference: str, compensator: str = "exact", start: str = "y0"):
    design = cached_design("pendulum")
    law = make_compensator(compensator, numeric_model(design), 0.1)
    x0 = [sp.sympify(start), sp.Integer(0), sp.pi / 2]
    return codegen.compiled_sweep_kernel(design, law, sp.sympify(reference), x0, ["y0"])[0]


def test_kernels_of_two_references_share_one_module(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    first, second = _kernel("0.3"), _kernel("0.3*sin(t)")
    assert first is not second and first.SHARED is second.SHARED
    assert first.actuator is first.SHARED.actuator      # one function, compiled once
    assert "def actuator(" not in (tmp_path / "kernels" / f"{first.__name__}.py").read_text()


def test_kernels_of_one_design_and_law_share_all_but_the_scenario_and_the_loops(
        tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    first, second = _kernel("0.3"), _kernel("0.3*sin(t)", start="y0/2")
    other = _kernel("0.3", compensator="paper")
    assert first.DESIGN is second.DESIGN and other.DESIGN is not first.DESIGN
    assert first.SHARED is second.SHARED
    text = (tmp_path / "kernels" / f"{second.__name__}.py").read_text()
    for name in ("rhs", "output", "compensate", "rk4_plant"):
        assert f"def {name}(" not in text and getattr(second, name) is first.DESIGN.__dict__[name]
    for name in ("initial_state", "reference", "reference_value", "run_rows", "run_record"):
        assert f"def {name}(" in text and name not in first.DESIGN.__dict__


def test_a_kernel_whose_shared_module_was_pruned_or_edited_is_made_again(tmp_path,
                                                                         monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    kernel = _kernel("0.25")
    name, shared = kernel.__name__, kernel.SHARED.__name__
    folder = tmp_path / "kernels"
    for damage in ("remove", "edit"):
        for module in (name, shared):        # (as a new process would)
            del sys.modules[module]
        path = folder / f"{shared}.py"
        if damage == "remove":
            path.unlink()
        else:
            path.write_text(path.read_text() + "\nVALUE = 1\n")
        assert kernel_cache.import_kernel(name) is None      # not run without it
        assert f"{name}.py" in {p.name for p in folder.iterdir()}    # (the kernel is kept)
        again = _kernel("0.25")
        assert again.__name__ == name and again.SHARED.__name__ == shared
        assert kernel_cache.kernel_name(path.read_bytes()) == shared    # written again
