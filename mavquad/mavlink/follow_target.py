"""FOLLOW_TARGET in: the follow-me target, validated and handed to the autopilot in local NED.

PX4's receiver takes lat/lon (degE7), alt (AMSL) and vel from every FOLLOW_TARGET and ignores
``est_capabilities`` (MAVSDK 4.1 sets only its POS bit yet sends the velocity). Here the bits are
checked as the message defines them (POS 1, VEL 2, ACCEL 4, ATT_RATES 8) and what they claim must
be there: a message is used only with POS set, latitude within +-90 deg, longitude within +-180 deg,
a finite altitude within +-100 km, no undefined bit, and finite acceleration (ACCEL) and a unit
attitude quaternion and finite rates (ATT_RATES) when it claims them. The velocity is used when
VEL is set (it must then be finite and below 100 m/s) and, as PX4 does, when it is finite and
plausible without the bit; otherwise the target has no velocity and the autopilot estimates it.
Anything else is dropped and counted (``link.stats["rx_bad_follow_target"]``): a bad message changes
nothing. Each good one is pushed into ``ap.target_in`` stamped with simulated time (PX4 also
stamps it on arrival and ignores the sender's ``timestamp``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavquad.autopilot.tasks.follow_me import Target
from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["FollowTargetService", "target_of"]

POS, VEL, ACCEL, ATT_RATES = 1, 2, 4, 8  # FOLLOW_TARGET est_capabilities bits
MAX_ALT_M = 100_000.0
MAX_SPEED_M_S = 100.0
UNIT_Q_TOL = 0.1  # |q| within 1 +- this


def _finite(values: list[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _velocity(msg: m.MAVLink_follow_target_message) -> tuple[float, float, float] | None:
    v = list(msg.vel)
    if _finite(v) and math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < MAX_SPEED_M_S:
        return (float(v[0]), float(v[1]), float(v[2]))
    return None


def _claims_hold(msg: m.MAVLink_follow_target_message) -> bool:
    """What ``est_capabilities`` says the message carries is there (position bit required)."""
    caps = msg.est_capabilities
    if caps & ~(POS | VEL | ACCEL | ATT_RATES) or not caps & POS:
        return False
    if not (abs(msg.lat) <= 900_000_000 and abs(msg.lon) <= 1_800_000_000
            and math.isfinite(msg.alt) and abs(msg.alt) <= MAX_ALT_M):
        return False
    if caps & VEL and _velocity(msg) is None:
        return False
    if caps & ACCEL and not _finite(list(msg.acc)):
        return False
    if caps & ATT_RATES:
        q = list(msg.attitude_q)
        if not (_finite(q) and abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= UNIT_Q_TOL and _finite(list(msg.rates))):
            return False
    return True


def target_of(srv: VehicleServer, msg: m.MAVLink_follow_target_message) -> Target | None:
    """The local-NED target a FOLLOW_TARGET describes, None if it is not usable."""
    if not _claims_hold(msg):
        return None
    home = srv.ap.home
    north, east = home.to_local(msg.lat * 1e-7, msg.lon * 1e-7)
    return Target((north, east, home.alt_m - msg.alt), _velocity(msg))


class FollowTargetService:
    """Takes FOLLOW_TARGET; the follow-me task (``autopilot.tasks.follow_me``) does the rest."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.handlers: dict[str, Handler] = {"FOLLOW_TARGET": self.on_follow_target}

    def on_follow_target(self, msg: m.MAVLink_message, addr: Address) -> None:
        target = target_of(self.srv, msg)
        if target is None:
            self.srv.link.stats["rx_bad_follow_target"] += 1
            return
        self.srv.ap.target_in.push(target, self.srv.ap.t_s)

    def tick(self, wall_s: float) -> None:
        """Nothing to time out: the task judges the target's age on simulated time."""
