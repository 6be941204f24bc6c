"""Parameter files for MAVLink FTP and the shell: the vehicle's parameter list, PX4's BSON file, ``param.pck``.

``bson_file`` is what PX4 keeps in ``/fs/microsd/params``: one BSON document, INT32 parameters as
BSON int32 (0x10), FLOAT parameters as BSON double (0x01) of their float32 value (PX4 ``param_export``).

``param_pck`` is the packed file ``@PARAM/param.pck`` (ArduPilot's format, also served by PX4, read
by MAVProxy's ``param ftp``): a header ``<HHH`` (magic 0x671b, or 0x671c with defaults; the number
of entries in the file; the number of parameters), then per parameter a type byte (3 int32, 4 float;
0x10 set when a default follows), a length byte (low nibble: characters shared with the previous
name; high nibble: suffix length - 1), the name suffix, the little-endian value and, flagged, the
default. Zero bytes pad an entry so that its value (and default) do not straddle a ``block``-byte
boundary of the file, as PX4 does for its 239-byte FTP reads.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from typing import NamedTuple

from mavquad.autopilot.tunables import TUNABLES

__all__ = ["PCK_MAGIC", "PCK_MAGIC_DEFAULTS", "ParamEntry", "bson_file", "param_pck", "vehicle_params"]

PCK_MAGIC = 0x671B
PCK_MAGIC_DEFAULTS = 0x671C
PCK_TYPE_INT32 = 3
PCK_TYPE_FLOAT = 4
PCK_HAS_DEFAULT = 0x10
BSON_DOUBLE = 0x01
BSON_INT32 = 0x10
NAME_MAX = 16


class ParamEntry(NamedTuple):
    """One parameter as the files show it; ``default`` is NaN where the vehicle has no fixed default."""

    name: str
    is_int: bool
    value: float
    default: float


def vehicle_params(values: Mapping[str, float]) -> list[ParamEntry]:
    """The parameters the vehicle lists (the param protocol's order and indices), with their values."""
    return [ParamEntry(t.name, t.is_int, values[t.name], t.default) for t in TUNABLES
            if not math.isnan(values[t.name])]


def _value_bytes(p: ParamEntry, value: float) -> bytes:
    return struct.pack("<i", int(value)) if p.is_int else struct.pack("<f", value)


def bson_file(params: Sequence[ParamEntry]) -> bytes:
    """The parameters as one BSON document (PX4's parameter file)."""
    body = bytearray()
    for p in params:
        name = p.name.encode("ascii") + b"\0"
        if p.is_int:
            body += bytes([BSON_INT32]) + name + struct.pack("<i", int(p.value))
        else:
            as_float32 = struct.unpack("<f", struct.pack("<f", p.value))[0]
            body += bytes([BSON_DOUBLE]) + name + struct.pack("<d", as_float32)
    return struct.pack("<i", 4 + len(body) + 1) + bytes(body) + b"\0"


def param_pck(params: Sequence[ParamEntry], *, start: int = 0, count: int = 0, with_defaults: bool = False,
              block: int = 239) -> bytes:
    """``params[start:start + count]`` (count 0: to the end) packed; ValueError for a start past the end."""
    if not 0 <= start < len(params) or count < 0 or block <= 0:
        raise ValueError(f"param.pck: start {start} / count {count} outside {len(params)} parameters")
    chosen = params[start:start + count] if count else params[start:]
    out = bytearray(struct.pack("<HHH", PCK_MAGIC_DEFAULTS if with_defaults else PCK_MAGIC, len(chosen),
                                len(params)))
    previous = ""
    for p in chosen:
        name = p.name[:NAME_MAX]
        common = 0
        while common < min(len(name), len(previous), 15) and name[common] == previous[common]:
            common += 1
        if common == len(name):  # a suffix of at least one character is always sent
            common -= 1
        suffix = name[common:].encode("ascii")
        value = _value_bytes(p, p.value)
        default = b""
        if with_defaults and not math.isnan(p.default):
            candidate = _value_bytes(p, p.default)
            default = candidate if candidate != value else b""
        payload = value + default
        entry_len = 2 + len(suffix) + len(payload)
        end_mod = (len(out) + entry_len) % block
        pad = len(payload) - end_mod if 0 < end_mod < len(payload) else 0
        out += bytes(pad)
        out.append((PCK_TYPE_INT32 if p.is_int else PCK_TYPE_FLOAT) | (PCK_HAS_DEFAULT if default else 0))
        out.append(common | (len(suffix) - 1) << 4)
        out += suffix + payload
        previous = name
    return bytes(out)
