"""The package's layering: its import graph has no cycle, and the declarations
that engines and exports ask are the ones they obey."""

import ast
from pathlib import Path

import pytest

import flatinput
from flatinput.laws.registry import COMPENSATORS, CONTROLLERS, ENGINES, unsupported

PACKAGE = Path(flatinput.__file__).parent


def _runtime_nodes(tree):
    """Every node but those under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            stack.extend(node.orelse)
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


def _subpackages() -> list:
    """The package's folders of modules (a layer each holds as one node)."""
    return [p.parent for p in PACKAGE.glob("*/__init__.py")]


def _import_graph() -> dict:
    """Module (or subpackage) -> package modules and subpackages it imports anywhere at
    run time (top level or inside functions; imports for type annotations only are left
    out).  Imports within a subpackage are its own business."""
    modules = ({p.stem for p in PACKAGE.glob("*.py")}
               | {p.name for p in _subpackages()})
    graph = {}
    files = [(path.stem, path, 1) for path in PACKAGE.glob("*.py")]
    files += [(folder.name, path, 2) for folder in _subpackages() for path in folder.glob("*.py")]
    for name, path, top in files:
        deps = set()
        for node in _runtime_nodes(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == top:
                names = [node.module.split(".")[0]] if node.module else [a.name for a in node.names]
                deps.update(n for n in names if n in modules)
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("flatinput."):
                deps.add(node.module.split(".")[1])
        graph[name] = graph.get(name, set()) | (deps - {name})
    return graph


def _cycle(graph: dict):
    """One import cycle as a list of modules, or None (depth-first search)."""
    state, path = {}, []

    def visit(module):
        state[module] = "open"
        path.append(module)
        for dep in sorted(graph.get(module, ())):
            if state.get(dep) == "open":
                return path[path.index(dep):] + [dep]
            if dep not in state:
                found = visit(dep)
                if found:
                    return found
        state[module] = "done"
        path.pop()
        return None

    for module in sorted(graph):
        if module not in state:
            found = visit(module)
            if found:
                return found
    return None


def test_type_checking_imports_are_left_out_and_others_kept():
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import A\n"
                     "def f():\n    from .b import B\n")
    found = {n.module for n in _runtime_nodes(tree) if isinstance(n, ast.ImportFrom)}
    assert found == {"typing", "b"}


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_import_graph_has_no_cycle():
    graph = _import_graph()
    assert {"errors", "cli", "__init__", "__main__", *FOLDERS} == set(graph)
    assert "program" in graph["symbolic"]          # a subpackage is a node of the graph
    assert _cycle(graph) is None


#: The layers, bottom first: a folder each, the error hierarchy below them all and the
#: command line and the package's front above (docs/architecture.md).
FOLDERS = ["support", "results", "model", "program", "symbolic", "laws", "engines", "sweeps",
           "export", "studies"]
LAYERS = [{"errors"}, *({folder} for folder in FOLDERS), {"cli"}, {"__init__", "__main__"}]


def test_every_module_is_in_a_folder_of_its_layer_and_imports_none_above_it():
    graph = _import_graph()
    layer = {m: i for i, modules in enumerate(LAYERS) for m in modules}
    assert set(graph) <= set(layer), set(graph) - set(layer)
    upward = [(m, d) for m, deps in graph.items() for d in deps
              if m not in ("__init__", "__main__") and layer[d] > layer[m]]
    assert upward == []
    assert sorted(p.stem for p in PACKAGE.glob("*.py")) == ["__init__", "__main__", "errors"]


@pytest.mark.parametrize("low, allowed", [("support", {"errors"}),
                                          ("results", {"errors", "support"}),
                                          ("model", {"errors", "support"}),
                                          ("program", {"errors", "support", "results"})])
def test_low_layers_import_nothing_above_them(low, allowed):
    assert _import_graph()[low] <= allowed


def test_engines_take_the_class_declarations():
    """unsupported() answers from the classes: no engine keeps a list of names."""
    for name, cls in COMPENSATORS.items():
        for engine in ENGINES:
            assert (unsupported(engine, "feedback", name) is None) == (engine in cls.engines)
        assert (unsupported("c", "feedback", name) is None) == ("c" in cls.exports)
    for name, law in CONTROLLERS.items():
        assert (unsupported("numba", name, "exact") is None) == ("numba" in law.engines)
    assert "RK4" in unsupported("numba", "feedback", "exact", integrator="scipy")


def test_no_module_is_over_400_lines():
    lengths = {path.relative_to(PACKAGE).as_posix(): len(path.read_text().splitlines())
               for path in PACKAGE.rglob("*.py")}
    assert {name: lines for name, lines in lengths.items() if lines > 400} == {}


def test_no_module_keeps_products_on_another_modules_objects():
    """What a module derives from a design or a numeric model is kept through the
    object's public ``derived`` (flatinput.support.memo), and no module reads another's
    private attributes of a design or model."""
    import re
    written, private = [], []
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        if path.name != "memo.py" and re.search(r"\.__dict__\.setdefault\(", text):
            written.append(path.name)
        if path.name not in ("design.py", "kernels.py"):
            private += [f"{path.name}: {m}" for m in
                        re.findall(r"\b(?:d|design|model)\._[a-z]\w*", text)]
        private += [f"{path.name}: {a.name}" for node in ast.walk(ast.parse(text))
                    if isinstance(node, ast.ImportFrom) and node.level
                    for a in node.names if a.name.startswith("_") and a.name != "__version__"]
    assert written == [] and private == []


def test_importing_the_package_leaves_the_heavy_optional_libraries_unloaded():
    """SciPy's integrators (0.4-0.6 s of every start-up), numba, CasADi, matplotlib
    and pyarrow load where they are used, not with ``import flatinput``."""
    import subprocess
    import sys
    heavy = ("scipy", "numba", "casadi", "matplotlib", "pyarrow", "pandas")
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, flatinput; print(' '.join(sorted(m for m in "
         f"{heavy!r} if m in sys.modules)))"], capture_output=True, text=True, check=True)
    assert loaded.stdout.split() == []


def test_the_package_loads_its_layers_on_first_use_and_types_every_name():
    """``import flatinput`` loads no SymPy (a repeated sweep needs none, test_replay);
    each public name is found where ``_HOMES`` says, and the type checkers' imports
    name the same places."""
    import subprocess
    import sys
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, flatinput; print('sympy' in sys.modules)"],
        capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == "False"
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    checked = {a.name: node.module for node in ast.walk(tree)
               if isinstance(node, ast.ImportFrom) and node.level == 1 for a in node.names}
    assert checked == flatinput._HOMES and sorted(flatinput.__all__) == sorted(checked)
    for name in flatinput.__all__:
        assert getattr(flatinput, name).__module__.startswith("flatinput.")
