"""Run the docstring examples of the installed package (works for any install mode)."""

import doctest
import gc
import importlib
import pkgutil

import pytest

import flatinput

MODULES = sorted(m.name for m in pkgutil.walk_packages(flatinput.__path__, "flatinput.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    tests = [test for test in doctest.DocTestFinder().find(module) if test.examples]
    if not tests:
        pytest.skip(f"{name} has no docstring examples")
    # doctest's debugger scans linecache, where SymPy's lambdify registers each generated
    # function with a finalizer that removes it: a collection during the scan raises
    # KeyError (seen under pytest-xdist), so the collector is kept still while the
    # examples run. (No collection first: the garbage it would free is not collected
    # during the scan either, and in a worker that has run hundreds of tests a full
    # collection takes about 0.6 s, 11 s of the suite for the 18 modules with examples.)
    gc.disable()
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    try:
        for test in tests:
            runner.run(test)
    finally:
        gc.enable()
    result = runner.summarize(verbose=False)
    # every example found was run (none skipped by a directive), and none failed
    assert result.attempted == sum(len(test.examples) for test in tests)
    assert result.failed == 0
