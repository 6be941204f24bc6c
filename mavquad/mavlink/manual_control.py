"""MANUAL_CONTROL (joystick input from MAVSDK's ManualControl, QGroundControl, a companion) -> ``ap.manual_in``.

PX4's scaling (mavlink_receiver handle_message_manual_control): x is pitch (+forward), y roll
(+right), r yaw (+clockwise), each -1000..1000 -> -1..1; z is throttle 0..1000 -> 0..1, 500 being the
centre (PX4 keeps this MAVSDK/QGC convention "for backwards compatibility" rather than the common
spec's -1000..1000). INT16_MAX marks an axis the sender does not have (MAVLink spec): it reads as
centred, which is also what PX4 makes of it. Buttons and the extension axes are not used (PX4 takes
no action on them either; QGC maps buttons to commands itself).

Refused, with the vehicle's input left exactly as it was (no value, no freshness: loss detection
still runs): a target that is neither 0 nor this system (PX4 ignores it too), and any other
out-of-range axis, where PX4 would centre that axis and still count the message as live input.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mavquad.autopilot.tasks.manual import Sticks
from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["ManualControlInput", "decode"]

UNUSED_AXIS = 0x7FFF  # INT16_MAX: "this axis is invalid" (MAVLink MANUAL_CONTROL)
FULL = 1000.0


def _axis(v: int, lo: int, centre: int) -> float | None:
    """One axis in 1/1000: ``centre`` if unused, None if outside lo..1000."""
    if v == UNUSED_AXIS:
        v = centre
    elif not lo <= v <= FULL:
        return None
    return v / FULL


def decode(msg: m.MAVLink_message) -> Sticks | None:
    """The sticks a MANUAL_CONTROL carries, or None if an axis is out of range."""
    pitch, roll, yaw = _axis(msg.x, -1000, 0), _axis(msg.y, -1000, 0), _axis(msg.r, -1000, 0)
    throttle = _axis(msg.z, 0, 500)
    if pitch is None or roll is None or yaw is None or throttle is None:
        return None
    return Sticks(roll=roll, pitch=pitch, yaw=yaw, throttle=throttle)


class ManualControlInput:
    """The manual-control microservice: validated sticks, stamped with simulated time."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.handlers: dict[str, Handler] = {"MANUAL_CONTROL": self.on_manual_control}

    def tick(self, wall_s: float) -> None:
        """Nothing runs on the wall clock: loss is judged by the flight task on simulated time."""

    def on_manual_control(self, msg: m.MAVLink_message, addr: Address) -> None:
        link = self.srv.link
        if msg.target not in (0, link.sysid):
            link.stats["rx_other_system"] += 1
            return
        sticks = decode(msg)
        if sticks is None:
            link.stats["rx_bad_manual_control"] += 1
            return
        self.srv.ap.manual_in.push(sticks, self.srv.ap.t_s)
