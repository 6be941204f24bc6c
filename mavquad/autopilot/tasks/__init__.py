"""Flight tasks: the flight modes that compute their own setpoint every tick, one module each.

The AUTO modes (hold, takeoff, mission, RTL, land) are the navigator's and live in
:mod:`mavquad.autopilot.vehicle`; every other mode is a :class:`FlightTask` here, entered through
:data:`TASKS` (DO_SET_MODE) or built by a command (DO_ORBIT) and handed to
:meth:`Autopilot.start_task`. A task reads the vehicle through the narrow :class:`TaskVehicle`
view and returns what the controller tracks; it never changes the vehicle's mode itself: when its
input is lost it says which mode to fall back to, and the autopilot switches.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from mavquad.autopilot.modes import Mode, Outcome
from mavquad.autopilot.tasks import follow_me, manual, offboard

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot
    from mavquad.control.reference import ControlSetpoint

__all__ = ["TASKS", "FlightTask", "TaskFactory"]


class FlightTask(Protocol):
    """One flight mode's setpoint generator."""

    mode: Mode

    def update(self, ap: Autopilot, dt_s: float) -> ControlSetpoint:
        """The setpoint for the next ``dt_s`` of flight (may advance ``ap.follower``)."""
        ...

    def input_lost(self, ap: Autopilot) -> tuple[Mode, str] | None:
        """The mode to fall back to and why, once this task's input stream is lost; None while alive."""
        ...


TaskFactory = Callable[["Autopilot"], "FlightTask | Outcome"]
"""Builds the task for a DO_SET_MODE, or returns the refusal (e.g. offboard without setpoints)."""

TASKS: dict[Mode, TaskFactory] = {
    Mode.POSCTL: manual.position_task,
    Mode.ALTCTL: manual.altitude_task,
    Mode.STABILIZED: manual.stabilized_task,
    Mode.OFFBOARD: offboard.start,
    Mode.FOLLOW_ME: follow_me.follow_me,
}
