"""A mission-protocol item as received, and the checks every positioned item shares (all mission types).

Kept apart from the protocol state machine so that each mission type's item rules (missions in
:mod:`mavquad.mavlink.mission`, fence and rally in :mod:`mavquad.mavlink.fence_rally`) use the same
frame, latitude, longitude and altitude checks with the same MAV_MISSION_* codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavquad.mavlink.link import mavlink2 as m

__all__ = ["POSITION_FRAMES", "RawItem", "param_error", "position_error"]

#: the frames PX4 accepts for an item with a position; value: altitude relative to home
POSITION_FRAMES = {m.MAV_FRAME_GLOBAL: False, m.MAV_FRAME_GLOBAL_INT: False,
                   m.MAV_FRAME_GLOBAL_RELATIVE_ALT: True, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True}
_PARAM_ERRORS = (m.MAV_MISSION_INVALID_PARAM1, m.MAV_MISSION_INVALID_PARAM2, m.MAV_MISSION_INVALID_PARAM3,
                 m.MAV_MISSION_INVALID_PARAM4)


@dataclass(frozen=True, slots=True)
class RawItem:
    """A MISSION_ITEM_INT as received (x, y in degE7)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_msg(cls, msg: m.MAVLink_message) -> RawItem:
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon: convert to degE7
            x, y = _to_int_deg(msg.x), _to_int_deg(msg.y)
        else:
            x, y = msg.x, msg.y
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                   msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)

    def up_m(self, home_alt_m: float) -> float:
        """Altitude above home (m) of a positioned item (frame already checked)."""
        return self.z if POSITION_FRAMES[self.frame] else self.z - home_alt_m


def _to_int_deg(v: float) -> int:
    if not math.isfinite(v) or abs(v) > 214:
        return 0x7FFFFFFF  # out of range for degE7: rejected by position_error()
    return round(v * 1e7)


def param_error(raw: RawItem) -> int | None:
    """MAV_MISSION_INVALID_PARAMn for the first infinite param1..4 (NaN means "unused": allowed)."""
    for i, v in enumerate((raw.p1, raw.p2, raw.p3, raw.p4)):
        if math.isinf(v):
            return _PARAM_ERRORS[i]
    return None


def position_error(raw: RawItem) -> int | None:
    """The MAV_MISSION_* code refusing the frame, latitude, longitude or altitude of a positioned item."""
    if raw.frame not in POSITION_FRAMES:
        return m.MAV_MISSION_UNSUPPORTED_FRAME
    if not -900_000_000 <= raw.x <= 900_000_000:
        return m.MAV_MISSION_INVALID_PARAM5_X
    if not -1_800_000_000 <= raw.y <= 1_800_000_000:
        return m.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(raw.z) or abs(raw.z) > 100_000:
        return m.MAV_MISSION_INVALID_PARAM7
    return None
