"""SETUP_SIGNING in: set, change or remove the link's signing key at run time (docs/signing.md).

As PX4 (``MavlinkSignControl``): with signing off, anyone may set a key (so do it over a link you
trust); with signing on, SETUP_SIGNING is an ordinary message and reaches this handler only when
correctly signed with the current key (``signing.py`` drops it otherwise), so only a key holder can
change or remove the key. An all-zero key with a zero timestamp removes it (the message's
definition; ArduPilot and PX4 alike). The message must name us: target_system our sysid,
target_component ours or 0 (MAVProxy sends its target component, often 0). The timestamp is that
of the spec (10 µs units since 2015-01-01, 48 bits); the vehicle signs from
max(initial_timestamp, its own clock, the last timestamp it used), so it never goes backwards. The
key lives in memory only (PX4 and ArduPilot store it). No MAVLink reply exists: a STATUSTEXT says
what happened, and is itself signed with the new key.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.signing import KEY_BYTES, TIMESTAMP_LIMIT

if TYPE_CHECKING:
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["SigningSetup"]


class SigningSetup:
    """Handles SETUP_SIGNING for the server's link."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.handlers: dict[str, Handler] = {"SETUP_SIGNING": self.on_setup_signing}

    def _refuse(self, why: str) -> None:
        self.srv.link.stats["rx_setup_signing_refused"] += 1
        self.srv.statustext(f"SETUP_SIGNING refused: {why}", "warning")

    def on_setup_signing(self, msg: m.MAVLink_message, addr: Address) -> None:
        link = self.srv.link
        if msg.target_system != link.sysid or msg.target_component not in (0, link.compid):
            link.stats["rx_setup_signing_refused"] += 1  # not for us: silently, like any other system's message
            return
        key = bytes(msg.secret_key)
        if len(key) != KEY_BYTES:
            self._refuse("key is not 32 bytes")
        elif msg.initial_timestamp >= TIMESTAMP_LIMIT:
            self._refuse("timestamp beyond 48 bits")
        elif not any(key):
            if msg.initial_timestamp != 0:
                self._refuse("all-zero key with a timestamp")
            else:
                link.signing.disable()
                self.srv.statustext("Signing disabled")
        else:
            link.signing.enable(key, msg.initial_timestamp, self.srv.clock.unix_s())
            self.srv.statustext("Signing enabled")

    def tick(self, wall_s: float) -> None:
        """Nothing to time out."""
