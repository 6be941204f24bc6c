"""One whole flight in one compiled call: reference, controller, RK4 physics, ground, crashes, metrics.

:func:`fly` is :func:`mavquad.simulate.simulate` without the Python loop: the waypoint reference is
packed into arrays (:func:`pack_reference`) and sampled in compiled code, the controller's own
constant vector drives the compiled law and mixer (``control.kernels``), and the physics is the
same ``models.kernels.advance`` that :class:`mavquad.simulate.Flight` calls, with the command held
for ``controller_every`` steps. Every operation is the one ``simulate`` does, in the same order,
so the numbers are the same (docs/batch.md says how that is kept and tested).

The figures of merit are accumulated on the fly, on the controller-sample grid: the samples are the
state at each controller sample time t_k against the reference at t_k, plus the final state against
the reference at the end time (a ``simulate`` run logged at the controller rate holds exactly these
states). The trajectory is kept only when asked (``log_rate_hz``), with ``simulate``'s layout.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from mavquad.control import kernels as ck
from mavquad.control.controllers import Cascade, PaperPD
from mavquad.control.reference import WaypointReference
from mavquad.models import Model
from mavquad.models import kernels as mk
from mavquad.simulate import ContactLimits, EndReason, SimResult
from mavquad.state import N_STATES, FloatArray

__all__ = ["END_REASONS", "SUMMARY_FIELDS", "FlightSummary", "PackedFlight", "fly", "fly_packed", "log_rows",
           "pack_flight", "pack_reference", "reference_at", "trajectory_from_log"]

LAW_PAPER_PD, LAW_CASCADE = range(2)
PROFILES = ("minjerk", "step")  # WaypointReference's profiles; a profile's code is its index
PROFILE_STEP = PROFILES.index("step")
KNOT_T, KNOT_POS, KNOT_YAW, KNOT_COLS = 0, 1, 4, 5  # a knot row: t_s, n, e, d (m), yaw (rad)
N_SP = 11  # ``control.kernels`` SP_POSITION vector; the acceleration slots stay 0, as WaypointReference gives
N_K = ck.PD_MIXER + ck.MIXER_SLOTS  # the longest constant vector (the paper PD's)
# summary-vector slots, in FlightSummary's field order
S_OUTCOME, S_END_TIME, S_RMS, S_MAX, S_FINAL, S_HEADING, S_TILT, S_SATURATED, N_SUMMARY = range(9)
# log columns: t, state, rotor speeds, reference position and yaw (SimResult's arrays side by side)
L_T, L_X, L_W, L_REF, L_YAW, LOG_COLS = 0, 1, 1 + N_STATES, 5 + N_STATES, 8 + N_STATES, 9 + N_STATES
# outcome code (models.kernels.STATUS_*) -> why the flight ended
END_REASONS = (EndReason.COMPLETED, EndReason.CRASH_IMPACT, EndReason.CRASH_ATTITUDE, EndReason.DIVERGED)


@njit(cache=True)
def _hold_knot(knots: np.ndarray, j: int, sp: np.ndarray) -> None:
    """Setpoint at rest on knot ``j``."""
    for i in range(3):
        sp[i] = knots[j, KNOT_POS + i]
        sp[3 + i] = 0.0
    sp[6] = knots[j, KNOT_YAW]
    sp[7] = 0.0


@njit(cache=True)
def reference_at(knots: np.ndarray, n_knots: int, profile: int, t: float, sp: np.ndarray) -> None:
    """Write ``WaypointReference.__call__(t)`` as a position setpoint vector into ``sp``.

    The same arithmetic in the same order as the Python class (min-jerk blend and its rate, or the
    step to the next knot), so the setpoint is bit-identical.
    """
    if t <= knots[0, KNOT_T]:
        _hold_knot(knots, 0, sp)
        return
    for j in range(1, n_knots):
        t1 = knots[j, KNOT_T]
        if t < t1:
            if profile == PROFILE_STEP:
                _hold_knot(knots, j, sp)
                return
            t0 = knots[j - 1, KNOT_T]
            span = t1 - t0
            s = (t - t0) / span
            blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
            rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / span
            for i in range(3):
                d = knots[j, KNOT_POS + i] - knots[j - 1, KNOT_POS + i]
                sp[i] = knots[j - 1, KNOT_POS + i] + d * blend
                sp[3 + i] = d * rate
            y0, y1 = knots[j - 1, KNOT_YAW], knots[j, KNOT_YAW]
            sp[6] = y0 + (y1 - y0) * blend
            sp[7] = (y1 - y0) * rate
            return
    _hold_knot(knots, n_knots - 1, sp)


@njit(cache=True)
def _log_row(log: np.ndarray, row: int, t: float, x: np.ndarray, w: np.ndarray, sp: np.ndarray) -> None:
    log[row, L_T] = t
    for i in range(N_STATES):
        log[row, L_X + i] = x[i]
    for i in range(4):
        log[row, L_W + i] = w[i]
    for i in range(3):
        log[row, L_REF + i] = sp[i]
    log[row, L_YAW] = sp[6]


@njit(cache=True)
def fly_packed(kind: int, plant: np.ndarray, law: int, k: np.ndarray, knots: np.ndarray, n_knots: int,
               profile: int, x0: np.ndarray, dt: float, every: int, n_ticks: int, contact: np.ndarray,
               log_every: int, log: np.ndarray, summary: np.ndarray) -> int:
    """Fly one packed flight; write its summary (``S_*`` slots) and, if ``log_every`` > 0, its log rows.

    Each tick is ``Flight.tick`` as ``simulate`` drives it: the reference at t = steps * dt, the
    compiled law and mixer, ``advance`` over ``every`` steps with the command held. Logging is
    ``simulate``'s: row 0 at t = 0, then every ``log_every`` ticks and at the end, each row holding
    the state after the tick, its rotor command and the setpoint it flew to (row 0 takes row 1's
    command). ``log`` needs ``n_ticks // log_every + 2`` rows. Returns the rows written.
    """
    x = x0.copy()
    on_ground = contact[mk.C_GROUND] != 0.0 and x[2] >= 0.0
    sp = np.zeros(N_SP)
    w = np.zeros(4)
    at = ck.PD_MIXER if law == LAW_PAPER_PD else ck.CASCADE_MIXER
    w_lo, w_hi = math.sqrt(k[at + 20]), math.sqrt(k[at + 21])  # the mixer's clip, as |w| it gives
    steps = 0
    status = mk.STATUS_OK
    rows = 0
    samples = 0
    sum_e2 = 0.0
    max_e2 = 0.0
    min_cos_tilt = 1.0
    saturated_steps = 0
    if log_every > 0:
        reference_at(knots, n_knots, profile, 0.0, sp)
        _log_row(log, 0, 0.0, x, w, sp)
        rows = 1
    for i in range(n_ticks):
        reference_at(knots, n_knots, profile, steps * dt, sp)
        e2 = (x[0] - sp[0]) ** 2 + (x[1] - sp[1]) ** 2 + (x[2] - sp[2]) ** 2
        sum_e2 += e2
        max_e2 = max(max_e2, e2)
        min_cos_tilt = min(min_cos_tilt, math.cos(x[3]) * math.cos(x[4]))
        samples += 1
        if law == LAW_PAPER_PD:
            w = ck.paper_pd_rotors(x, ck.SP_POSITION, sp, k)
        else:
            w = ck.cascade_rotors(x, ck.SP_POSITION, sp, k)
        x, taken, status, on_ground = mk.advance(kind, x, w, plant, dt, every, on_ground, contact)
        steps += taken
        for j in range(4):
            if abs(w[j]) <= w_lo or abs(w[j]) >= w_hi:
                saturated_steps += taken
                break
        if log_every > 0 and (status != mk.STATUS_OK or (i + 1) % log_every == 0):
            _log_row(log, rows, steps * dt, x, w, sp)
            rows += 1
        if status != mk.STATUS_OK:
            break
    t_end = steps * dt
    reference_at(knots, n_knots, profile, t_end, sp)
    e2 = (x[0] - sp[0]) ** 2 + (x[1] - sp[1]) ** 2 + (x[2] - sp[2]) ** 2
    sum_e2 += e2
    max_e2 = max(max_e2, e2)
    min_cos_tilt = min(min_cos_tilt, math.cos(x[3]) * math.cos(x[4]))
    samples += 1
    if rows > 1:
        for j in range(4):
            log[0, L_W + j] = log[1, L_W + j]
    summary[S_OUTCOME] = status
    summary[S_END_TIME] = t_end
    summary[S_SATURATED] = saturated_steps * dt
    if status == mk.STATUS_DIVERGED:  # no finite final state: no errors to report
        for j in (S_RMS, S_MAX, S_FINAL, S_HEADING, S_TILT):
            summary[j] = math.nan
    else:
        summary[S_RMS] = math.sqrt(sum_e2 / samples)
        summary[S_MAX] = math.sqrt(max_e2)
        summary[S_FINAL] = math.sqrt(e2)
        summary[S_HEADING] = math.degrees(abs(ck.wrap_pi(x[5] - sp[6])))
        summary[S_TILT] = math.degrees(math.acos(min_cos_tilt))
    return rows


@dataclass(frozen=True, slots=True)
class FlightSummary:
    """How one flight went: the figures a parameter study tabulates.

    Errors are 3-D distances to the reference on the controller-sample grid plus the end
    (module docstring); the heading error is |wrap(yaw - yaw_ref)| at the end; tilt is the angle
    between body and world z (acos(cos roll cos pitch)); ``saturated_s`` is the time any rotor
    command sat at the mixer's speed limits. A diverged flight has NaN errors and tilt.
    """

    outcome: EndReason
    end_time_s: float
    rms_error_m: float
    max_error_m: float
    final_error_m: float
    final_heading_error_deg: float
    max_tilt_deg: float
    saturated_s: float
    trajectory: SimResult | None = None  # when logged

    @classmethod
    def from_row(cls, row: Sequence[float] | np.ndarray | np.void,
                 trajectory: SimResult | None = None) -> FlightSummary:
        """From a summary vector in the ``S_*`` slot order (the outcome as its code), or a batch table's row."""
        v = [float(row[j]) for j in range(N_SUMMARY)]
        return cls(END_REASONS[int(v[S_OUTCOME])], v[S_END_TIME], v[S_RMS], v[S_MAX], v[S_FINAL], v[S_HEADING],
                   v[S_TILT], v[S_SATURATED], trajectory)


# the summary's columns, in S_* slot order (a batch's table has these)
SUMMARY_FIELDS = tuple(f.name for f in dataclasses.fields(FlightSummary))[:N_SUMMARY]


@dataclass(frozen=True, slots=True)
class PackedFlight:
    """One flight as the compiled loop reads it (``fly_packed``'s arguments but the outputs)."""

    kind: int  # models.kernels.MODEL_*
    plant: FloatArray  # (N_PLANT,)
    law: int  # LAW_*
    k: FloatArray  # the controller's constant vector, (N_K,) at most
    knots: FloatArray  # (n_knots, KNOT_COLS)
    profile: int  # index into PROFILES
    x0: FloatArray  # (12,)
    dt: float  # s
    every: int  # physics steps per controller sample
    n_ticks: int  # controller samples
    contact: FloatArray  # models.kernels C_* slots
    log_every: int  # ticks per log row; 0 = no log

    def log_rows(self) -> int:
        """Rows the log needs (0 without one)."""
        return int(log_rows(self.n_ticks, self.log_every))


def log_rows(n_ticks: int | npt.NDArray[np.int64], log_every: int | npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Rows ``fly_packed``'s log needs: n_ticks // log_every + 2, or 0 without a log (per flight, elementwise)."""
    return np.where(np.asarray(log_every) > 0, np.asarray(n_ticks) // np.maximum(log_every, 1) + 2, 0)


def pack_reference(reference: WaypointReference) -> tuple[FloatArray, int]:
    """Knot array (n, KNOT_COLS) and profile code of a waypoint reference."""
    if not isinstance(reference, WaypointReference):
        raise TypeError(f"the compiled loop flies a WaypointReference, got {type(reference).__name__}")
    knots = np.array([(t, *pos, yaw) for t, pos, yaw in reference.knots], dtype=np.float64)
    return knots.reshape(-1, KNOT_COLS), PROFILES.index(reference.profile)


def _contact_vector(limits: ContactLimits) -> FloatArray:
    """``models.kernels.advance``'s contact vector, as ``Flight`` builds it."""
    return np.array([float(limits.ground), limits.max_impact_speed_m_s,
                     math.cos(math.radians(limits.max_touchdown_tilt_deg)),
                     math.cos(math.radians(limits.max_tilt_deg))])


def _require(ok: bool, name: str, rule: str, value: object) -> None:
    if not ok:
        raise ValueError(f"{name} must be {rule}, got {value!r}")


def pack_flight(model: Model, controller: PaperPD | Cascade, reference: WaypointReference, x0: FloatArray,
                duration_s: float, *, dt_s: float = 1e-3, controller_rate_hz: float = 0.0,
                limits: ContactLimits | None = None, log_rate_hz: float | None = None) -> PackedFlight:
    """Check one flight's inputs and pack them; the schedule is ``simulate``'s (controller rate 0 = every step)."""
    if isinstance(controller, PaperPD):
        law = LAW_PAPER_PD
    elif isinstance(controller, Cascade):
        law = LAW_CASCADE
    else:
        raise TypeError(f"the compiled loop flies PaperPD or Cascade, got {type(controller).__name__}; "
                        "use mavquad.simulate for any other controller")
    knots, profile = pack_reference(reference)
    x = np.array(x0, dtype=np.float64)
    if x.shape != (N_STATES,) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be {N_STATES} finite numbers, got {x0!r}")
    _require(math.isfinite(dt_s) and dt_s > 0, "dt_s", "finite and > 0", dt_s)
    _require(math.isfinite(duration_s) and duration_s >= 0, "duration_s", "finite and >= 0", duration_s)
    _require(math.isfinite(controller_rate_hz) and controller_rate_hz >= 0, "controller_rate_hz",
             "finite and >= 0 (0: every step)", controller_rate_hz)
    _require(log_rate_hz is None or (math.isfinite(log_rate_hz) and log_rate_hz > 0), "log_rate_hz",
             "None or finite and > 0", log_rate_hz)
    every = 1 if controller_rate_hz <= 0 else max(1, round(1.0 / (controller_rate_hz * dt_s)))
    tick_s = dt_s * every
    log_every = 0 if log_rate_hz is None else max(1, round(1.0 / (log_rate_hz * tick_s)))
    return PackedFlight(model.kind, model.plant, law, controller._k, knots, profile, x, float(dt_s), every,
                        round(duration_s / tick_s), _contact_vector(limits or ContactLimits()), log_every)


def trajectory_from_log(log: FloatArray, outcome: EndReason, end_time_s: float) -> SimResult:
    """The log rows of ``fly_packed`` as ``simulate``'s result."""
    return SimResult(log[:, L_T].copy(), log[:, L_X:L_W].copy(), log[:, L_W:L_REF].copy(),
                     log[:, L_REF:L_YAW].copy(), log[:, L_YAW].copy(), outcome, end_time_s)


def fly(model: Model, controller: PaperPD | Cascade, reference: WaypointReference, x0: FloatArray,
        duration_s: float, *, dt_s: float = 1e-3, controller_rate_hz: float = 0.0,
        limits: ContactLimits | None = None, log_rate_hz: float | None = None) -> FlightSummary:
    """Fly ``reference`` from ``x0`` for ``duration_s`` in one compiled call; the numbers of ``simulate``.

    Same arguments as ``simulate``; the controller must be a ``PaperPD`` or ``Cascade`` and the
    reference a ``WaypointReference``. With ``log_rate_hz`` the summary carries the trajectory
    (``simulate``'s ``SimResult``, equal to it); without, nothing grows with the flight's length.
    """
    p = pack_flight(model, controller, reference, x0, duration_s, dt_s=dt_s, controller_rate_hz=controller_rate_hz,
                    limits=limits, log_rate_hz=log_rate_hz)
    log = np.empty((p.log_rows(), LOG_COLS))
    summary = np.empty(N_SUMMARY)
    rows = fly_packed(p.kind, p.plant, p.law, p.k, p.knots, len(p.knots), p.profile, p.x0, p.dt, p.every,
                      p.n_ticks, p.contact, p.log_every, log, summary)
    trajectory = None
    if p.log_every:
        trajectory = trajectory_from_log(log[:rows], END_REASONS[int(summary[S_OUTCOME])], float(summary[S_END_TIME]))
    return FlightSummary.from_row(summary, trajectory)
