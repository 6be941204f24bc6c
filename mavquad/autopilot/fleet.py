"""Many autopilots on one clock: every vehicle's controller and physics in one compiled call per period.

A :class:`Fleet` binds its autopilots to one :class:`~mavquad.inner_loop.ControlRows` (a fleet is a
batch dimension of the numerics) and steps them together: each vehicle's outer loop (navigation,
modes, landing; Python) writes its row, one :func:`~mavquad.inner_loop.step` advances all rows,
each vehicle then reads its row back. Optional collision detection treats each vehicle as a sphere
of its rotor span (``docs/fleet.md``). Nothing here touches the network.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mavquad.autopilot.vehicle import Autopilot, tick_all
from mavquad.inner_loop import ControlRows

__all__ = ["Fleet"]


class Fleet:
    """``autopilots`` (one physics rate and controller rate for all) stepped as one batch.

    ``offsets_ned`` places each vehicle's local frame (its home) in a common frame, for collisions.
    """

    def __init__(self, autopilots: Sequence[Autopilot], offsets_ned: Sequence[tuple[float, float, float]] = (),
                 *, collide: bool = False) -> None:
        if not autopilots:
            raise ValueError("a fleet needs at least one vehicle")
        first = autopilots[0]
        for ap in autopilots:
            if (ap.dt_s, ap.flight.controller_every, ap.nav_ticks) != (first.dt_s, first.flight.controller_every,
                                                                       first.nav_ticks):
                raise ValueError("every vehicle of a fleet needs the same physics and controller rates")
        self.autopilots = list(autopilots)
        self.rows = ControlRows(len(self.autopilots)) if len(self.autopilots) > 1 else first._rows
        for i, ap in enumerate(self.autopilots):
            if ap._rows is not self.rows:
                ap._bind(self.rows, i)
        self.offsets = np.array(offsets_ned or [(0.0, 0.0, 0.0)] * len(self.autopilots), dtype=float)
        if self.offsets.shape != (len(self.autopilots), 3):
            raise ValueError("one offset per vehicle")
        self.collide = collide
        self._radius = np.array([_sphere_radius_m(ap) for ap in self.autopilots])
        self.collisions: list[tuple[int, int, float]] = []  # (i, j, simulated time) of every collision

    @property
    def t_s(self) -> float:
        return self.autopilots[0].t_s

    @property
    def tick_s(self) -> float:
        return self.autopilots[0].tick_s

    def tick(self) -> None:
        """One navigation period for every vehicle."""
        aps = self.autopilots
        tick_all(aps, self.rows)
        if self.collide and len(aps) > 1:
            self._check_collisions()

    def _check_collisions(self) -> None:
        """Any two vehicles (one of them in the air) whose spheres overlap end their flights as a crash."""
        aps = self.autopilots
        flying = np.array([ap.crashed is None and ap.in_air for ap in aps])
        if not flying.any():
            return
        alive = np.array([ap.crashed is None for ap in aps])
        pos = self.rows.x[:, :3] + self.offsets
        idx = np.flatnonzero(alive)
        p = pos[idx]
        d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))
        reach = self._radius[idx][:, None] + self._radius[idx][None, :]
        hit = (d < reach) & np.triu(np.ones_like(d, dtype=bool), 1) & (flying[idx][:, None] | flying[idx][None, :])
        for a, b in zip(*np.nonzero(hit), strict=True):
            i, j = int(idx[a]), int(idx[b])
            self.collisions.append((i, j, self.t_s))
            for me, other in ((i, j), (j, i)):
                aps[me].crash_collision(f"collision with vehicle {other + 1} ({d[a, b]:.2f} m apart)")


def _sphere_radius_m(ap: Autopilot) -> float:
    """Half the rotor span: the arm (centre to rotor hub) plus the rotor radius."""
    v = ap.model.vehicle
    return v.frame.arm_length_m + v.rotor.radius_m
