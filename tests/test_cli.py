"""``mavquad sim`` as a process: bad flags and files in one line, tlog, parameter files, clean stop."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavquad.mavlink.link import mavlink2 as m

from .harness import ROOT, command, connect, gcs, vehicle_process

pytestmark = pytest.mark.timeout(60)


def _sim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavquad", "sim", *args], capture_output=True, text=True,
                          timeout=30, cwd=ROOT)


@pytest.mark.parametrize("args,fragment", [
    (["--speedup", "0"], "--speedup: must be positive"),
    (["--speedup", "fast"], "--speedup: expected a number"),
    (["--out", "localhost"], "--out: expected HOST:PORT"),
    (["--home", "91,0,0"], "--home: home out of range"),
    (["--sysid", "245"], "--sysid: sysid must be 1..254 and not 245"),
    (["--model", "medium"], "--model: invalid choice"),
    (["--params", "/no/such/file.toml"], "no such file"),
    (["--no-such-flag"], "unrecognized arguments"),
])
def test_bad_flags_one_line_exit_2(args, fragment):
    r = _sim(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr


def test_bad_param_file_names_the_line(tmp_path: Path):
    f = tmp_path / "bad.parm"
    f.write_text("# tunables\nMIS_TAKEOFF_ALT 3.0\nRTL_RETURN_ALT 9999\n")
    r = _sim("--param-file", str(f), "--duration", "1")
    assert r.returncode == 2
    assert r.stderr.strip() == f"mavquad: {f}:3: RTL_RETURN_ALT: 9999.0 outside [0.0, 200.0]"


def test_port_in_use_is_one_line():
    with vehicle_process() as (_, port, _):
        r = _sim("--port", str(port), "--duration", "1")
    assert r.returncode == 2 and r.stderr.strip().startswith(f"mavquad sim: cannot use UDP 127.0.0.1:{port}")


def test_tlog_records_both_directions_and_mavlogdump_reads_it(tmp_path: Path):
    tlog = tmp_path / "flight.tlog"
    with vehicle_process("--tlog", str(tlog)) as (_, _, port):
        conn = gcs(port)
        connect(conn)
        assert command(conn, 31337) == m.MAV_RESULT_UNSUPPORTED
        conn.close()
    log = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_LONG", "COMMAND_ACK"} <= kinds
    dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "COMMAND_LONG", str(tlog)],
                          capture_output=True, text=True, timeout=30)
    assert dump.returncode == 0 and "COMMAND_LONG" in dump.stdout and "31337" in dump.stdout


def test_param_file_loaded_at_start_and_saved_on_storage_command(tmp_path: Path):
    start, saved = tmp_path / "start.parm", tmp_path / "saved.parm"
    start.write_text("MIS_TAKEOFF_ALT 7.5\nSIM_MODEL 1\n")
    with vehicle_process("--param-file", str(start), "--save-params", str(saved)) as (_, _, port):
        conn = gcs(port)
        connect(conn)
        conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
        assert conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5).param_value == 7.5
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 25.0, m.MAV_PARAM_TYPE_REAL32)
        conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert command(conn, m.MAV_CMD_PREFLIGHT_STORAGE, 1) == m.MAV_RESULT_ACCEPTED
        conn.close()
    text = saved.read_text()
    assert "MIS_TAKEOFF_ALT  7.5" in text and "RTL_RETURN_ALT   25.0" in text and "SIM_MODEL        1" in text


def test_sigterm_stops_cleanly_with_stats():
    with vehicle_process() as (proc, _, _):
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
        proc.drain.join(timeout=5)
    assert proc.returncode == 0 and "stopped at t =" in "".join(proc.output)


def test_demo_with_a_bad_vehicle_file_is_one_line(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nname = 1\n")
    r = subprocess.run([sys.executable, "-m", "mavquad", "demo", "--params", str(bad), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"mavquad: {bad}: vehicle.name: expected a string, got 1"]
