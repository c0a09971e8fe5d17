"""Bad options get exit code 2 and one line naming the option, on every engine and command
(a start on issue 15: the shared LoopSpec validation and the sweep's own checks)."""

import pytest

from flatinput.cli import main

SIM = ["simulate", "pendulum", "--reference", "0.1", "--x0", "0,0,pi/2"]
SWEEP = ["sweep", "pendulum", "--reference", "c", "--x0", "0,0,pi/2", "--values", "c=0.1,0.2",
         "--t-final", "1"]


@pytest.mark.parametrize("argv, needle", [
    (SIM + ["--h", "0.3"], "multiple of h"),
    (SWEEP + ["--h", "0.3", "--engine", "numpy"], "multiple of h"),
    (SWEEP + ["--h", "0.03"], "multiple of h"),
    (SIM + ["--dt", "inf"], "dt"),
    (SIM + ["--t-final", "inf"], "t_final"),
    (SIM + ["--t-final", "1e9"], "integrator steps"),
    (SWEEP + ["--dt", "0"], "dt"),
    (SIM + ["--integrator", "bogus"], "unknown integrator"),
    (SWEEP + ["--chunk-size", "-1"], "chunk_size"),
    (SWEEP + ["--chunk-size", "0"], "chunk_size"),
    (SWEEP[:6] + ["--grid", "c=-1:1:2.5", "--t-final", "1"], "whole number"),
    (SWEEP[:6] + ["--random", "c=2:-2", "--samples", "3", "--t-final", "1"], "above high"),
    (SWEEP[:6] + ["--grid", "c=-1:1:1000000000", "--t-final", "1"], "scenarios"),
    (SIM + ["--json", "/nonexistent-folder/r.json"], "does not exist"),
    (SIM + ["--tolerance", "-1"], "tolerance"),
    (["export", "pendulum", "--c", "out-unused", "--dt", "nan"], "dt"),
    (["export", "pendulum", "--c", "out-unused", "--dt", "0"], "dt"),
])
def test_bad_option_gives_exit_2_and_one_line(argv, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if argv[0] == "sweep":
        argv += ["--out", str(tmp_path / "s.csv")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flatinput: error:") and needle in err[0]
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "out-unused").exists()


def test_resume_refuses_a_sweep_with_other_scenarios(tmp_path, monkeypatch):
    """The fingerprint covers the scenario values: another seed is another sweep."""
    import flatinput as fi
    import flatinput.sweep as sweep_module

    d = fi.design(fi.load_model("pendulum"))
    out = tmp_path / "s.csv"
    kw = dict(random={"c": (-0.5, 0.5)}, samples=4, t_final=1.0, engine="numpy", out=out)

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(sweep_module, "write_final", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=1, **kw)
    monkeypatch.undo()
    partial = tmp_path / "s.csv.partial"
    kept = partial.read_text()
    with pytest.raises(fi.ModelError, match="different sweep"):
        sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=2, resume=True, **kw)
    assert partial.read_text() == kept and not out.exists()       # nothing touched
    table = sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=1, resume=True, **kw)
    assert len(table["status"]) == 4 and out.exists() and not partial.exists()


HEAD = "states: [x1, x2]\ninput: u\noutput: x1\n"


@pytest.mark.parametrize("text, needle", [
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\n"
     "c: [*b, *b, *b, *b, *b, *b, *b, *b]\n" + HEAD + "dynamics: {x1: x2, x2: u}\n",
     "aliases"),
    (HEAD + "dynamics:\n  x1: " + " + ".join(["x2"] * 400) + "\n  x2: u\n", "nested"),
    (HEAD + "dynamics:\n  x1: " + "-" * 990 + "x2\n  x2: u\n", "nested"),
    (HEAD + "dynamics:\n  x1: " + "(" * 1200 + "x2" + ")" * 1200 + "\n  x2: u\n", "nested"),
])
def test_hostile_model_files_get_one_line_in_bounded_time(tmp_path, capsys, text, needle):
    import time
    path = tmp_path / "m.yaml"
    path.write_text(text)
    start = time.perf_counter()
    assert main(["design", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and len(err[0]) < 400   # the echo is capped
    assert time.perf_counter() - start < 30      # a bound against hangs, not a benchmark


@pytest.mark.parametrize("name", ["demo */ int injected = 42; /*", "two\nlines \\input{x}",
                                  "nul\x00byte"])
def test_a_model_name_cannot_escape_the_comments_it_is_printed_in(tmp_path, name):
    import flatinput as fi
    system = fi.System(["x1", "x2"], "u", "x1", ["x2", "-x1 + u"], name=name)
    d = fi.design(system)
    header, source = fi.export_c.export_c(d, tmp_path, compensator="exact")
    import re
    for text in (header.read_text(), source.read_text()):
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.DOTALL)     # what the compiler reads
        assert "injected = 42" not in code and "\x00" not in text
    latex = d.to_latex()
    assert all(line.startswith("%") or "input{x}" not in line for line in latex.splitlines())


def test_a_bad_alpha_is_named_once(capsys):
    assert main(["design", "pendulum", "--alpha", "u"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("alpha:") == 1 and "unknown name 'u'" in err
