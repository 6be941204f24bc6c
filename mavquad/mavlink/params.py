"""The parameter protocol (v1): list, read by name or index, set with type and bounds checks.

Integers travel bytewise in the float field (PX4 / MAVSDK convention: the int32 bits
reinterpreted as a float32). A refused PARAM_SET (unknown name, wrong type, NaN, out of bounds,
airframe change in flight) gets PARAM_ERROR and then a PARAM_VALUE carrying the unchanged
value, so any client sees what is really set. An integer parameter also takes a REAL32 set whose
value is a whole number (MAVProxy types every parameter it fetched by FTP as REAL32).
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING

from mavquad.autopilot.tunables import TUNABLES, Tunable, TunableError
from mavquad.mavlink.link import Address, Handler
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["ParamProtocol", "decode", "encode"]

PARAM_ERROR_TYPE_MISMATCH = 7  # MAV_PARAM_ERROR_TYPE_MISMATCH (development.xml; not in pymavlink's enum yet)
_ERROR = {"unknown": m.MAV_PARAM_ERROR_DOES_NOT_EXIST, "range": m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
          "busy": m.MAV_PARAM_ERROR_PERMISSION_DENIED, "type": PARAM_ERROR_TYPE_MISMATCH}


def _type(t: Tunable) -> int:
    return m.MAV_PARAM_TYPE_INT32 if t.is_int else m.MAV_PARAM_TYPE_REAL32


def encode(t: Tunable, value: float) -> float:
    """Wire float for ``value``: bytewise for INT32."""
    if t.is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode(param_type: int, wire: float) -> float:
    """Value of a wire float of ``param_type`` (bytewise for the integer types)."""
    if param_type in (m.MAV_PARAM_TYPE_INT32, m.MAV_PARAM_TYPE_UINT32, m.MAV_PARAM_TYPE_INT16,
                      m.MAV_PARAM_TYPE_UINT16, m.MAV_PARAM_TYPE_INT8, m.MAV_PARAM_TYPE_UINT8):
        fmt = "<I" if param_type == m.MAV_PARAM_TYPE_UINT32 else "<i"
        return float(struct.unpack(fmt, struct.pack("<f", wire))[0])
    return float(wire)


def _name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET against the autopilot's tunables."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        # the parameters this vehicle has: the gains of a controller it does not run are not listed
        self.table = [t for t in TUNABLES if not math.isnan(srv.ap.values[t.name])]
        self.index = {t.name: i for i, t in enumerate(self.table)}
        self.handlers: dict[str, Handler] = {"PARAM_REQUEST_LIST": self.on_list, "PARAM_REQUEST_READ": self.on_read,
                         "PARAM_SET": self.on_set}

    def _value(self, index: int, addr: Address | None = None) -> None:
        t = self.table[index]
        value = self.srv.ap.values[t.name]
        self.srv.send(self.srv.link.encoder.param_value_encode(
            t.name.encode(), encode(t, value), _type(t), len(self.table), index), addr)

    def _error(self, msg: m.MAVLink_message, addr: Address, name: str, index: int, code: int) -> None:
        self.srv.send(self.srv.link.encoder.param_error_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], index, code), addr)

    def tick(self, wall_s: float) -> None:
        """The parameter protocol has no timeouts of its own."""

    def on_list(self, msg: m.MAVLink_message, addr: Address) -> None:
        for i in range(len(self.table)):
            self._value(i, addr)

    def on_read(self, msg: m.MAVLink_message, addr: Address) -> None:
        name = _name(msg.param_id)
        index = msg.param_index if msg.param_index >= 0 else self.index.get(name, -1)
        if not 0 <= index < len(self.table):
            self._error(msg, addr, name, msg.param_index, m.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        self._value(index, addr)

    def on_set(self, msg: m.MAVLink_message, addr: Address) -> None:
        name = _name(msg.param_id)
        index = self.index.get(name)
        if index is None:
            self._error(msg, addr, name, -1, m.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        t = self.table[index]
        try:
            lenient = t.is_int and msg.param_type == m.MAV_PARAM_TYPE_REAL32  # MAVProxy after an FTP download
            if msg.param_type != _type(t) and not lenient:
                raise TunableError("type", f"{name}: type {msg.param_type}, expected {_type(t)}")
            self.srv.ap.set_param(name, decode(msg.param_type, msg.param_value))
        except TunableError as exc:
            self._error(msg, addr, name, index, _ERROR[exc.code])
            self.srv.statustext(f"Param refused: {exc}", "warning")
        self._value(index)  # to every peer: the value now in force
