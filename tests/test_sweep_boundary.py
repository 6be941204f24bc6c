"""``mavquad sweep --boundary``: the linear prediction against the flown outcomes on a small arm x rate grid.

Runs the real CLI (embedded LocalCluster) on 6 arm lengths x 3 controller rates x 2 mixers of the
paper's Model 2 mission (toolbox cascade), then checks the ``linear_stable`` column against what the
flights did. Band: a cell may disagree only if its spectral radius is within ``BAND`` of 1, i.e.
the linear mode is mildly unstable (or barely stable) and the mixer's clip can hold it to a limit
cycle that still flies the mission (docs/sweeps.md).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

ARMS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
RATES = (250.0, 500.0, 1000.0)
BAND = 0.5  # |z| in (1 - BAND, 1 + BAND): near the boundary
TIMEOUT_S = 120


def test_predicted_unstable_cells_are_the_failed_flights(tmp_path: Path) -> None:
    out = tmp_path / "b"
    proc = subprocess.run(
        [sys.executable, "-m", "mavquad", "sweep", "--model", "full",
         "--vary", "vehicle.frame.arm_length_m=" + ",".join(map(str, ARMS)),
         "--vary", "controller.rate_hz=" + ",".join(map(str, RATES)),
         "--vary", "controller.mixer=matlab_cm4,exact", "--boundary", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    assert (out / "sweep_outcome_map.png").stat().st_size > 0
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == len(ARMS) * len(RATES) * 2
    cm4 = [r for r in rows if r["controller.mixer"] == "matlab_cm4"]

    # the paper's l2-like point: CM4 at 1 kHz with a 1 m arm, lambda T = -4, z = -3 (docs/stability.md)
    paper = next(r for r in cm4 if r["vehicle.frame.arm_length_m"] == 1.0 and r["controller.rate_hz"] == 1000.0)
    assert paper["linear_stable"] is False and abs(paper["linear_radius"] - 3.0) < 0.01

    # both verdicts occur, and real crashes among the predicted-unstable flights
    assert {r["linear_stable"] for r in cm4} == {True, False}
    assert any(r["outcome"] == "loss of control" for r in cm4 if not r["linear_stable"])
    near = [r for r in cm4 if abs(r["linear_radius"] - 1.0) < BAND]
    assert len(near) <= len(cm4) // 4
    for r in cm4:
        failed = r["outcome"] != "completed"
        assert failed == (not r["linear_stable"]) or r in near, r

    # CM4: the boundary moves to longer arms as the rate rises (the stable arms at each rate are a prefix)
    stable_arms = {rate: [r["vehicle.frame.arm_length_m"] for r in cm4 if r["controller.rate_hz"] == rate
                          and r["linear_stable"]] for rate in RATES}
    for rate, arms in stable_arms.items():
        assert arms == list(ARMS[:len(arms)]), (rate, arms)
    assert len(stable_arms[250.0]) <= len(stable_arms[500.0]) <= len(stable_arms[1000.0])
    assert len(stable_arms[1000.0]) > len(stable_arms[250.0])

    # the exact mixer: no boundary in arm length at any rate
    exact = [r for r in rows if r["controller.mixer"] == "exact"]
    for rate in RATES:
        assert len({r["linear_stable"] for r in exact if r["controller.rate_hz"] == rate}) == 1, rate
