"""The public API as a type checker sees it (the package ships py.typed): what a
user's script gets back is typed, not Any."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy")

# (one worker runs both tests, ``--dist loadgroup``: they read one run of mypy)
pytestmark = pytest.mark.xdist_group("typing")

USE = '''
import flatinput as fi
from flatinput import sweep

system = fi.load_model("pendulum")
d = fi.design(system)
run = fi.simulate(d, "0.1", [0.0, 0.0, 1.5], 2.0)
table = sweep(d, "c", ["0.1", "0", "1.5"], values={"c": [0.1]}, t_final=1.0)
tracked = table["tracked"]              # keep=True (the default): the rows, indexable
summary = fi.sweep(d, "c", ["0.1", "0", "1.5"], values={"c": [0.1]}, out="s.csv", keep=False)
reveal_type(system)
reveal_type(d)
reveal_type(run)
reveal_type(run.status)
reveal_type(run.tracked)
reveal_type(d.to_latex())
reveal_type(fi.read_table("x.csv"))
reveal_type(table)
reveal_type(summary)
reveal_type(summary.statuses)
'''

EXPECTED = ["flatinput.model.system.System", "flatinput.symbolic.design.FlatInputDesign",
            "flatinput.results.run.SimulationResult", "str", "bool", "str",
            "dict[str, numpy.ndarray", "flatinput.sweeps.outcome.SweepTable",
            "flatinput.sweeps.outcome.SweepSummary", "dict[str, int]"]


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    """One run of mypy, as the project's settings check the package (pyproject.toml:
    untyped libraries are Any, untyped function bodies checked too), over the package
    and a user's script: the package is analysed once for both tests."""
    folder = tmp_path_factory.mktemp("typing")
    script = folder / "use.py"
    script.write_text(USE)
    run = subprocess.run([sys.executable, "-m", "mypy", "--config-file",
                          str(ROOT / "pyproject.toml"), "--cache-dir", str(folder / "cache"),
                          str(ROOT / "src" / "flatinput"), str(script)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    return run, script


def test_public_api_types(checked):
    run, script = checked
    said = [line for line in run.stdout.splitlines() if line.startswith(str(script))]
    assert not [line for line in said if ": error:" in line], run.stdout
    revealed = [line.split('Revealed type is "', 1)[1].rstrip('"')
                for line in said if "Revealed type is" in line]
    assert len(revealed) == len(EXPECTED), run.stdout
    for got, wanted in zip(revealed, EXPECTED):
        assert got.startswith(wanted), (got, wanted)


def test_the_package_is_clean_under_mypy(checked):
    run, script = checked
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "Success: no issues found" in run.stdout, run.stdout
    assert [line for line in run.stdout.splitlines()
            if not line.startswith((str(script), "Success"))] == [], run.stdout
