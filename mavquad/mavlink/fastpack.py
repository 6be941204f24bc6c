"""MAVLink 2 frames without pymavlink's per-message Python: the same bytes, about three times faster.

pymavlink's ``MAVLink.send`` packs a message through several Python layers (a header object, a
bytearray grown piece by piece, the CRC object). With many vehicles streaming telemetry from one
process (issue 9) that is the largest part of sending. :func:`frame` writes the identical frame:
one :class:`Packer` per message class, built on first use from pymavlink's own metadata (its
``unpacker`` struct, ``ordered_fieldnames``, ``array_lengths``, ``crc_extra``; no layout is written
here), MAVLink 2's trailing-zero truncation, the X.25 (CRC-16/MCRF4XX) checksum at C speed and,
when the encoder signs, the signature block exactly as pymavlink appends it. It takes the encoder's
sequence number, ids and signing state and advances them as ``MAVLink.send`` does, so frames sent
either way interleave with consecutive sequence numbers (tests/test_fastpack.py proves the bytes
equal for every message of the common dialect).
"""

from __future__ import annotations

import binascii
import hashlib
import operator
import struct
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["Packer", "crc16", "crc16_hqx", "frame"]

_MAGIC = bytes((mavlink2.PROTOCOL_MARKER_V2,))
_HEADER = struct.Struct("<BBBBBB")  # after the magic: length, incompat and compat flags, seq, sysid, compid; msgid next
_CRC = struct.Struct("<H")
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_LINK_TIMESTAMP = struct.Struct("<BQ")  # link id and the timestamp, of which the frame carries 48 bits
_SIGNATURE_HEAD = 7  # link id + 48-bit timestamp
_SIGNATURE_BYTES = 6  # the first 48 bits of SHA-256(secret key + frame so far)
_REVERSED_BITS = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc16_hqx(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) with the standard library alone.

    MCRF4XX is the bit-reflected CRC-CCITT (polynomial 0x1021) with init 0xFFFF; ``binascii.crc_hqx``
    is the unreflected one, so it runs over the bit-reversed bytes from the bit-reversed ``crc`` and
    its result is reversed back."""
    r = binascii.crc_hqx(data.translate(_REVERSED_BITS), _REVERSED_BITS[crc & 0xFF] << 8 | _REVERSED_BITS[crc >> 8])
    return _REVERSED_BITS[r & 0xFF] << 8 | _REVERSED_BITS[r >> 8]


# pymavlink's own CRC backend (fastcrc, a dependency of current pymavlink) is ~2x faster than crc_hqx's translations
crc16: Callable[[bytes, int], int] = mavlink2.mcrf4xx or crc16_hqx


def _getter(names: Sequence[str], arrays: Sequence[tuple[int, int]]) -> Callable[[Any], Sequence[Any]]:
    """A function returning a message's values in wire order, each array element on its own."""
    several = operator.attrgetter(*names)  # a tuple for two names or more, the value itself for one
    get: Callable[[Any], Sequence[Any]] = several if len(names) > 1 else lambda msg: (several(msg),)
    if not arrays:
        return get

    def flat(msg: Any) -> list[Any]:
        values = list(get(msg))
        for i, n in reversed(arrays):  # from the back: earlier positions stay valid
            values[i:i + 1] = values[i][:n]  # pymavlink packs the first n, however long the sequence
        return values
    return flat


class Packer:
    """Frames of one message class, laid out from the class's pymavlink metadata."""

    __slots__ = ("_extra", "_msgid", "_pack", "_values")

    def __init__(self, cls: type[mavlink2.MAVLink_message]) -> None:
        wire = cls.native_format.decode()[1:]  # one type character per field, in wire order
        names, arrays = [], []
        for i, name in enumerate(cls.ordered_fieldnames):
            if wire[i] == "c":  # char[n]: pymavlink packs the bytes the message was built from
                names.append(f"_{name}_raw")
            else:
                names.append(name)
                if cls.array_lengths[i]:
                    arrays.append((i, cls.array_lengths[i]))
        self._values = _getter(names, arrays)
        self._pack = cls.unpacker.pack  # pymavlink's own struct (arrays expanded, char[n] as "ns")
        self._msgid = cls.id.to_bytes(3, "little")
        self._extra = bytes((cls.crc_extra,))

    def frame(self, msg: mavlink2.MAVLink_message, mav: mavlink2.MAVLink) -> bytes:
        """What ``mav.send(msg)`` writes; advances ``mav.seq`` (and the signing timestamp) as it does."""
        payload = self._pack(*self._values(msg)).rstrip(b"\0") or b"\0"  # MAVLink 2 truncation, >= 1 byte
        seq = mav.seq
        mav.seq = (seq + 1) % 256
        signing = mav.signing
        flags = _SIGNED if signing.sign_outgoing else 0
        body = _HEADER.pack(len(payload), flags, 0, seq, mav.srcSystem, mav.srcComponent) + self._msgid + payload
        out = _MAGIC + body + _CRC.pack(crc16(body + self._extra, 0xFFFF))  # the CRC covers all but the magic
        if flags:
            out += _LINK_TIMESTAMP.pack(signing.link_id, signing.timestamp)[:_SIGNATURE_HEAD]
            signing.timestamp += 1
            out += hashlib.sha256(signing.secret_key + out).digest()[:_SIGNATURE_BYTES]
        return out


class _Packers(dict[type, Packer]):
    """One packer per message class, made when the class is first sent."""

    def __missing__(self, cls: type[mavlink2.MAVLink_message]) -> Packer:
        packer = self[cls] = Packer(cls)
        return packer


_PACKERS = _Packers()


def frame(msg: mavlink2.MAVLink_message, mav: mavlink2.MAVLink) -> bytes:
    """The MAVLink 2 frame ``mav.send(msg)`` would write (same bytes, same sequence and signing bookkeeping)."""
    return _PACKERS[type(msg)].frame(msg, mav)
