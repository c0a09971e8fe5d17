"""Closed-loop kernels generated from the symbolic design, compiled with numba.

:func:`compiled_sweep_kernel` writes one Python module per (design,
reference, x0, compensator) - common-subexpression-eliminated scalar
functions of the model plus the whole sampled-data loop (RK4 sub-steps, ZOH,
feedback law, compensator, status checks, metrics) - into a cache folder keyed
by a hash of its source, and imports it.  With numba installed the loop is
``njit(parallel=True, cache=True)`` over scenarios; without it the same code
runs as plain Python (slow; :mod:`flatinput.batch` is the NumPy path).
Supported: feedback control with the ``paper``, ``strict``, ``exact``,
``implicit``, ``lookahead`` and ``implicit_lookahead`` compensators
(polynomial compensator equations) and no measurement noise;
anything else stays on the NumPy path.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .compensators import make_compensator
from .design import input_symbol, output_symbol
from .errors import ModelError
from .kernels import _pieces, numeric_model
from .loop import Status
from .metrics import METRIC_NAMES, MetricSums
from .references import Constant, ExpressionReference
from .results import SimulationResult

__all__ = ["numba_available", "compiled_sweep_kernel", "cache_dir", "simulate_compiled",
           "metrics_from_kernel", "ROW"]

#: Columns of the kernel's result row: status code, status time, then the running
#: sums of :class:`~flatinput.metrics.MetricSums` in field order.
ROW = {name: i for i, name in enumerate(("status", "status_time", *MetricSums.names()))}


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


class _Printer(PythonCodePrinter):
    """math-module code; no mpmath, no numpy."""

    def _print_Float(self, expr):
        return repr(float(expr))


def _function(name: str, args: list[str], exprs, symbols: dict, scalar: bool = False) -> str:
    """Source of one CSE'd function of scalars returning a tuple (or one scalar)."""
    printer = _Printer({"fully_qualified_modules": True, "standard": "python3"})
    exprs = [sp.sympify(e).xreplace(symbols) for e in exprs]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_c"))
    lines = [f"def {name}({', '.join(args)}):"]
    lines += [f"    {printer.doprint(s)} = {printer.doprint(e)}" for s, e in replacements]
    # float() keeps every tuple homogeneous, so that numba may index it with a variable.
    values = [f"float({printer.doprint(e)})" for e in reduced]
    if scalar:
        lines.append(f"    return {values[0]}")
    else:
        lines.append(f"    return ({', '.join(values)},)")
    return "\n".join(lines)


def _names(prefix: str, count: int) -> list[str]:
    return [f"{prefix}_{i}" for i in range(count)]


def _symbols(prefix: str, symbols) -> dict:
    """Model symbols -> scalar argument names (``x_0``, ``p_1``, ...), collision-free."""
    return {s: sp.Symbol(f"{prefix}_{i}") for i, s in enumerate(symbols)}


def kernel_source(design, compensator, reference, x0, swept: list[str],
                  metrics=METRIC_NAMES) -> str:
    """Python source of the closed-loop module for one design and scenario family.

    Every model function takes and returns scalars (tuples), so that numba keeps
    the state in registers; the loop is unrolled over the n states.  Only the
    per-step work that ``metrics`` need is generated (the others are left
    NaN), and the det Q sign check is left out where the design proved
    det Q != 0 on the domain, since the domain check then implies it.
    """
    system = design.system
    n, m = design.n, design.m
    x = list(system.states)
    params = list(system.parameters)
    us = [input_symbol(j) for j in range(m + 1)]
    X, P = _symbols("x", x), _symbols("p", params)
    xs, ps, ls = _names("x", n), _names("p", len(params)), _names("lw", m)
    hs, vs = _names("h", m), _names("v", len(swept))
    nominal = {k: sp.Float(v) for k, v in system.nominal.items()}
    U = {system.input: sp.Symbol("u")}
    L = _symbols("lw", us[:m])
    V = _symbols("v", [sp.Symbol(s) for s in swept])
    t = sp.Symbol("t")
    U0 = {us[0]: sp.Symbol("u0")}
    margins = [rel.gts - rel.lts for rel in system.domain]
    pieces = _pieces(design)
    parts = [
        "import math", "import numpy as np",
        _function("rhs", [*xs, "u", *ps], system.dynamics, {**X, **U, **P}),
        _function("output", [*xs, *ps], [system.output], {**X, **P}, scalar=True),
        _function("phi_lower", [*xs, *ls], [e.xreplace(nominal) for e in
                                            design.output_derivatives[:n]], {**X, **L}),
        _function("det_q", xs, [design.observability_det.xreplace(nominal)], X, scalar=True),
        _function("rd", [*xs, "u0"], [e.xreplace(nominal) for e in
                                      (pieces["rd_coefficient"], *pieces["rd_gradient"])],
                  {**X, **U0}),
        _function("margins", [*xs, *ps], margins or [sp.Integer(1)], {**X, **P}),
    ]
    if compensator.solution == "rule":
        parts.append(_function("paper_parts", [*xs, "u0"],
                               [e.xreplace(nominal) for e in compensator.rule_exprs],
                               {**X, **U0}))
        degree, mode = 1, 0
    else:
        past, step = compensator.coefficient_args[n:n + m], compensator.coefficient_args[-1]
        H = {s: sp.Symbol(name) for s, name in zip(past, hs)}
        parts.append(_function("coefficients", [*xs, *hs, "dt"],
                               [e.xreplace(nominal) for e in compensator.coefficient_exprs],
                               {**X, **H, step: sp.Symbol("dt")}))
        degree = compensator.degree
        mode = 2 if compensator.without_root == "least_residual" else 1
    lookahead = compensator.root_choice == "lookahead"
    if lookahead:   # the one-period prediction of each root runs on the nominal model
        parts.append(_function("rhs_nominal", [*xs, "u"],
                               [e.xreplace(nominal) for e in system.dynamics], {**X, **U}))
        if margins:
            parts.append(_function("margins_nominal", xs,
                                   [e.xreplace(nominal) for e in margins], X))
        parts.append(_predictor(n, bool(margins)))
    derivatives = [reference]
    for _ in range(n):
        derivatives.append(sp.diff(derivatives[-1], t))
    parts.append(_function("reference", ["t", *vs], derivatives, {**V, t: sp.Symbol("t")}))
    parts.append(_function("reference_value", ["t", *vs], derivatives[:1],
                           {**V, t: sp.Symbol("t")}, scalar=True))
    parts.append(_function("initial_state", vs, x0, V))
    ys = [output_symbol(i) for i in range(n)]
    flat = design.io_flat
    uf = ((sp.Symbol("v") - flat.q) / flat.p_f).xreplace(nominal) if flat else sp.Integer(0)
    parts.append(_function("flat_input", [*_names("y", n), "v"], [uf],
                           {**_symbols("y", ys), sp.Symbol("v"): sp.Symbol("v")}, scalar=True))
    parts.append(_HELPERS)
    check_sign = design.observability_zero_set.on_domain != "nonzero"
    parts.append(_loop(n, m, degree, mode, len(margins), len(params), len(swept),
                       frozenset(metrics), check_sign, lookahead))
    parts.append(_loop(n, m, degree, mode, len(margins), len(params), len(swept),
                       frozenset(METRIC_NAMES), check_sign, lookahead, record=True))
    return "\n\n\n".join(parts) + "\n"


def compiled_sweep_kernel(design, compensator, reference, x0, swept, metrics=METRIC_NAMES):
    """Import (generating and compiling if needed) the kernel module.

    ``metrics`` (names of :data:`~flatinput.metrics.METRIC_NAMES`) are those
    that ``run`` must measure; ``run_record`` always measures all.

    Returns
    -------
    (module, float)
        The module, whose ``run(values, plant, gains, settings)`` simulates all
        scenarios, and the seconds spent importing/compiling on this call.
    """
    source = kernel_source(design, compensator, reference, x0, swept, metrics)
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


_HELPERS = '''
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


def _sign(value):
    return 0.0 if (value == 0.0 or not np.isfinite(value)) else (1.0 if value > 0 else -1.0)
'''


_ERROR_METRICS = frozenset({"max_error", "rms_error", "max_error_settled", "rms_error_settled"})


def _predictor(n: int, has_margins: bool) -> str:
    """``predicted_margin``: NumericModel.predicted_margin (ten RK4 steps over one held
    period on the nominal model; the smallest domain margin and signed det Q)."""
    X = ", ".join(_names("x", n))

    def stage(out, base=None, scale=None):
        names = ", ".join(f"{out}_{i}" for i in range(n)) + ("," if n == 1 else "")
        args = (", ".join(f"x_{i} + {scale} * {base}_{i}" for i in range(n)) if base else X)
        return f"        {names} = rhs_nominal({args}, u)"

    lines = [f"def predicted_margin({X}, u, dt):",
             "    h = dt / 10.0",
             f"    sign = math.copysign(1.0, det_q({X}))",
             "    worst = np.inf",
             "    for _ in range(10):",
             stage("k1"), stage("k2", "k1", "0.5 * h"),
             stage("k3", "k2", "0.5 * h"), stage("k4", "k3", "h")]
    lines += [f"        x_{i} = x_{i} + h / 6 * (k1_{i} + 2 * k2_{i} + 2 * k3_{i} + k4_{i})"
              for i in range(n)]
    if has_margins:
        lines.append(f"        worst = min(worst, min(margins_nominal({X})), sign * det_q({X}))")
    else:
        lines.append(f"        worst = min(worst, sign * det_q({X}))")
    lines.append("    return worst if np.isfinite(worst) else -np.inf")
    return "\n".join(lines)


def _loop(n: int, m: int, degree: int, mode: int, k: int, P: int, V: int,
          metrics: frozenset, check_sign: bool, lookahead: bool = False,
          record: bool = False) -> str:
    """The sampled-data loop over scenarios, unrolled over the n states.

    With ``record`` the function is ``run_record`` for one scenario, which also
    writes the trajectories (x, u, y, y*, u_f at every integrator step) into
    arrays given by the caller.

    Per-step accumulators that no name in ``metrics`` needs are not generated;
    their result entries stay NaN.  The result row has the layout of :data:`ROW`:
    status code, status time, then the running sums of
    :class:`~flatinput.metrics.MetricSums` (same semantics as batch.py).
    """
    X = ", ".join(_names("x", n)) + ("," if n == 1 else "")
    XN = ", ".join(_names("xn", n)) + ("," if n == 1 else "")
    Xa = ", ".join(_names("x", n))
    Pa = ", ".join(_names("p", P))
    Va = ", ".join(_names("v", V))
    Ha = ", ".join(f"hist[{i}]" for i in range(m))
    comma = lambda *parts: ", ".join(p for p in parts if p)  # noqa: E731
    ind = " " * 16

    def stage(out, base, scale):
        args = [f"x_{i} + {scale} * {base}_{i}" for i in range(n)] if base else _names("x", n)
        names = ", ".join(f"{out}_{i}" for i in range(n)) + ("," if n == 1 else "")
        return f"{ind}{names} = rhs({comma(', '.join(args), 'u', Pa)})"

    rk4 = [stage("k1", None, None), stage("k2", "k1", "0.5 * h"), stage("k3", "k2", "0.5 * h"),
           stage("k4", "k3", "h")]
    rk4 += [f"{ind}xn_{i} = x_{i} + h / 6.0 * (k1_{i} + 2.0 * k2_{i} + 2.0 * k3_{i} + k4_{i})"
            for i in range(n)]
    # |x| <= bound is False for NaN and, with bound at most the largest float, for inf.
    finite = " and ".join(f"abs(xn_{i}) <= bound" for i in range(n))
    lower = []
    for j in range(m):
        terms = " + ".join(f"({(-1) ** i * math.comb(j, i)}.0) * hist[{i}]" for i in range(j + 1))
        lower.append(f"            lw_{j} = ({terms}) / dt ** {j}")
    demand = " + ".join(f"gains[{i}] * (r[{i}] - y[{i}])" for i in range(n))
    inside = (f"min(margins({comma(Xa, Pa)})) > 0.0" if k else "True")
    # lookahead: among several real roots the best predicted margin (rounded to 1e-12,
    # as np.round), the nearest to u[k-1] among equals (as batch._compensate).
    choose = ("""
                if count >= 2:
                    best_score = -np.inf
                    best_distance = np.inf
                    for i in range(count):
                        score = np.rint(predicted_margin(""" + Xa + """, roots[i], dt) * 1e12) / 1e12
                        distance = abs(roots[i] - previous)
                        if score > best_score or (score == best_score and distance < best_distance):
                            best_score = score
                            best_distance = distance
                            u = roots[i]""" if lookahead else "")
    if mode == 0:
        compensate = f"""            a0, at, bb = paper_parts({comma(Xa, 'previous')})
            u = (demand - a0 + bb * previous / dt) / (at + bb / dt)
            ok = np.isfinite(u)"""
    else:
        compensate = f"""            cs = coefficients({comma(Xa, Ha, 'dt')})
            for i in range({degree + 1}):
                coeff[i] = cs[i]
            coeff[{degree}] -= demand
            finite = True
            for i in range({degree + 1}):
                if not np.isfinite(coeff[i]):
                    finite = False
            if finite:
                count = _real_roots(coeff, roots)
                best = np.inf
                for i in range(count):
                    if abs(roots[i] - previous) < best:
                        best = abs(roots[i] - previous)
                        u = roots[i]{choose}
                if count == 0 and {mode} == 2:
                    u = _least_residual(coeff, previous)
                    degraded = np.isfinite(u)
            ok = finite and np.isfinite(u)"""
    compensate = "\n".join("    " + line for line in compensate.splitlines())
    shift = (f"            for i in range({m - 1}, 0, -1):\n                hist[i] = hist[i - 1]\n"
             if m > 1 else "")
    history = f"{shift}            hist[0] = u\n" if m else ""
    track_error = bool(metrics & _ERROR_METRICS)
    track_u = "max_abs_u" in metrics
    track_distance = "min_singular_distance" in metrics
    track_det = "min_abs_det_q" in metrics
    need_det = track_det or check_sign

    def account(indent: str, u: str, t: str, dq: str, final: bool = False) -> str:
        """Row metrics on local accumulators (as batch._Accumulator.row); the final
        row always leaves e, the final error."""
        grad = " + ".join(f"g_{i} * g_{i}" for i in range(1, n + 2))
        g = ", ".join(f"g_{i}" for i in range(n + 2))
        blocks = []
        if track_error or final:
            blocks.append(f"e = abs(reference_value({comma(t, Va)}) - output({comma(Xa, Pa)}))")
        if track_error:
            blocks.append(f"""if e > max_e:
    max_e = e
sum_e += e * e
count_e += 1.0
if {t} >= settle - 1e-12:
    if e > max_s:
        max_s = e
    sum_s += e * e
    count_s += 1.0""")
        if track_u:
            blocks.append(f"if abs({u}) > max_u:\n    max_u = abs({u})")
        if track_distance:
            blocks.append(f"""{g} = rd({comma(Xa, u)})
norm = math.sqrt({grad})
if not np.isfinite(g_0):
    distance = 0.0
elif norm == 0.0:
    distance = np.inf if g_0 != 0.0 else 0.0
else:
    distance = abs(g_0) / norm
if distance < min_d:
    min_d = distance""")
        if track_det:
            blocks.append(f"""adq = abs({dq})
if not np.isfinite(adq):
    adq = 0.0
if adq < min_q:
    min_q = adq""")
        lines = "\n".join(blocks).splitlines() or ["pass"]
        return "\n".join(indent + line for line in lines)

    def kept(flag: bool, value: str) -> str:
        return value if flag else "np.nan"

    det_now = f"det_q({Xa})" if need_det else "1.0"
    sign_ok = " and _sign(pending_dq) == sign" if check_sign else ""
    # Without the sign check, det Q of a row is needed only for its metric: evaluated
    # before the k1 stage, which shares its arguments (LLVM may then pair sin and cos).
    row_det = f"pending_dq = det_q({Xa})\n" if track_det and not check_sign else ""
    after_step = f"{ind}pending_dq = {det_now}\n" if check_sign else ""
    xs_row = "; ".join(f"xs[row, {i}] = x_{i}" for i in range(n))
    sums = {"max_error": kept(track_error, "max_e"), "sum_sq": kept(track_error, "sum_e"),
            "count": kept(track_error, "count_e"), "max_settled": kept(track_error, "max_s"),
            "sum_sq_settled": kept(track_error, "sum_s"),
            "count_settled": kept(track_error, "count_s"), "final_error": "e",
            "max_abs_u": kept(track_u, "max_u"), "max_du": "max_du",
            "min_distance": kept(track_distance, "min_d"), "min_det": kept(track_det, "min_q"),
            "inside": "inside_rows", "degraded": "degraded_steps", "duration": "pending_t"}
    stores = "\n".join(f"        res[{ROW[name]}] = {sums[name]}" for name in MetricSums.names())
    if record:
        head = "def run_record(values, plant, gains, settings, xs, us, ys, yr, ufs):"
        scenarios = "range(1)"
        rec0 = (f"        row = 0\n        {xs_row}\n"
                f"        ys[0] = output({comma(Xa, Pa)})\n"
                f"        yr[0] = reference_value({comma('0.0', Va)})\n")
        rec_u = (f"            uf = flat_input({comma(', '.join(f'y[{i}]' for i in range(n)), 'demand')})\n"
                 "            for j in range(substeps):\n"
                 "                us[k * substeps + j] = u\n"
                 "                ufs[k * substeps + j] = uf if np.isfinite(uf) else 0.0\n")
        rec_x = (f"                row = k * substeps + j + 1\n                {xs_row}\n"
                 f"                ys[row] = output({comma(Xa, Pa)})\n"
                 f"                yr[row] = reference_value({comma('t_next', Va)})\n")
        rec_end = ("        last = int(round(pending_t / h))\n        us[last] = pending_u\n"
                   "        ufs[last] = ufs[last - 1] if last > 0 else 0.0\n")
    else:
        head = "def run(values, plant, gains, settings):"
        scenarios = "numba.prange(S)"
        rec0 = rec_u = rec_x = rec_end = ""
    return f"""

{head}
    \"\"\"Simulate every scenario; one row of status and metrics per scenario.\"\"\"
    S = values.shape[0]
    dt = settings[1]
    h = settings[2]
    u_init = settings[3]
    stop = settings[4] > 0.5
    bound = min(settings[5], 1.7976931348623157e308)
    settle = settings[6]
    substeps = int(round(dt / h))
    samples = int(round(settings[0] / dt))
    out = np.zeros((S, {len(ROW)}))
    for s in {scenarios}:
        res = out[s]
        res[{ROW['status_time']}] = np.nan
        max_e = 0.0
        sum_e = 0.0
        count_e = 0.0
        max_s = -np.inf
        sum_s = 0.0
        count_s = 0.0
        max_u = 0.0
        max_du = 0.0
        min_d = np.inf
        min_q = np.inf
        inside_rows = 0.0
        degraded_steps = 0.0
{chr(10).join(f"        v_{j} = values[s, {j}]" for j in range(V))}
{chr(10).join(f"        p_{j} = plant[s, {j}]" for j in range(P))}
        {X} = initial_state({Va})
        hist = np.full({max(m, 1)}, u_init)
        coeff = np.empty({degree + 1})
        roots = np.empty({max(degree, 1)})
        held = u_init
        dq = {det_now}
        sign = _sign(dq)
        exited = False
        active = True
        pending_u = u_init
        pending_t = 0.0
        pending_dq = dq
{rec0}        if not ({inside}) or sign == 0.0:
            res[0] = {int(Status.LEFT_DOMAIN)}
            res[{ROW['status_time']}] = 0.0
            exited = True
            if stop:
                active = False
        k = 0
        while active and k < samples:
            tk = k * substeps * h
            r = reference({comma('tk', Va)})
{chr(10).join(lower)}
            y = phi_lower({comma(Xa, ', '.join(_names('lw', m)))})
            demand = r[{n}] + {demand}
            previous = {'hist[0]' if m else '0.0'}
            ok = np.isfinite(demand)
            u = np.nan
            degraded = False
            if ok:
{compensate}
            if not ok:
                res[0] = {int(Status.SINGULAR)}
                res[{ROW['status_time']}] = tk
                break
            degraded_steps += degraded
            if abs(u - held) / dt > max_du:
                max_du = abs(u - held) / dt
{history}{rec_u}            pending_u = held
            for j in range(substeps):
                t_next = (k * substeps + j + 1) * h
{ind + row_det if row_det else ""}{chr(10).join(rk4)}
                if not ({finite}):
                    res[0] = {int(Status.DIVERGED)}
                    res[{ROW['status_time']}] = t_next
                    pending_u = u if j > 0 else held
                    active = False
                    break
{account(" " * 16, "u", "pending_t", "pending_dq")}
                {X} = {XN}
{rec_x}                pending_t = t_next
                pending_u = u
{after_step}                here = {inside}{sign_ok}
                inside_rows += here
                if not here and not exited:
                    res[0] = {int(Status.LEFT_DOMAIN)}
                    res[{ROW['status_time']}] = t_next
                    exited = True
                    if stop:
                        active = False
                        break
            if not active:
                break
            held = u
            k += 1
{"        " + row_det if row_det else ""}{account(" " * 8, "pending_u", "pending_t", "pending_dq", final=True)}
{stores}
{rec_end}
    return out
"""


def metrics_from_kernel(raw: np.ndarray, h: float) -> dict:
    """Status and metric columns from the kernel's result rows (layout :data:`ROW`)."""
    sums = MetricSums.from_rows(raw, offset=ROW["status_time"] + 1)
    return {"status": Status.labels(raw[:, ROW["status"]]),
            "status_time": raw[:, ROW["status_time"]], **sums.columns(h)}


def simulate_compiled(spec, reference, x0, plant_parameters=None) -> SimulationResult:
    """One run of ``spec`` through the compiled kernel (``simulate(..., engine="numba")``).

    The kernel is keyed by the design, the reference expression, the
    compensator and the gains; the initial state is an argument, so new
    initial states reuse it.
    """
    if isinstance(reference, Constant):
        expression = sp.Float(reference.value)
    elif isinstance(reference, ExpressionReference):
        expression = reference.expression
    else:
        raise ModelError("engine='numba' needs the reference as an expression or a constant",
                         field="reference")
    design, gains, h = spec.design, spec.gains, spec.h
    n = design.n
    cache = design.__dict__.setdefault("_compiled_runs", {})
    key = (sp.srepr(expression), spec.compensator, tuple(gains), spec.dt)
    if key not in cache:
        names = [f"_x0_{i}" for i in range(n)]
        comp = make_compensator(spec.compensator, numeric_model(design), spec.dt, gains)
        cache[key] = compiled_sweep_kernel(design, comp, expression,
                                           [sp.Symbol(v) for v in names], names)[0]
    module = cache[key]
    model = numeric_model(design, plant_parameters)
    plant = np.array([[model.plant_parameters[p.name] for p in design.system.parameters]])
    rows = spec.samples * spec.substeps + 1
    xs, us, ys, yr, ufs = (np.zeros((rows, n)), np.zeros(rows), np.zeros(rows),
                           np.zeros(rows), np.zeros(rows))
    raw = module.run_record(np.array([x0], dtype=float), plant.reshape(1, -1),
                            np.asarray(gains, float), kernel_settings(spec), xs, us, ys, yr,
                            ufs)
    columns = metrics_from_kernel(raw, h)
    metrics = {k: (None if math.isnan(float(columns[k][0])) else float(columns[k][0]))
               for k in METRIC_NAMES}
    metrics["degraded_steps"] = int(metrics["degraded_steps"])
    status = str(columns["status"][0])
    last = int(round(metrics["duration"] / h)) + 1
    t = np.arange(last) * h
    when = None if status == "ok" else float(raw[0, ROW["status_time"]])
    message = {"ok": "the run completed", "singular": "the compensator had no solution",
               "diverged": "state left the divergence bound or became non-finite",
               "left_domain": "the state left the design domain (or det Q = 0)"}[status]
    return SimulationResult(t, xs[:last], us[:last], ufs[:last], ys[:last], yr[:last],
                            yr[:last] - ys[:last], status, when,
                            message if when is None else f"{message} at t = {when:.6g}",
                            metrics, spec.settings(x0, reference, model.plant_parameters, 0.0))


def kernel_settings(spec) -> np.ndarray:
    """The kernel's ``settings`` argument from a :class:`~flatinput.spec.LoopSpec`."""
    return np.array([spec.t_final, spec.dt, spec.h, spec.u_init,
                     float(spec.stop_at_domain_exit), spec.divergence_bound, spec.settle_time])
