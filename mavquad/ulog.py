"""ULog v1, PX4's flight-log format: a writer for the file format only (no MAVLink, no autopilot).

As docs.px4.io "ULog File Format" specifies and PX4's logger writes it: a 16-byte header (magic,
version 1, start timestamp in microseconds), the flag bits message first, then the definitions
(formats 'F', information 'I', initial parameters 'P'), then the data section: one subscription
'A' per topic, data 'D', logged strings 'L' and sync 'S'. Little endian throughout.

Message layouts follow PX4's uORB generator (``px_generate_uorb_topic_helper.py``): fields sorted by
element size, largest first and otherwise in ``.msg`` order (so ``uint64_t timestamp`` leads), then
padded to a multiple of 8 bytes with a trailing ``_padding0`` field that the format declares but data
messages leave out (PX4 writes ``o_size_no_padding`` bytes). A :class:`Topic` is declared in its
``.msg`` order and takes its values in that order; it reorders them into the layout itself.
"""

from __future__ import annotations

import operator
import re
import struct
from collections.abc import Callable, Mapping, Sequence
from typing import BinaryIO

__all__ = ["MAGIC", "SYNC_MAGIC", "Topic", "ULogWriter"]

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
ALIGN = 8  # PX4 pads every message to the 64-bit timestamp's alignment

# ULog type -> (struct code, size in bytes)
_TYPES: dict[str, tuple[str, int]] = {
    "int8_t": ("b", 1), "uint8_t": ("B", 1), "int16_t": ("h", 2), "uint16_t": ("H", 2),
    "int32_t": ("i", 4), "uint32_t": ("I", 4), "int64_t": ("q", 8), "uint64_t": ("Q", 8),
    "float": ("f", 4), "double": ("d", 8), "bool": ("?", 1), "char": ("c", 1),
}
_FIELD_TYPE = re.compile(r"^([a-z0-9_]+)(?:\[([1-9][0-9]*)\])?$")
_FIELD_NAME = re.compile(r"^[a-z_][a-z0-9_]*$")
_KEY = re.compile(r"^[a-zA-Z0-9_\-/]+$")
_HEADER = struct.Struct("<HB")


def _message(kind: str, payload: bytes) -> bytes:
    """One definitions/data message: header (size, type) + payload."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog '{kind}' message too long ({len(payload)} bytes)")
    return _HEADER.pack(len(payload), ord(kind)) + payload


class Topic:
    """A uORB message layout, e.g. ``Topic("vehicle_attitude", [("uint64_t", "timestamp"), ("float[4]", "q")])``.

    ``fields`` are (type, name) pairs in the ``.msg`` order, types as ULog names them (``float``,
    ``double``, ``uint8_t``, ``bool``, ``char[16]``, ``float[4]``...; basic types only, no nested
    messages); the first must be ``uint64_t timestamp`` (microseconds). Samples are given as flat
    tuples in the ``.msg`` order (array elements inline); ``reorder`` puts them in the layout's.
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, str]]) -> None:
        if not _KEY.match(name):
            raise ValueError(f"bad topic name {name!r}")
        if not fields or tuple(fields[0]) != ("uint64_t", "timestamp"):
            raise ValueError(f"{name}: the first field must be 'uint64_t timestamp'")
        parsed: list[tuple[str, int, str, int]] = []  # (type, count, name, offset of its first value)
        offset = 0
        for type_str, field_name in fields:
            match = _FIELD_TYPE.match(type_str)
            if match is None or match.group(1) not in _TYPES:
                raise ValueError(f"{name}: unknown field type {type_str!r}")
            if not _FIELD_NAME.match(field_name) or field_name.startswith("_padding"):
                raise ValueError(f"{name}: bad field name {field_name!r}")
            count = int(match.group(2) or 0)
            parsed.append((match.group(1), count, field_name, offset))
            offset += max(count, 1)
        if len({f[2] for f in parsed}) != len(parsed):
            raise ValueError(f"{name}: duplicate field names")
        layout = sorted(parsed, key=lambda f: _TYPES[f[0]][1], reverse=True)  # stable: .msg order within a size
        self.name = name
        self.n_values = offset
        self.fields: tuple[tuple[str, int, str], ...] = tuple((t, n, f) for t, n, f, _ in layout)
        self.size = sum(_TYPES[t][1] * max(n, 1) for t, n, _ in self.fields)  # bytes written per sample
        if self.size + 2 > 0xFFFF:
            raise ValueError(f"{name}: {self.size} bytes do not fit a ULog message")
        self.padding = -self.size % ALIGN
        self.codes = "".join(f"{max(n, 1)}{_TYPES[t][0]}" for t, n, _ in self.fields)
        order = [i for _, n, _, first in layout for i in range(first, first + max(n, 1))]
        # None when the .msg order already is the layout (no reordering to pay for)
        self.reorder: Callable[[Sequence[object]], tuple[object, ...]] | None = (
            None if order == sorted(order) else operator.itemgetter(*order))

    @property
    def format(self) -> str:
        """The 'F' message text: ``name:type field;...`` in layout order, trailing padding included."""
        parts = [f"{t}[{n}] {f};" if n else f"{t} {f};" for t, n, f in self.fields]
        if self.padding:
            parts.append(f"uint8_t[{self.padding}] _padding0;")
        return f"{self.name}:{''.join(parts)}"



def _info_payload(key: str, type_str: str, value: bytes) -> bytes:
    full_key = f"{type_str} {key}".encode()
    if not _KEY.match(key) or len(full_key) > 255:
        raise ValueError(f"bad ULog key {key!r}")
    return bytes((len(full_key),)) + full_key + value


class ULogWriter:
    """Writes one ULog to ``stream``: the definitions at construction, then data, strings and syncs.

    ``info`` values are strings (``char[n]``) or ``(type, int)`` pairs such as ``("uint32_t", v)``;
    ``params`` are ints (``int32_t``) or floats (``float``), PX4's two parameter types. Topics get
    ``msg_id`` 0, 1, ... in the order given (:meth:`data` takes that id).
    """

    def __init__(self, stream: BinaryIO, start_us: int, topics: Sequence[Topic],
                 info: Mapping[str, str | tuple[str, int]], params: Mapping[str, int | float]) -> None:
        self._out = stream
        self._topics = tuple(topics)
        out = [MAGIC, bytes((FILE_VERSION,)), struct.pack("<Q", start_us),
               _message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))]  # no flags, nothing appended
        out += [_message("F", t.format.encode()) for t in self._topics]
        for key, value in info.items():
            if isinstance(value, str):
                raw = value.encode()
                out.append(_message("I", _info_payload(key, f"char[{len(raw)}]", raw)))
            else:
                type_str, number = value
                if type_str not in _TYPES or type_str in ("float", "double", "bool", "char"):
                    raise ValueError(f"info {key}: {type_str!r} is not an integer type")
                out.append(_message("I", _info_payload(key, type_str, struct.pack("<" + _TYPES[type_str][0], number))))
        for key, param in params.items():
            type_str, code = ("int32_t", "<i") if isinstance(param, int) else ("float", "<f")
            out.append(_message("P", _info_payload(key, type_str, struct.pack(code, param))))
        for msg_id, t in enumerate(self._topics):
            out.append(_message("A", struct.pack("<BH", 0, msg_id) + t.name.encode()))
        stream.write(b"".join(out))
        self._emit = [self.emitter(msg_id) for msg_id in range(len(self._topics))]

    def emitter(self, msg_id: int) -> Callable[[Sequence[object]], None]:
        """A function writing one sample of topic ``msg_id`` (what :meth:`data` calls; bind it in hot loops)."""
        topic = self._topics[msg_id]
        pack, write = struct.Struct("<HBH" + topic.codes).pack, self._out.write
        n, reorder, size, kind = topic.n_values, topic.reorder, topic.size + 2, ord("D")

        def emit(values: Sequence[object]) -> None:
            if len(values) != n:
                raise ValueError(f"{topic.name}: expected {n} values, got {len(values)}")
            write(pack(size, kind, msg_id, *(values if reorder is None else reorder(values))))

        return emit

    def data(self, msg_id: int, values: Sequence[object]) -> None:
        """One sample of topic ``msg_id``; ``values`` in the topic's ``.msg`` order, timestamp first."""
        self._emit[msg_id](values)

    def text(self, level: int, timestamp_us: int, message: str) -> None:
        """A logged string ('L'); ``level`` 0 (emergency) .. 7 (debug), written as '0'..'7' as PX4 does."""
        if not 0 <= level <= 7:
            raise ValueError(f"log level {level} outside 0..7")
        raw = message.encode()[:0xFFFF - 9]
        self._out.write(_message("L", struct.pack("<BQ", ord("0") + level, timestamp_us) + raw))

    def sync(self) -> None:
        """A sync message, from which a reader can recover after a corrupt message."""
        self._out.write(_message("S", SYNC_MAGIC))
