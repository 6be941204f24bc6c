"""What every command handler shares: the normalised :class:`Command`, its result, and the validators.

A handler (``commands.HANDLERS`` and the handlers of other services' modules) takes a
:class:`Command` and returns a :data:`Result` (MAV_RESULT, reason). Its parameters are checked with
:func:`optional` (NaN is MAVLink's "default/unchanged"), :func:`number` and :func:`integer`; a bad
one raises :class:`BadParam`, which the dispatcher answers with DENIED and the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import Outcome, Verdict
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["BadParam", "Command", "Handler", "Result", "denied", "from_outcome", "integer", "number", "optional"]

_RESULT = {Verdict.ACCEPTED: m.MAV_RESULT_ACCEPTED, Verdict.DENIED: m.MAV_RESULT_DENIED,
           Verdict.TEMPORARILY_REJECTED: m.MAV_RESULT_TEMPORARILY_REJECTED, Verdict.FAILED: m.MAV_RESULT_FAILED}


@dataclass(frozen=True, slots=True)
class Command:
    """A command in either encoding; ``lat``/``lon`` in degrees (NaN: none), ``alt`` per ``frame``."""

    command: int
    p: tuple[float, float, float, float, float, float, float]  # param1..param7 (index 0..6)
    frame: int  # COMMAND_LONG: MAV_FRAME_GLOBAL (altitude AMSL)
    lat: float
    lon: float
    alt: float
    is_int: bool

    @classmethod
    def from_long(cls, msg: m.MAVLink_command_long_message) -> Command:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(msg.command, p, m.MAV_FRAME_GLOBAL, msg.param5, msg.param6, msg.param7, False)

    @classmethod
    def from_int(cls, msg: m.MAVLink_command_int_message) -> Command:
        no_pos = msg.x == 0x7FFFFFFF or (msg.x == 0 and msg.y == 0)
        lat = math.nan if no_pos else msg.x * 1e-7
        lon = math.nan if no_pos else msg.y * 1e-7
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        return cls(msg.command, p, msg.frame, lat, lon, msg.z, True)


Result = tuple[int, str]
Handler = Callable[["VehicleServer", Command], Result]


class BadParam(ValueError):
    """A parameter the command cannot take; the message is the reason sent back (DENIED)."""


def optional(v: float, what: str) -> float | None:
    """None for NaN (MAVLink's "default/unchanged"), ``v`` if finite; an infinity is :class:`BadParam`."""
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise BadParam(f"{what} must be finite, got {v}")
    return v


def number(v: float, what: str) -> float:
    """``v`` if finite, else :class:`BadParam`."""
    if not math.isfinite(v):
        raise BadParam(f"{what} must be a finite number, got {v}")
    return v


def integer(v: float, what: str, lo: int, hi: int) -> int:
    """``v`` as an int in [lo, hi], else :class:`BadParam`."""
    if not math.isfinite(v) or v != int(v) or not lo <= v <= hi:
        raise BadParam(f"{what} must be an integer in {lo}..{hi}, got {v}")
    return int(v)


def from_outcome(outcome: Outcome) -> Result:
    """The MAV_RESULT and reason of an autopilot verdict."""
    return _RESULT[outcome.verdict], outcome.reason


def denied(reason: str) -> Result:
    return m.MAV_RESULT_DENIED, reason
