"""Vectorised real roots of polynomials, by companion eigenvalues (as numpy.roots).

The baselines choose roots with them (on one row); the step
program (:mod:`flatinput.program.compensation`), which chooses for every other
engine, calls :func:`real_roots_into` and :func:`least_residual` on the Python
target above degree two.
"""

from __future__ import annotations

import numpy as np

from .compensation import REAL_TOLERANCE as _REAL  # |imag| <= _REAL (1 + |real|): real

__all__ = ["polynomial_roots", "nearest_real_root", "least_residual_point", "real_roots_into",
           "least_residual"]


def polynomial_roots(coefficients: np.ndarray) -> np.ndarray:
    """All roots of each row's polynomial (highest power first), NaN-padded.

    Parameters
    ----------
    coefficients : numpy.ndarray
        Shape ``(S, d + 1)``.

    Returns
    -------
    numpy.ndarray
        Complex array of shape ``(S, d)``; rows of lower degree (leading
        zeros) are padded with NaN.  Companion-matrix eigenvalues, as
        :func:`numpy.roots`.
    """
    c = np.asarray(coefficients, dtype=float)
    rows, width = c.shape
    degree = width - 1
    out = np.full((rows, max(degree, 0)), np.nan + 0j)
    if degree < 1:
        return out
    leading_zero = c[:, 0] == 0
    if leading_zero.any():
        out[leading_zero, 1:] = polynomial_roots(c[leading_zero, 1:])
    good = ~leading_zero
    if good.any():
        lead = c[good, :1]
        companion = np.zeros((int(good.sum()), degree, degree))
        companion[:, 0, :] = -c[good, 1:] / lead
        if degree > 1:
            companion[:, np.arange(1, degree), np.arange(degree - 1)] = 1.0
        try:
            out[good] = np.linalg.eigvals(companion)
        except np.linalg.LinAlgError:   # a row overflowed: it has no roots, the others do
            finite = np.all(np.isfinite(companion[:, 0, :]), axis=1)
            rows = np.flatnonzero(good)[finite]
            if len(rows):
                out[rows] = np.linalg.eigvals(companion[finite])
    return out


def _real_mask(roots: np.ndarray) -> np.ndarray:
    finite = np.isfinite(roots)
    return finite & (np.abs(roots.imag) <= _REAL * (1 + np.abs(roots.real)))


def nearest_real_root(coefficients: np.ndarray, previous: np.ndarray):
    """Per row, the real root nearest ``previous``.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The chosen values (NaN where there is none) and a boolean "found" mask.
    """
    roots = polynomial_roots(coefficients)
    real = _real_mask(roots)
    distance = np.where(real, np.abs(roots.real - previous[:, None]), np.inf)
    if distance.shape[1] == 0:
        return np.full(len(previous), np.nan), np.zeros(len(previous), bool)
    best = np.argmin(distance, axis=1)
    found = real.any(axis=1)
    value = roots.real[np.arange(len(previous)), best]
    return np.where(found, value, np.nan), found


def least_residual_point(coefficients: np.ndarray, previous: np.ndarray):
    """Per row, the real critical point of p(u)^2 with least |p|, nearest ``previous``.

    For a quadratic without real roots this is its vertex, the common real part
    of the complex pair.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Values (NaN where none) and the "found" mask.
    """
    c = np.asarray(coefficients, dtype=float)
    rows, width = c.shape
    square = np.zeros((rows, 2 * width - 1))
    for i in range(width):
        square[:, i:i + width] += c[:, i:i + 1] * c
    powers = np.arange(2 * width - 2, 0, -1)
    derivative = square[:, :-1] * powers
    critical = polynomial_roots(derivative)
    real = _real_mask(critical)
    points = np.where(real, critical.real, np.nan)
    values = np.abs(sum(c[:, k:k + 1] * points ** (width - 1 - k) for k in range(width)))
    values = np.where(real, values, np.inf)
    smallest = values.min(axis=1, keepdims=True) if values.shape[1] else values
    tied = real & np.isclose(values, smallest, rtol=1e-9, atol=0)
    distance = np.where(tied, np.abs(points - previous[:, None]), np.inf)
    found = tied.any(axis=1)
    if distance.shape[1] == 0:
        return np.full(rows, np.nan), np.zeros(rows, bool)
    best = np.argmin(distance, axis=1)
    value = points[np.arange(rows), best]
    return np.where(found, value, np.nan), found


def real_roots_into(coefficients: np.ndarray, out: np.ndarray) -> int:
    """The real roots of one polynomial (highest power first) into ``out``: their count.
    The step program's ``_real_roots`` above degree two on the Python target."""
    roots = polynomial_roots(np.asarray(coefficients, dtype=float)[None])[0]
    real = roots.real[_real_mask(roots)]
    out[:len(real)] = real
    return len(real)


def least_residual(coefficients: np.ndarray, previous: float) -> float:
    """:func:`least_residual_point` of one polynomial (NaN where there is none): the
    step program's ``_least_residual`` on the Python target."""
    value, found = least_residual_point(np.asarray(coefficients, dtype=float)[None],
                                        np.array([previous], dtype=float))
    return float(value[0]) if found[0] else float("nan")
