"""The injected clocks: the only module that reads wall time or sleeps.

A clock answers two questions for the vehicle loop: what wall time is it (protocol timeouts,
heartbeat liveness, pacing) and how far should simulated time have got by now. ``PacedClock``
runs simulated time at ``speedup`` times wall time with ArduPilot-style sleep debt (a late
loop catches up, but never by more than ``MAX_LAG_S``: a stalled host slows the sim instead of
jumping it). ``LockstepClock`` lets a test decide: simulated time moves only when ``advance`` is
called, while wall time stays real so that protocol timeouts behave as on a real link.
"""

from __future__ import annotations

import time
from typing import Protocol

__all__ = ["Clock", "LockstepClock", "PacedClock"]

MAX_LAG_S = 0.1  # wall seconds of simulation the pacer may fall behind before it lets go


class Clock(Protocol):
    def wall_s(self) -> float:
        """Monotonic wall time, s."""
        ...

    def unix_s(self) -> float:
        """Wall time since the epoch, s (tlog timestamps)."""
        ...

    def sim_target_s(self, sim_now_s: float) -> float:
        """Simulated time the loop should reach now, given where it is."""
        ...

    def sleep(self, seconds: float) -> None: ...


class PacedClock:
    """Simulated time = ``speedup`` x wall time since start (``speedup`` inf: as fast as possible)."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = speedup
        self._wall0 = time.monotonic()
        self._sim0 = 0.0

    def wall_s(self) -> float:
        return time.monotonic()

    def unix_s(self) -> float:
        return time.time()

    def sim_target_s(self, sim_now_s: float) -> float:
        if self.speedup == float("inf"):
            return sim_now_s + 0.02
        target = self._sim0 + (time.monotonic() - self._wall0) * self.speedup
        if target - sim_now_s > MAX_LAG_S * self.speedup:  # too far behind: re-anchor, let go
            self._wall0 = time.monotonic()
            self._sim0 = target = sim_now_s + MAX_LAG_S * self.speedup
        return target

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class LockstepClock:
    """Simulated time advances only by :meth:`advance`; wall time is real."""

    def __init__(self) -> None:
        self._target = 0.0

    def advance(self, seconds: float) -> None:
        self._target += seconds

    def wall_s(self) -> float:
        return time.monotonic()

    def unix_s(self) -> float:
        return time.time()

    def sim_target_s(self, sim_now_s: float) -> float:
        return self._target

    def sleep(self, seconds: float) -> None:
        """Lockstep never waits on the wall clock."""
