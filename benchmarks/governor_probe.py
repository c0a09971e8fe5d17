"""Probe for issue 11, part 3: shaping the flat-input demand by a small rollout search.

Not a flatinput feature yet: a measurement of whether the idea closes the gap to
NMPC on DESIGN.md's public pendulum grid.

At each sample, the feedback law's demand v gets a few offsets, v + delta with
delta in ``--deltas``. Each real root u[k] of the ``lookahead`` compensator's
equation is then rolled out ``--horizon`` samples ahead. The rollout runs on the
nominal model, RK4 with ``--substeps`` steps a period, with the reference
previewed, and applies the plain compensator after the first sample. The root
that scores best is applied: the squared output error at the samples, plus
1e-3 delta^2, and infinite when the prediction leaves 0.02 < x3 < pi - 0.02.

The verdicts are DESIGN.md's. A hold tracks when |y* - y| < 1e-2 at 20 s. A sine
tracks when the RMS of y* - y over t >= 10 s is below 0.05, measured at every
integrator step. Both need 0 < x3 < pi throughout.

    python benchmarks/governor_probe.py [--horizon 20] [--deltas 0,-1,1,-3,3] [--substeps 1]
"""

import argparse
import math
import time

import numpy as np

import flatinput as fi
from flatinput.compensators import make_compensator
from flatinput.controllers import feedback_demand
from flatinput.kernels import numeric_model, rk4_step
from flatinput.references import as_reference
from flatinput.reproduce import public_grid
from flatinput.roots import real_roots_sorted

DT, H, GAINS = 0.1, 0.01, [2.0, 6.0, 4.0]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--deltas", default="0,-1,1,-3,3")
    parser.add_argument("--substeps", type=int, default=1)
    args = parser.parse_args()
    deltas = [float(v) for v in args.deltas.split(",")]
    design = fi.design(fi.load_model("pendulum"))
    model = numeric_model(design)
    comp = make_compensator("lookahead", model, DT, GAINS)

    def roots(x, history, v):
        c = np.array(comp._coefficients(*x, *history, DT), dtype=float)
        c[-1] -= v
        if not np.all(np.isfinite(c)):
            return []
        ranked = real_roots_sorted(c[None], np.array([history[0]]))[0]
        return [float(u) for u in ranked[np.isfinite(ranked)]]

    def rollout(x, u, ref, t):
        cost = 0.0
        for j in range(args.horizon):
            for _ in range(args.substeps):
                x = rk4_step(model.nominal_rhs, x, u, DT / args.substeps)
            if not (0.02 < x[2] < math.pi - 0.02 and all(map(math.isfinite, x))):
                return math.inf
            r = ref(t + (j + 1) * DT)
            cost += (r[0] - x[0]) ** 2
            _, v = feedback_demand(model, comp, GAINS, x, [u], r)
            step = comp.step(x, [u], v)
            if not step.ok or not math.isfinite(step.u):
                return math.inf
            u = step.u
        return cost

    def run(reference, x0, t_final=20.0):
        shape = as_reference(reference).require(3)
        ref = lambda t: list(shape.derivatives(t, 3))       # noqa: E731
        x, u_prev, errors, rollouts = list(x0), 0.0, [], 0
        for k in range(int(round(t_final / DT))):
            t = k * DT
            _, v = feedback_demand(model, comp, GAINS, x, [u_prev], ref(t))
            best, chosen = math.inf, None
            for delta in deltas:
                for u in roots(x, [u_prev], v + delta):
                    rollouts += 1
                    score = rollout(x, u, ref, t) + 1e-3 * delta ** 2
                    if score < best:
                        best, chosen = score, u
            if chosen is None:
                step = comp.step(x, [u_prev], v)
                if not step.ok:
                    return "singular", errors, rollouts / (k + 1)
                chosen = step.u
            for j in range(10):
                x = rk4_step(model.plant_rhs, x, chosen, H)
                errors.append((t + (j + 1) * H, ref(t + (j + 1) * H)[0] - x[0]))
                if not 0 < x[2] < math.pi:
                    return "left_domain", errors, rollouts / (k + 1)
            u_prev = chosen
        return "ok", errors, rollouts / (k + 1)

    counts = {"hold": 0, "sine": 0}
    for case in public_grid():
        start = time.perf_counter()
        status, errors, per_sample = run(case.reference, case.x0)
        if case.kind == "hold":
            tracked = status == "ok" and abs(errors[-1][1]) < 1e-2
            measure = f"final error {abs(errors[-1][1]):.2g}"
        else:
            settled = np.array([e for t, e in errors if t >= 10.0 - 1e-9])
            rms = float(np.sqrt(np.mean(settled ** 2))) if len(settled) else math.nan
            tracked = status == "ok" and rms < 0.05
            measure = f"rms {rms:.3g}"
        counts[case.kind] += tracked
        print(f"{case.kind} {case.label:20s} {status:12s} {measure:18s} tracked {tracked}  "
              f"{per_sample:.1f} rollouts/sample  {time.perf_counter() - start:.1f} s",
              flush=True)
    print(f"holds {counts['hold']}/16, sines {counts['sine']}/9")


if __name__ == "__main__":
    main()
