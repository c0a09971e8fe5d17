"""Bad options get exit code 2 and one line naming the option, on every engine and command,
and leave no file behind (issue 15: the table is tests/bad_commands.py)."""

import pytest

from bad_commands import BAD_COMMANDS
from flatinput.cli import main

@pytest.mark.parametrize("argv, needle", BAD_COMMANDS,
                         ids=[f"{i}-{' '.join(a[2:])[-40:]}" for i, (a, _) in
                              enumerate(BAD_COMMANDS)])
def test_bad_command_line_gives_exit_2_and_one_line(argv, needle, tmp_path, capsys,
                                                    monkeypatch):
    monkeypatch.chdir(tmp_path)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    argv = [a.replace("{tmp}", str(scratch)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:          # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("flatinput: error:") and needle in err[0]
    assert len(err[0]) <= 700
    assert list(scratch.iterdir()) == [] and list(tmp_path.iterdir()) == [scratch]


SIMULATE = ["simulate", "pendulum", "--reference", "0.1", "--x0", "0,0,pi/2"]


@pytest.mark.parametrize("command", [[*SIMULATE, "--json"], [*SIMULATE, "--plot"],
                                     ["invert", "pendulum", "--transition", "0,0.1,2", "--csv"],
                                     ["analyze", "pendulum", "--json"]])
def test_a_result_file_that_cannot_be_written_is_refused_before_the_work(
        command, tmp_path, capsys, monkeypatch):
    """Its folder missing, a folder in its place or (a figure) a format matplotlib does
    not write: refused before the model is designed (on 8f0c605 the run was made
    first, then lost)."""
    import flatinput.cli.commands as commands

    def no_work(args):
        raise AssertionError("the command designed the model before checking its files")
    monkeypatch.setattr(commands, "load_design", no_work)
    cases = [(tmp_path / "no" / "r.png", "does not exist"), (tmp_path, "folder")]
    if command[-1] == "--plot":
        cases.append((tmp_path / "r.txt", "cannot write a figure as '.txt'"))
    for path, needle in cases:
        assert main([*command, str(path)]) == 2
        assert needle in capsys.readouterr().err


def test_resume_refuses_a_sweep_with_other_scenarios(tmp_path, monkeypatch):
    """The fingerprint covers the scenario values and the model: another seed, sample
    count, range or model parameter is another sweep, refused without touching the file."""
    import flatinput as fi
    import flatinput.sweeps.runner as sweep_module
    import flatinput.sweeps.streaming as streaming

    d = fi.design(fi.load_model("pendulum"))
    out = tmp_path / "s.csv"
    kw = dict(random={"c": (-0.5, 0.5)}, samples=4, t_final=1.0, engine="python", out=out)

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(streaming.PartialTable, "finish", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=1, **kw)
    monkeypatch.undo()
    partial = tmp_path / "s.csv.partial" / "rows.csv"
    kept = partial.read_text()
    assert kept.count("\n") == 5                                 # the header and 4 rows
    with pytest.raises(fi.FileError, match="different sweep"):
        sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=2, resume=True, **kw)
    assert partial.read_text() == kept and not out.exists()       # nothing touched
    others = [dict(kw, samples=5), dict(kw, random={"c": (-0.5, 0.6)})]
    for other in others:                                          # other draws
        with pytest.raises(fi.FileError, match="different sweep"):
            sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=1, resume=True, **other)
    heavier = fi.design(fi.System(["x1", "x2", "x3"], "u", "x1",
                                  ["x2", "-a*cos(x3) + x1*u**2", "u"], parameters={"a": 1.1},
                                  domain=["x3 > 0", "x3 < pi"]))
    with pytest.raises(fi.FileError, match="different sweep"):   # another model parameter
        sweep_module.sweep(heavier, "c", ["0", "0", "pi/2"], seed=1, resume=True, **kw)
    assert partial.read_text() == kept and not out.exists()
    table = sweep_module.sweep(d, "c", ["0", "0", "pi/2"], seed=1, resume=True, **kw)
    assert len(table["status"]) == 4 and out.exists() and not partial.parent.exists()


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
    header, source = fi.export_c(d, tmp_path, compensator="exact")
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


def test_a_recursion_error_that_gets_past_the_parser_is_one_line(monkeypatch, capsys):
    from flatinput.cli import commands

    def too_deep(args):
        raise RecursionError("maximum recursion depth exceeded")
    monkeypatch.setattr(commands, "load_design", too_deep)
    assert main(["design", "pendulum"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nest too deeply" in err[0]
