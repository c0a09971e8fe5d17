"""The whole-process baseline of a large sweep, written by hand: the seed's pendulum
loop over random y0 (``baseline_kernel.run_with_metrics``, a parallel numba kernel
measuring what a flatinput sweep measures), the tracked verdict, and the same
columns written with pyarrow.  Independent of flatinput.

    python baseline_sweep.py SCENARIOS OUT.csv|OUT.parquet
"""

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv
import pyarrow.parquet

import baseline_kernel

STATUS = np.array(["ok", "left_domain", "singular", "diverged"], dtype=object)


def main(scenarios: int, out: Path) -> None:
    t_final = 20.0
    # the draws of flatinput's sweep --random y0=-1:1 --seed 0
    y0 = np.random.default_rng(0).uniform(-1.0, 1.0, size=(scenarios, 1))[:, 0]
    raw = baseline_kernel.run_with_metrics(y0, 0.0, t_final, 0.1, 0.01, 2.0, 6.0, 4.0,
                                           t_final / 2, 1e6)
    status = STATUS[raw[:, 0].astype(int)]
    rms_settled = raw[:, 6]
    with np.errstate(invalid="ignore"):
        tracked = (status == "ok") & np.isfinite(rms_settled) & (rms_settled <= 1e-3)
    columns = {"scenario": np.arange(scenarios), "y0": y0, "status": status,
               "status_time": raw[:, 1], "tracked": tracked}
    columns.update({name: raw[:, 2 + i] for i, name in enumerate(baseline_kernel.METRICS[:9])})
    columns["time_in_domain"] = raw[:, 11]
    columns["degraded_steps"] = np.zeros(scenarios)
    columns["duration"] = raw[:, 12]
    columns["reference_range"] = np.zeros(scenarios)
    table = pa.table(columns)
    if out.suffix == ".csv":
        pyarrow.csv.write_csv(table, out)
    else:
        pyarrow.parquet.write_table(table, out)


if __name__ == "__main__":
    main(int(sys.argv[1]), Path(sys.argv[2]))
