"""Benchmark: wall time of N paper missions with Model 2 through ``mavquad sweep``'s default LocalCluster.

Run by hand, once, never in CI (the machine is shared; quote one run):

    python benchmarks/bench_sweep.py             # 10 000 missions (issue 10's target: < 120 s on 2 cores)
    python benchmarks/bench_sweep.py --n 1000    # a tenth, and the extrapolation to 10 000

The flights are the paper's 20 s mission at 1 kHz with the toolbox's sl_quadrotor cascade and
Control Mixer 4 (arm l1), from start points scattered uniformly by ±0.5 m on each axis (so that no
two flights are the same). The time is the whole command as a user runs it, in a subprocess:
import, building and packing every flight, starting the LocalCluster (one single-threaded worker
process per core), flying, the journal, results.parquet/csv and summary.md (no figures).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000, help="missions (default 10 000)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "mavquad", "sweep", "--model", "full", "--samples", str(args.n), "--seed", "0",
               *(f"--sample=init.{axis}_m=-0.5:0.5" for axis in ("north", "east", "down")), "--no-figures",
               "--quiet", "--out", out]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - start
    load = os.getloadavg()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average (1 min) at the end "
          f"{load[0]:.2f}")
    print(proc.stdout.strip().splitlines()[0])
    print(f"{args.n} Model 2 paper missions through the default LocalCluster: {wall:.1f} s wall "
          f"({wall / args.n * 1e3:.2f} ms a mission, {args.n * 20 / wall:.0f} simulated s per s)")
    if args.n != 10_000:
        print(f"extrapolated to 10 000 missions: {wall / args.n * 10_000:.0f} s (the fixed start-up cost included "
              "once per run, so this overestimates slightly)")


if __name__ == "__main__":
    main()
