"""Large sweeps, whole process: ``flatinput sweep`` against a hand-written kernel that
does the same work and writes the same columns with pyarrow, in the same run.

    python benchmarks/sweep_scale.py [--quick]

For CSV and Parquet: 10^5 pendulum scenarios (seed settings, ``paper``,
``--gains 2,6,4``, y* = 0, y0 ~ U[-1, 1]), both commands run as fresh
processes, interleaved, after one warm-up each (kernels compiled and cached);
the ratio of median wall times and the range of the per-repeat ratios.  Then
the 10^6-scenario run's wall time and peak memory beside the 10^5 one's, and a
Dask run on a two-process local cluster against the local run.  Writes
``out/sweep_scale.json`` (``--quick``: 2x10^4 scenarios, three repeats, written to
``out/sweep_scale_quick.json``, so that the full run's record stays).
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def timed_process(command, env) -> tuple[float, int]:
    """Wall seconds and peak resident memory (bytes) of one child process."""
    start = time.perf_counter()
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    seconds = time.perf_counter() - start
    error = process.stderr.read().decode()
    process.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{command[:4]} failed: {error}")
    return seconds, usage.ru_maxrss * 1024


def flatinput_command(scenarios, out):
    return [sys.executable, "-m", "flatinput", "sweep", "pendulum", "--reference", "0",
            "--x0", "y0,0,pi/2", "--random", "y0=-1:1", "--samples", str(scenarios),
            "--gains", "2,6,4", "--compensator", "paper", "--controller", "feedback",
            "--no-progress", "--out", str(out)]


def baseline_command(scenarios, out):
    return [sys.executable, str(HERE / "baseline_sweep.py"), str(scenarios), str(out)]


def same_table(ours: Path, theirs: Path) -> dict:
    """How far the two files agree: statuses, and the metrics of runs both call ok."""
    import pyarrow.csv
    import pyarrow.parquet
    read = pyarrow.csv.read_csv if ours.suffix == ".csv" else pyarrow.parquet.read_table
    a, b = read(ours), read(theirs)
    status_a = np.asarray(a["status"].to_pylist(), dtype=object)
    status_b = np.asarray(b["status"].to_pylist(), dtype=object)
    ok = (status_a == "ok") & (status_b == "ok")
    worst = 0.0
    for name in ("final_error", "max_error", "rms_error", "max_abs_u", "min_abs_det_q"):
        x = np.asarray(a[name].to_pylist(), float)[ok]
        y = np.asarray(b[name].to_pylist(), float)[ok]
        worst = max(worst, float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-12))))
    return {"columns_equal": a.column_names == b.column_names,
            "same_ok_statuses": bool(np.array_equal(status_a == "ok", status_b == "ok")),
            "same_status_fraction": float(np.mean(status_a == status_b)),
            "ok_runs": int(ok.sum()), "metrics_max_rel_diff_on_ok_runs": worst}


def compare_formats(scenarios, repeats, folder, env) -> dict:
    out = {}
    for suffix in (".csv", ".parquet"):
        ours, theirs = folder / f"flatinput{suffix}", folder / f"baseline{suffix}"
        timed_process(flatinput_command(scenarios, ours), env)      # warm-up: caches
        timed_process(baseline_command(scenarios, theirs), env)
        mine, base = [], []
        for _ in range(repeats):
            mine.append(timed_process(flatinput_command(scenarios, ours), env)[0])
            base.append(timed_process(baseline_command(scenarios, theirs), env)[0])
        ratios = [m / b for m, b in zip(mine, base)]
        out[suffix[1:]] = {
            "flatinput_s": statistics.median(mine), "handwritten_s": statistics.median(base),
            "ratio": statistics.median(mine) / statistics.median(base),
            "ratio_range": [min(ratios), max(ratios)], "repeats": repeats,
            "agreement": same_table(ours, theirs)}
    return out


def memory_scaling(counts, folder, env) -> dict:
    rows = {}
    for count in counts:
        seconds, peak = timed_process(flatinput_command(count, folder / "big.parquet"), env)
        base_seconds, base_peak = timed_process(baseline_command(count, folder / "b.parquet"),
                                                env)
        rows[str(count)] = {"flatinput_s": seconds, "flatinput_peak_mb": peak / 2**20,
                            "handwritten_s": base_seconds,
                            "handwritten_peak_mb": base_peak / 2**20}
    return rows


DASK_SNIPPET = """
import json, sys, time
from distributed import Client, LocalCluster
import flatinput as fi
from flatinput import sweep
d = fi.design(fi.load_model("pendulum"))
kw = dict(random={"y0": (-1, 1)}, samples=int(sys.argv[1]), seed=0, gains=[2, 6, 4],
          compensator="paper", controller="feedback", progress=False, keep=False)
out = sys.argv[2]
sweep(d, "0", ["y0", "0", "pi/2"], out=out, **kw)                         # warm-up
with LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster, \\
        Client(cluster) as client:
    sweep(d, "0", ["y0", "0", "pi/2"], out=out, scheduler=client, **kw)  # warm the workers
    local, dask = [], []
    for _ in range(int(sys.argv[3])):
        start = time.perf_counter(); sweep(d, "0", ["y0", "0", "pi/2"], out=out, **kw)
        local.append(time.perf_counter() - start)
        start = time.perf_counter()
        sweep(d, "0", ["y0", "0", "pi/2"], out=out, scheduler=client, **kw)
        dask.append(time.perf_counter() - start)
print(json.dumps({"local_s": sorted(local)[len(local) // 2],
                  "dask_s": sorted(dask)[len(dask) // 2]}))
"""


def dask_against_local(scenarios, repeats, folder, env) -> dict:
    run = subprocess.run([sys.executable, "-c", DASK_SNIPPET, str(scenarios),
                          str(folder / "dask.csv"), str(repeats)], env=env,
                         capture_output=True, text=True, check=True)
    result = json.loads(run.stdout.strip().splitlines()[-1])
    result["ratio"] = result["dask_s"] / result["local_s"]
    return result


def main(argv=None) -> dict:
    quick = "--quick" in (argv or sys.argv[1:])
    scenarios, repeats = (20_000, 3) if quick else (100_000, 5)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        env = dict(os.environ, FLATINPUT_CACHE=str(folder / "cache"),
                   PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
        results = {"scenarios": scenarios, "formats": compare_formats(scenarios, repeats,
                                                                      folder, env)}
        results["memory"] = memory_scaling([scenarios, 10 * scenarios], folder, env)
        results["dask"] = dask_against_local(scenarios, repeats, folder, env)
    (HERE / "out").mkdir(exist_ok=True)
    name = "sweep_scale_quick.json" if quick else "sweep_scale.json"
    (HERE / "out" / name).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
