"""The closed loop: fixed-step RK4 physics, a sampled controller, ground contact, crash detection.

:class:`Flight` is the steppable core that the MAVLink vehicle drives one physics step at a time;
:func:`simulate` runs it against a time-varying reference and returns arrays. Time is whatever
the caller says it is: nothing here reads a clock.

Ground (z = 0 in NED, z > 0 below ground): a step that ends below ground is a touchdown. It
is a crash if the descent speed exceeds ``max_impact_speed_m_s`` or the tilt exceeds
``max_touchdown_tilt_deg``; otherwise the vehicle is put on the ground at rest, level, keeping
its heading (friction), until the thrust lifts it again. In the air, a tilt beyond
``max_tilt_deg`` is loss of control, and a non-finite state is divergence.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mavquad.control.controllers import Controller
from mavquad.control.reference import ControlSetpoint, Setpoint
from mavquad.models import Model, kernels
from mavquad.state import FloatArray
from mavquad.wind import WindField

__all__ = ["STATUS_END", "ContactLimits", "EndReason", "Flight", "SimResult", "simulate"]


class EndReason(enum.Enum):
    """Why a run ended."""

    COMPLETED = "completed"
    CRASH_IMPACT = "crash: ground impact"
    CRASH_ATTITUDE = "crash: attitude beyond limit (loss of control)"
    DIVERGED = "diverged: non-finite state"
    CRASH_COLLISION = "crash: collision with another vehicle"


@dataclass(frozen=True, slots=True, kw_only=True)
class ContactLimits:
    """Ground contact and crash thresholds."""

    ground: bool = True
    max_impact_speed_m_s: float = 2.0
    max_touchdown_tilt_deg: float = 30.0
    max_tilt_deg: float = 80.0


STATUS_END = {  # a kernel status -> why the flight ended
    kernels.STATUS_IMPACT: EndReason.CRASH_IMPACT, kernels.STATUS_ATTITUDE: EndReason.CRASH_ATTITUDE,
    kernels.STATUS_DIVERGED: EndReason.DIVERGED}


@dataclass
class Flight:
    """Mutable simulation state: the vehicle's state, rotor speeds, time and contact.

    Each :meth:`tick` samples the controller once and holds its rotor command (zero-order hold)
    for ``controller_every`` physics steps, integrated in one compiled call.
    """

    model: Model
    controller: Controller | Callable[[FloatArray, ControlSetpoint], FloatArray]
    x: FloatArray
    dt_s: float = 1e-3
    controller_every: int = 1  # physics steps per controller sample
    limits: ContactLimits = field(default_factory=ContactLimits)
    t_s: float = 0.0
    steps: int = 0
    w: FloatArray = field(default_factory=lambda: np.zeros(4))
    on_ground: bool = False
    end: EndReason | None = None

    def __post_init__(self) -> None:
        self.x = np.array(self.x, dtype=float)
        self.on_ground = self.limits.ground and self.x[2] >= 0.0
        lim = self.limits
        self._contact = np.array([float(lim.ground), lim.max_impact_speed_m_s,
                                  math.cos(math.radians(lim.max_touchdown_tilt_deg)),
                                  math.cos(math.radians(lim.max_tilt_deg))])

    @property
    def contact(self) -> FloatArray:
        """The contact limits as the kernels read them (``models.kernels.C_*``)."""
        return self._contact

    @property
    def tick_s(self) -> float:
        """Simulated time of one tick (one controller period)."""
        return self.dt_s * self.controller_every

    def tick(self, sp: ControlSetpoint) -> EndReason | None:
        """Sample the controller towards ``sp`` and advance one controller period; the end reason if it ended."""
        if self.end is not None:
            return self.end
        self.w = np.asarray(self.controller(self.x, sp), dtype=float)
        x, taken, status, self.on_ground = kernels.advance(
            self.model.kind, self.x, self.w, self.model.plant, self.dt_s, self.controller_every,
            self.on_ground, self._contact)
        self.x = x
        self.steps += taken
        self.t_s = self.steps * self.dt_s
        if status != kernels.STATUS_OK:
            self.end = STATUS_END[status]
        return self.end


@dataclass(frozen=True, slots=True)
class SimResult:
    """A run as arrays sampled at the log rate, and how it ended."""

    t: FloatArray  # (n,) s
    x: FloatArray  # (n, 12) state, mavquad.state layout
    w: FloatArray  # (n, 4) signed rotor speeds, rad/s
    ref_pos_ned: FloatArray  # (n, 3)
    ref_yaw: FloatArray  # (n,)
    end: EndReason
    end_time_s: float

    @property
    def completed(self) -> bool:
        return self.end is EndReason.COMPLETED


def simulate(model: Model, controller: Controller, reference: Callable[[float], Setpoint],
             x0: FloatArray, duration_s: float, *, dt_s: float = 1e-3, controller_rate_hz: float = 0.0,
             log_rate_hz: float = 100.0, limits: ContactLimits | None = None,
             progress: Callable[[float], None] | None = None, wind: WindField | None = None) -> SimResult:
    """Fly ``reference`` from ``x0`` for ``duration_s``; ``controller_rate_hz`` 0 = every step.

    The reference is sampled whenever the controller runs. ``progress(t)`` is called at the log rate.
    ``wind`` is sampled along the path once per controller period and held over it (the model's
    plant vector carries it; calm air when None).
    """
    every = 1 if controller_rate_hz <= 0 else max(1, round(1.0 / (controller_rate_hz * dt_s)))
    flight = Flight(model, controller, np.asarray(x0, float), dt_s, every, limits or ContactLimits())
    n_ticks = round(duration_s / flight.tick_s)
    log_every = max(1, round(1.0 / (log_rate_hz * flight.tick_s)))
    ts, xs, ws, rp, ry = [0.0], [flight.x.copy()], [np.zeros(4)], [], []
    sp = reference(0.0)
    rp.append(sp.pos_ned)
    ry.append(sp.yaw_rad)
    for i in range(n_ticks):
        if wind is not None:
            x = flight.x
            model.plant[kernels.WIND:kernels.WIND + 3] = wind.sample(flight.t_s, x[:3].tolist(), x[6:9].tolist(),
                                                                     flight.tick_s)
        sp = reference(flight.t_s)
        end = flight.tick(sp)
        if end is not None or (i + 1) % log_every == 0:
            ts.append(flight.t_s)
            xs.append(flight.x.copy())
            ws.append(flight.w.copy())
            rp.append(sp.pos_ned)
            ry.append(sp.yaw_rad)
            if progress is not None:
                progress(flight.t_s)
        if end is not None:
            break
    ws[0] = ws[1] if len(ws) > 1 else ws[0]
    return SimResult(np.array(ts), np.array(xs), np.array(ws), np.array(rp), np.array(ry),
                     flight.end or EndReason.COMPLETED, flight.t_s)
