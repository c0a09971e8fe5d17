"""The counts of the README's reliability table, measured.

``python benchmarks/hostile_inputs.py`` runs every file of the test corpus
(``tests/hostile_corpus.py``) through ``flatinput design`` with a 3 s design
budget, as the tests do, and prints how many were refused in one line, how
many designed, whether anything executed or raised, the slowest case and which
cases the budget stopped; then the size of the bad-command table.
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
from hostile_corpus import CASES, HAND_WRITTEN  # noqa: E402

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


if __name__ == "__main__":
    report()
