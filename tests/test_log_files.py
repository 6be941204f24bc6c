"""Flight logs end to end: a flight writes one ULog (read back with pyulog), the log protocol serves it to
pymavlink and MAVSDK byte for byte, and ``--no-log`` / ``SDLOG_MODE -1`` / a bad ``--log-dir`` write nothing."""

from __future__ import annotations

import asyncio
import math
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesError, LogFilesResult
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pyulog import ULog

from mavquad.autopilot.tunables import by_name
from mavquad.mavlink.flight_log import TOPICS, FlightLog
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.params import encode

from .harness import ROOT, InProcessVehicle, command, connect, gcs, vehicle_process, wait_for
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(120)

ARMED = m.MAV_MODE_FLAG_SAFETY_ARMED
OLD_NAME = ("2020-01-02", "03_04_05.ulg")  # 2020-01-02T03:04:05Z
OLD_TIME = 1577934245


class LoggingVehicle(InProcessVehicle):
    """The harness's in-process vehicle, its server writing and serving flight logs in ``log_dir``."""

    def __init__(self, log_dir: Path) -> None:
        super().__init__(log_dir=log_dir)  # paced at 20x
        self.flight_log = next(s for s in self.server.services if isinstance(s, FlightLog))

    def wait_log_closed(self, timeout_s: float = 5.0) -> None:
        end = time.monotonic() + timeout_s
        while self.flight_log.recording:
            assert time.monotonic() < end, "the log was not closed"
            time.sleep(0.01)


def _fly(conn, profile: list[tuple[float, float]] | None = None) -> None:
    """Arm, take off to MIS_TAKEOFF_ALT (2.5 m), land, and wait for the auto-disarm; ``profile`` gets
    (simulated s, relative altitude m) from GLOBAL_POSITION_INT all along."""
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
    landing = False
    end = time.monotonic() + 30
    while time.monotonic() < end:
        msg = conn.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=1)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            if landing and not msg.base_mode & ARMED:
                return
            continue
        if profile is not None:
            profile.append((msg.time_boot_ms / 1000, msg.relative_alt / 1000))
        if not landing and msg.relative_alt > 2400:
            assert command(conn, m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == \
                m.MAV_RESULT_ACCEPTED
            landing = True
    raise AssertionError("the flight did not end in a disarm")


def _logs(root: Path) -> list[Path]:
    for _ in range(100):  # the vehicle may remove an emptied date folder while we list it
        try:
            return sorted(root.glob("*/*.ulg"))
        except FileNotFoundError:
            continue
    raise AssertionError(f"could not list {root}")


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> Path:
    """A log folder holding the log of one real flight."""
    root = tmp_path_factory.mktemp("flown")
    with LoggingVehicle(root) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        _fly(conn)
        v.wait_log_closed()
        conn.close()
    return root


@pytest.fixture
def two_logs(flown: Path, tmp_path: Path) -> tuple[Path, list[Path]]:
    """The flown log plus a copy dated 2020 (so older): ids 0 = the copy, 1 = the flight."""
    root = tmp_path / "logs"
    shutil.copytree(flown, root)
    (new,) = _logs(root)
    old = root / OLD_NAME[0] / OLD_NAME[1]
    old.parent.mkdir()
    shutil.copyfile(new, old)
    with old.open("ab") as f:
        f.write(b"\x00" * 7)  # a different size, to tell them apart
    return root, [old, new]


@pytest.fixture
def served(two_logs):
    root, files = two_logs
    with LoggingVehicle(root) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        yield v, conn, root, files
        conn.close()


def _entries(conn, start: int = 0, end: int = 0xFFFF, timeout_s: float = 3.0) -> list:
    conn.mav.log_request_list_send(1, 1, start, end)
    out = [wait_for(conn, "LOG_ENTRY", timeout_s)]
    while out[-1].num_logs and out[-1].id < out[-1].last_log_num:
        out.append(wait_for(conn, "LOG_ENTRY", timeout_s))
    return out


def _download(conn, log_id: int, size: int, timeout_s: float = 30.0) -> bytes:
    """The whole log, asking for what is still missing until nothing is (as MAVSDK and QGC do)."""
    data, have = bytearray(size), [False] * math.ceil(size / 90)
    end = time.monotonic() + timeout_s
    while not all(have):
        assert time.monotonic() < end, f"download stalled at {sum(have)}/{len(have)} chunks"
        first = have.index(False)
        conn.mav.log_request_data_send(1, 1, log_id, first * 90, 0xFFFFFFFF)
        while (msg := conn.recv_match(type="LOG_DATA", blocking=True, timeout=0.5)) is not None:
            if msg.id != log_id or msg.ofs % 90 or msg.ofs >= size:
                continue
            data[msg.ofs:msg.ofs + msg.count] = bytes(msg.data[:msg.count])
            have[msg.ofs // 90] = True
            if msg.count < 90 or msg.ofs + msg.count == size:
                break
    return bytes(data)


def _no_log_data(conn, seconds: float = 1.0) -> bool:
    return conn.recv_match(type="LOG_DATA", blocking=True, timeout=seconds) is None


# ---------------------------------------------------------------------------------------------- the log
def test_a_flight_writes_one_log_with_its_altitude_profile_and_arming(tmp_path: Path):
    profile: list[tuple[float, float]] = []
    with LoggingVehicle(tmp_path) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        _fly(conn, profile)
        v.wait_log_closed()
        epoch = v.ap.epoch_unix_s
        conn.close()
    (path,) = _logs(tmp_path)
    ulog = ULog(str(path))
    assert not ulog.file_corruption
    assert {d.name for d in ulog.data_list} == {t.name for t in TOPICS}
    for d in ulog.data_list:
        t = d.data["timestamp"].astype(np.int64)
        assert np.all(np.diff(t) > 0) and t[0] >= ulog.start_timestamp, d.name

    status = ulog.get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1  # armed ... disarmed
    assert {17, 4, 18} <= set(status["nav_state"].tolist())  # AUTO_TAKEOFF, AUTO_LOITER, AUTO_LAND
    armed_s = int(status["armed_time"][0]) / 1e6
    assert armed_s * 1e6 <= status["timestamp"][0] and status["takeoff_time"][-1] > status["armed_time"][0]
    assert path.parent.name == time.strftime("%Y-%m-%d", time.gmtime(epoch + armed_s))
    assert path.name == time.strftime("%H_%M_%S.ulg", time.gmtime(epoch + armed_s))

    local = ulog.get_dataset("vehicle_local_position").data
    t_log, z = local["timestamp"] / 1e6, local["z"].astype(float)
    assert abs(z[0]) < 0.05 and abs(z[-1]) < 0.05 and -z.min() == pytest.approx(2.5, abs=0.3)
    inside = [(t, alt) for t, alt in profile if t_log[0] <= t <= t_log[-1]]
    assert len(inside) > 50
    t_tel, alt_tel = np.array(inside).T
    np.testing.assert_allclose(-np.interp(t_tel, t_log, z), alt_tel, atol=0.03)  # the log is the flight
    assert np.all(local["xy_valid"] == 1) and local["ref_lat"][0] == pytest.approx(47.397742)

    texts = [msg.message for msg in ulog.logged_messages]
    assert texts[0] == "Armed" and texts[-1] == "Disarmed"
    assert texts.index("Takeoff to 2.5 m") < texts.index("Landing detected")
    assert ulog.msg_info_dict["sys_name"] == "mavquad" and ulog.msg_info_dict["ver_hw"] == "SITL"
    assert ulog.initial_parameters["MIS_TAKEOFF_ALT"] == 2.5 and ulog.initial_parameters["SDLOG_MODE"] == 0
    assert ulog.initial_parameters["MAV_TYPE"] == 2


def test_sdlog_mode_minus_one_writes_nothing_and_the_list_is_empty(tmp_path: Path):
    with LoggingVehicle(tmp_path) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        conn.mav.param_set_send(1, 1, b"SDLOG_MODE", encode(by_name("SDLOG_MODE"), -1), m.MAV_PARAM_TYPE_INT32)
        wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "SDLOG_MODE")
        assert v.ap.values["SDLOG_MODE"] == -1
        _fly(conn)
        (entry,) = _entries(conn)
        assert (entry.id, entry.num_logs, entry.last_log_num, entry.size) == (0, 0, 0, 0)
        conn.close()
    assert _logs(tmp_path) == []


def test_a_log_that_cannot_be_written_is_reported_and_the_flight_goes_on(tmp_path: Path):
    with LoggingVehicle(tmp_path) as v:
        now = v.ap.epoch_unix_s + v.ap.t_s
        for day in (now, now + 86400):  # a file where the date folder has to go
            (tmp_path / time.strftime("%Y-%m-%d", time.gmtime(day))).write_text("in the way")
        conn = gcs(v.gcs_port)
        connect(conn)
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        text = wait_for(conn, "STATUSTEXT", cond=lambda s: s.text.startswith("Logging failed"))
        assert text.severity == m.MAV_SEVERITY_WARNING
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 0) == m.MAV_RESULT_ACCEPTED
        _fly(conn)  # the next flight tries again, fails again, and flies all the same
        assert not v.flight_log.recording
        conn.close()
    assert _logs(tmp_path) == []


def test_a_log_open_when_the_process_stops_is_closed_complete(tmp_path: Path):
    with vehicle_process("--log-dir", str(tmp_path), speedup=5) as (proc, _, port):
        conn = gcs(port)
        connect(conn)
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
        wait_for(conn, "GLOBAL_POSITION_INT", 10, lambda g: g.relative_alt > 2000)
        proc.send_signal(signal.SIGTERM)  # in the air, armed
        assert proc.wait(timeout=10) == 0
        conn.close()
    (path,) = _logs(tmp_path)
    ulog = ULog(str(path))
    assert not ulog.file_corruption
    assert ulog.get_dataset("vehicle_local_position").data["z"].min() < -1.5  # logged at 10 Hz up to the end
    assert [msg.message for msg in ulog.logged_messages][:2] == ["Armed", "Takeoff to 2.5 m"]


# ---------------------------------------------------------------------------------------------- the protocol
def test_list_is_oldest_first_with_sizes_times_and_clamped_ranges(served):
    _v, conn, _root, files = served
    entries = _entries(conn)
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 2, 1), (1, 2, 1)]
    assert [e.size for e in entries] == [f.stat().st_size for f in files]
    assert entries[0].time_utc == OLD_TIME
    name = time.strftime("%Y-%m-%d/%H_%M_%S.ulg", time.gmtime(entries[1].time_utc))
    assert files[1].as_posix().endswith(name)
    (only,) = _entries(conn, 1, 1)
    assert (only.id, only.num_logs, only.last_log_num) == (1, 2, 1)
    (clamped,) = _entries(conn, 5, 9)  # PX4 clamps both ends to the last log
    assert clamped.id == 1


def test_download_is_exact_and_ranges_and_offsets_past_the_end_are_answered(served):
    _v, conn, _root, files = served
    entries = _entries(conn)
    for entry, f in zip(entries, files, strict=True):
        assert _download(conn, entry.id, entry.size) == f.read_bytes()
    raw = files[1].read_bytes()
    conn.mav.log_request_data_send(1, 1, 1, 180, 100)
    a, b = wait_for(conn, "LOG_DATA"), wait_for(conn, "LOG_DATA")
    assert (a.ofs, a.count, b.ofs, b.count) == (180, 90, 270, 10)
    assert bytes(a.data[:90]) + bytes(b.data[:10]) == raw[180:280]
    assert _no_log_data(conn, 0.5)  # exactly the 100 bytes asked for
    for ofs, count in ((len(raw), 90), (len(raw) + 1000, 0xFFFFFFFF), (90, 0)):
        conn.mav.log_request_data_send(1, 1, 1, ofs, count)
        end = wait_for(conn, "LOG_DATA")
        assert (end.id, end.ofs, end.count) == (1, ofs, 0)  # PX4: one LOG_DATA with count 0


def test_unknown_log_or_component_gets_no_answer_and_the_vehicle_goes_on(served):
    _v, conn, _root, files = served
    _entries(conn)
    conn.mav.log_request_data_send(1, 1, 7, 0, 90)  # no log 7: PX4 ignores it
    assert _no_log_data(conn)
    conn.mav.log_request_data_send(1, 99, 1, 0, 90)  # another component's request
    assert _no_log_data(conn)
    conn.mav.log_request_list_send(1, 99, 0, 0xFFFF)
    assert conn.recv_match(type="LOG_ENTRY", blocking=True, timeout=1.0) is None
    conn.mav.log_request_data_send(1, 1, 1, 0, 90)
    first = wait_for(conn, "LOG_DATA")
    assert (first.id, first.ofs, first.count) == (1, 0, 90) and bytes(first.data) == files[1].read_bytes()[:90]
    assert command(conn, 31337) == m.MAV_RESULT_UNSUPPORTED  # and everything else still works


def test_request_end_stops_a_transfer(served):
    _v, conn, root, files = served
    big = root / "2019-01-01" / "00_00_00.ulg"  # id 0 now: 20 flights' worth, seconds to send
    big.parent.mkdir()
    big.write_bytes(files[1].read_bytes() * 20)
    _entries(conn)
    conn.mav.log_request_data_send(1, 1, 0, 0, 0xFFFFFFFF)
    wait_for(conn, "LOG_DATA")
    conn.mav.log_request_end_send(1, 1)
    received = 1
    while conn.recv_match(type="LOG_DATA", blocking=True, timeout=0.5) is not None:  # what was already sent
        received += 1
    assert received < math.ceil(big.stat().st_size / 90) / 2 and _no_log_data(conn)


def test_erase_deletes_the_finished_logs(served):
    _v, conn, root, _files = served
    assert len(_entries(conn)) == 2
    conn.mav.log_erase_send(1, 1)
    end = time.monotonic() + 5
    while _logs(root):
        assert time.monotonic() < end, "logs not erased"
        time.sleep(0.02)
    (entry,) = _entries(conn)
    assert (entry.id, entry.num_logs) == (0, 0)  # PX4's answer to an empty list
    assert not (root / OLD_NAME[0]).exists()  # emptied date folders go too


def test_mavsdk_lists_and_downloads_the_exact_file(tmp_path: Path):
    logs = tmp_path / "logs"
    with vehicle_process("--log-dir", str(logs), speedup=10) as (_, _, port):
        async def body(drone) -> None:
            tel, action, files = TelemetryAsync(drone), ActionAsync(drone), LogFilesAsync(drone)
            with pytest.raises(LogFilesError) as none:
                await files.get_entries()
            assert none.value.result == LogFilesResult.NO_LOGFILES  # PX4's one LOG_ENTRY with num_logs 0
            await action.arm()
            await action.takeoff()
            await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.0, 30)
            await action.land()
            await _until(tel.subscribe_armed(), lambda armed: not armed, 60)
            entries = await _retry(files.get_entries, 5)
            assert len(entries) == 1 and entries[0].id == 0
            (disk,) = _logs(logs)
            assert entries[0].size_bytes == disk.stat().st_size
            assert entries[0].date == time.strftime("%Y-%m-%dT%H:%M:%SZ", time.strptime(
                f"{disk.parent.name} {disk.stem}", "%Y-%m-%d %H_%M_%S"))
            target = tmp_path / "downloaded.ulg"
            async for result, _progress in files.download_log_file(entries[0], str(target)):
                if result == LogFilesResult.SUCCESS:
                    break
            assert target.read_bytes() == disk.read_bytes()

        asyncio.run(_session(port, body))


async def _retry(call, timeout_s: float):
    """``call()`` until it stops raising (the log closes just after the disarm)."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            return await call()
        except LogFilesError:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(0.2)


async def _session(port: int, body) -> None:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        drone = await mavsdk.first_autopilot(timeout_s=10)
        assert drone is not None, "MAVSDK found no autopilot"
        await asyncio.wait_for(body(drone), 90)


# ---------------------------------------------------------------------------------------------- the CLI
def _sim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavquad", "sim", "--port", "0", *args], capture_output=True,
                          text=True, timeout=30, cwd=ROOT)


def test_no_log_writes_nothing_and_the_default_is_a_new_temp_folder(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the vehicle's tempfile.mkdtemp goes
    start = _sim("--no-log", "--duration", "0.5").stdout.splitlines()[0]
    assert start.endswith("; logs off") and re.search(r"udp [\d.]+:(\d+)", start)
    with vehicle_process("--no-log") as (_, _, port):
        conn = gcs(port)
        connect(conn)
        _fly(conn)
        (entry,) = _entries(conn)
        assert entry.num_logs == 0
        conn.close()
    assert list(tmp_path.iterdir()) == []
    start = _sim("--duration", "0.5").stdout.splitlines()[0]
    folder = Path(start.rsplit("; logs ", 1)[1])
    assert folder.parent == tmp_path and folder.name.startswith("mavquad-log-")
    assert re.search(r"udp [\d.]+:(\d+)", start)  # the harness's pattern still matches
    assert not folder.exists()  # no flight: the empty default folder is removed at exit
    with vehicle_process(default_logs=True) as (_, _, port):
        conn = gcs(port)
        connect(conn)
        _fly(conn)
        conn.close()
    (logged,) = tmp_path.iterdir()
    assert logged.name.startswith("mavquad-log-") and len(_logs(logged)) == 1


def test_a_bad_log_dir_is_one_line_exit_2(tmp_path: Path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    for args in (["--log-dir", str(blocker / "logs")], ["--log-dir", str(blocker)]):
        r = _sim(*args, "--duration", "1")
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"mavquad sim: cannot write flight logs to {args[1]}: "), lines
    r = _sim("--log-dir", str(tmp_path), "--no-log")
    assert r.returncode == 2 and "not allowed with" in r.stderr.strip()
