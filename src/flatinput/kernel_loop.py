"""The sampled-data loop of the compiled engine, as numba-ready Python source.

:func:`loop_source` writes the loop over scenarios (RK4 sub-steps, zero-order
hold, feedback law, compensator, status checks, running metric sums) for
:mod:`flatinput.codegen`, which adds the model functions it calls; the
result row has the layout of :data:`ROW`.
"""

from __future__ import annotations

from .loop import Status
from .program.compensation import DEGRADED, NO_ROOT, REAL_TOLERANCE
from .metrics import MetricSums
from .stepgen import names as _names

__all__ = ["loop_source", "compensate_source", "HELPERS", "ROW"]

#: Columns of the kernel's result row: status code, status time, then the running
#: sums of :class:`~flatinput.metrics.MetricSums` in field order.
ROW = {name: i for i, name in enumerate(("status", "status_time", *MetricSums.names()))}


#: Root finding and sign helpers that the generated kernels call (numba-compatible):
#: the eigenvalue solves of the step program above degree two.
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


def _sign(value):
    return 0.0 if (value == 0.0 or not np.isfinite(value)) else (1.0 if value > 0 else -1.0)
'''


_ERROR_METRICS = frozenset({"max_error", "rms_error", "max_error_settled", "rms_error_settled"})


def loop_source(n: int, m: int, degree: int, k: int, P: int, V: int, metrics: frozenset,
                check_sign: bool, record: bool = False, shaped: dict | None = None) -> str:
    """The sampled-data loop over scenarios, unrolled over the n states.

    With ``record`` the function is ``run_record`` for one scenario, which also
    writes the trajectories (x, u, y, y*, u_f at every integrator step) into
    arrays given by the caller.

    With ``shaped`` (the options of
    :class:`~flatinput.controllers.ShapedFeedbackController`) the demand is
    shaped by its search (:mod:`flatinput.program.shaped`), which the module must
    hold; the loop previews the reference over its horizon.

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

    rk4 = [f"{ind}{XN} = rk4_plant({comma(Xa, 'u', 'h', Pa)})"]
    # |x| <= bound is False for NaN and, with bound at most the largest float, for inf.
    finite = " and ".join(f"abs(xn_{i}) <= bound" for i in range(n))
    lw = ", ".join(_names("lw", m)) + ("," if m == 1 else "")
    lower = [f"            {lw} = lower_derivatives({comma(Ha, 'dt')})"] if m else []
    demand = " + ".join(f"gains[{i}] * (r[{i}] - y[{i}])" for i in range(n))
    inside = (f"min(margins({comma(Xa, Pa)})) > 0.0" if k else "True")
    compensate = ("            u, ok, degraded = compensate_step("
                  f"{Xa}, hist, demand, previous, dt, coeff, roots, ranked)")
    width = (shaped["horizon"] + 1) * (n + 1) if shaped else 0
    search_state = (f"        cand = np.empty({max(degree, 1)})\n"
                    f"        preview = np.empty({width})\n"
                    "        lead = 0.0\n" if shaped else "")
    if shaped:     # the search calls the compensator; the loop calls the search
        compensate = (f"            for jj in range({shaped['horizon'] + 1}):   # the preview\n"
                      f"                rj = reference({comma('tk + jj * dt', Va)})\n"
                      f"                for ii in range({n + 1}):\n"
                      f"                    preview[jj * {n + 1} + ii] = rj[ii]\n"
                      f"            u, flag, lead = shaped_step({comma(Xa, Ha)}, demand, previous, "
                      "dt, preview, gains, lead, roots, ranked, coeff, cand)\n"
                      f"            ok = flag < {NO_ROOT}\n"
                      f"            degraded = flag == {DEGRADED}")
    compensate = "\n".join("    " + line for line in compensate.splitlines())
    shift = (f"            for i in range({m - 1}, 0, -1):\n                hist[i] = hist[i - 1]\n"
             if m > 1 else "")
    history = f"{shift}            hist[0] = u\n" if m else ""
    track_error = bool(metrics & _ERROR_METRICS)
    track_u = "max_abs_u" in metrics
    track_reference = "reference_range" in metrics
    track_distance = "min_singular_distance" in metrics
    track_det = "min_abs_det_q" in metrics
    need_det = track_det or check_sign

    def account(indent: str, u: str, t: str, dq: str, final: bool = False) -> str:
        """Row metrics on local accumulators (as batch._Accumulator.row); the final
        row always leaves e, the final error."""
        grad = " + ".join(f"g_{i} * g_{i}" for i in range(1, n + 2))
        g = ", ".join(f"g_{i}" for i in range(n + 2))
        blocks = []
        if track_error or final or track_reference:
            blocks.append(f"r0 = reference_value({comma(t, Va)})")
        if track_error or final:
            blocks.append(f"e = abs(r0 - output({comma(Xa, Pa)}))")
        if track_reference:
            blocks.append("if r0 < rmin:\n    rmin = r0\nif r0 > rmax:\n    rmax = r0")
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
            "inside": "inside_rows", "degraded": "degraded_steps", "duration": "pending_t",
            "ref_min": kept(track_reference, "rmin"), "ref_max": kept(track_reference, "rmax")}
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
    # A row reads 'failed' until its scenario ends: numba drops an exception raised
    # in a parallel loop, with the rest of that thread's rows (numba issue 6976).
    out[:, {ROW['status']}] = {int(Status.FAILED)}
    for s in {scenarios}:
        res = out[s]
        res[{ROW['status_time']}] = np.nan
        status = {int(Status.OK)}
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
        rmin = np.inf
        rmax = -np.inf
        inside_rows = 0.0
        degraded_steps = 0.0
{chr(10).join(f"        v_{j} = values[s, {j}]" for j in range(V))}
{chr(10).join(f"        p_{j} = plant[s, {j}]" for j in range(P))}
        {X} = initial_state({Va})
        hist = np.full({max(m, 1)}, u_init)
        coeff = np.empty({degree + 1})
        roots = np.empty({max(degree, 1)})
        ranked = np.empty({max(degree, 1)})
{search_state}        held = u_init
        dq = {det_now}
        sign = _sign(dq)
        exited = False
        active = True
        pending_u = u_init
        pending_t = 0.0
        pending_dq = dq
{rec0}        if not ({inside}) or sign == 0.0:
            status = {int(Status.LEFT_DOMAIN)}
            res[{ROW['status_time']}] = 0.0
            exited = True
            if stop:
                active = False
        k = 0
        while active and k < samples:
            tk = k * substeps * h
            res[{ROW['duration']}] = tk        # how far a failed scenario got
            r = reference({comma('tk', Va)})
{chr(10).join(lower)}
            y = phi_lower({comma(Xa, ', '.join(_names('lw', m)))})
            demand = r[{n}] + {demand}
            previous = held
            ok = np.isfinite(demand)
            u = np.nan
            degraded = False
            if ok:
{compensate}
            if not ok:
                status = {int(Status.SINGULAR)}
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
                    status = {int(Status.DIVERGED)}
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
                    status = {int(Status.LEFT_DOMAIN)}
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
        res[{ROW['status']}] = status
{rec_end}
    return out
"""


def compensate_source(n: int, m: int) -> str:
    """``compensate_step(x.., hist, demand, previous, dt, coeff, roots, ranked)``: the
    step program's ``compensate`` (:mod:`flatinput.program.compensation`) as the loop
    and the shaped search take it, ``(u, ok, degraded)``; no step for a demand that is
    not finite."""
    Xa = ", ".join(_names("x", n))
    Ha = ", ".join(f"hist[{i}]" for i in range(m))
    call = ", ".join(p for p in (Xa, Ha) if p)
    return f"""def compensate_step({Xa}, hist, demand, previous, dt, coeff, roots, ranked):
    if not np.isfinite(demand):
        return np.nan, False, False
    u, flag = compensate({call}, demand, previous, dt, roots, ranked, coeff)
    return u, flag < {NO_ROOT}, flag == {DEGRADED}
"""
