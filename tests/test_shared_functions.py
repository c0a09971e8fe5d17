"""The functions kernels share: which move, what they run, and a cache that lost them."""

import sys
import types

import sympy as sp

from flatinput.engines import codegen, kernel_cache
from flatinput.engines.shared_functions import share_functions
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


def scenario(x):
    return 2 * x


def run_rows(x):
    return middle(x) + step(scenario(x))
'''


#: The line that loads shared functions: the tests give ``_shared_module`` themselves.
_IMPORT = "from flatinput.engines.kernel_cache import shared_module as _shared_module\n"


def _loader(sources: dict):
    """``_shared_module`` for the modules ``share_functions`` made, loaded as the
    cache would load them (each once)."""
    loaded: dict = {}

    def load(name):
        if name not in loaded:
            namespace = {"_shared_module": load}
            exec(sources[name].decode().replace(_IMPORT, ""), namespace)
            loaded[name] = types.SimpleNamespace(**namespace)
        return loaded[name]
    return load


def test_every_function_but_the_unshared_moves_into_a_module_of_its_own():
    kept, sources = share_functions(SOURCE, {"scenario", "run_rows"}, str.encode)
    assert len(sources) == 4                       # rhs, leaf, middle, step
    for name in ("rhs", "leaf", "middle", "step"):
        assert f"def {name}(" not in kept
        [text] = [t.decode() for t in sources.values() if f"def {name}(" in t.decode()]
        assert "LIMIT = 2.0" in text and "import math" in text and text.count("def ") == 1
    assert "def scenario(" in kept and "def run_rows(" in kept
    # a module names the modules of what it calls: ``step`` loads ``leaf`` and ``rhs``
    [step] = [t.decode() for t in sources.values() if "def step(" in t.decode()]
    assert "leaf = _shared_module('flatinput_kernel_" in step and "rhs = _shared_module(" in step
    # the kept functions reach the shared ones as globals: the same numbers as the whole
    split: dict = {"_shared_module": _loader(sources)}
    exec(kept.replace(_IMPORT, ""), split)
    whole: dict = {}
    exec(SOURCE, whole)
    assert split["run_rows"](0.3) == whole["run_rows"](0.3)
    # what calls an unshared function stays with it; nothing to share leaves the source
    kept, sources = share_functions(SOURCE, {"rhs", "scenario", "run_rows"}, str.encode)
    assert "def step(" in kept and "def leaf(" not in kept and len(sources) == 2
    assert share_functions(SOURCE, {"rhs", "leaf", "scenario", "run_rows"}, str.encode)[1] == {}


def test_a_function_is_named_after_its_text_and_what_it_calls():
    _, first = share_functions(SOURCE, {"scenario", "run_rows"}, str.encode)
    _, again = share_functions(SOURCE, {"scenario", "run_rows"}, str.encode)
    assert first == again
    _, changed = share_functions(SOURCE.replace("LIMIT = 2.0", "LIMIT = 3.0"),
                                 {"scenario", "run_rows"}, str.encode)
    assert not set(first) & set(changed)          # (the constant is in every module)
    _, deeper = share_functions(SOURCE.replace("math.sin(x)", "math.cos(x)"),
                                {"scenario", "run_rows"}, str.encode)
    # rhs and step (which calls it) change; leaf and middle do not
    assert len(set(first) & set(deeper)) == 2


def _kernel(reference: str, compensator: str = "exact", start: str = "y0"):
    design = cached_design("pendulum")
    law = make_compensator(compensator, numeric_model(design), 0.1)
    x0 = [sp.sympify(start), sp.Integer(0), sp.pi / 2]
    return codegen.compiled_sweep_kernel(design, law, sp.sympify(reference), x0, ["y0"])[0]


def _text(tmp_path, kernel) -> str:
    return (tmp_path / "kernels" / f"{kernel.__name__}.py").read_text()


def test_kernels_share_every_function_they_both_print(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    first, second = _kernel("0.3"), _kernel("0.3*sin(t)", start="y0/2")
    other = _kernel("0.3", compensator="paper")
    assert first is not second and first is not other
    text = _text(tmp_path, second)
    for name in ("rhs", "output", "compensate", "rk4_plant", "actuator"):
        assert f"def {name}(" not in text and getattr(second, name) is getattr(first, name)
    for name in ("initial_state", "reference", "reference_value", "run_rows", "run_record"):
        assert f"def {name}(" in text and getattr(second, name) is not getattr(first, name)
    # another compensator: the model's functions are the same, the compensator's not
    assert other.rk4_plant is first.rk4_plant and other.actuator is first.actuator
    assert other.compensate is not first.compensate
    assert kernel_cache.kernel_modules(first)[0] == first.__name__
    assert first.rk4_plant.py_func.__module__ in kernel_cache.kernel_modules(first)


def test_a_kernel_whose_shared_module_was_pruned_or_edited_is_made_again(tmp_path,
                                                                         monkeypatch):
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    kernel = _kernel("0.25")
    name, shared = kernel.__name__, kernel.rk4_plant.py_func.__module__
    folder = tmp_path / "kernels"
    for damage in ("remove", "edit"):
        for module in kernel_cache.kernel_modules(kernel):      # (as a new process would)
            sys.modules.pop(module, None)
        path = folder / f"{shared}.py"
        if damage == "remove":
            path.unlink()
        else:
            path.write_text(path.read_text() + "\nVALUE = 1\n")
        assert kernel_cache.import_kernel(name) is None      # not run without it
        assert f"{name}.py" in {p.name for p in folder.iterdir()}    # (the kernel is kept)
        kernel = _kernel("0.25")
        assert kernel.__name__ == name and kernel.rk4_plant.py_func.__module__ == shared
        assert kernel_cache.kernel_name(path.read_bytes()) == shared    # written again


def test_functions_that_call_each_other_stay_with_the_kernel():
    source = SOURCE + '''

def ping(x):
    return leaf(x) if x > 0 else pong(x + 1)


def pong(x):
    return ping(x)


def caller(x):
    return pong(x)
'''
    kept, sources = share_functions(source, {"scenario", "run_rows"}, str.encode)
    for name in ("ping", "pong", "caller"):           # (a module each could not name both)
        assert f"def {name}(" in kept
    assert len(sources) == 4 and "leaf = _shared_module(" in kept
    namespace: dict = {"_shared_module": _loader(sources)}
    exec(kept.replace(_IMPORT, ""), namespace)
    assert namespace["caller"](-1.5) == min(0.5, 2.0)
