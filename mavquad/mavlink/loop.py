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
SERVICE_PERIOD_S = 0.005  # microservice timeouts and peer pruning are looked at this often (wall s)


class FleetLoop:
    """``servers`` (one per vehicle) on ``clock``; their autopilots form one :class:`Fleet` (or ``fleet``)."""

    def __init__(self, servers: Sequence[VehicleServer], clock: Clock, fleet: Fleet | None = None) -> None:
        self.servers = list(servers)
        self.clock = clock
        self.fleet = fleet or Fleet([s.ap for s in self.servers])
        self._selector = selectors.DefaultSelector()
        for server in self.servers:
            self._selector.register(server.link.sock, selectors.EVENT_READ, server)
        self._services_s = -math.inf

    def _readable(self, timeout_s: float) -> list[VehicleServer]:
        with contextlib.suppress(OSError, ValueError):  # a socket closed under us (shutdown)
            return [key.data for key, _ in self._selector.select(timeout_s)]
        return []

    def poll(self) -> None:
        """One iteration: inbound messages, simulation up to the clock's target, streams, services."""
        clock, fleet = self.clock, self.fleet
        wall, unix = clock.wall_s(), clock.unix_s()
        for server in self._readable(0.0):
            server.receive(wall, unix)
        target = clock.sim_target_s(fleet.t_s)
        servers = self.servers
        while fleet.t_s + 0.5 * fleet.tick_s <= target:
            fleet.tick()
            now = clock.wall_s()
            for server in servers:
                server.after_tick(now)
            if now - wall > SLICE_S:
                break
        now = clock.wall_s()
        services_due = now - self._services_s >= SERVICE_PERIOD_S
        if services_due:
            self._services_s = now
        for server in servers:
            server.housekeeping(now, services_due)

    def serve(self, should_stop: Callable[[], bool], until_sim_s: float = math.inf) -> None:
        """Run until ``should_stop()`` or simulated time reaches ``until_sim_s``."""
        for server in self.servers:
            server.heartbeat()
        fleet = self.fleet
        while not should_stop() and fleet.t_s < until_sim_s:
            self.poll()
            if fleet.t_s + fleet.tick_s <= self.clock.sim_target_s(fleet.t_s):
                continue  # behind: no waiting
            self._readable(IDLE_S)

    def close(self) -> None:
        self._selector.close()
