"""The autopilot's vocabulary: flight modes, landed states, mission states, command verdicts."""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["OK", "Landed", "MissionState", "Mode", "Outcome", "Verdict", "denied"]


class Mode(enum.Enum):
    """Flight modes; the first five are the navigator's, the rest are flight tasks (``autopilot.tasks``)."""

    HOLD = "hold"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    OFFBOARD = "offboard"
    POSCTL = "position"
    ALTCTL = "altitude"
    STABILIZED = "stabilized"
    ORBIT = "orbit"
    FOLLOW_ME = "follow_me"


class Landed(enum.Enum):
    ON_GROUND = "on_ground"
    TAKEOFF = "takeoff"
    IN_AIR = "in_air"
    LANDING = "landing"


class MissionState(enum.Enum):
    """Values as MAVLink's MISSION_STATE (the MAVLink layer sends ``.value``)."""

    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    DENIED = "denied"
    TEMPORARILY_REJECTED = "temporarily rejected"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class Outcome:
    """A command's verdict and, when refused, the reason a person should read."""

    verdict: Verdict
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.verdict is Verdict.ACCEPTED


OK = Outcome(Verdict.ACCEPTED)


def denied(reason: str) -> Outcome:
    return Outcome(Verdict.DENIED, reason)
