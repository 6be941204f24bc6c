"""The vehicle loop for one vehicle or N: read every socket, advance the simulation, stream, heartbeat.

One loop, one clock: each iteration reads the sockets that have datagrams (one selector over all
vehicles' sockets), advances the whole fleet in navigation periods up to where the clock says
simulated time should be (in slices of at most ``SLICE_S`` of wall time, so that inbound messages
are answered within milliseconds at any speedup), lets each vehicle stream what is due, and
ticks the microservices' timeouts every ``SERVICE_PERIOD_S`` of wall time.
"""

from __future__ import annotations

import contextlib
import math
import selectors
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from mavquad.autopilot.fleet import Fleet
from mavquad.clock import Clock

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["IDLE_S", "SLICE_S", "FleetLoop"]

SLICE_S = 0.002  # wall time spent simulating before the sockets are looked at again (bounds ack latency)
IDLE_S = 0.02  # longest wait when caught up (a datagram ends it at once)
SERVICE_PERIOD_S = 0.005  # microservice timeouts and peer pruning: this often for one vehicle (wall s)
FLEET_SERVICE_PERIOD_S = 0.02  # ... and for each vehicle of a fleet, the vehicles spread over the period


class FleetLoop:
    """``servers`` (one per vehicle) on ``clock``; their autopilots form one :class:`Fleet` (or ``fleet``)."""

    def __init__(self, servers: Sequence[VehicleServer], clock: Clock, fleet: Fleet | None = None) -> None:
        self.servers = list(servers)
        self.clock = clock
        self.fleet = fleet or Fleet([s.ap for s in self.servers])
        self._selector = selectors.DefaultSelector()
        for server in self.servers:
            self._selector.register(server.link.sock, selectors.EVENT_READ, server)
        n = len(self.servers)
        self._service_period = SERVICE_PERIOD_S if n == 1 else FLEET_SERVICE_PERIOD_S
        start = clock.wall_s()
        self._services_due = [start + self._service_period * i / n for i in range(n)]

    def _readable(self, timeout_s: float) -> list[VehicleServer]:
        with contextlib.suppress(OSError, ValueError):  # a socket closed under us (shutdown)
            return [key.data for key, _ in self._selector.select(timeout_s)]
        return []

    def poll(self, readable: list[VehicleServer] | None = None) -> None:
        """One iteration: inbound messages (``readable``: the servers a wait just found with data; None: look
        now), simulation up to the clock's target, streams, services."""
        clock, fleet = self.clock, self.fleet
        wall, unix = clock.wall_s(), clock.unix_s()
        for server in self._readable(0.0) if readable is None else readable:
            server.receive(wall, unix)
        target = clock.sim_target_s(fleet.t_s)
        servers = self.servers
        ticked = False
        while fleet.t_s + 0.5 * fleet.tick_s <= target:
            fleet.tick()
            ticked = True
            now = clock.wall_s()
            for server in servers:
                server.after_tick(now)
            if now - wall > SLICE_S:
                break
        now = clock.wall_s()
        due, period = self._services_due, self._service_period
        for i, server in enumerate(servers):
            services = now >= due[i]
            if services:
                nxt = due[i] + period
                due[i] = nxt if nxt > now else now + period  # behind: no burst of catch-up ticks
            server.housekeeping(now, services, ticked)

    def serve(self, should_stop: Callable[[], bool], until_sim_s: float = math.inf) -> None:
        """Run until ``should_stop()`` or simulated time reaches ``until_sim_s``."""
        n = len(self.servers)
        for i, server in enumerate(self.servers):
            server.heartbeat()
            if i:
                server.stagger(i / n)
        fleet = self.fleet
        readable: list[VehicleServer] | None = None
        while not should_stop() and fleet.t_s < until_sim_s:
            self.poll(readable)
            readable = None
            if fleet.t_s + fleet.tick_s <= self.clock.sim_target_s(fleet.t_s):
                continue  # behind: no waiting
            readable = self._readable(IDLE_S)  # what woke the wait is read by the next poll

    def close(self) -> None:
        self._selector.close()
