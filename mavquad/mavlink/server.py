"""One vehicle's MAVLink side: dispatch by message type, the microservices, streams, heartbeat.

Dispatch is a table from message type to handler; each handler runs isolated (an exception
in one is counted and logged, never a crash or a stall). The loop that drives it (sockets,
clock, simulation) is :class:`mavquad.mavlink.loop.FleetLoop`, for one vehicle or many.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

from mavquad.autopilot.modes import Outcome
from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import Clock
from mavquad.mavlink import commands, telemetry
from mavquad.mavlink.calibration import Calibration
from mavquad.mavlink.flight_log import FlightLog
from mavquad.mavlink.follow_target import FollowTargetService
from mavquad.mavlink.ftp import FtpServer
from mavquad.mavlink.link import Address, Handler, Inbound, MavLink
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.loop import FleetLoop
from mavquad.mavlink.manual_control import ManualControlInput
from mavquad.mavlink.mission import MissionProtocol
from mavquad.mavlink.offboard import OffboardService
from mavquad.mavlink.orbit import OrbitStatus
from mavquad.mavlink.params import ParamProtocol
from mavquad.mavlink.shell import Shell
from mavquad.mavlink.signing_setup import SigningSetup
from mavquad.mavlink.telemetry import Streams
from mavquad.param_file import write_param_file

__all__ = ["VehicleServer"]

log = logging.getLogger("mavquad.vehicle")

HEARTBEAT_S = 1.0  # on simulation time and, at most, on wall time
STATUSTEXT_LEN = 50
_SEVERITY = {"emergency": m.MAV_SEVERITY_EMERGENCY, "critical": m.MAV_SEVERITY_CRITICAL,
             "warning": m.MAV_SEVERITY_WARNING, "notice": m.MAV_SEVERITY_NOTICE, "info": m.MAV_SEVERITY_INFO}

class Service(Protocol):
    """A MAVLink microservice: the messages it handles and a wall-clock tick (timeouts, streams).

    Each service is its own module and talks to the vehicle through the server it is built with
    (``srv.ap``, ``srv.send``, ``srv.statustext``); it is listed once in :data:`SERVICES`.
    """

    handlers: dict[str, Handler]

    def tick(self, wall_s: float) -> None:
        """Called once per loop iteration, after the simulation slice."""
        ...


@runtime_checkable
class SimRecorder(Protocol):
    """A service that also looks at every simulation tick (flight logs); keep it cheap."""

    def on_sim_tick(self) -> None: ...


ServiceFactory = Callable[["VehicleServer"], Service]
SERVICES: tuple[ServiceFactory, ...] = (MissionProtocol, ParamProtocol, FtpServer, Shell, Calibration, FlightLog,
                                        ManualControlInput, OrbitStatus, FollowTargetService, OffboardService,
                                        SigningSetup)


class VehicleServer:
    """One autopilot on one MAVLink link, paced by one clock."""

    def __init__(self, ap: Autopilot, link: MavLink, clock: Clock, *, save_params_to: Path | None = None,
                 log_dir: Path | None = None) -> None:
        self.ap = ap
        self.link = link
        self.clock = clock
        self.save_params_to = save_params_to
        self.log_dir = log_dir  # flight logs (ULog) are written and served from here; None: no logs
        ap.epoch_unix_s = clock.unix_s() - ap.t_s
        self.streams = Streams(ap)
        self.text_listeners: list[Callable[[str, str], None]] = []  # (text, severity) of every STATUSTEXT
        self.services: list[Service] = [factory(self) for factory in SERVICES]
        self.handlers: dict[str, Handler] = {
            "COMMAND_LONG": self._on_command, "COMMAND_INT": self._on_command, "PING": self._on_ping,
            "HEARTBEAT": self._on_heartbeat}
        for service in self.services:
            self.handlers.update(service.handlers)
        self._sim_hooks = [s.on_sim_tick for s in self.services if isinstance(s, SimRecorder)]
        self._hb_sim = -math.inf
        self._hb_wall = -math.inf
        self._state = (ap.armed, ap.mode)
        self._text_id = 0
        self._deferred: list[m.MAVLink_message] = []
        self._loop: FleetLoop | None = None

    # ------------------------------------------------------------------ sending
    def send(self, msg: m.MAVLink_message, to: Address | None = None) -> None:
        """Send ``msg``; with an injected link failure only command ACKs go out (so that OK can restore it)."""
        if self.ap.failures.link_off and msg.get_msgId() != m.MAVLINK_MSG_ID_COMMAND_ACK:
            self.link.stats["tx_link_failure"] += 1
            return
        self.link.send(msg, to, self.clock.unix_s())

    def send_message(self, msg_id: int) -> bool:
        """Send message ``msg_id`` now (REQUEST_MESSAGE); False if the vehicle cannot produce it."""
        if msg_id not in telemetry.BUILDERS or not self.streams.available(msg_id):
            return False
        self.send_after_ack(telemetry.build(msg_id, self.link.encoder, self.ap))
        return True

    def send_after_ack(self, msg: m.MAVLink_message) -> None:
        """Queue ``msg`` to follow the COMMAND_ACK being prepared."""
        self._deferred.append(msg)

    def _flush_deferred(self) -> None:
        """Messages a command asked for go out after its ACK (any order works for MAVSDK; this suits all)."""
        while self._deferred:
            self.send(self._deferred.pop(0))

    def statustext(self, text: str, severity: str = "info") -> None:
        """STATUSTEXT, split into 50-character chunks with an id when longer."""
        chunks = [text[i:i + STATUSTEXT_LEN] for i in range(0, len(text), STATUSTEXT_LEN)] or [""]
        self._text_id = (self._text_id % 65535) + 1 if len(chunks) > 1 else 0
        for seq, chunk in enumerate(chunks):
            self.send(self.link.encoder.statustext_encode(_SEVERITY[severity], chunk.encode(), self._text_id, seq))
        for listener in self.text_listeners:
            listener(text, severity)
        log.info("%s", text)

    def heartbeat(self) -> None:
        self.send(telemetry.heartbeat(self.link.encoder, self.ap))
        self._hb_sim, self._hb_wall = self.ap.t_s, self.clock.wall_s()

    def stagger(self, phase: float) -> None:
        """After the first HEARTBEAT, keep this vehicle's heartbeat and streams ``phase`` (0..1) of a period
        off the others' (a fleet's vehicles start together and would otherwise all send on one tick)."""
        self._hb_sim -= phase * HEARTBEAT_S
        self._hb_wall -= phase * HEARTBEAT_S
        self.streams.stagger(phase)

    def set_mission_current(self, seq: int) -> Outcome:
        out = self.ap.set_current(seq)
        self._flush_events()
        return out

    def save_params(self) -> bool:
        if self.save_params_to is None:
            return False
        write_param_file(self.save_params_to, self.ap.values)
        return True

    # ------------------------------------------------------------------ receiving
    def _dispatch(self, inbound: Inbound) -> None:
        handler = self.handlers.get(inbound.msg.get_type())
        if handler is None:
            self.link.stats["rx_unhandled"] += 1
            return
        try:
            handler(inbound.msg, inbound.addr)
        except Exception:  # isolate: one bad message must not stop the vehicle
            self.link.stats["handler_error"] += 1
            log.exception("handler for %s failed", inbound.msg.get_type())

    def _on_command(self, msg: m.MAVLink_message, addr: Address) -> None:
        target_comp = msg.target_component
        if target_comp not in (0, self.link.compid):
            return
        cmd = commands.Command.from_int(msg) if msg.get_type() == "COMMAND_INT" else commands.Command.from_long(msg)
        try:
            result, reason = commands.handle(self, cmd)
        except Exception:  # a handler bug still gets its one ACK, and the vehicle flies on
            self.link.stats["handler_error"] += 1
            log.exception("command %d failed", cmd.command)
            result, reason = m.MAV_RESULT_FAILED, f"Command {cmd.command} failed: internal error"
            self._deferred.clear()
        self.send(self.link.encoder.command_ack_encode(cmd.command, result, 0, 0, msg.get_srcSystem(),
                                                       msg.get_srcComponent()), addr)
        self._flush_deferred()
        if reason:
            self.statustext(reason, "warning" if result != m.MAV_RESULT_ACCEPTED else "info")
        self._after_change()

    def _on_heartbeat(self, msg: m.MAVLink_message, addr: Address) -> None:
        """A ground station's heartbeat keeps the data link alive (NAV_DLL_ACT; PX4 counts MAV_TYPE_GCS only)."""
        if msg.type == m.MAV_TYPE_GCS:
            self.ap.gcs_heartbeat()

    def _on_ping(self, msg: m.MAVLink_message, addr: Address) -> None:
        if msg.target_system == 0:
            self.send(self.link.encoder.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                    msg.get_srcComponent()), addr)

    # ------------------------------------------------------------------ stepping
    def _flush_events(self) -> None:
        ap = self.ap
        while ap.events:
            severity, text = ap.events.popleft()
            self.statustext(text, severity)
        while ap.mission_events:
            kind, seq = ap.mission_events.popleft()
            if kind == "reached":
                self.send(self.link.encoder.mission_item_reached_encode(seq))
            else:
                self.send(telemetry.mission_current(self.link.encoder, ap))

    def _after_change(self) -> None:
        """Events out; an extra HEARTBEAT when arming or mode changed (MAVSDK reads both from it)."""
        ap = self.ap
        if ap.events or ap.mission_events:
            self._flush_events()
        if ap.armed is not self._state[0] or ap.mode is not self._state[1]:
            self._state = (ap.armed, ap.mode)
            self.heartbeat()

    def _stream(self, wall_s: float) -> None:
        """Streams due on simulated time; the heartbeat on simulated and on wall time."""
        ap = self.ap
        t = ap.flight.t_s
        if t >= self.streams.next_s:
            enc = self.link.encoder
            for msg_id in self.streams.due(t):
                self.send(telemetry.build(msg_id, enc, ap))
        if t - self._hb_sim >= HEARTBEAT_S or wall_s - self._hb_wall >= HEARTBEAT_S:
            self.heartbeat()

    def receive(self, wall_s: float, unix_s: float) -> None:
        """Drain this vehicle's socket and dispatch what arrived."""
        for inbound in self.link.poll(wall_s, unix_s):
            self._dispatch(inbound)

    def after_tick(self, wall_s: float) -> None:
        """After each simulation tick: the flight-log hooks, events, streams due (a few comparisons when
        nothing is: this runs for every vehicle of a fleet on every tick)."""
        for hook in self._sim_hooks:
            hook()
        self._after_change()
        self._stream(wall_s)

    def housekeeping(self, wall_s: float, services_due: bool, ticked: bool = False) -> None:
        """After each loop iteration: streams (unless a tick just looked at them), and service timeouts and
        peer pruning when ``services_due``."""
        if not ticked:
            self._stream(wall_s)
        if services_due:
            for service in self.services:
                service.tick(wall_s)
            self.link.prune(wall_s)

    def poll(self) -> None:
        """One loop iteration of this vehicle alone (:class:`mavquad.mavlink.loop.FleetLoop` of one)."""
        self._own_loop().poll()

    def serve(self, should_stop: Callable[[], bool], until_sim_s: float = math.inf) -> None:
        """Run until ``should_stop()`` or simulated time reaches ``until_sim_s``."""
        self._own_loop().serve(should_stop, until_sim_s)

    def _own_loop(self) -> FleetLoop:
        if self._loop is None:
            self._loop = FleetLoop([self], self.clock)
        return self._loop
