"""The noise generator's seeding, and the noise arguments of a compiled loop: NumPy
only, so that a run whose kernel is cached needs no SymPy (the generator itself is
a program, :mod:`~flatinput.program.noise`)."""

from __future__ import annotations

import numpy as np

__all__ = ["noise_rows", "splitmix64", "noise_arguments", "STATE_SIZE", "M1", "M2"]

#: Numbers of the generator's state (two recurrences of order three).
STATE_SIZE = 6
#: The moduli of MRG32k3a's two recurrences.
M1, M2 = 4294967087.0, 4294944443.0


def noise_arguments(levels, seeds, channels: int, observer=None) -> list:
    """The loop's arguments after ``settings``, a row per seed: the noise rows
    (``levels``: each scenario's standard deviation per channel, or one number per
    scenario on every channel; None where the law measures without noise) and, with
    a filter, its settings ``observer``; none where the loop does not measure."""
    if levels is None and observer is None:
        return []
    seeds = np.atleast_1d(seeds)
    if levels is None:
        levels = np.zeros((len(seeds), channels))
    elif np.ndim(levels) == 1:
        levels = np.outer(np.asarray(levels, dtype=float), np.ones(channels))
    rows = [noise_rows(levels, seeds, channels)]
    return rows + ([np.asarray(observer, dtype=float)] if observer is not None else [])


def noise_rows(std, seeds, channels: int = 1) -> np.ndarray:
    """The ``noise`` argument of the loop: per scenario, the standard deviation of each
    of its ``channels`` measured channels (``std`` one per scenario, or a row of
    ``channels`` per scenario) and the generator's state seeded from its seed
    (shape ``(S, channels + STATE_SIZE)``)."""
    seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
    std = np.asarray(std, dtype=float)
    std = np.broadcast_to(std.reshape(-1, 1) if std.ndim < 2 else std, (len(seeds), channels))
    words = splitmix64(seeds, STATE_SIZE)
    moduli = np.array([M1] * 3 + [M2] * 3, dtype=np.uint64)
    state = (words % moduli).astype(float)
    for part in (slice(0, 3), slice(3, 6)):   # neither recurrence may start at zero
        zero = ~state[:, part].any(axis=1)
        state[zero, part.start] = 1.0
    return np.column_stack([std, state])


def splitmix64(seeds: np.ndarray, count: int) -> np.ndarray:
    """``count`` 64-bit words per seed from Vigna's SplitMix64 (the usual seeder of
    generators: neighbouring seeds give unrelated words), vectorised over ``seeds``."""
    z = seeds.astype(np.uint64).copy()
    out = np.empty((len(z), count), dtype=np.uint64)
    with np.errstate(over="ignore"):          # arithmetic modulo 2^64, as intended
        for j in range(count):
            z += np.uint64(0x9E3779B97F4A7C15)
            x = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            out[:, j] = x ^ (x >> np.uint64(31))
    return out
