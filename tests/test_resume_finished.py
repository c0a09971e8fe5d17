"""A resume of a sweep or a comparison that had already finished reads its rows back
and runs nothing; anything else about the file runs the sweep again."""

import json

import numpy as np
import pytest

import flatinput as fi
from flatinput.sweeps import streaming
from flatinput.results.metrics import TIMING_METRICS
from flatinput.studies import compare as compare_module

from conftest import cached_design

# (the continuous law: what is tested is the file, which the default law, the predictive
# plan, fills in about four times the time on the Python engine)
_SWEEP = dict(values={"c": [0.1, 0.3]}, t_final=2.0, engine="python", controller="feedback")


def _same(a, b):
    assert list(a) == list(b)
    for name in a:
        if a[name].dtype == object:
            assert list(a[name]) == list(b[name]), name
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def _nothing_runs(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a finished sweep ran again")
    monkeypatch.setattr(streaming, "run_chunks", refuse)


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".feather"])
def test_a_finished_sweep_is_read_back(tmp_path, monkeypatch, suffix):
    if suffix != ".csv":
        pytest.importorskip("pyarrow")
    d = cached_design("pendulum")
    out = tmp_path / f"s{suffix}"
    first = fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, **_SWEEP)
    with monkeypatch.context() as patch:
        _nothing_runs(patch)
        again = fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, resume=True, **_SWEEP)
        summary = fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, resume=True, keep=False,
                           **_SWEEP)
    _same(first, again)
    assert summary.scenarios == 2 and summary.tracked == int(first["tracked"].sum())
    # another sweep into the same file is run (and replaces it), as without resume
    longer = fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, resume=True,
                      **{**_SWEEP, "t_final": 3.0})
    assert longer["duration"].tolist() == [3.0, 3.0]


def test_a_damaged_or_foreign_provenance_runs_the_sweep_again(tmp_path):
    d = cached_design("pendulum")
    out = tmp_path / "s.csv"
    fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, **_SWEEP)
    sidecar = tmp_path / "s.csv.provenance.json"
    for text in ("not json", json.dumps({"sweep": "someone else's", "scenarios": 2})):
        sidecar.write_text(text)
        again = fi.sweep(d, "c", ["0", "0", "pi/2"], out=out, resume=True, **_SWEEP)
        assert len(again["scenario"]) == 2
        assert json.loads(sidecar.read_text())["sweep"] != "someone else's"   # rewritten


def test_a_finished_comparison_resumes_without_running(tmp_path, monkeypatch, capsys):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1], "y0": [0.0, 0.2]}, t_final=2.0, gains=[2, 6, 4],
              controllers=["feedback:exact", "linear"])
    first = fi.compare(d, "c", ["y0", "0", "pi/2"], tmp_path / "r", progress=True, **kw)
    said = capsys.readouterr().err
    assert "compare 1/2 feedback:exact" in said and "left at this pace" in said
    assert "compare 2/2 linear" in said
    written = []
    run = streaming.run_chunks

    def recording(job, table, partial, *args):
        written.append(partial)           # a sweep into a file (not the timing run)
        return run(job, table, partial, *args)
    monkeypatch.setattr(streaming, "run_chunks", recording)
    again = fi.compare(d, "c", ["y0", "0", "pi/2"], tmp_path / "r", resume=True, **kw)
    assert [p for p in written if p is not None] == []
    # (the compiled controller's step time is measured again, on its first scenario)
    assert written == [None]
    wall_clock = ("step_time", "step_overruns")     # measured again, on a busy machine
    for spec in first:
        assert {k: v for k, v in first[spec].items() if k not in wall_clock} == \
            {k: v for k, v in again[spec].items() if k not in wall_clock}


def test_a_comparison_of_many_scenarios_starts_with_its_estimate(tmp_path, capsys):
    d = cached_design("pendulum")
    kw = dict(values={"c": [0.1, 0.2, 0.3, 0.4], "y0": [0.0, 0.1, 0.2, 0.3, 0.4]},
              t_final=2.0, gains=[2, 6, 4], controllers=["feedback:exact", "linear"])
    assert len(kw["values"]["c"]) * len(kw["values"]["y0"]) == compare_module.ESTIMATE_FROM
    fi.compare(d, "c", ["y0", "0", "pi/2"], tmp_path / "r", progress=True, **kw)
    lines = capsys.readouterr().err.splitlines()
    estimate = [i for i, line in enumerate(lines) if "20 scenarios x 2 controllers: about" in line]
    assert len(estimate) == 1, lines
    text = lines[estimate[0]]
    assert "feedback:exact " in text and "linear " in text and text.rstrip().endswith(")")
    assert estimate[0] < min(i for i, line in enumerate(lines) if "compare 1/2" in line)
    # the probes write nothing and change nothing: the same rows as a quiet comparison
    fi.compare(d, "c", ["y0", "0", "pi/2"], tmp_path / "q", progress=False, **kw)
    for name in ("feedback-exact.csv", "linear.csv"):
        probed, quiet = (fi.read_table(tmp_path / folder / name) for folder in ("r", "q"))
        assert probed.keys() == quiet.keys()
        for column in set(probed) - set(TIMING_METRICS):     # (wall-clock columns differ)
            same = (np.array_equal(probed[column], quiet[column], equal_nan=True)
                    if probed[column].dtype.kind == "f" else
                    np.array_equal(probed[column], quiet[column]))
            assert same, column
    assert "scenarios x" not in capsys.readouterr().err
    # a resumed comparison whose controllers all finished has nothing to estimate
    fi.compare(d, "c", ["y0", "0", "pi/2"], tmp_path / "r", progress=True, resume=True, **kw)
    assert "scenarios x" not in capsys.readouterr().err
