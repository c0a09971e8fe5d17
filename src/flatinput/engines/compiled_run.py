"""One run on the compiled kernel as plain data: the kernel and its arguments, and
nothing of the design.

:func:`flatinput.engines.codegen.simulate_compiled` builds a :class:`CompiledRun`
and runs it; the result keeps it (``SimulationResult.compiled_run``), so that the
same run can be made again from JSON with NumPy and the cached kernel alone, as
``flatinput simulate ... --engine numba`` does when it is repeated (no SymPy, as
:class:`~flatinput.sweeps.compiled.CompiledSweep` does for sweeps).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .kernel_runs import call_kernel, load_kernel
from ..program.layout import MAX_STEPS, SETTINGS
from ..program.records import Record
from ..results.metrics import TIMING_METRICS, Tolerance
from ..results.run import SimulationResult

__all__ = ["CompiledRun"]

_MESSAGES = {"ok": "the run completed", "singular": "the compensator had no solution",
             "diverged": "state left the divergence bound or became non-finite",
             "left_domain": "the state left the design domain (or det Q = 0)"}


@dataclass(frozen=True)
class CompiledRun:
    """The arguments of one call of a kernel's ``run_record``, and what its result needs
    besides the recorded arrays."""

    name: str                 # the kernel module's name in the cache
    identity: str             # what it was generated from (checked where it is loaded)
    values: tuple             # x0, then the reference's numbers
    plant: tuple              # the simulated plant's parameter values
    gains: tuple
    settings: tuple           # :func:`flatinput.program.records.settings_of`
    inputs: tuple             # the noise rows and the filter's settings (nested lists)
    run_settings: dict        # ``SimulationResult.settings`` (states, t_final, dt, h)

    def to_json(self) -> dict:
        """A JSON-able dict (:meth:`from_json` reads it back)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "CompiledRun":
        """The run of :meth:`to_json`'s ``data``; a KeyError, TypeError or ValueError
        where it is not one."""
        floats = lambda values: tuple(map(float, values))     # noqa: E731
        settings = data["run_settings"]
        if not isinstance(settings, dict) or not all(
                isinstance(name, str) for name in settings["states"]):
            raise TypeError("run_settings is not a run's settings")
        run = cls(str(data["name"]), str(data["identity"]), floats(data["values"]),
                  floats(data["plant"]), floats(data["gains"]), floats(data["settings"]),
                  tuple(_array(rows).tolist() for rows in data["inputs"]), settings)
        times = [run.settings[SETTINGS.index(k)] for k in ("t_final", "dt", "h")]
        if not all(math.isfinite(t) and t > 0 for t in times) or \
                not 1 < run.rows <= MAX_STEPS + 1:
            raise ValueError("the kernel's settings are not a run's")
        return run

    @property
    def rows(self) -> int:
        """The integrator rows the kernel records: those of its own ``settings``."""
        t_final, dt, h = (self.settings[SETTINGS.index(k)] for k in ("t_final", "dt", "h"))
        return round(t_final / dt) * round(dt / h) + 1

    def kernel(self):
        """The kernel module, or None where it is not in the cache as generated."""
        return load_kernel(self.name, self.identity)

    def run(self, module=None) -> SimulationResult:
        """The run's result (its ``warnings`` empty: they are the caller's); ``module``
        is the kernel where it is loaded already."""
        module = self.kernel() if module is None else module
        if module is None:
            raise RuntimeError(f"the kernel {self.name} is no longer in the cache")
        settings = self.run_settings
        record = Record(self.rows, len(settings["states"]))
        h = self.settings[SETTINGS.index("h")]
        raw = call_kernel(module, "run_record", np.array([self.values]),
                          np.array([self.plant]).reshape(1, -1), np.array(self.gains),
                          np.array(self.settings),
                          *(_array(rows) for rows in self.inputs),
                          *record.arrays())
        status, when, metrics, last = Record.outcome(raw[0], h)
        metrics.update(dict.fromkeys(TIMING_METRICS))     # the kernel times no single step
        t = np.arange(last) * h
        ys, yr = record.ys[:last], record.yr[:last]
        message = _MESSAGES[status] + ("" if when is None else f" at t = {when:.6g}")
        verdict = Tolerance.of_run(self.run_settings).verdict(status, metrics)
        return SimulationResult(t, record.xs[:last], record.us[:last], record.ufs[:last], ys,
                                yr, yr - ys, status, when, message, metrics,
                                dict(settings), tracked=verdict, compiled_run=self)


def _array(rows) -> np.ndarray:
    """An argument of the loop after ``settings``: a noise row per scenario (2-D) or the
    filter's settings (1-D); a ValueError for anything else."""
    array = np.array(rows, dtype=float)
    if array.ndim not in (1, 2):
        raise ValueError("a loop argument is a row or a table of numbers")
    return array
