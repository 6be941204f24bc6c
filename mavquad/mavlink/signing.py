"""MAVLink 2 message signing: the key, the accept policy and the replay check (docs/signing.md).

pymavlink does the framing: with ``signing.sign_outgoing`` its encoder appends link id, 48-bit
timestamp and signature to every frame and bumps the timestamp by one; with ``signing.secret_key``
its parser verifies each signed frame (per-stream timestamps keyed by (link id, sysid, compid),
the one-minute rule for a new stream) and asks ``allow_unsigned_callback`` about the rest. The
encoder and the parser share one signing state, so a timestamp seen inbound raises the one we send
with, as the spec asks. Added here: the outbound timestamp follows the vehicle's wall clock
(10 µs units since 2015-01-01), a forged frame cannot move a stream's timestamp (pymavlink records
it before it checks the signature; the spec checks the signature first), and every dropped frame
is counted by reason in the link's stats: ``rx_unsigned``, ``rx_bad_signature``, ``rx_replay``.

Without a key nothing here runs per message: signed frames are then accepted unchecked, as PX4
does when signing is not set up.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["ACCEPT_UNSIGNED", "KEY_BYTES", "REJECTED_REASON", "TIMESTAMP_LIMIT", "Signing", "SigningKeyError",
           "SigningParser", "load_key", "timestamp_units"]

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, the spec's timestamp origin
TIMESTAMP_LIMIT = 1 << 48  # the signature block carries 48 bits of timestamp
LINK_ID = 0  # one link (one UDP socket)
# Accepted unsigned while signing is on: PX4's list (HEARTBEAT for link discovery, RADIO_STATUS from radios
# that cannot sign). Its traffic messages (ADSB_VEHICLE, COLLISION) need a traffic link, which we do not have.
ACCEPT_UNSIGNED = frozenset({mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})
REJECTED_REASON = "Invalid signature"  # pymavlink's BAD_DATA reason for a frame the policy refused


class SigningKeyError(ValueError):
    """A key file that is not 64 hex characters (one readable line)."""


def load_key(path: Path) -> bytes:
    """The 32-byte secret in ``path``: 64 hex characters, whitespace around them allowed."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if len(text) != 2 * KEY_BYTES:
        raise SigningKeyError(f"signing key {path}: expected {2 * KEY_BYTES} hex characters, got {len(text)}")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise SigningKeyError(f"signing key {path}: not hexadecimal") from None
    if not any(key):
        raise SigningKeyError(f"signing key {path}: all zero (the spec's 'signing off'), not a secret")
    return key


def timestamp_units(unix_s: float) -> int:
    """Signing timestamp for wall time ``unix_s``: 10 µs units since 2015-01-01 (never negative)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


class SigningParser(mavlink2.MAVLink):
    """pymavlink's parser, its signature check made spec-safe and saying why it failed."""

    rejected: str | None = None  # reason of the last failed check, taken by the accept policy

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        streams = self.signing.stream_timestamps
        stream = (msgbuf[-13], srcSystem, srcComponent)
        before = streams.get(stream)
        if super().check_signature(msgbuf, srcSystem, srcComponent):
            return True
        if streams.get(stream) == before:  # refused on its timestamp: not newer, or a new stream over a minute old
            self.rejected = "rx_replay"
            return False
        if before is None:  # pymavlink stored the forged frame's timestamp first: undo it
            del streams[stream]
        else:
            streams[stream] = before
        self.rejected = "rx_bad_signature"
        return False


class Signing:
    """One link's signing state, shared by its encoder and parser; off until a key is set."""

    def __init__(self, encoder: mavlink2.MAVLink, parser: SigningParser, stats: Counter[str]) -> None:
        self.state = mavlink2.MAVLinkSigning()
        self.state.link_id = LINK_ID
        self.state.allow_unsigned_callback = self._allow_unsigned
        encoder.signing = parser.signing = self.state
        self._parser = parser
        self._stats = stats
        self.active = False

    def enable(self, key: bytes, initial_timestamp: int = 0, unix_s: float = 0.0) -> None:
        """Sign with ``key`` and accept only frames signed with it; timestamps never go backwards."""
        if len(key) != KEY_BYTES or not any(key):
            raise ValueError("a signing key is 32 bytes, not all zero")
        self.state.secret_key = bytes(key)
        self.state.timestamp = max(self.state.timestamp, initial_timestamp, timestamp_units(unix_s))
        self.state.sign_outgoing = self.active = True

    def disable(self) -> None:
        """Back to unsigned: send unsigned, accept everything (stream timestamps are kept against replays)."""
        self.state.secret_key = None
        self.state.sign_outgoing = self.active = False

    def stamp(self, unix_s: float) -> None:
        """Before a send: the timestamp is at least the wall clock (pymavlink adds one per frame)."""
        now = timestamp_units(unix_s)
        if now > self.state.timestamp:
            self.state.timestamp = now

    def _allow_unsigned(self, _mav: mavlink2.MAVLink, msg_id: int) -> bool:
        """pymavlink asks this for every unsigned frame and every frame whose signature check failed."""
        reason, self._parser.rejected = self._parser.rejected or "rx_unsigned", None
        if reason == "rx_unsigned" and msg_id in ACCEPT_UNSIGNED:
            self._stats["rx_unsigned_allowed"] += 1
            return True
        self._stats[reason] += 1
        return False
