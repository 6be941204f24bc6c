"""``mavquad sweep``: spec parsing, bad input, a 20-flight sweep on a LocalCluster and on a real Dask cluster.

The sweeps run the real CLI in a subprocess; the external cluster is a real ``dask scheduler`` and
two ``dask worker`` processes on loopback, started here and stopped by PID. Rows are checked
against ``closed_loop.fly`` of the same flight built directly from the public API.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import mavquad
from mavquad.closed_loop import fly
from mavquad.params import ParamsError
from mavquad.sweep.spec import SweepSpec, parse_sample, parse_vary

BIN = Path(sys.executable).parent
# 5 arm lengths x 2 mixers x 2 initial-north draws = 20 short Model 2 flights; small tasks so both workers get some
SWEEP = ["--model", "full", "--duration", "1.5", "--vary", "vehicle.frame.arm_length_m=0.3:1.2:5",
         "--vary", "controller.mixer=exact,matlab_cm4", "--sample", "init.north_m=-0.3:0.3", "--samples", "2",
         "--seed", "7", "--task-s", "0.004", "--quiet"]
TIMEOUT_S = 120


def sweep(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavquad", "sweep", *map(str, args)], capture_output=True,
                          text=True, timeout=TIMEOUT_S)


def flown(proc: subprocess.CompletedProcess[str]) -> tuple[int, int]:
    """(flights flown by this run, flights taken from the journal), from the CLI's report line."""
    m = re.search(r"flew (\d+) flights \((\d+) from the journal\)", proc.stdout)
    assert m, proc.stdout + proc.stderr
    return int(m.group(1)), int(m.group(2))


def table(out: Path) -> dict[str, list[object]]:
    return pq.read_table(out / "results.parquet").to_pydict()


def same(a: object, b: object) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


# --- spec ---------------------------------------------------------------------------------------------------------

def test_grid_sizes_and_linspace() -> None:
    arm = parse_vary("vehicle.frame.arm_length_m=0.2:1.5:14")
    assert len(arm.values) == 14 and arm.values[0] == 0.2 and arm.values[-1] == 1.5 and 0.3 in arm.values
    rate = parse_vary("controller.rate_hz=100,250,500,0")
    mixer = parse_vary("controller.mixer=exact,matlab_cm4")
    spec = SweepSpec((arm, rate, mixer))
    rows = spec.rows()
    assert len(spec) == len(rows) == 14 * 4 * 2
    assert rows[0] == ({"vehicle.frame.arm_length_m": 0.2, "controller.rate_hz": 100.0, "controller.mixer": "exact"},
                       -1)
    assert rows[1][0]["controller.mixer"] == "matlab_cm4"  # the last key varies fastest
    assert len({tuple(r.values()) for r, _ in rows}) == len(rows)


def test_sampling_is_seeded_and_crossed_with_the_grid() -> None:
    samples = (parse_sample("vehicle.mass_kg=normal:4:0.4"), parse_sample("init.north_m=-0.5:0.5"))
    a = SweepSpec((parse_vary("controller.rate_hz=0,500"),), samples, 50, seed=3)
    b = SweepSpec((parse_vary("controller.rate_hz=0,500"),), samples, 50, seed=3)
    c = SweepSpec((parse_vary("controller.rate_hz=0,500"),), samples, 50, seed=4)
    assert len(a) == 100 and a.rows() == b.rows() and a.rows() != c.rows()
    rows = a.rows()
    assert [j for _, j in rows] == list(range(50)) * 2
    assert [r["vehicle.mass_kg"] for r, _ in rows[:50]] == [r["vehicle.mass_kg"] for r, _ in rows[50:]]
    mass = np.array([r["vehicle.mass_kg"] for r, _ in rows[:50]])
    north = np.array([r["init.north_m"] for r, _ in rows[:50]])
    assert 3.6 < mass.mean() < 4.4 and 0.2 < mass.std() < 0.6
    assert np.all((north >= -0.5) & (north < 0.5))


@pytest.mark.parametrize("bad", ["vehicle.nope=1", "vehicle.mass_kg=a,b", "vehicle.mass_kg=1:2:x",
                                 "controller.mixer=fancy", "vehicle.mass_kg=1,1", "model.flapping=yes"])
def test_parse_errors_name_the_key(bad: str) -> None:
    with pytest.raises(ParamsError, match=re.escape(bad.split("=")[0])):
        parse_vary(bad)


@pytest.mark.parametrize(("args", "needle"), [
    (["--vary", "vehicle.frame.arm_lenght_m=0.3,1"], "vehicle.frame.arm_lenght_m"),
    (["--vary", "vehicle.mass_kg=-1,4"], "vehicle.mass_kg: must be positive"),
    (["--vary", "vehicle.mass_kg=1:3:zero"], "vehicle.mass_kg"),
    (["--sample", "vehicle.mass_kg=normal:4:0"], "SD > 0"),
    (["--sample", "controller.mixer=0:1"], "controller.mixer"),
    (["--samples", "10"], "--samples"),
    (["--vary", "controller.paper_pd.kp_att=50,100"], "controller.paper_pd.kp_att"),  # the cascade has no such gain
    (["--vary", "sim.dt_s=0"], "sim.dt_s"),
    (["--vary", "controller.rate_hz=-5"], "controller.rate_hz"),
    (["--model", "fast"], "--model"),
])
def test_bad_input_is_one_line_exit_2(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = sweep(*args, "--out", tmp_path / "out", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()  # refused before anything was flown or written


def test_list_keys() -> None:
    proc = sweep("--list-keys", "--model", "simple")
    assert proc.returncode == 0, proc.stderr
    lines = {line.split()[0]: line for line in proc.stdout.splitlines()}
    for name in ("vehicle.frame.arm_length_m", "vehicle.mass_kg", "vehicle.inertia_scale", "controller.rate_hz",
                 "controller.mixer", "controller.cascade.p_att", "controller.paper_pd.kp_att", "sim.dt_s",
                 "reference.profile", "init.north_m", "init.east_m", "init.down_m"):
        assert name in lines
    assert lines["vehicle.frame.arm_length_m"].split()[1:3] == ["m", "0.315"]
    assert lines["controller.paper_pd.kp_att"].split()[1:3] == ["1/s^2", "100.0"]  # Model 1's paper PD


# --- sweeps on Dask --------------------------------------------------------------------------------------------------

def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "out"
    proc = sweep(*SWEEP, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert flown(proc) == (20, 0)
    return out


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real ``dask scheduler`` and two single-threaded ``dask worker`` processes on loopback."""
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    procs = [subprocess.Popen([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=(logs / "scheduler").open("w"))]
    procs += [subprocess.Popen([BIN / "dask", "worker", address, "--nthreads", "1", "--nworkers", "1",
                                "--host", "127.0.0.1", "--no-dashboard", "--no-nanny", "--name", f"w{i}"],
                               stdout=subprocess.DEVNULL, stderr=(logs / f"worker{i}").open("w")) for i in range(2)]
    try:
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_local_cluster_outputs(local_run: Path) -> None:
    t = table(local_run)
    assert len(t["flight"]) == 20 and t["flight"] == list(range(20))
    assert set(t) >= {"vehicle.frame.arm_length_m", "controller.mixer", "init.north_m", "sample", "seed", "outcome",
                      "end_time_s", "rms_error_m", "max_error_m", "final_error_m", "final_heading_error_deg",
                      "max_tilt_deg", "saturated_s"}
    assert set(t["seed"]) == {7} and t["sample"] == [0, 1] * 10
    assert set(t["outcome"]) <= {"completed", "mission lost", "ground impact", "loss of control", "diverged"}
    # the toolbox's CM4 ignores the arm length and loses the 1.2 m vehicle; the exact mixer flies every arm
    rows = list(zip(t["vehicle.frame.arm_length_m"], t["controller.mixer"], t["outcome"], strict=True))
    assert all(o == "completed" for a, m, o in rows if m == "exact")
    assert all(o == "loss of control" for a, m, o in rows if m == "matlab_cm4" and a == 1.2)
    csv_lines = (local_run / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 21 and "outcome" in csv_lines[0]
    summary = (local_run / "summary.md").read_text()
    assert "Failure rate" in summary and "Wilson" in summary
    for png in ("sweep_outcome_map.png", "sweep_rms_map.png", "sweep_monte_carlo.png"):
        assert (local_run / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rows_equal_fly(local_run: Path) -> None:
    """A sweep row is closed_loop.fly of the same flight, built here from the public API."""
    t = table(local_run)
    names = ("end_time_s", "rms_error_m", "max_error_m", "final_error_m", "final_heading_error_deg", "max_tilt_deg",
             "saturated_s")
    for i in (0, 7, 19):
        vehicle = mavquad.load_vehicle("paper_l1")
        vehicle = dataclasses.replace(vehicle, frame=dataclasses.replace(
            vehicle.frame, layout="plus", arm_length_m=t["vehicle.frame.arm_length_m"][i]))
        cparams = dataclasses.replace(mavquad.load_controller("sl_quadrotor_cascade"), mixer=t["controller.mixer"][i])
        reference = mavquad.paper_reference()
        start = reference(0.0)
        x0 = mavquad.hover_state((start.pos_ned[0] + t["init.north_m"][i], *start.pos_ned[1:]), start.yaw_rad)
        s = fly(mavquad.build_model("full", vehicle), mavquad.build_controller(cparams, vehicle), reference, x0, 1.5)
        assert (s.outcome.value == "completed") == (t["outcome"][i] in ("completed", "mission lost"))
        for name in names:
            assert same(getattr(s, name), t[name][i]), (i, name)


def test_external_cluster_gives_identical_results(local_run: Path, dask_cluster: str, tmp_path: Path) -> None:
    proc = sweep(*SWEEP, "--out", tmp_path / "out", "--scheduler", dask_cluster)
    assert proc.returncode == 0, proc.stderr
    assert flown(proc) == (20, 0)
    a, b = table(local_run), table(tmp_path / "out")
    assert a.keys() == b.keys()
    for name in a:
        assert all(same(x, y) for x, y in zip(a[name], b[name], strict=True)), name


def test_resume_flies_only_the_missing_rows(local_run: Path, dask_cluster: str, tmp_path: Path) -> None:
    """A journal cut after 7 flights (and a torn line) resumes to the same results, flying only 13."""
    out = tmp_path / "out"
    shutil.copytree(local_run, out)
    for name in ("results.parquet", "results.csv"):
        os.remove(out / name)
    lines = (out / "journal.csv").read_text().splitlines(keepends=True)
    (out / "journal.csv").write_text("".join(lines[:8]) + lines[8][:15])
    proc = sweep(*SWEEP, "--out", out, "--scheduler", dask_cluster, "--resume")
    assert proc.returncode == 0, proc.stderr
    assert flown(proc) == (13, 7)
    assert len((out / "journal.csv").read_text().splitlines()) == 1 + 20  # nothing flown twice
    a, b = table(local_run), table(out)
    for name in a:
        assert all(same(x, y) for x, y in zip(a[name], b[name], strict=True)), name
    again = sweep(*SWEEP, "--out", out, "--scheduler", dask_cluster, "--resume")
    assert again.returncode == 0 and flown(again) == (0, 20)
    other_seed = [("8" if flag == "--seed" else a) for flag, a in zip(["", *SWEEP], SWEEP, strict=False)]
    changed = sweep(*other_seed, "--out", out, "--resume")
    assert changed.returncode == 2 and "different sweep" in changed.stderr


def test_interrupted_sweep_keeps_finished_chunks(tmp_path: Path) -> None:
    """SIGINT in mid-sweep: the command exits, the journal holds whole finished flights, --resume completes it."""
    out = tmp_path / "out"
    args = ["--model", "simple", "--duration", "4", "--vary", "controller.paper_pd.kp_att=50:150:60", "--task-s",
            "0.02", "--quiet", "--no-figures", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "mavquad", "sweep", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    journal = out / "journal.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) > 1:
            break
        time.sleep(0.05)
    proc.send_signal(2)
    proc.communicate(timeout=60)
    kept = len(journal.read_text().splitlines()) - 1
    assert kept > 0
    done = sweep(*args, "--resume")
    assert done.returncode == 0, done.stderr
    assert flown(done) == (60 - kept, kept)
    assert len(table(out)["flight"]) == 60
