"""Every command gets exactly one COMMAND_ACK, whatever its parameters; bad ones change nothing.

Each supported command (``commands.HANDLERS``, so commands added later are covered too) is sent
with NaN, +inf and -inf in each parameter in turn (the others 0), as COMMAND_LONG and as
COMMAND_INT, to a real in-process vehicle over loopback UDP. Afterwards the vehicle is still
disarmed on the ground in HOLD with its parameters unchanged, and its telemetry is finite.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
import pytest

from mavquad.autopilot.modes import Mode
from mavquad.mavlink import commands
from mavquad.mavlink.link import mavlink2 as m

from .harness import InProcessVehicle, command, connect, gcs, wait_for

pytestmark = pytest.mark.timeout(120)
BAD = (math.nan, math.inf, -math.inf)


def _acks_for(conn, sent: Counter[int], send) -> Counter[int]:
    """Send each case with ``send`` and collect every COMMAND_ACK until the link is quiet."""
    acks: Counter[int] = Counter()
    for cmd, params in _cases():
        send(cmd, params)
        sent[cmd] += 1
        wait_for(conn, "COMMAND_ACK", 3.0, lambda a, cmd=cmd: acks.update([a.command]) is None and a.command == cmd)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # a second ACK for anything would arrive here
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if ack is not None:
            acks[ack.command] += 1
    return acks


def _cases():
    for cmd in sorted(commands.HANDLERS):
        for i in range(7):
            for bad in BAD:
                params = [0.0] * 7
                params[i] = bad
                yield cmd, params


def test_every_command_with_nan_and_inf_gets_one_ack_and_changes_nothing():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        values_before = dict(v.ap.values)
        sent: Counter[int] = Counter()
        acks = _acks_for(conn, sent, lambda cmd, p: conn.mav.command_long_send(1, 1, cmd, 0, *p))
        acks += _acks_for(conn, sent, lambda cmd, p: conn.mav.command_int_send(
            1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 0, p[0], p[1], p[2], p[3], 0, 0, p[6]))
        assert acks == sent, {c: (sent[c], acks[c]) for c in sent if acks[c] != sent[c]}
        hb = wait_for(conn, "HEARTBEAT")
        assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
        assert v.ap.mode is Mode.HOLD and not v.ap.armed and v.ap.flight.on_ground
        assert v.ap.values == values_before
        assert np.all(np.isfinite(v.ap.x))
        for kind in ("ATTITUDE", "LOCAL_POSITION_NED", "VFR_HUD"):
            msg = wait_for(conn, kind)
            floats = [val for val in msg.to_dict().values() if isinstance(val, float)]
            assert all(math.isfinite(f) for f in floats), (kind, msg)
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED  # still commandable
        conn.close()


def test_a_handler_that_raises_is_answered_failed_and_the_vehicle_flies_on(monkeypatch):
    def broken(srv, c):
        raise ZeroDivisionError("a bug")

    monkeypatch.setitem(commands.HANDLERS, m.MAV_CMD_DO_SET_SERVO, broken)
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        assert command(conn, m.MAV_CMD_DO_SET_SERVO, 1.0) == m.MAV_RESULT_FAILED
        assert v.link.stats["handler_error"] == 1
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED
        conn.close()


@pytest.mark.parametrize(("params", "why"), [
    ((1.0, 4.0, math.nan), "sub mode NaN means none: main 4 alone is not a mode"),
    ((math.nan, 4.0, 3.0), "base mode NaN"),
    ((1.0, math.inf, 3.0), "main mode inf"),
    ((1.0, 4.5, 3.0), "main mode not an integer"),
])
def test_set_mode_with_bad_numbers_is_denied_not_dropped(params, why):
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        assert command(conn, m.MAV_CMD_DO_SET_MODE, *params) == m.MAV_RESULT_DENIED, why
        assert v.ap.mode is Mode.HOLD
        conn.close()
