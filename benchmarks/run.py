"""flatinput benchmarks: ratios against baselines measured side by side in one run.

Usage: python benchmarks/run.py [--quick] [--out benchmarks/out]
Prints medians and ratios, writes results.json and scaling.png.  Not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import flatinput as fi
from flatinput import sweep

sys.path.insert(0, str(Path(__file__).parent))


def timed(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        value = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), value


def side_by_side(functions: dict, repeats: int) -> dict:
    """Median seconds of each function, the repeats interleaved so that drift in the
    machine's speed affects every function alike."""
    times = {name: [] for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            start = time.perf_counter()
            function()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def bench_sweep(d, scenarios, repeats, t_final=20.0, detail=True):
    """Whole sweep() calls against the hand-written kernels, as ratios.

    ``ratio``: the default sweep (all twelve metrics at every integrator step)
    against ``baseline_kernel.run`` (status, time and final error only);
    ``same_outputs``: the sweep asked for the baseline's outputs
    (``metrics=["final_error"]``) against the same kernel; ``all_metrics``: the
    default sweep against ``baseline_kernel.run_with_metrics``, which measures
    what the sweep measures.
    """
    import baseline_kernel

    y0s = np.random.default_rng(0).uniform(-1, 1, scenarios)
    kwargs = dict(random={"y0": (-1, 1)}, samples=scenarios, seed=0, t_final=t_final,
                  gains=[2, 6, 4], compensator="paper", controller="feedback",
                  chunk_size=scenarios, progress=False)
    seed_loop = (0.0, t_final, 0.1, 0.01, 2.0, 6.0, 4.0)
    first = time.perf_counter()
    table = sweep(d, "0", ["y0", "0", "pi/2"], **kwargs)        # compiles or loads the cache
    first = time.perf_counter() - first
    raw = baseline_kernel.run(y0s, *seed_loop)
    functions = {"flatinput": lambda: sweep(d, "0", ["y0", "0", "pi/2"], **kwargs),
                 "handwritten": lambda: baseline_kernel.run(y0s, *seed_loop)}
    if detail:
        full = baseline_kernel.run_with_metrics(y0s, *seed_loop, t_final / 2, 1e6)
        functions["flatinput_final_error_only"] = lambda: sweep(
            d, "0", ["y0", "0", "pi/2"], metrics=["final_error"], **kwargs)
        functions["handwritten_all_metrics"] = lambda: baseline_kernel.run_with_metrics(
            y0s, *seed_loop, t_final / 2, 1e6)
        functions["flatinput_final_error_only"]()
    seconds = side_by_side(functions, repeats)
    ok = raw[:, 0] == 0
    out = {"scenarios": scenarios, "flatinput_s": seconds["flatinput"],
           "handwritten_numba_s": seconds["handwritten"],
           "ratio": seconds["flatinput"] / seconds["handwritten"], "first_call_s": first,
           "final_error_max_diff": float(np.max(np.abs(table["final_error"] - raw[:, 2])[ok])),
           "same_ok_statuses": bool(np.all((table["status"] == "ok") == ok))}
    if detail:
        both = ok & (full[:, 0] == 0)
        worst = max(float(np.max(np.abs(full[both, 2 + i] - table[name][both])
                                 / np.maximum(np.abs(table[name][both]), 1e-12)))
                    for i, name in enumerate(baseline_kernel.METRICS))
        out["same_outputs"] = {
            "flatinput_s": seconds["flatinput_final_error_only"],
            "ratio": seconds["flatinput_final_error_only"] / seconds["handwritten"]}
        out["all_metrics"] = {
            "handwritten_numba_s": seconds["handwritten_all_metrics"],
            "ratio": seconds["flatinput"] / seconds["handwritten_all_metrics"],
            "ok_runs_compared": int(both.sum()), "metrics_max_rel_diff_on_ok_runs": worst}
    return out


def bench_single(d, repeats):
    from plain_loop import plain_loop

    def run(engine):
        return fi.simulate(d, "0.25", [0.2, 0, math.pi / 2], 20.0, gains=[2, 6, 4],
                           controller="feedback", engine=engine)

    run("numba")                                   # compile or load the cached kernel
    compiled, _ = timed(lambda: run("numba"), repeats)
    run("python")
    reference, _ = timed(lambda: run("python"), repeats)
    plain, _ = timed(lambda: plain_loop(0.2, 0.25), repeats)
    out = {"simulate_numba_s": compiled, "simulate_python_s": reference,
           "plain_python_s": plain}
    try:
        import control
        plant = control.nlsys(lambda t, x, u, p: [x[1], -math.cos(x[2]) + x[0] * u[0] ** 2, u[0]],
                              None, inputs=1, states=3)
        times = np.arange(0, 20.0 + 1e-9, 0.01)
        inputs = 0.05 * np.sin(times)
        control.input_output_response(plant, times, inputs, [0.2, 0, math.pi / 2])
        out["python_control_open_loop_s"], _ = timed(
            lambda: control.input_output_response(plant, times, inputs, [0.2, 0, math.pi / 2]),
            repeats)
    except ImportError:
        out["python_control_open_loop_s"] = None
    return out


def bench_design(repeats):
    from flatinput.laws.compensators import make_compensator
    from flatinput.symbolic.kernels import NumericModel

    def with_kernels(system):
        d = fi.design(system)
        model = NumericModel(d)
        make_compensator("exact", model, 0.1)

    out = {}
    for name in fi.list_models():
        system = fi.load_model(name)
        out[name] = {"design_s": timed(lambda: fi.design(system), repeats)[0],
                     "design_and_kernels_s": timed(lambda: with_kernels(system), 1)[0],
                     "design_and_json_s": timed(lambda: fi.design(system).to_dict(), 1)[0]}
    return out


def bench_scaling(d, counts, finals, repeats):
    """Sweep seconds against scenarios (t_final = 20 s) and against t_final (2000
    scenarios), every size timed in each repeat (interleaved, medians)."""
    def call(scenarios, t_final):
        return lambda: sweep(d, "0", ["y0", "0", "pi/2"], random={"y0": (-1, 1)},
                             samples=scenarios, seed=0, t_final=t_final, gains=[2, 6, 4],
                             compensator="paper", controller="feedback",
                             chunk_size=scenarios, progress=False)

    functions = {("n", c): call(c, 20.0) for c in counts}
    functions.update({("t", t): call(2000, t) for t in finals})
    for function in functions.values():
        function()                                             # compile or load the cache
    seconds = side_by_side(functions, repeats)
    return [seconds["n", c] for c in counts], [seconds["t", t] for t in finals]


def bench_lookahead_map(d, repeats, side=20):
    """A side x side pendulum hold map with the lookahead compensator: the compiled
    kernel against the Python engine on two processes (the same step program, run
    as Python per scenario; the same table)."""
    options = dict(grid={"c": (-0.9, 0.9, side), "y0": (-0.9, 0.9, side)}, gains=[2, 6, 4],
                   compensator="lookahead", controller="feedback", progress=False)
    jobs = {"numba": 1, "python": 2}
    tables = {e: sweep(d, "c", ["y0", "0", "pi/2"], engine=e, jobs=jobs[e], **options)
              for e in jobs}
    seconds = side_by_side({e: (lambda e=e: sweep(d, "c", ["y0", "0", "pi/2"], engine=e,
                                                  jobs=jobs[e], **options))
                            for e in tables}, repeats)
    return {"scenarios": side * side, "numba_s": seconds["numba"],
            "python_s": seconds["python"], "ratio": seconds["python"] / seconds["numba"],
            "same_status": bool(np.all(tables["numba"]["status"] == tables["python"]["status"])),
            "max_final_error_difference": float(np.nanmax(np.abs(
                tables["numba"]["final_error"] - tables["python"]["final_error"])))}


def bench_cold_compile(scenarios=1000):
    """Seconds of the first sweep call in a fresh process with an empty kernel cache
    (the kernel is generated and compiled by numba), and of a second fresh process
    that finds it in the cache."""
    import os
    import subprocess
    import tempfile

    code = ("import time, flatinput as fi; from flatinput import sweep; "
            "d = fi.design(fi.load_model('pendulum')); t = time.perf_counter(); "
            f"sweep(d, '0', ['y0', '0', 'pi/2'], random={{'y0': (-1, 1)}}, samples={scenarios}, "
            "seed=0, gains=[2, 6, 4], compensator='paper', controller='feedback', "
            "progress=False); "
            "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "FLATINPUT_CACHE": cache}
        runs = [float(subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                     capture_output=True, text=True).stdout.split()[-1])
                for _ in range(2)]
    return {"empty_cache_s": runs[0], "warm_cache_s": runs[1]}


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer scenarios and repeats")
    parser.add_argument("--out", default=str(Path(__file__).parent / "out"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    repeats = 1 if args.quick else 7
    d = fi.design(fi.load_model("pendulum"))
    results = {"sweep_10000": bench_sweep(d, 1000 if args.quick else 10_000, repeats)}
    print("sweep:", json.dumps(results["sweep_10000"]))
    results["lookahead_map"] = bench_lookahead_map(d, 1 if args.quick else 3)
    print("lookahead map:", json.dumps(results["lookahead_map"]))
    results["first_call"] = bench_cold_compile()
    print("first call:", json.dumps(results["first_call"]))
    results["single_run"] = bench_single(d, 5 if args.quick else 20)
    print("single run:", json.dumps(results["single_run"]))
    results["design"] = bench_design(1 if args.quick else 3)
    print("design:", json.dumps(results["design"]))
    counts = [500, 1000, 2000] if args.quick else [1000, 2500, 5000, 10000]
    finals = [5.0, 10.0] if args.quick else [5.0, 10.0, 20.0, 40.0]
    by_count, by_time = bench_scaling(d, counts, finals, repeats)
    results["scaling"] = {"scenarios": counts, "seconds_by_scenarios": by_count,
                          "t_final": finals, "seconds_by_t_final": by_time}
    print("scaling:", json.dumps(results["scaling"]))
    (out / "results.json").write_text(json.dumps(results, indent=2))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    axes[0].plot(counts, by_count, "o-")
    axes[0].set_xlabel("scenarios (t_final = 20 s)")
    axes[0].set_ylabel("sweep seconds")
    axes[1].plot(finals, by_time, "o-")
    axes[1].set_xlabel("t_final (2000 scenarios)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.set_xlim(left=0)
    fig.suptitle("flatinput pendulum sweep (numba kernel), 2 cores")
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=100)
    print(f"wrote {out / 'results.json'} and {out / 'scaling.png'}")


if __name__ == "__main__":
    main()
