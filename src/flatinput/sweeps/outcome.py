"""What a sweep returns: its rows (:class:`SweepTable`) or, without them, the counts of
its outcomes (:class:`SweepSummary`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..results.run import require_pandas

__all__ = ["SweepSummary", "SweepTable"]


@dataclass
class SweepSummary:
    """The outcome of a sweep without its rows: what ``sweep(keep=False)`` returns
    and what :attr:`SweepTable.summary` says.

    Attributes
    ----------
    scenarios : int
        How many scenarios ran.
    statuses : dict of str to int
        How many ended in each status.
    tracked : int or None
        How many tracked (None when the metrics do not include what the
        verdict reads).
    warnings : list of str
        What the internal dynamics say about the scenarios' references and, where
        some scenario did not track, what may explain it
        (:mod:`flatinput.engines.holds`).
    path : Path or None
        The file written.
    """

    scenarios: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    tracked: int | None = None
    warnings: list = field(default_factory=list)
    path: Path | None = None

    def add(self, chunk: dict) -> None:
        """Count the rows of one chunk."""
        self.scenarios += len(chunk["scenario"])
        labels, counts = np.unique(np.asarray(chunk["status"], dtype=str), return_counts=True)
        for label, count in zip(labels.tolist(), counts.tolist()):
            self.statuses[label] = self.statuses.get(label, 0) + count
        if self.tracked is not None:
            self.tracked += int(np.count_nonzero(chunk["tracked"]))

    def __str__(self) -> str:
        # "ok" is a status (the run stayed in the domain), not the verdict: say both
        untracked = self.statuses.get("ok", 0) - (self.tracked or 0)
        followed = ("" if self.tracked is None else
                    f"tracked {self.tracked} (ok but not tracked {untracked}); ")
        wrote = "" if self.path is None else f"; wrote {self.path}"
        return (f"{self.scenarios} scenarios: {followed}ended " +
                ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items())) + wrote)


class SweepTable(dict):
    """Column name -> array, one entry per scenario; ``warnings`` lists what the
    internal dynamics say about the scenarios' references (see
    :func:`flatinput.symbolic.internal.reference_warnings`) and, where some did not
    track, what may explain it (:mod:`flatinput.engines.holds`)."""

    def __init__(self, columns: dict, warnings: list | None = None):
        super().__init__(columns)
        self.warnings = list(warnings or [])

    @property
    def summary(self) -> SweepSummary:
        """The counts of the outcomes (see :class:`SweepSummary`)."""
        counted = SweepSummary(warnings=self.warnings,
                               tracked=0 if "tracked" in self else None)
        if "status" in self:
            counted.add(self)
        return counted

    def __repr__(self) -> str:
        return f"<SweepTable: {self.summary}; columns {', '.join(self)}>"

    def _repr_html_(self, head: int = 5) -> str:
        """A notebook's view: the outcome, then the first and last ``head`` rows."""
        import html
        rows = len(next(iter(self.values()))) if self else 0
        shown = list(range(rows)) if rows <= 2 * head else [*range(head), -1,
                                                           *range(rows - head, rows)]
        header = "".join(f"<th>{html.escape(str(k))}</th>" for k in self)
        body = []
        for i in shown:
            cells = ("<td>...</td>" * len(self) if i < 0 else
                     "".join(f"<td>{html.escape(_cell(column[i]))}</td>"
                             for column in self.values()))
            body.append(f"<tr>{cells}</tr>")
        return (f"<p>{html.escape(str(self.summary))}</p><table><tr>{header}</tr>"
                f"{''.join(body)}</table>")

    def to_pandas(self):
        """The table as a ``pandas.DataFrame``, one row per scenario (pandas is optional).
        polars: ``polars.DataFrame(dict(table))``; xarray: ``table.to_pandas().to_xarray()``."""
        return require_pandas().DataFrame(dict(self))


def _cell(value) -> str:
    """One table cell as text: floats to six digits, NaN as empty."""
    if isinstance(value, (float, np.floating)):
        return "" if np.isnan(value) else f"{value:.6g}"
    return str(value)
