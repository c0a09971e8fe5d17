"""The sampled-data loop of the compiled engine, as numba-ready Python source.

:func:`loop_source` writes the loop over scenarios (RK4 sub-steps, zero-order
hold, feedback law, compensator, status checks, running metric sums) for
:mod:`flatinput.codegen`, which adds the model functions it calls; the
result row has the layout of :data:`ROW`.
"""

from __future__ import annotations

from .loop import Status
from .metrics import MetricSums
from .stepgen import names as _names

__all__ = ["loop_source", "shaped_source", "HELPERS", "ROW"]

#: Columns of the kernel's result row: status code, status time, then the running
#: sums of :class:`~flatinput.metrics.MetricSums` in field order.
ROW = {name: i for i, name in enumerate(("status", "status_time", *MetricSums.names()))}


#: Root finding and sign helpers that the generated kernels call (numba-compatible).
HELPERS = '''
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
        if abs(r.imag) <= 1e-9 * (1.0 + abs(r.real)):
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


def loop_source(n: int, m: int, degree: int, mode: int, k: int, P: int, V: int,
          metrics: frozenset, check_sign: bool, lookahead: bool = False,
          record: bool = False, shaped: dict | None = None) -> str:
    """The sampled-data loop over scenarios, unrolled over the n states.

    With ``record`` the function is ``run_record`` for one scenario, which also
    writes the trajectories (x, u, y, y*, u_f at every integrator step) into
    arrays given by the caller.

    With ``shaped`` (the options of
    :class:`~flatinput.controllers.ShapedFeedbackController`) the demand is
    shaped by its search, :func:`shaped_source`, which the module must hold.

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
    # lookahead: among several real roots the best predicted margin (rounded to 1e-12,
    # as np.round), the nearest to u[k-1] among equals (as batch._compensate).
    compensate = compensator_block(n, m, degree, mode, lookahead)
    search_state = (f"        cand = np.empty({max(degree, 1)})\n        rolled = np.empty("
                    f"{max(degree, 1)})\n        hbuf = np.empty({max(m, 1)})\n"
                    "        lead = 0.0\n" if shaped else "")
    if shaped:     # the search calls the compensator; the loop calls the search
        compensate = (f"            u, ok, degraded, lead = shaped_step({comma(Xa, 'hist')}, "
                      f"demand, previous, dt, tk, gains, lead, {comma(Va, 'coeff')}, roots, "
                      "cand, rolled, hbuf)")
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


def compensator_block(n: int, m: int, degree: int, mode: int, lookahead: bool) -> str:
    """The compensator's step as the loop runs it (u, ok and degraded from the state
    x_i, ``hist``, ``demand`` and ``previous``), at an indentation of 12."""
    Xa = ", ".join(_names("x", n))
    Ha = ", ".join(f"hist[{i}]" for i in range(m))
    comma = lambda *parts: ", ".join(p for p in parts if p)  # noqa: E731
    choose = ("""
                if count >= 2:
                    best_score = -np.inf
                    best_distance = np.inf
                    for i in range(count):
                        score = lookahead_score(""" + Xa + """, roots[i], dt)
                        distance = abs(roots[i] - previous)
                        if score > best_score or (score == best_score and distance < best_distance):
                            best_score = score
                            best_distance = distance
                            u = roots[i]""" if lookahead else "")
    if mode == 0:
        return f"""            a0, at, bb = paper_parts({comma(Xa, 'previous')})
            u = (demand - a0 + bb * previous / dt) / (at + bb / dt)
            ok = np.isfinite(u)"""
    return f"""            cs = coefficients({comma(Xa, Ha, 'dt')})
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


def shaped_source(n: int, m: int, degree: int, mode: int, lookahead: bool, V: int,
                  options: dict) -> str:
    """The shaped search of :class:`~flatinput.controllers.ShapedFeedbackController`,
    step by step, as numba-ready functions of the kernel: ``compensate`` (the
    loop's compensator step, :func:`compensator_block`), ``candidates``,
    ``rollout``, ``offer`` and ``shaped_step``.  They call the step description's
    functions (``phi_lower``, ...), the step program's (``advance``, ``worst``,
    ``rounded``, :mod:`flatinput.program.prediction`) and the kernel's ``reference``
    for the preview."""
    from .controllers import refinement_steps, shaping_offsets
    X = ", ".join(_names("x", n)) + ("," if n == 1 else "")
    Xa = ", ".join(_names("x", n))
    XN = ", ".join(_names("xn", n)) + ("," if n == 1 else "")
    XNa = ", ".join(_names("xn", n))
    XO = ", ".join(_names("xo", n)) + ("," if n == 1 else "")
    XOa = ", ".join(_names("xo", n))
    Va = ", ".join(_names("v", V))
    comma = lambda *parts: ", ".join(p for p in parts if p)  # noqa: E731
    block = "\n".join(line[4:] for line in
                      compensator_block(n, m, degree, mode, lookahead).splitlines())
    offsets = tuple(shaping_offsets(options["delta"]))
    steps = refinement_steps(options["delta"], options["refine"])
    horizon = options["horizon"]
    Hb = ", ".join(f"hbuf[{i}]" for i in range(m))
    lw = ", ".join(_names("lw", m)) + ("," if m == 1 else "")
    lower = f"        {lw} = lower_derivatives({comma(Hb, 'dt')})\n" if m else ""
    shift = (f"        for i in range({m - 1}, 0, -1):\n            hbuf[i] = hbuf[i - 1]\n"
             if m > 1 else "")
    history = f"{shift}        hbuf[0] = u\n" if m else ""
    demand = " + ".join(f"gains[{i}] * (r[{i}] - y[{i}])" for i in range(n))
    far = (f"""
        if here < {float(options["root_margin"])!r}:
            for i in range(1, count):
                {XO} = advance({Xa}, out[i], dt)
                there = worst({XOa}, sign)
                if rounded(there) > rounded(here):
                    best = out[i]
                    {XN} = {XOa}
                    here = there""" if lookahead else "")
    if mode == 0:
        candidates = f"""def candidates({Xa}, hist, demand, previous, dt, coeff, roots, out):
    \"\"\"The compensator's u[k] for demand (one, by its rule), finite: their count.\"\"\"
    a0, at, bb = paper_parts({comma(Xa, 'previous')})
    u = (demand - a0 + bb * previous / dt) / (at + bb / dt)
    if np.isfinite(u):
        out[0] = u
        return 1
    return 0"""
    else:
        Ha = ", ".join(f"hist[{i}]" for i in range(m))
        # closed forms for degree <= 2 (as the C export: an eigenvalue solve per rollout
        # sample would cost more than the rest of it), companion eigenvalues above
        solve = ("""    count = 0
    if abs(coeff[0]) <= 0.0:
        roots[0] = -coeff[2] / coeff[1]
        count = 1
    else:
        disc = coeff[1] * coeff[1] - 4.0 * coeff[0] * coeff[2]
        if disc >= 0.0:
            q = -0.5 * (coeff[1] + math.copysign(math.sqrt(disc), coeff[1]))
            roots[0] = q / coeff[0]
            roots[1] = coeff[2] / q if abs(q) > 0.0 else roots[0]
            count = 2""" if degree == 2 else
                 """    roots[0] = -coeff[1] / coeff[0]
    count = 1""" if degree == 1 else "    count = _real_roots(coeff, roots)")
        candidates = f"""def candidates({Xa}, hist, demand, previous, dt, coeff, roots, out):
    \"\"\"The real roots u[k] for demand into out, nearest to previous first (a tie
    keeps their order): their count.\"\"\"
    cs = coefficients({comma(Xa, Ha, 'dt')})
    for i in range({degree + 1}):
        coeff[i] = cs[i]
    coeff[{degree}] -= demand
    for i in range({degree + 1}):
        if not np.isfinite(coeff[i]):
            return 0
{solve}
    kept = 0
    for i in range(count):
        if np.isfinite(roots[i]):
            out[kept] = roots[i]
            kept += 1
    for i in range(1, kept):
        value = out[i]
        j = i - 1
        while j >= 0 and abs(out[j] - previous) > abs(value - previous):
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = value
    return kept"""
    # no real root in a rollout: a quadratic's least residual is its vertex, in closed form
    # as in C (the loop's general least-residual solve costs two eigenvalue problems)
    fallback = ("""            if not abs(coeff[0]) > 0.0:
                return np.inf
            out[0] = -coeff[1] / (2.0 * coeff[0])
            if not np.isfinite(out[0]):
                return np.inf
            count = 1""" if degree == 2 and mode == 2 else
                """            fallback, ok, degraded = compensate({Xa}, hbuf, demand, previous, dt, coeff, roots)
            if not (ok and np.isfinite(fallback)):
                return np.inf
            out[0] = fallback
            count = 1""".replace("{Xa}", Xa))
    # the compass polls, printed only where there are steps
    refinement = (f"""        for step in _STEPS:   # compass polls: halved after a failure, ended by a success
            moved = False
            shift = 0.0
            for side in (-1.0, 1.0):
                best, u, won = offer({Xa}, hist, demand, centre + side * step, previous, dt,
                                     tk, gains, best, u, {comma(Va, 'coeff')}, roots, cand,
                                     out, hbuf)
                if won:
                    moved = True
                    shift = side * step
            if moved:
                centre += shift
                break
""" if steps else "")
    return f"""
_OFFSETS = {offsets!r}
_STEPS = {tuple(float(s) for s in steps)!r}


def compensate({Xa}, hist, demand, previous, dt, coeff, roots):
    \"\"\"The loop's compensator step for demand: (u, ok, degraded).\"\"\"
    u = np.nan
    degraded = False
    ok = np.isfinite(demand)
    if ok:
{block}
    return u, ok, degraded


{candidates}


def rollout({Xa}, hist, u, tk, bound, dt, gains, {comma(Va, 'coeff')}, roots, out, hbuf):
    \"\"\"Squared output errors of the plain law from x after holding u; inf as soon
    as they reach bound, or where the rollout fails.\"\"\"
    if not bound > 0.0:
        return np.inf
    for i in range({max(m, 1)}):
        hbuf[i] = hist[i]
    previous = u
    sign = math.copysign(1.0, det_q({Xa}))
    {X} = advance({Xa}, u, dt)
    here = worst({Xa}, sign)
    cost = 0.0
    for j in range({horizon}):
        if not here > {float(options["domain_margin"])!r}:
            return np.inf
{history}        r = reference({comma('tk + (j + 1) * dt', Va)})
{lower}        y = phi_lower({comma(Xa, ', '.join(_names('lw', m)))})
        cost += (r[0] - y[0]) ** 2
        if not cost < bound:
            return np.inf
        if j == {horizon - 1}:
            break
        demand = r[{n}] + {demand}
        count = candidates({Xa}, hbuf, demand, previous, dt, coeff, roots, out)
        if count == 0:
{fallback}
        best = out[0]
        {XN} = advance({Xa}, best, dt)
        here = worst({XNa}, sign){far}
        previous = best
        u = best
        {X} = {XNa}
    return cost


def offer({Xa}, hist, demand, offset, previous, dt, tk, gains, best, u, {comma(Va, 'coeff')},
          roots, cand, out, hbuf):
    \"\"\"Roll out each u[k] that demand + offset admits: (best, u, whether one beat best).\"\"\"
    penalty = 1e-3 * offset * offset
    won = False
    count = candidates({Xa}, hist, demand + offset, previous, dt, coeff, roots, cand)
    for i in range(count):
        score = rollout({Xa}, hist, cand[i], tk, best - penalty, dt, gains,
                        {comma(Va, 'coeff')}, roots, out, hbuf) + penalty
        if score < best:
            best = score
            u = cand[i]
            won = True
    return best, u, won


def shaped_step({Xa}, hist, demand, previous, dt, tk, gains, lead, {comma(Va, 'coeff')}, roots,
                cand, out, hbuf):
    \"\"\"The shaped search at one sample: (u, ok, degraded, the offset that won), lead
    the offset that won the last sample.\"\"\"
    best = np.inf
    found = False
    u = np.nan
    centre = lead
    # the offset that won the last sample first (t = -1): its score bounds the others sooner
    for t in range(-1, {len(offsets)}):
        offset = lead if t < 0 else _OFFSETS[t]
        if t >= 0 and offset == lead:
            continue
        best, u, won = offer({Xa}, hist, demand, offset, previous, dt, tk, gains, best, u,
                             {comma(Va, 'coeff')}, roots, cand, out, hbuf)
        found = found or won
        if won and t >= 0:
            centre = offset
    if found:
{refinement}        return u, True, False, centre
    u, ok, degraded = compensate({Xa}, hist, demand, previous, dt, coeff, roots)
    return u, ok, degraded, 0.0
"""
