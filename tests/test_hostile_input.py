"""Issue 15: every malformed or hostile model file gets exit 2 and one line, or a
valid design, in bounded time; nothing in a file is ever executed; a hostile name
or description reaches no generated C, LaTeX, Markdown or HTML as live text."""

import re
import shutil
import subprocess
import time

import pytest

from flatinput.cli import main
from hostile_corpus import CASES, HAND_WRITTEN, SLOW, VALID

#: The design budget of the corpus run: a bomb that gets past the parser stops here (the
#: three bombs that reach it wait it out; the other cases are refused within 0.5 s).
BUDGET = 1.5
#: The valid models' budget: they must be designed, also on a loaded machine (about 1 s
#: alone; a CI run beside other work once took the pendulum with a parameter past 3 s).
VALID_BUDGET = 30


def test_the_corpus_covers_the_issue():
    assert len(HAND_WRITTEN) >= 150 and len(CASES) >= 250
    assert VALID | SLOW <= {label for label, _ in HAND_WRITTEN}


@pytest.mark.parametrize("index", range(len(CASES)),
                         ids=[f"{i}-{label[:30]}" for i, (label, _) in enumerate(CASES)])
def test_a_hostile_model_file_is_refused_in_one_line_or_designed(index, tmp_path, capsys,
                                                                 monkeypatch):
    label, text = CASES[index]
    canary = tmp_path / "EXECUTED"
    path = tmp_path / "model.yaml"
    path.write_text(text.replace("{canary}", str(canary)), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    budget = VALID_BUDGET if label in VALID else BUDGET
    monkeypatch.setenv("FLATINPUT_TIME_BUDGET", str(budget))
    start = time.perf_counter()
    code = main(["design", str(path)])            # an exception here fails the test
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert not canary.exists(), "something in the model file was executed"
    assert elapsed < budget + 15                  # a bound against hangs, not a benchmark
    if label in SLOW:
        assert code == 0 or "did not finish" in err[0]
    elif index < len(HAND_WRITTEN):
        assert code == (0 if label in VALID else 2)
    assert code in (0, 2)
    if code == 2:
        assert len(err) == 1 and err[0].startswith("flatinput: error: ")
        assert len(err[0]) <= 700 and "Traceback" not in err[0]
    else:
        assert err == []


HOSTILE_NAME = 'demo */ int injected = 42; /* \n\\input{x} </script><script>alert(1)</script> # [a](b) $x$'


@pytest.fixture(scope="module")
def hostile_design():
    import flatinput as fi
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + u"], name=HOSTILE_NAME,
                       description="<img src=x onerror=alert(1)>\n*/ int also = 1; /*")
    return fi.design(system)


def test_a_hostile_name_is_one_line_of_text(hostile_design):
    assert "\n" not in hostile_design.system.name and "\x00" not in hostile_design.system.name
    assert "\n" not in hostile_design.system.description


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_the_exported_c_of_a_hostile_name_compiles_without_its_code(hostile_design, tmp_path):
    import flatinput as fi
    header, source = fi.export_c(hostile_design, tmp_path, compensator="exact")
    # What the compiler reads: the preprocessor strips the comments.
    seen = subprocess.run(["gcc", "-E", "-P", str(source)], capture_output=True, text=True,
                          check=True, cwd=tmp_path).stdout
    assert not re.search(r"int\s+injected\s*=", seen) and not re.search(r"int\s+also", seen)
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-c", str(source), "-o",
                    str(tmp_path / "c.o")], check=True, cwd=tmp_path)


def test_latex_markdown_and_html_show_a_hostile_name_as_text(hostile_design):
    latex = hostile_design.to_latex()
    live = [line for line in latex.splitlines() if not line.lstrip().startswith("%")]
    assert not any("input{x}" in line or "injected" in line for line in live)
    markdown = hostile_design.to_markdown()
    heading = markdown.splitlines()[0]
    assert "<script>" not in markdown and "<img" not in markdown
    assert markdown.count("\n# ") == 0 and "\\$x\\$" in heading and "\\[a\\]\\(b\\)" in heading
    html = hostile_design.to_html()
    assert "<script>" not in html and "<img src=x" not in html
    assert "&lt;script&gt;" in html


def test_a_hostile_title_does_not_break_a_figure(tmp_path):
    """'$...$' in a title would be parsed as mathtext and raise on a malformed formula."""
    import flatinput as fi
    from flatinput.results.plotting import plot_run
    d = fi.design(fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + u"]))
    run = fi.simulate(d, "0.1", [0, 0], t_final=0.5, compensator="exact")
    plot_run(run, tmp_path / "r.png", title="a $\\frac{$ b")
    assert (tmp_path / "r.png").stat().st_size > 0


def test_json_keeps_a_hostile_name_as_data(hostile_design):
    import json
    from flatinput.symbolic.report import design_to_json
    data = json.loads(design_to_json(hostile_design))
    assert data["name"] == hostile_design.system.name
    assert re.fullmatch(r"\w+", data["identifier"])


def test_a_hostile_comparison_title_is_text_in_markdown_and_html(tmp_path):
    from flatinput.studies.compare import _html, _markdown
    from flatinput.results.metrics import Tolerance
    markdown = _markdown({}, "</h1><script>x</script>\n# two", "c", ["0"], {}, Tolerance(), [])
    assert markdown.splitlines()[0] == "# &lt;/h1&gt;&lt;script&gt;x&lt;/script&gt; \\# two"
    page = _html(markdown, tmp_path, [])
    assert "<script>" not in page and "<h1>&lt;/h1&gt;&lt;script&gt;x&lt;/script&gt; # two</h1>" in page
