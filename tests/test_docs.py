"""The documentation site builds from docs/ (its Markdown pages and the API reference
generated from the docstrings) with every Sphinx warning an error."""

import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_the_documentation_builds_without_warnings(tmp_path):
    for module in ("sphinx", "myst_parser", "numpydoc"):
        pytest.importorskip(module)
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q",
                          "-b", "html", str(DOCS), str(tmp_path / "html")],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    api = (tmp_path / "html" / "api.html").read_text()
    for name in ("flatinput.simulate", "flatinput.sweep", "flatinput.compare",
                 "flatinput.export_c", "flatinput.FlatInputDesign"):
        assert f'id="{name}"' in api, name        # generated from the docstrings
    pages = {p.stem for p in (tmp_path / "html").glob("*.html")}
    assert {"method", "usage", "controllers", "design", "benchmarks", "reliability",
            "architecture"} <= pages
