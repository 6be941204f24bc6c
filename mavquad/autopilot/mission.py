"""Mission items as the autopilot understands them, independent of MAVLink.

``mavquad.mavlink.mission`` validates MAVLink items and converts them into these; the autopilot
never sees a MAV_CMD number. Positions are local NED metres from home.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

__all__ = ["MissionItem", "Nav"]


class Nav(enum.Enum):
    """What an item asks the vehicle to do."""

    WAYPOINT = "waypoint"
    TAKEOFF = "takeoff"
    LAND = "land"
    RETURN_TO_LAUNCH = "rtl"
    LOITER_TIME = "loiter_time"
    DELAY = "delay"
    CHANGE_SPEED = "change_speed"


@dataclass(frozen=True, slots=True, kw_only=True)
class MissionItem:
    """One step of a mission; ``seq`` is its index in the uploaded list."""

    seq: int
    nav: Nav
    target_ned: tuple[float, float, float] | None = None  # None: where the vehicle is (LAND at 0, 0)
    hold_s: float = 0.0
    acceptance_radius_m: float = 0.0  # 0: the NAV_ACC_RAD parameter
    yaw_rad: float = math.nan  # NaN: keep / face along the leg
    speed_m_s: float = math.nan  # CHANGE_SPEED only; NaN: back to the default
