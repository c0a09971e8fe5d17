"""Closed-loop kernels generated from the symbolic design, compiled with numba.

:func:`compiled_sweep_kernel` writes one Python module per (design,
reference, x0, compensator) - common-subexpression-eliminated scalar
functions of the model plus the whole sampled-data loop (RK4 sub-steps, ZOH,
feedback law, compensator, status checks, metrics) - into a cache folder keyed
by a hash of its source, and imports it.  With numba installed the loop is
``njit(parallel=True, cache=True)`` over scenarios; without it the same code
runs as plain Python (slow; :mod:`flatinput.batch` is the NumPy path).
Supported: feedback control with the ``paper``, ``strict`` and ``exact``
compensators (polynomial compensator equations) and no measurement noise;
anything else stays on the NumPy path.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import time
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .compensators import ExactCompensator, PaperCompensator, StrictCompensator
from .design import input_symbol
from .metrics import METRIC_NAMES

__all__ = ["numba_available", "compiled_sweep_kernel", "cache_dir", "supports"]


def numba_available() -> bool:
    """Whether numba can be imported here."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def cache_dir() -> Path:
    """Where generated kernels live (``FLATINPUT_CACHE`` or ~/.cache/flatinput)."""
    root = os.environ.get("FLATINPUT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "flatinput")
    path = Path(root) / "kernels"
    path.mkdir(parents=True, exist_ok=True)
    return path


def supports(controller: str, compensator: str, noise) -> bool:
    """Whether the compiled kernel covers these options."""
    return (controller == "feedback" and compensator in ("paper", "strict", "exact")
            and not noise)


class _Printer(PythonCodePrinter):
    """math-module code; no mpmath, no numpy."""

    def _print_Float(self, expr):
        return repr(float(expr))


def _function(name: str, args: list[str], exprs, symbols: dict, out: bool = True) -> str:
    """Source of one CSE'd scalar function writing its values into ``out``."""
    printer = _Printer({"fully_qualified_modules": True, "standard": "python3"})
    exprs = [sp.sympify(e).xreplace(symbols) for e in exprs]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_c"))
    lines = [f"def {name}({', '.join(args + (['out'] if out else []))}):"]
    lines += [f"    {printer.doprint(s)} = {printer.doprint(e)}" for s, e in replacements]
    if out:
        lines += [f"    out[{i}] = {printer.doprint(e)}" for i, e in enumerate(reduced)]
        lines.append("    return out")
    else:
        lines.append(f"    return {printer.doprint(reduced[0])}")
    return "\n".join(lines)


def _symbols(prefix: str, names) -> dict:
    return {s: sp.Symbol(f"{prefix}[{i}]") for i, s in enumerate(names)}


def kernel_source(design, compensator, reference, x0, swept: list[str]) -> str:
    """Python source of the closed-loop module for one design and scenario family."""
    system = design.system
    n, m = design.n, design.m
    x = list(system.states)
    params = list(system.parameters)
    us = [input_symbol(j) for j in range(m + 1)]
    X, P = _symbols("x", x), _symbols("p", params)
    nominal = {k: sp.Float(v) for k, v in system.nominal.items()}
    U = {system.input: sp.Symbol("u")}
    L = _symbols("lw", us[:m])
    V = _symbols("v", [sp.Symbol(s) for s in swept])
    t = sp.Symbol("t")
    parts = [
        "import math", "import numpy as np",
        _function("rhs", ["x", "u", "p"], system.dynamics, {**X, **U, **P}),
        _function("output", ["x", "p"], [system.output], {**X, **P}, out=False),
        _function("phi_lower", ["x", "lw"], [e.xreplace(nominal) for e in
                                             design.output_derivatives[:n]], {**X, **L}),
        _function("det_q", ["x"], [design.observability_det.xreplace(nominal)], X, out=False),
    ]
    b = design.relative_degree_coefficient.xreplace(nominal)
    U0 = {us[0]: sp.Symbol("u0")}
    parts.append(_function("rd", ["x", "u0"], [b, *[sp.diff(b, v) for v in [*x, us[0]]]],
                           {**X, **U0}))
    margins = [rel.gts - rel.lts for rel in system.domain]
    parts.append(_function("margins", ["x", "p"], margins or [sp.Integer(1)], {**X, **P}))
    if isinstance(compensator, PaperCompensator):
        parts.append(_function("paper_parts", ["x", "u0"],
                               [e.xreplace(nominal) for e in compensator.parts], {**X, **U0}))
        parts.append("def coefficients(x, hist, dt, out):\n    return out")
        degree, mode = 1, 0
    else:
        past, step = compensator.coefficient_args[n:n + m], compensator.coefficient_args[-1]
        H = {s: sp.Symbol(f"hist[{i}]") for i, s in enumerate(past)}
        parts.append(_function("coefficients", ["x", "hist", "dt"],
                               [e.xreplace(nominal) for e in compensator.coefficient_exprs],
                               {**X, **H, step: sp.Symbol("dt")}))
        parts.append("def paper_parts(x, u0, out):\n    return out")
        degree = compensator.degree
        mode = 2 if isinstance(compensator, ExactCompensator) else 1
    derivatives = [reference]
    for _ in range(n):
        derivatives.append(sp.diff(derivatives[-1], t))
    parts.append(_function("reference", ["t", "v"], derivatives, {**V, t: sp.Symbol("t")}))
    parts.append(_function("reference_value", ["t", "v"], derivatives[:1],
                           {**V, t: sp.Symbol("t")}, out=False))
    parts.append(_function("initial_state", ["v"], x0, V))
    parts.append(_LOOP.format(n=n, m=m, degree=degree, mode=mode, k=len(margins) or 1,
                              p=len(params), metrics=len(METRIC_NAMES),
                              has_domain=bool(margins)))
    return "\n\n\n".join(parts) + "\n"


def compiled_sweep_kernel(design, compensator, reference, x0, swept):
    """Import (generating and compiling if needed) the kernel module.

    Returns
    -------
    (module, float)
        The module, whose ``run(values, plant, gains, settings)`` simulates all
        scenarios, and the seconds spent importing/compiling on this call.
    """
    source = kernel_source(design, compensator, reference, x0, swept)
    use_numba = numba_available()
    header = ("import numba\n_jit = numba.njit(cache=True, fastmath=False)\n"
              "_pjit = numba.njit(cache=True, parallel=True)\n" if use_numba else
              "def _jit(f):\n    return f\n_pjit = _jit\nimport numpy as _np\n")
    source = header + source.replace("def ", "@_jit\ndef ").replace(
        "@_jit\ndef run(", "@_pjit\ndef run(")
    if not use_numba:
        source = source.replace("numba.prange", "range")
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    name = f"flatinput_kernel_{digest}"
    if name in sys.modules:
        return sys.modules[name], 0.0
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(source)
        os.replace(tmp, path)
    start = time.perf_counter()
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module, time.perf_counter() - start


_LOOP = '''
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
    A = np.zeros((deg, deg))
    for j in range(deg):
        A[0, j] = -c[start + 1 + j] / c[start]
    for j in range(1, deg):
        A[j, j - 1] = 1.0
    roots = np.linalg.eigvals(A.astype(np.complex128))
    for r in roots:
        if abs(r.imag) <= 1e-9 * (1.0 + abs(r.real)):
            out[count] = r.real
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


def _inside(x, p, sign, gbuf, dq):
    ok = True
    if {has_domain}:
        g = margins(x, p, gbuf)
        for i in range({k}):
            if not g[i] > 0.0:
                ok = False
    s = 0.0 if (dq == 0.0 or not np.isfinite(dq)) else (1.0 if dq > 0 else -1.0)
    return ok and s == sign


def _account(res, x, p, u, t, v, settle, dbuf, dq):
    """Row metrics: errors, |u|, singular distance, |det Q| (as batch._Accumulator.row)."""
    e = abs(reference_value(t, v) - output(x, p))
    res[1] = max(res[1], e)
    res[2] += e * e
    res[14] += 1.0
    if t >= settle - 1e-12:
        res[3] = max(res[3], e)
        res[4] += e * e
        res[15] += 1.0
    res[5] = max(res[5], abs(u))
    g = rd(x, u, dbuf)
    norm = 0.0
    for i in range(1, {n} + 2):
        norm += g[i] * g[i]
    norm = np.sqrt(norm)
    if not np.isfinite(g[0]):
        distance = 0.0
    elif norm == 0.0:
        distance = np.inf if g[0] != 0.0 else 0.0
    else:
        distance = abs(g[0]) / norm
    res[7] = min(res[7], distance)
    dq = abs(dq)
    res[8] = min(res[8], dq if np.isfinite(dq) else 0.0)
    return e


def run(values, plant, gains, settings):
    """Simulate every scenario; one row of status and metrics per scenario.

    settings = (t_final, dt, h, u_init, stop_at_domain_exit, divergence_bound, settle_time)
    Row layout: 0 status code, 1 max_error, 2 sum sq, 3 max settled, 4 sum sq settled,
    5 max |u|, 6 max |du/dt|, 7 min singular distance, 8 min |det Q|, 9 inside rows,
    10 degraded, 11 duration, 12 final error, 13 status time, 14 count, 15 count settled.
    """
    S = values.shape[0]
    dt = settings[1]
    h = settings[2]
    u_init = settings[3]
    stop = settings[4] > 0.5
    bound = settings[5]
    settle = settings[6]
    substeps = int(round(dt / h))
    samples = int(round(settings[0] / dt))
    out = np.zeros((S, 16))
    for s in numba.prange(S):
        res = out[s]
        res[7] = np.inf
        res[8] = np.inf
        res[13] = np.nan
        v = values[s]
        p = plant[s]
        x = initial_state(v, np.empty({n}))
        hist = np.full({m} if {m} > 0 else 1, u_init)
        held = u_init
        dq = det_q(x)
        sign = 0.0 if (dq == 0.0 or not np.isfinite(dq)) else (1.0 if dq > 0 else -1.0)
        exited = False
        active = True
        pending_u = u_init
        pending_t = 0.0
        pending_dq = dq
        if not _inside(x, p, sign, np.empty({k}), dq):
            res[0] = 1
            res[13] = 0.0
            exited = True
            if stop:
                active = False
        coeff = np.empty({degree} + 1)
        roots = np.empty({degree} if {degree} > 0 else 1)
        lw = np.empty({m} if {m} > 0 else 1)
        rbuf = np.empty({n} + 1)
        dbuf = np.empty({n} + 2)
        gbuf = np.empty({k})
        ybuf = np.empty({n})
        pbuf = np.empty(3)
        k1 = np.empty({n})
        k2 = np.empty({n})
        k3 = np.empty({n})
        k4 = np.empty({n})
        z = np.empty({n})
        xn = np.empty({n})
        k = 0
        while active and k < samples:
            tk = k * substeps * h
            ref = reference(tk, v, rbuf)
            for j in range({m}):
                total = 0.0
                for i in range(j + 1):
                    c = 1.0
                    for q in range(i):
                        c = c * (j - q) / (q + 1)
                    total += (-1.0) ** i * c * hist[i]
                lw[j] = total / dt ** j
            y = phi_lower(x, lw, ybuf)
            demand = ref[{n}]
            for i in range({n}):
                demand += gains[i] * (ref[i] - y[i])
            previous = hist[0] if {m} > 0 else 0.0
            ok = np.isfinite(demand)
            u = np.nan
            degraded = False
            if ok and {mode} == 0:
                parts = paper_parts(x, previous, pbuf)
                u = (demand - parts[0] + parts[2] * previous / dt) / (parts[1] + parts[2] / dt)
                ok = np.isfinite(u)
            elif ok:
                coefficients(x, hist, dt, coeff)
                coeff[{degree}] -= demand
                finite = True
                for i in range({degree} + 1):
                    if not np.isfinite(coeff[i]):
                        finite = False
                if finite:
                    count = _real_roots(coeff, roots)
                    best = np.inf
                    for i in range(count):
                        if abs(roots[i] - previous) < best:
                            best = abs(roots[i] - previous)
                            u = roots[i]
                    if count == 0 and {mode} == 2:
                        u = _least_residual(coeff, previous)
                        degraded = np.isfinite(u)
                ok = finite and np.isfinite(u)
            if not ok:
                res[0] = 2
                res[13] = tk
                break
            res[10] += degraded
            res[6] = max(res[6], abs(u - held) / dt)
            if {m} > 0:
                for i in range({m} - 1, 0, -1):
                    hist[i] = hist[i - 1]
                hist[0] = u
            pending_u = held
            for j in range(substeps):
                t_next = (k * substeps + j + 1) * h
                rhs(x, u, p, k1)
                for i in range({n}):
                    z[i] = x[i] + 0.5 * h * k1[i]
                rhs(z, u, p, k2)
                for i in range({n}):
                    z[i] = x[i] + 0.5 * h * k2[i]
                rhs(z, u, p, k3)
                for i in range({n}):
                    z[i] = x[i] + h * k3[i]
                rhs(z, u, p, k4)
                for i in range({n}):
                    xn[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                bad = False
                for i in range({n}):
                    if not (np.isfinite(xn[i]) and abs(xn[i]) <= bound):
                        bad = True
                if bad:
                    res[0] = 3
                    res[13] = t_next
                    pending_u = u if j > 0 else held
                    active = False
                    break
                _account(res, x, p, u, pending_t, v, settle, dbuf, pending_dq)
                for i in range({n}):
                    x[i] = xn[i]
                pending_t = t_next
                pending_u = u
                pending_dq = det_q(x)
                here = _inside(x, p, sign, gbuf, pending_dq)
                res[9] += here
                if not here and not exited:
                    res[0] = 1
                    res[13] = t_next
                    exited = True
                    if stop:
                        active = False
                        break
            if not active:
                break
            held = u
            k += 1
        res[12] = _account(res, x, p, pending_u, pending_t, v, settle, dbuf, pending_dq)
        res[11] = pending_t
    return out
'''
