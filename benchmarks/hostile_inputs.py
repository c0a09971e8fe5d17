"""The counts of the reliability table (docs/reliability.md), measured.

``python benchmarks/hostile_inputs.py`` runs every file of the test corpus
(``tests/hostile_corpus.py``) through ``flatinput design`` with a 3 s design
budget, as the tests do, and prints how many were refused in one line, how
many designed, whether anything executed or raised, the slowest case and which
cases the budget stopped; then the size of the bad-command table.  Then the
sweeps of issue 26 that lost data on 12fad53, each on every engine, and what
they give now (``--quick`` skips them).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bad_commands import BAD_COMMANDS  # noqa: E402
from hostile_corpus import CASES, DIVIDING, HAND_WRITTEN  # noqa: E402

from flatinput.cli import main  # noqa: E402


def run(text: str, folder: Path) -> tuple:
    canary = folder / "EXECUTED"
    path = folder / "model.yaml"
    path.write_text(text.replace("{canary}", str(canary)), encoding="utf-8")
    err = io.StringIO()
    start = time.perf_counter()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["design", str(path)])
    except BaseException as exc:        # what the tests forbid; counted, not hidden
        code = f"raised {type(exc).__name__}"
    return code, time.perf_counter() - start, err.getvalue().strip(), canary.exists()


def report() -> None:
    os.environ["FLATINPUT_TIME_BUDGET"] = "3"
    refused = designed = executed = raised = 0
    slowest, budget = (0.0, ""), []
    with tempfile.TemporaryDirectory() as folder:
        for label, text in CASES:
            code, seconds, err, ran = run(text, Path(folder))
            refused += code == 2 and len(err.splitlines()) == 1
            designed += code == 0
            raised += isinstance(code, str)
            executed += ran
            slowest = max(slowest, (seconds, label))
            if "did not finish" in err:
                budget.append(label)
    print(f"{len(CASES)} model files ({len(HAND_WRITTEN)} written by hand, "
          f"{len(CASES) - len(HAND_WRITTEN)} generated): {refused} refused in one line, "
          f"{designed} designed, {raised} raised, {executed} executed something")
    print(f"slowest: {slowest[0]:.2f} s ({slowest[1]}); stopped by the budget: "
          f"{', '.join(budget) or 'none'}")
    print(f"{len(BAD_COMMANDS)} bad command lines in the table")


def data_loss() -> None:
    """The data-loss sweeps: statuses per engine and whether the engines' rows agree."""
    import numpy as np
    import yaml

    import flatinput as fi
    from flatinput import sweep
    dividing = fi.design(fi.System.from_dict(yaml.safe_load(DIVIDING)))
    pendulum = fi.design(fi.load_model("pendulum"))
    cases = [
        ("L = 0 in 40 scenarios", dividing, "0.3", ["0.2", "0", "pi/2"],
         {"values": {"L": [1.0] * 20 + [0.0] + [1.0] * 19}, "t_final": 5.0}),
        ("y0 = +-1e300 x x3 in {1, 4, 0}", pendulum, "0.3", ["y0", "0", "x3"],
         {"values": {"y0": [1e300, 0.1, -1e300], "x3": [1, 4, 0]}, "t_final": 2.0}),
        ("gains 1e300", pendulum, "c", ["0.2", "0", "pi/2"],
         {"values": {"c": [0.3]}, "gains": [1e300, 6, 4], "t_final": 1.0}),
        ("y* = 1e299", pendulum, "c", ["0.2", "0", "pi/2"],
         {"values": {"c": [1e299]}, "t_final": 1.0}),
    ]
    for label, design, reference, x0, options in cases:
        tables = {engine: sweep(design, reference, x0, engine=engine, progress=False,
                                **{"gains": [2, 6, 4], **options})
                  for engine in ("numba", "python")}
        same = all(t["status"].tolist() == tables["python"]["status"].tolist() and
                   np.allclose(t["final_error"], tables["python"]["final_error"], rtol=1e-9,
                               equal_nan=True) for t in tables.values())
        labels, counts = np.unique(tables["numba"]["status"].astype(str), return_counts=True)
        statuses = ", ".join(f"{k} {v}" for k, v in zip(labels.tolist(), counts.tolist()))
        print(f"{label}: {statuses} on numba; every engine's rows "
              f"{'agree' if same else 'DIFFER'}")
    try:
        sweep(pendulum, "a*t**1.5", ["0", "0", "pi/2"], values={"a": [0.1]}, progress=False)
        print("a*t**1.5: ran")
    except fi.errors.ModelError as exc:
        print(f"a*t**1.5: refused: {exc}")


if __name__ == "__main__":
    report()
    if "--quick" not in sys.argv:
        data_loss()
