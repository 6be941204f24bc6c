"""MAVLink addresses: pymavlink's (``udpin:HOST:PORT``) or MAVSDK's (``udpin://HOST:PORT``), checked up front.

A malformed address is an :class:`AddressError` with one readable line, before any socket is opened.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["AddressError", "to_pymavlink"]

_NETWORK = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
_MAVSDK = {"udpin": "udpin", "udpout": "udpout", "udp": "udpin", "tcpin": "tcpin", "tcpout": "tcp", "tcp": "tcp"}
_HOST = re.compile(r"^[A-Za-z0-9.\-]*$")


class AddressError(ValueError):
    """An address the view cannot use."""


def _host_port(rest: str, text: str) -> str:
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or not _HOST.match(host):
        raise AddressError(f"bad MAVLink address {text!r}: expected SCHEME:HOST:PORT with a port 1..65535")
    return f"{host or '0.0.0.0'}:{int(port)}"


def to_pymavlink(text: str) -> str:
    """The pymavlink connection string for ``text``; AddressError if it is not a usable address.

    Accepted: ``udpin:``/``udpout:``/``udp:``/``udpbcast:``/``tcp:``/``tcpin:`` + ``HOST:PORT``
    (pymavlink), ``udpin://``, ``udpout://``, ``udp://`` (listen, MAVSDK's old form), ``tcpin://``,
    ``tcpout://`` (MAVSDK), and a serial device ``serial:///dev/ttyX[:BAUD]`` or ``/dev/ttyX``.
    """
    if "://" in text:
        scheme, _, rest = text.partition("://")
        if scheme == "serial":
            return _serial(rest, text)
        if scheme not in _MAVSDK:
            raise AddressError(f"bad MAVLink address {text!r}: unknown scheme {scheme!r}")
        return f"{_MAVSDK[scheme]}:{_host_port(rest, text)}"
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _NETWORK:
        return f"{scheme}:{_host_port(rest, text)}"
    if text.startswith("/dev/"):
        return _serial(text, text)
    raise AddressError(f"bad MAVLink address {text!r}: expected udpin:HOST:PORT, udpin://HOST:PORT, tcp:HOST:PORT "
                       "or a serial device")


def _serial(rest: str, text: str) -> str:
    device, _, baud = rest.partition(":")
    if not Path(device).exists():
        raise AddressError(f"bad MAVLink address {text!r}: no serial device {device}")
    if baud and not baud.isdigit():
        raise AddressError(f"bad MAVLink address {text!r}: the baud rate must be a number")
    return f"{device},{baud}" if baud else device
