"""Issue 14, first pieces: values with a leading minus on the command line, documented
exit codes, no forced matplotlib backend, a clear refusal of engine='numba' without
numba, py.typed, and atomic writes that reach the disk before the rename."""

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import flatinput as fi
from flatinput.cli import main


@pytest.mark.parametrize("argv", [
    ["--x0", "-0.5,0,pi/2"],
    ["--x0", "-0.5,0,pi/2", "--poles", "-1,-2,-3"],
    ["--x0", "-pi/8,0,pi/2", "--gains", "2,6,4"],
])
def test_list_options_take_a_leading_minus(argv, capsys):
    code = main(["simulate", "pendulum", "--reference", "-0.1", "--t-final", "2",
                 "--compensator", "exact", *argv])
    out = capsys.readouterr().out
    assert code in (0, 1) and out.startswith("status: ")


def test_a_leading_minus_value_is_the_same_run_as_the_equals_form(capsys):
    base = ["simulate", "pendulum", "--reference", "0.1", "--t-final", "3",
            "--compensator", "exact"]
    def results(argv):          # (step times are wall-clock, not results)
        main(base + argv)
        return [line for line in capsys.readouterr().out.splitlines() if "step_time" not in line]
    assert results(["--x0", "-0.5,0,pi/2", "--poles", "-1,-2,-3"]) == \
        results(["--x0=-0.5,0,pi/2", "--poles=-1,-2,-3"])


def test_exit_codes_are_documented_and_kept(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "exit codes:" in capsys.readouterr().out
    ok = main(["simulate", "pendulum", "--reference", "0.1", "--x0", "0.1,0,pi/2",
               "--t-final", "2", "--compensator", "exact"])
    left = main(["simulate", "pendulum", "--reference", "0.1", "--x0", "0.1,0,0.01",
                 "--t-final", "2", "--compensator", "paper"])
    assert (ok, left) == (0, 1)


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """``flatinput models | head``: the pipe's reader gone before the first write gives
    exit 141 and no traceback."""
    process = subprocess.Popen([sys.executable, "-m", "flatinput", "models"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()                    # before the command has written anything
    err = process.stderr.read().decode()
    assert process.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_plotting_leaves_the_backend_to_the_user():
    code = ("import matplotlib, flatinput.results.plotting; print(matplotlib.get_backend())")
    env = dict(os.environ, MPLBACKEND="pdf")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == "pdf"


def test_engine_numba_without_numba_is_refused(monkeypatch, pendulum):
    import flatinput.engines.simulation as simulation
    monkeypatch.setattr(simulation, "numba_available", lambda: False)
    with pytest.raises(fi.OptionError, match="numba, which is not installed"):
        fi.simulate(pendulum, "0.1", [0.1, 0, math.pi / 2], 2.0, compensator="exact",
                    engine="numba")


def test_the_package_is_typed():
    assert (Path(fi.__file__).parent / "py.typed").exists()


def test_atomic_writes_sync_before_the_rename(tmp_path, monkeypatch):
    from flatinput.support import files
    order = []
    monkeypatch.setattr(files.os, "fsync", lambda fd: order.append("fsync"))
    real_replace = files.os.replace
    monkeypatch.setattr(files.os, "replace",
                        lambda a, b: (order.append("replace"), real_replace(a, b)))
    files.atomic_text(tmp_path / "a.txt", "hello")
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert order[:2] == ["fsync", "replace"]


def test_the_kernel_cache_is_bounded_least_recently_used_first(tmp_path, monkeypatch, capsys):
    from flatinput.engines import codegen
    monkeypatch.setenv("FLATINPUT_CACHE", str(tmp_path))
    folder = codegen.cache_dir()
    (folder / "__pycache__").mkdir(exist_ok=True)
    for age, name in enumerate(["c", "b", "a"]):          # a is the oldest
        source = folder / f"flatinput_kernel_{name}.py"
        # (c: a module of shared functions; a kernel's has functions Python calls)
        source.write_text(("\n@_jit\n" if name == "c" else "\n@_entry\n").ljust(1000, "x"))
        (folder / "__pycache__" / f"flatinput_kernel_{name}.run-1.py311.nbc").write_bytes(
            b"y" * 1000)
        os.utime(source, (1e9 - 1000 * age, 1e9 - 1000 * age))
    (folder / "flatinput_kernel_d.py").write_text("x" * 500)    # neither: in no count
    info = codegen.cache_info()
    assert (info["kernels"], info["shared"], info["bytes"]) == (2, 1, 6500)
    (folder / "flatinput_kernel_d.py").unlink()
    assert codegen.clear_cache(keep_bytes=4000) == 1                 # a goes
    assert sorted(p.name for p in folder.glob("*.py")) == ["flatinput_kernel_b.py",
                                                           "flatinput_kernel_c.py"]
    assert codegen.clear_cache(keep_bytes=0, keep="flatinput_kernel_b") == 1
    assert main(["cache"]) == 0 and "1 kernel(s) and 0 module(s)" in capsys.readouterr().out
    assert main(["cache", "clear"]) == 0 and codegen.cache_info()["kernels"] == 0
    monkeypatch.setenv("FLATINPUT_CACHE_MAX_MB", "0.3")      # (not rounded to 0 MB)
    assert main(["cache"]) == 0 and "(bound 0.3 MB" in capsys.readouterr().out
    monkeypatch.setenv("FLATINPUT_CACHE_MAX_MB", "abc")
    assert main(["cache"]) == 2


def test_results_and_tables_convert_to_pandas(pendulum):
    pd = pytest.importorskip("pandas")
    run = fi.simulate(pendulum, "0.1", [0.1, 0, math.pi / 2], 2.0, compensator="exact")
    frame = run.to_pandas()
    assert list(frame.columns) == ["x1", "x2", "x3", "u", "u_f", "y", "y_ref", "error"]
    assert frame.index.name == "t" and len(frame) == len(run.t)
    assert frame["y"].to_numpy().tolist() == run.y.tolist()
    assert "<table>" in run._repr_html_() and run.status in run._repr_html_()
    from flatinput import sweep
    table = sweep(pendulum, "c", ["0", "0", "pi/2"], values={"c": [0.1, 0.2]}, t_final=2.0,
                  compensator="exact", engine="python")
    frame = table.to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame["c"].tolist() == [0.1, 0.2]
    assert list(frame.columns) == list(table)


def _latex_problems(tex: str) -> list[str]:
    """What would stop a TeX engine: unbalanced braces or environments, and text-mode
    specials left unescaped inside \\text{...}."""
    import re
    problems = []
    plain = re.sub(r"\\[{}]", "", tex.replace("\\\\", ""))
    if plain.count("{") != plain.count("}"):
        problems.append("unbalanced braces")
    stack = []
    for kind, name in re.findall(r"\\(begin|end)\{([^}]*)\}", tex):
        if kind == "begin":
            stack.append(name)
        elif not stack or stack.pop() != name:
            problems.append(f"\\end{{{name}}} without its \\begin")
    problems += [f"unclosed {name}" for name in stack]
    for start in (m.end() for m in re.finditer(r"\\text\{", tex)):
        depth, i = 1, start
        while depth and i < len(tex):
            if tex[i] == "\\":
                i += 2
                continue
            depth += {"{": 1, "}": -1}.get(tex[i], 0)
            i += 1
        body = re.sub(r"\\.", "", tex[start:i - 1])
        bad = set(body) & set("_^$#%&")
        if bad:
            problems.append(f"unescaped {''.join(sorted(bad))} in \\text{{{tex[start:i - 1]}}}")
    return problems


@pytest.mark.parametrize("model", ["pendulum", "ballbeam", "linear3"])
def test_standalone_latex_is_a_well_formed_document(model, tmp_path):
    from conftest import cached_design
    tex = cached_design(model).to_latex(standalone=True)
    lines = tex.strip().splitlines()
    assert lines[1] == r"\documentclass{article}" and lines[-1] == r"\end{document}"
    assert _latex_problems(tex) == []
    fragment = cached_design(model).to_latex()
    assert "documentclass" not in fragment and "fragment" in fragment.splitlines()[1]
    engine = next((e for e in ("pdflatex", "lualatex", "xelatex") if shutil.which(e)), None)
    if engine:                                     # compiled where a TeX engine exists
        (tmp_path / "d.tex").write_text(tex)
        run = subprocess.run([engine, "-interaction=nonstopmode", "-halt-on-error", "d.tex"],
                             cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stdout[-2000:]


def test_the_latex_check_finds_what_a_tex_engine_would_reject():
    assert _latex_problems(r"\begin{align*} \text{u_0} \end{align*}") == [
        r"unescaped _ in \text{u_0}"]
    assert _latex_problems(r"\begin{a} x \end{b}")
    assert _latex_problems(r"{ \{ ")


def test_latex_notes_are_mathematics_in_a_list_that_wraps(pendulum):
    tex = pendulum.to_latex(standalone=True)
    notes = tex[tex.index(r"\subsection*{Notes}"):]
    assert r"\begin{itemize}" in notes and r"\item $\varphi^{-1}$: $x_{3} = " in notes
    assert r"\operatorname{acos}" in notes
    assert "**" not in tex and "phi\\^{}" not in tex and "u\\_0" not in tex
    assert _latex_problems(tex) == []
    html = pendulum.to_html()
    assert "font-size:1.2em" in html and "<mi>arccos</mi>" in html[html.index("Notes"):]
    assert "u_0**2" not in html


def test_long_sums_are_broken_over_rows():
    import sympy as sp
    from flatinput.symbolic.latex_layout import LINE, broken
    x = sp.symbols("x1:13")
    terms = [sp.sin(a) * sp.cos(b) ** 2 / (1 + a ** 2) for a, b in zip(x, x[1:] + x[:1])]
    rows = broken(sp.Add(*terms) - sp.exp(x[0])).split(" \\\\\n&\\quad ")
    assert len(rows) >= 4
    longest_term = max(len(sp.latex(t)) for t in terms) + 3
    assert all(len(row) <= LINE + longest_term for row in rows)
    assert all(sp.latex(t) in "".join(rows) for t in terms)
    assert broken(x[0] + 1) == "x_{1} + 1"
    # a long sum inside a quotient or a product is broken too, its terms all kept
    inner = sp.Add(*terms)
    for expr in (inner / (x[0] ** 2 + 1), x[1] * x[2] * inner):
        rows = broken(expr).split(" \\\\\n&\\quad ")
        assert len(rows) >= 4 and all(len(row) <= LINE + longest_term for row in rows)
        assert all(sp.latex(t) in "".join(rows) for t in terms)
        assert "".join(rows).count(r"\Bigl(") == "".join(rows).count(r"\Bigr)") == 1
