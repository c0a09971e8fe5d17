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
    argv = [a if a != "SWEEPOUT" else str(tmp_path / "s.csv") for a in argv]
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
