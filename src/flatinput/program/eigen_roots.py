"""The compensator's real roots above degree two, for the Python targets.

The step program (:mod:`flatinput.program.compensation`) finds the real roots of
a polynomial of degree one or two in closed form; above that it calls
``_real_roots`` (companion-matrix eigenvalues, as :func:`numpy.roots`) and
``_least_residual``.  An eigenvalue solve has no tree of its own in
``sympy.codegen`` nor a C99 spelling without LAPACK, so these two are written
once here as the Python that numba compiles and the reference engine runs.
"""

from __future__ import annotations

from .compensation import REAL_TOLERANCE

__all__ = ["HELPERS"]

#: The eigenvalue solves the compensator step calls above degree two, as Python that
#: numba compiles (NumPy's ``eigvals``; C covers degree two at most).
HELPERS = f"_REAL_TOLERANCE = {REAL_TOLERANCE!r}\n" + '''
def _real_roots(c, out):
    """Real roots of c[0] w^d + ... + c[d] by companion eigenvalues, as numpy.roots."""
    d = c.shape[0] - 1
    start = 0
    while start < d and c[start] == 0.0:
        start += 1
    count = 0
    deg = d - start
    if deg < 1:
        return 0
    # Roots of a size beyond 2**+-30 (Fujiwara's bound) are found on the polynomial in
    # w / s, s a power of two: numba's eigvals, unlike numpy's, returns +-1e-11 for the
    # roots +-1.4e149 of 4.8 w^2 + w - 1e299.  Ordinary polynomials are left as they are.
    size = -np.inf
    for j in range(1, deg + 1):
        if c[start + j] != 0.0:
            size = max(size, (math.log2(abs(c[start + j])) - math.log2(abs(c[start]))) / j)
    s = 1.0
    if np.isfinite(size) and abs(size) > 30.0:
        s = 2.0 ** min(max(round(size), -1000.0), 1000.0)
    A = np.zeros((deg, deg))
    for j in range(deg):
        A[0, j] = -c[start + 1 + j] / c[start]
        for _ in range(j + 1):
            A[0, j] /= s
    for j in range(1, deg):
        A[j, j - 1] = 1.0
    for j in range(deg):
        if not np.isfinite(A[0, j]):     # overflowed: eigvals would raise (no real root)
            return 0
    roots = np.linalg.eigvals(A.astype(np.complex128))
    for r in roots:
        if abs(r.imag) <= _REAL_TOLERANCE * (1.0 + abs(r.real)):
            out[count] = r.real * s
            count += 1
    return count


def _least_residual(c, previous):
    """Real critical point of p^2 with least |p| nearest previous (as roots.least_residual_point)."""
    width = c.shape[0]
    sq = np.zeros(2 * width - 1)
    for i in range(width):
        for j in range(width):
            sq[i + j] += c[i] * c[j]
    deriv = np.zeros(2 * width - 2)
    for i in range(2 * width - 2):
        deriv[i] = sq[i] * (2 * width - 2 - i)
    pts = np.zeros(2 * width - 3 if 2 * width - 3 > 0 else 1)
    count = _real_roots(deriv, pts)
    if count == 0:
        return np.nan
    values = np.empty(count)
    for i in range(count):
        value = 0.0
        for k in range(width):
            value += c[k] * pts[i] ** (width - 1 - k)
        values[i] = abs(value)
    best_value = values.min()
    chosen = np.nan
    best_distance = np.inf
    for i in range(count):
        if abs(values[i] - best_value) <= 1e-9 * abs(best_value):
            distance = abs(pts[i] - previous)
            if distance < best_distance:
                best_distance = distance
                chosen = pts[i]
    return chosen

'''
