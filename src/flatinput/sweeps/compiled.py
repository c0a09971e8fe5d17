"""A sweep on the compiled kernel, as plain data: what its chunks need once the kernels
exist, and nothing of the design.

:class:`CompiledSweep` is built by the sweep's preparation
(:func:`flatinput.sweeps.loops.compiled_sweep`) and runs a chunk with NumPy and the
cached kernel alone, so that a worker needs no design and a repeated command no
SymPy (:mod:`flatinput.sweeps.replay` keeps it on disk as JSON).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..engines.kernel_runs import load_kernel, metrics_from_kernel, run_kernel
from ..program.noise_seeds import noise_arguments
from ..results.metrics import TIMING_METRICS, Tolerance, tracked

__all__ = ["CompiledSweep", "PeriodKernel", "by_period", "chunk_columns"]


@dataclass(frozen=True)
class PeriodKernel:
    """The compiled kernel of one controller period and the arguments it takes."""

    dt: float
    name: str                 # the kernel module's name in the cache
    identity: str             # what it was generated from (checked where it is loaded)
    h: float
    settings: tuple           # :func:`flatinput.program.records.settings_of`
    gains: tuple
    observer: tuple | None    # the filter's settings row, where there is a filter


@dataclass(frozen=True)
class CompiledSweep:
    """What a chunk of a compiled sweep needs: the swept names, the model's
    parameters, the measured channels' noise and the kernel of each period."""

    names: tuple              # the scenario table's columns
    symbols: tuple            # the swept names the kernel's reference and x0 take
    parameters: tuple         # (name, nominal value) of each model parameter
    metrics: tuple            # the metric columns
    verdict: bool             # whether the ``tracked`` column is there
    tolerance: tuple          # (relative, floor) of :class:`Tolerance`
    noise: float              # the noise option (a swept ``noise`` column overrides it)
    noise_seed: int
    noisy: bool               # whether the law measures with noise
    channels: int             # measured channels
    periods: tuple            # PeriodKernel per controller period
    threads: int = 0          # the kernel's threads (0: numba's default)

    def to_json(self) -> dict:
        """A JSON-able dict (:meth:`from_json` reads it back)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "CompiledSweep":
        """The sweep of :meth:`to_json`'s ``data``; a KeyError, TypeError or ValueError
        where it is not one."""
        periods = tuple(PeriodKernel(float(p["dt"]), str(p["name"]), str(p["identity"]),
                                     float(p["h"]), tuple(map(float, p["settings"])),
                                     tuple(map(float, p["gains"])),
                                     None if p["observer"] is None
                                     else tuple(map(float, p["observer"])))
                        for p in data["periods"])
        return cls(tuple(map(str, data["names"])), tuple(map(str, data["symbols"])),
                   tuple((str(k), float(v)) for k, v in data["parameters"]),
                   tuple(map(str, data["metrics"])), bool(data["verdict"]),
                   tuple(map(float, data["tolerance"])), float(data["noise"]),
                   int(data["noise_seed"]), bool(data["noisy"]), int(data["channels"]),
                   periods, int(data["threads"]))

    def kernels_present(self) -> bool:
        """Whether every period's kernel is in the cache, as generated."""
        return all(_module(p) is not None for p in self.periods)

    def run_chunk(self, indices, values) -> dict:
        """The result columns of the scenarios ``indices`` (their swept ``values``)."""
        kernels = {p.dt: p for p in self.periods}
        return by_period(self.names, indices, values, lambda i, v, dt: self._run_period(
            self.periods[0] if dt is None else kernels[dt], i, v))

    def _run_period(self, kernel: PeriodKernel, indices, values) -> dict:
        S = len(indices)
        column = {name: values[:, j] for j, name in enumerate(self.names)}
        noise = column.get("noise", np.full(S, self.noise))
        seeds = np.uint64(self.noise_seed) + indices.astype(np.uint64)
        inputs = noise_arguments(noise if self.noisy else None, seeds, self.channels,
                                 kernel.observer)
        module = _module(kernel)
        if module is None:
            raise RuntimeError(f"the kernel {kernel.name} is no longer in the cache")
        swept = (np.column_stack([column[k] for k in self.symbols]) if self.symbols
                 else np.zeros((S, 0)))
        plant = (np.column_stack([column.get(k, np.full(S, v)) for k, v in self.parameters])
                 if self.parameters else np.zeros((S, 0)))
        raw = run_kernel(module, np.ascontiguousarray(swept, dtype=float),
                         np.ascontiguousarray(plant, dtype=float),
                         np.asarray(kernel.gains, dtype=float),
                         np.asarray(kernel.settings, dtype=float), *inputs,
                         threads=self.threads)
        return chunk_columns(self.names, indices, values, metrics_from_kernel(raw, kernel.h),
                             self.metrics, Tolerance(*self.tolerance) if self.verdict else None)


_MODULES: dict = {}


def _module(kernel: PeriodKernel):
    """The kernel module of ``kernel`` (loaded once per process), or None."""
    if kernel.name not in _MODULES:
        module = load_kernel(kernel.name, kernel.identity)
        if module is None:
            return None
        _MODULES[kernel.name] = module
    return _MODULES[kernel.name]


def by_period(names, indices, values, run) -> dict:
    """The columns of ``run(indices, values, dt)`` over the scenarios of a chunk, one
    call per controller period (the swept ``dt``, or None), in the chunk's order."""
    values = np.asarray(values, dtype=float).reshape(len(indices), len(names))
    indices = np.asarray(indices, dtype=int)
    if "dt" not in names:
        return run(indices, values, None)
    dt = values[:, list(names).index("dt")]
    groups = [dt == value for value in dict.fromkeys(dt.tolist())]
    if len(groups) == 1:
        return run(indices, values, float(dt[0]))
    parts = [run(indices[g], values[g], float(dt[g][0])) for g in groups]
    order = np.argsort(np.concatenate([indices[g] for g in groups]), kind="stable")
    return {name: np.concatenate([p[name] for p in parts])[order] for name in parts[0]}


def chunk_columns(names, indices, values, result: dict, metrics,
                  tolerance: Tolerance | None) -> dict:
    """A chunk's columns from an engine's ``result`` columns: the scenario, the swept
    names, status, status time, ``tracked`` (with a ``tolerance``), the ``metrics``
    and the step times where the engine measured them."""
    chunk = {"scenario": np.asarray(indices, dtype=int)}
    chunk.update({name: values[:, k].astype(float) for k, name in enumerate(names)})
    chunk["status"] = np.asarray(result["status"], dtype=object)
    chunk["status_time"] = np.asarray(result["status_time"], dtype=float)
    if tolerance is not None:
        chunk["tracked"] = tracked(chunk["status"], result["rms_error_settled"],
                                   result["reference_range"], tolerance,
                                   result["initial_error"])
    chunk.update({name: np.asarray(result[name], dtype=float) for name in metrics})
    chunk.update({name: np.asarray(result[name], dtype=float) for name in TIMING_METRICS
                  if name in result})
    return chunk
