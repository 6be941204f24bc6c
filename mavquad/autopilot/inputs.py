"""Streams of operator input (offboard setpoints, sticks, a follow-me target), stamped on simulation time.

The MAVLink layer pushes validated, SI-unit values; flight tasks read the latest and ask whether
the stream is alive. PX4 decides "offboard is available" by the setpoint rate (at least 2 Hz) and
"lost" by the age of the last one (COM_OF_LOSS_T, COM_RC_LOSS_T): both questions are here.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Generic, TypeVar

__all__ = ["InputStream"]

T = TypeVar("T")


class InputStream(Generic[T]):
    """The latest value of one input and the arrival times of the last few."""

    def __init__(self, history: int = 4) -> None:
        self.value: T | None = None
        self.t_s = -math.inf
        self._times: deque[float] = deque(maxlen=history)

    def push(self, value: T, t_s: float) -> None:
        self.value, self.t_s = value, t_s
        self._times.append(t_s)

    def age_s(self, t_s: float) -> float:
        """Simulated seconds since the last value (inf if none ever came)."""
        return t_s - self.t_s

    def arriving(self, t_s: float, min_rate_hz: float) -> bool:
        """True if the last two values came within ``1/min_rate_hz`` and the newest is that recent."""
        period = 1.0 / min_rate_hz
        times = self._times
        return len(times) >= 2 and times[-1] - times[-2] <= period and t_s - times[-1] <= period

    def clear(self) -> None:
        self.value, self.t_s = None, -math.inf
        self._times.clear()
