"""Streams of operator input (offboard setpoints, sticks, a follow-me target), stamped on simulated time.

The MAVLink layer pushes validated, SI-unit values; flight tasks read the latest and ask how old
it is. PX4 decides both "offboard/manual is available" (a value within one 2 Hz period) and
"lost" (COM_OF_LOSS_T, COM_RC_LOSS_T) by that age.
"""

from __future__ import annotations

import math
from typing import Generic, TypeVar

__all__ = ["InputStream"]

T = TypeVar("T")


class InputStream(Generic[T]):
    """The latest value of one input and when it arrived (simulated s)."""

    def __init__(self) -> None:
        self.value: T | None = None
        self.t_s = -math.inf

    def push(self, value: T, t_s: float) -> None:
        self.value, self.t_s = value, t_s

    def age_s(self, t_s: float) -> float:
        """Simulated seconds since the last value (inf if none ever came)."""
        return t_s - self.t_s
