"""The MAVLink shell (SERIAL_CONTROL, device SERIAL_CONTROL_DEV_SHELL): a small read-only NuttShell.

As PX4's MAVLink shell: only the SHELL device is served, messages flagged REPLY are ignored,
typed bytes are echoed, output goes back as SERIAL_CONTROL REPLY messages of at most 70 bytes to
the sender, and a message without the RESPOND flag and without data closes the console. One
console per client (system, component), opened with NuttShell's banner and the ``nsh> `` prompt.
Bytes sent without RESPOND still reach the console but their output is dropped (MAVSDK sends the
first 70-byte pieces of a long command that way). Commands: ``help``, ``param show [-c] [NAME[*]]``
(PX4's format), ``ver all``, ``commander status``; anything else is ``nsh: <cmd>: command not found``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavquad import __version__
from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.param_formats import ParamEntry, vehicle_params

if TYPE_CHECKING:
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["Shell"]

PROMPT = "nsh> "
BANNER = f"\nNuttShell (NSH) mavquad {__version__}\n{PROMPT}"
DATA_LEN = 70  # SERIAL_CONTROL.data
LINE_MAX = 256
MAX_CONSOLES = 8
HELP = """help usage:  help [-v] [<cmd>]

Builtin Apps (read-only shell of the mavquad simulator):
  commander status           armed, mode, landed state, battery
  help                       this text
  param show [-c] [NAME[*]]  parameters, PX4's format (-c: changed from default)
  ver all                    firmware, model, SITL
"""
PARAM_USAGE = "usage: param show [-c] [NAME[*]]  (read-only: set parameters with the parameter protocol)\n"

Client = tuple[int, int]


class _Console:
    """A line editor and the commands, for one client."""

    def __init__(self, shell: Shell) -> None:
        self.shell = shell
        self.line = ""
        self.last = ""

    def feed(self, text: str) -> str:
        out: list[str] = []
        for ch in text:
            if ch in "\r\n":
                if not (ch == "\n" and self.last == "\r"):  # CR LF is one line end
                    out.append("\n" + self.shell.run(self.line) + PROMPT)
                    self.line = ""
            elif ch == "\x03":  # Ctrl-C drops the line
                out.append("^C\n" + PROMPT)
                self.line = ""
            elif ch in "\x08\x7f":
                if self.line:
                    self.line = self.line[:-1]
                    out.append("\b \b")
            elif ch.isprintable() and len(self.line) < LINE_MAX:
                self.line += ch
                out.append(ch)
            self.last = ch
        return "".join(out)


class Shell:
    """SERIAL_CONTROL's SHELL device: consoles per client and the read-only commands."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.consoles: dict[Client, _Console] = {}
        self.handlers: dict[str, Handler] = {"SERIAL_CONTROL": self.on_serial_control}

    def tick(self, wall_s: float) -> None:
        """Output goes out with each request; nothing to pace."""

    def on_serial_control(self, msg: m.MAVLink_message, addr: Address) -> None:
        if msg.device != m.SERIAL_CONTROL_DEV_SHELL or msg.flags & m.SERIAL_CONTROL_FLAG_REPLY:
            return  # other devices are not served; replies are not for us (PX4)
        if not 0 <= msg.count <= DATA_LEN:
            self.srv.link.stats["rx_bad_serial_control"] += 1
            return
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        respond = bool(msg.flags & m.SERIAL_CONTROL_FLAG_RESPOND)
        if not respond and msg.count == 0:
            self.consoles.pop(client, None)  # the client is done with the shell
            return
        out = ""
        console = self.consoles.get(client)
        if console is None:
            if len(self.consoles) >= MAX_CONSOLES:
                del self.consoles[next(iter(self.consoles))]
            console = self.consoles[client] = _Console(self)
            out = BANNER
        out += console.feed(bytes(msg.data[:msg.count]).decode("latin-1"))
        if respond:
            self._send(out, addr)

    def _send(self, text: str, addr: Address) -> None:
        raw = text.encode("utf-8", "replace")
        for i in range(0, len(raw), DATA_LEN):
            chunk = raw[i:i + DATA_LEN]
            self.srv.send(self.srv.link.encoder.serial_control_encode(
                m.SERIAL_CONTROL_DEV_SHELL, m.SERIAL_CONTROL_FLAG_REPLY, 0, 0, len(chunk),
                chunk.ljust(DATA_LEN, b"\0")), addr)

    # ---------------------------------------------------------------- commands
    def run(self, line: str) -> str:
        """The output of one command line."""
        words = line.split()
        if not words:
            return ""
        cmd, args = words[0], words[1:]
        if cmd == "help":
            return HELP
        if cmd == "param":
            return self._param(args)
        if cmd == "ver":
            return self._ver() if args == ["all"] else "usage: ver all\n"
        if cmd == "commander":
            return self._status() if args == ["status"] else "usage: commander status  (read-only shell)\n"
        return f"nsh: {cmd}: command not found\n"

    def _param(self, args: list[str]) -> str:
        if not args or args[0] != "show":
            return PARAM_USAGE
        rest = args[1:]
        changed_only = bool(rest) and rest[0] == "-c"
        rest = rest[1:] if changed_only else rest
        if len(rest) > 1:
            return PARAM_USAGE
        pattern = rest[0].upper() if rest else "*"
        if "*" in pattern[:-1]:
            return "WARN  [param] * symbol only allowed at end of search string\n"
        params = vehicle_params(self.srv.ap.values)
        lines = ["Symbols: x = used, + = saved, * = unsaved"]
        for i, p in enumerate(params):
            if _matches(p.name, pattern) and not (changed_only and not _changed(p)):
                lines.append(f"x {'+' if _changed(p) else ' '} {p.name} [{i},{i}] : {_value(p)}")
        lines.append(f"\n {len(params)}/{len(params)} parameters used.")
        return "\n".join(lines) + "\n"

    def _ver(self) -> str:
        model = int(self.srv.ap.values["SIM_MODEL"])
        return (f"HW arch: MAVQUAD_SITL\nFW version: mavquad {__version__} (alpha)\n"
                f"Vehicle: quadrotor, Model {model} ({'simple' if model == 1 else 'full'}), "
                f"{self.srv.ap.values['SIM_MASS_KG']:.3f} kg\nOS: SITL (simulated vehicle, no hardware)\n")

    def _status(self) -> str:
        ap = self.srv.ap
        b = ap.battery
        return (f"Armed: {'yes' if ap.armed else 'no'}\nNavigation mode: {ap.mode.name}\n"
                f"Landed state: {ap.landed.name}\nCrashed: {ap.crashed.value if ap.crashed is not None else 'no'}\n"
                f"Battery: {b.voltage_v:.2f} V, {b.current_a:.2f} A, {round(b.remaining * 100)} % remaining\n")


def _matches(name: str, pattern: str) -> bool:
    """PX4's ``param show`` match: case-insensitive, exact, or a prefix before a final ``*``."""
    return name.startswith(pattern[:-1]) if pattern.endswith("*") else name == pattern


def _changed(p: ParamEntry) -> bool:
    return not math.isnan(p.default) and p.value != p.default


def _value(p: ParamEntry) -> str:
    return str(int(p.value)) if p.is_int else f"{p.value:.4f}"
