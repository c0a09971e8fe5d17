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
    # doctest's debugger scans linecache, where SymPy's lambdify registers each generated
    # function with a finalizer that removes it: a collection during the scan raises
    # KeyError (seen under pytest-xdist). Collect first, then keep the collector still.
    gc.collect()
    gc.disable()
    try:
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    finally:
        gc.enable()
    if result.attempted == 0:
        pytest.skip(f"{name} has no docstring examples")
    assert result.failed == 0
